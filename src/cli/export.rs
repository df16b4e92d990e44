//! `chase export`: a training run's checkpoint as self-describing TorchScript.
use anyhow::Result;
use chase_agents::play::export_run;
use chase_env::provenance::write_atomic;
use std::path::PathBuf;

/// Export a training run's checkpoint as self-describing TorchScript.
#[derive(clap::Args)]
pub struct Args {
    /// The run folder (holds run.json and model.ot), relative to the working directory.
    run: PathBuf,
    /// Output file (default RUN/policy.pt).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write the compared observations and in-training actor means as JSON (what
    /// `scripts/check_policy_python` feeds to Python's `torch.jit.load`).
    #[arg(long)]
    samples: Option<PathBuf>,
}

/// Exports, reports the reloaded file's agreement with the actor; a mismatch is refused
/// before the file is moved into place.
pub fn run(args: Args) -> Result<()> {
    let out = args.out.unwrap_or_else(|| args.run.join("policy.pt"));
    // Replacing an earlier export is what --out is for; replacing some other file is not.
    for (flag, path, ext) in [
        ("--out", Some(&out), "pt"),
        ("--samples", args.samples.as_ref(), "json"),
    ] {
        if let Some(p) = path.filter(|p| p.is_file()) {
            anyhow::ensure!(
                p.extension().is_some_and(|e| e == ext),
                "{flag} {}: a file that is not a .{ext} is there; not replaced",
                p.display()
            );
        }
    }
    // An existing --samples file is replaced only when it is an earlier samples file (a
    // run's own run.json or checkpoint.json is a .json too).
    if let Some(p) = args.samples.as_ref().filter(|p| p.is_file()) {
        let earlier = std::fs::read_to_string(p)
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .is_some_and(|v| v.get("rows").is_some() && v.get("max_abs_diff").is_some());
        anyhow::ensure!(
            earlier,
            "--samples {}: a file that is not an earlier samples file is there; not replaced",
            p.display()
        );
    }
    if let Some(samples) = &args.samples {
        let same = crate::cli::same_path(samples, &out);
        anyhow::ensure!(
            !same,
            "--samples {}: the same file as the policy (--out); give it another path",
            samples.display()
        );
    }
    anyhow::ensure!(
        out.extension().is_some_and(|e| e == "pt"),
        "--out {}: an exported policy is a TorchScript .pt file",
        out.display()
    );
    let (meta, agreement) = export_run(&crate::cli::input(&args.run), &out)?;
    println!(
        "wrote {} ({} joints, {} observations, config {}); reloaded, its actions on {} \
         running-task observations differ from the training actor mean by at most {:.1e}",
        out.display(),
        meta.joint_names.len(),
        meta.obs_dim(),
        meta.config_hash,
        agreement.rows,
        agreement.max_abs_diff
    );
    if let Some(path) = args.samples {
        write_atomic(&path, serde_json::to_string(&agreement)?.as_bytes())?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
