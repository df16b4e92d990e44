//! The `chase` command line: argument parsing and dispatch only; each verb (its flags and
//! what it prints) lives in its own module of [`cli`], the work in the crates.
use anyhow::Result;
use clap::{Parser, Subcommand};

mod cli;

#[derive(Parser)]
#[command(
    name = "chase",
    version,
    about = "Fast, controllable humanoid running on CPU"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    Sim(cli::sim::Args),
    Robot(cli::robot::Args),
    Bench(cli::bench::Args),
    Retarget(cli::retarget::Args),
    Train(cli::train::Args),
    Export(cli::export::Args),
    Play(cli::play::Args),
    Eval(cli::eval::Args),
    Course(cli::course::Args),
}

/// Runs the verb; an error prints as one `Error:` line with its causes (`{:#}`), never a
/// backtrace (one set in `RUST_BACKTRACE` is for panics), and exits 1, or 130 (the
/// shell's code for SIGINT) for a training run stopped by an interrupt after its
/// checkpoint.
fn main() -> std::process::ExitCode {
    match dispatch(Cli::parse().command) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {e:#}");
            let interrupted = matches!(
                e.downcast_ref::<chase_agents::error::TrainError>(),
                Some(chase_agents::error::TrainError::Interrupted { .. })
            );
            std::process::ExitCode::from(if interrupted { 130 } else { 1 })
        }
    }
}

fn dispatch(command: Command) -> Result<()> {
    match command {
        Command::Sim(args) => cli::sim::run(args),
        Command::Robot(args) => cli::robot::run(args),
        Command::Bench(args) => cli::bench::run(args),
        Command::Retarget(args) => cli::retarget::run(args),
        Command::Train(args) => cli::train::run(args),
        Command::Export(args) => cli::export::run(args),
        Command::Play(args) => cli::play::run(args),
        Command::Eval(args) => cli::eval::run(args),
        Command::Course(args) => cli::course::run(args),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_command_line_is_well_formed() {
        use clap::CommandFactory;
        super::Cli::command().debug_assert();
    }
}
