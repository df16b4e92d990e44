//! `chase robot`: the joint table and the assembled scene.
use anyhow::Result;
use chase_env::provenance::write_atomic;
use chase_env::Robot;
use std::path::PathBuf;

/// Print the robot's joint table and write the assembled scene MJCF.
#[derive(clap::Args)]
pub struct Args {
    /// Robot config.
    /// Relative to the working directory; the default falls back to the repository root's
    /// file when the working directory has none.
    #[arg(long, default_value = crate::cli::ROBOT)]
    robot: PathBuf,
    /// Where to write the scene XML.
    #[arg(long, default_value = "runs/robot/g1_scene.xml")]
    xml: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    // --xml replaces an earlier scene, never the config or another file.
    if args.xml.is_file() {
        anyhow::ensure!(
            args.xml.extension().is_some_and(|e| e == "xml"),
            "--xml {}: a file that is not an .xml is there; not replaced",
            args.xml.display()
        );
    }
    let robot = Robot::from_config_file(&crate::cli::input_or_default(
        &args.robot,
        crate::cli::ROBOT,
    ))?;
    println!(
        "{:>3} {:<28} {:>8} {:>8} {:>8} {:>7} {:>7} {:>6}",
        "#", "joint", "default", "K", "D", "effort", "scale", "mirror"
    );
    for (i, n) in robot.joint_names.iter().enumerate() {
        let p = robot.mirror.joint_partner[i];
        println!(
            "{:>3} {:<28} {:>8.3} {:>8.3} {:>8.3} {:>7.1} {:>7.4} {:>+3}{:>3}",
            i,
            n,
            robot.default_joint_pos[i],
            robot.kp[i],
            robot.kd[i],
            robot.effort[i],
            robot.action_scale[i],
            robot.mirror.joint_sign[i] as i32,
            p
        );
    }
    println!(
        "model: {} kB, {} geoms, feet {:?}",
        robot.model.size_bytes() / 1024,
        robot.model.ngeom(),
        robot.foot_geoms
    );
    write_atomic(&args.xml, robot.xml.as_bytes())?;
    println!("wrote {}", args.xml.display());
    Ok(())
}
