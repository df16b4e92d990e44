"""Runs an exported chase policy in Python MuJoCo on mjlab's own G1 MJCF, from the policy
file alone (in the manner of unitree_rl_gym's deploy_mujoco.py).

    python3 scripts/run_policy_mujoco.py POLICY.pt --xml path/to/mjlab/.../g1.xml
        [--speed 3.6] [--seconds 20] [--start running|standing] [--timestep 0.001]
        [--no-self-collision]

Everything comes from the metadata inside the file (`extra/chase_metadata.json`, format 2 to 6):
the joints and their order, default pose, action scales, PD gains, effort limits and
armature, the PD law, the observation layout and scales, the phase convention and period,
the welded joints of the robot config, a running start, and (format 3) the frames of
observation history the policy reads behind the current one, and (format 4) the
observation tail after the frames: the base's body-frame linear velocity, which a robot reads
from its state estimator and this script from MuJoCo (format 5 adds the noise it trained
with, which a client need not add; format 6 a second tail term, the leaky integral of the
planar velocity error in the heading frame with its time constant
`velocity_error_integral_s`, computed here as the metadata says). The model is mjlab's MJCF with
those joints welded (deleted from the tree), a floor, mjlab's FULL_COLLISION contacts
(every `*_collision` geom against every other, condim 3 with priority 1 on the foot
capsules) unless --no-self-collision, and the PD torques applied every physics step.
Prints one JSON line: seconds up, forward speed over the last 5 s, smallest leg clearance.
"""
import argparse
import json
import math
import re
import sys

import mujoco
import numpy as np
import torch

EXPECTED_LAYOUT = [
    "base_angular_velocity",
    "projected_gravity",
    "command_vx_vy_yaw_rate",
    "joint_position_minus_default",
    "joint_velocity",
    "previous_action",
    "gait_phase_sin_cos",
]
VELOCITY_TERM = ["base_linear_velocity_body", 3, 1.0]
ERROR_INTEGRAL_TERM = ["velocity_error_integral_heading", 2, 5.0]
KNOWN_TAILS = [[], [VELOCITY_TERM], [VELOCITY_TERM, ERROR_INTEGRAL_TERM]]
FOOT = re.compile(r"^(left|right)_foot[1-7]_collision$")
LEG = re.compile(r"^(left|right)_(hip|thigh|shin|linkage_brace|foot)")


def load_policy(path):
    extra = {"chase_metadata.json": ""}
    module = torch.jit.load(path, _extra_files=extra)
    meta = json.loads(extra["chase_metadata.json"])
    if meta.get("format", 1) < 2 or meta.get("deployment") is None:
        sys.exit(f"{path}: metadata format {meta.get('format')} has no deployment record; re-export it")
    names = [o[0] for o in meta["observation"]]
    if names != EXPECTED_LAYOUT:
        sys.exit(f"{path}: unknown observation layout {names}")
    tail = [list(t) for t in meta.get("observation_tail", [])]
    if tail not in KNOWN_TAILS:
        sys.exit(f"{path}: unknown observation tail {tail}")
    if (ERROR_INTEGRAL_TERM in tail) != (meta.get("velocity_error_integral_s") is not None):
        sys.exit(f"{path}: the error integral's term and its time constant come together")
    return module, meta


def build_model(xml, meta, timestep, self_collision):
    dep = meta["deployment"]
    rc = dep["robot_config"]
    spec = mujoco.MjSpec.from_file(xml)
    for name in rc["welded_joints"]:
        spec.delete(spec.joint(name))
    for a in list(spec.actuators):
        spec.delete(a)
    for s in list(spec.sensors):
        spec.delete(s)
    for g in spec.geoms:
        if not g.name.endswith("_collision"):
            continue
        foot = bool(FOOT.match(g.name))
        g.contype = 1 if self_collision else 0
        g.conaffinity = 1
        g.condim = 3 if foot else 1
        g.priority = 1 if foot else 0
        if foot:
            g.friction = [rc["collision"]["foot_friction"], 0.005, 0.0001]
    spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0, 0, 0.05],
        contype=1,
        conaffinity=0 if self_collision else 1,
    )
    spec.option.timestep = timestep
    model = spec.compile()
    for j, name in enumerate(meta["joint_names"]):
        model.dof_armature[model.joint(name).dofadr[0]] = dep["armature"][j]
    return model


def leg_pairs(model):
    legs = {"left": [], "right": []}
    for g in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        m = LEG.match(name)
        if m and name.endswith("_collision"):
            legs[m.group(1)].append(g)
    return [(a, b) for a in legs["left"] for b in legs["right"]]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy")
    ap.add_argument("--xml", required=True, help="mjlab's G1 MJCF (asset_zoo/robots/unitree_g1/xmls/g1.xml)")
    ap.add_argument("--speed", type=float, default=3.6)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--start", choices=["running", "standing"], default="running")
    ap.add_argument("--timestep", type=float, default=0.001)
    ap.add_argument("--no-self-collision", action="store_true")
    args = ap.parse_args()

    module, meta = load_policy(args.policy)
    dep = meta["deployment"]
    model = build_model(args.xml, meta, args.timestep, not args.no_self_collision)
    data = mujoco.MjData(model)
    names = meta["joint_names"]
    qadr = np.array([model.joint(n).qposadr[0] for n in names])
    vadr = np.array([model.joint(n).dofadr[0] for n in names])
    default = np.array(meta["default_joint_pos"])
    scale = np.array(meta["action_scale"])
    kp, kd = np.array(meta["kp"]), np.array(meta["kd"])
    effort = np.array(dep["effort_limit"])
    decimation = round(meta["policy_dt"] / args.timestep)
    if abs(decimation * args.timestep - meta["policy_dt"]) > 1e-9:
        sys.exit(f"--timestep {args.timestep} does not divide the policy step {meta['policy_dt']}")

    # The command picks the nearest gait (and start) inside the policy's forward range
    # (to 1e-6 m/s: the 0 m/s gait stores -9e-18), the nearest of all when none is inside
    # (the metadata's phase_convention).
    lo, hi = dep["command_ranges"][0]

    def pick(items):
        inside = [x for x in items if lo - 1e-6 <= x["speed"] <= hi + 1e-6] or items
        return min(inside, key=lambda x: abs(x["speed"] - args.speed))

    gait = pick(dep["gaits"])
    period = gait["period"]
    if args.start == "running":
        start = pick(dep["running_starts"])
        qpos, qvel = np.array(start["qpos"]), np.array(start["qvel"])
        # Map the start onto this model by joint name.
        data.qpos[:7] = qpos[:7]
        data.qvel[:6] = qvel[:6]
        for k, n in enumerate(dep["qpos_joint_names"]):
            data.qpos[model.joint(n).qposadr[0]] = qpos[7 + k]
            data.qvel[model.joint(n).dofadr[0]] = qvel[6 + k]
        phase0 = start["phase"]
    else:
        data.qpos[:7] = [0, 0, rc_base_height(meta), 1, 0, 0, 0]
        data.qpos[qadr] = default
        phase0 = 0.0
    mujoco.mj_forward(model, data)

    pairs = leg_pairs(model)
    action = np.zeros(len(names))
    # The policy's input is this step's frame and the `observation_history` frames of the
    # previous steps, newest first; at the start the missing ones repeat the oldest there is.
    history = meta.get("observation_history", 0)
    past = []
    steps = round(args.seconds / meta["policy_dt"])
    window = round(5.0 / meta["policy_dt"])
    speeds, clearance, up_s = [], 0.1, 0.0
    cmd_scale = np.array(meta["command_scale"])
    # The velocity error integral (format 6): zeta_0 = 0, then
    # zeta_k = lambda zeta_{k-1} + (1 - lambda) (c_{k-1} - v_k), v_k the heading-frame velocity.
    integral_s = meta.get("velocity_error_integral_s")
    zeta, last_command = np.zeros(2), None
    for k in range(steps):
        t = k * meta["policy_dt"]
        phi = ((t + phase0 * period) / period) % 1.0
        quat = data.qpos[3:7]
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, quat)
        gravity = rot.reshape(3, 3).T @ np.array([0.0, 0.0, -1.0])
        command = np.array([args.speed, 0.0, 0.0])
        if integral_s is not None and last_command is not None:
            lam = math.exp(-meta["policy_dt"] / integral_s)
            yaw_now = math.atan2(2 * (quat[0] * quat[3] + quat[1] * quat[2]), 1 - 2 * (quat[2] ** 2 + quat[3] ** 2))
            c, s = math.cos(yaw_now), math.sin(yaw_now)
            v = np.array([c * data.qvel[0] + s * data.qvel[1], -s * data.qvel[0] + c * data.qvel[1]])
            zeta = lam * zeta + (1 - lam) * (last_command[:2] - v)
        last_command = command
        obs = np.concatenate([
            data.qvel[3:6],
            gravity,
            cmd_scale * command,
            data.qpos[qadr] - default,
            0.05 * data.qvel[vadr],
            action,
            [math.sin(2 * math.pi * phi), math.cos(2 * math.pi * phi)],
        ]).astype(np.float32)
        frames = [obs] + past + [past[-1] if past else obs] * (history - len(past))
        if meta.get("observation_tail"):
            # The body-frame linear velocity of the free joint, R(q)^T v_world.
            frames.append((rot.reshape(3, 3).T @ data.qvel[0:3]).astype(np.float32))
            if integral_s is not None:
                frames.append((ERROR_INTEGRAL_TERM[2] * zeta).astype(np.float32))
        policy_input = np.concatenate(frames)
        past = ([obs] + past)[:history]
        with torch.no_grad():
            action = module(torch.from_numpy(policy_input)[None]).numpy()[0].astype(np.float64)
        target = default + scale * action
        for _ in range(decimation):
            tau = np.clip(kp * (target - data.qpos[qadr]) - kd * data.qvel[vadr], -effort, effort)
            data.qfrc_applied[:] = 0.0
            data.qfrc_applied[vadr] = tau
            mujoco.mj_step(model, data)
        if data.qpos[2] < 0.25 or not np.all(np.isfinite(data.qpos)):
            break
        up_s = t + meta["policy_dt"]
        for a, b in pairs:
            clearance = min(clearance, mujoco.mj_geomDistance(model, data, a, b, 0.1, None))
        yaw = math.atan2(2 * (quat[0] * quat[3] + quat[1] * quat[2]), 1 - 2 * (quat[2] ** 2 + quat[3] ** 2))
        speeds.append(math.cos(yaw) * data.qvel[0] + math.sin(yaw) * data.qvel[1])
    last = speeds[-window:] if up_s >= args.seconds - 1e-9 else []
    print(json.dumps({
        "policy": args.policy,
        "mujoco": mujoco.__version__,
        "start": args.start,
        "speed_command": args.speed,
        "timestep": args.timestep,
        "self_collision": not args.no_self_collision,
        "seconds_up": round(up_s, 3),
        "ran_whole_time": up_s >= args.seconds - 1e-9,
        "forward_speed_last_5s": float(np.mean(last)) if last else None,
        "min_leg_clearance_m": clearance,
    }))


def rc_base_height(meta):
    return meta["deployment"]["robot_config"]["base_height"]


if __name__ == "__main__":
    main()
