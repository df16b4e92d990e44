"""Loads a chase policy with Python's torch.jit.load, reads the metadata from inside the
file, and checks its actions against the in-training actor means that `chase export
--samples` wrote. Exit status 0 when they agree to 1e-5.

    python3 scripts/check_policy.py POLICY.pt SAMPLES.json
"""
import json
import sys

import torch


def main(policy_path: str, samples_path: str) -> int:
    extra = {"chase_metadata.json": ""}
    module = torch.jit.load(policy_path, map_location="cpu", _extra_files=extra)
    meta = json.loads(extra["chase_metadata.json"])
    obs_dim = sum(size for _, size, _ in meta["observation"]) * (1 + meta.get("observation_history", 0)) + sum(
        size for _, size, _ in meta.get("observation_tail", [])
    )
    act_dim = len(meta["joint_names"])
    samples = json.load(open(samples_path))
    rows = samples["rows"]
    obs = torch.tensor(samples["observations"], dtype=torch.float32).view(rows, obs_dim)
    want = torch.tensor(samples["actor_mean"], dtype=torch.float32).view(rows, act_dim)
    with torch.no_grad():
        got = module(obs)
    assert got.shape == want.shape, f"{policy_path}: output {tuple(got.shape)}, want {tuple(want.shape)}"
    worst = (got - want).abs().max().item()
    print(
        f"{policy_path}: torch {torch.__version__}, {act_dim} joints ({meta['joint_names'][0]} .. "
        f"{meta['joint_names'][-1]}), {obs_dim} observations, policy dt {meta['policy_dt']} s; "
        f"{rows} rows, largest difference from the training actor mean {worst:.2e}"
    )
    return 0 if worst <= 1e-5 else 1


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    sys.exit(main(sys.argv[1], sys.argv[2]))
