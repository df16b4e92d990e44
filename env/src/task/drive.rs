//! Closed-loop commands: a share of the training environments hear a command source that
//! watches its robot and answers what it does, as the autonomy stack does on an obstacle
//! course (`chase_autonomy::drive` runs the stack on virtual courses beside each driven
//! robot). The open-loop groups and the command replay (`super::replay`) hear commands that
//! ignore the robot; a driven environment hears the brake for a wall it is running into
//! (down to the task's `vx` range) and the sidestep back when it drifted out.
//!
//! Each policy step, after the physics and before the next observation, every driven
//! environment that goes on is asked for its command in parallel ([`CommandDrive::command`],
//! from its planar state [`DriveState`]); an environment that resets starts a new drive
//! ([`CommandDrive::start`]) and is asked at once from its reset state. The command is
//! clipped to the task's ranges, the forward one reached through `task.vx_rate_limit` as
//! every other command, and no group's P control or resample overrides it.
//!
//! A drive's state is not part of the task's snapshot: [`CommandDrive::restart`] starts
//! every drive anew under an epoch number, and a training run restarts them at each
//! checkpoint of its schedule (`checkpoint_every`) and after restoring any checkpoint, so
//! that a run resumed from a checkpoint of the schedule goes on bit for bit (from a stop
//! between them it drives fresh courses, and says so).

/// A driven environment's planar state after a physics step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveState {
    /// Episode time (s).
    pub time: f64,
    /// World pose of the base: x, y (m), yaw (rad).
    pub pose: [f64; 3],
    /// The base's velocity in its heading frame: forward, lateral (m/s), yaw rate (rad/s).
    pub velocity: [f64; 3],
}

/// A source of closed-loop commands for some of the environments. Calls for different
/// environments may come from several threads at once.
pub trait CommandDrive: Send + Sync {
    /// Whether environment `env` hears this source.
    fn drives(&self, env: usize) -> bool;
    /// Environment `env` began a new episode: its next command begins a new drive from
    /// where it stands.
    fn start(&self, env: usize);
    /// The body command (vx, vy, yaw rate) for environment `env` now, at its state
    /// `state`.
    fn command(&self, env: usize, state: &DriveState) -> [f64; 3];
    /// Starts every drive anew under `epoch` (a training run's iteration at a
    /// checkpoint): the drives after it depend only on the epoch and the environments'
    /// states.
    fn restart(&self, epoch: u64);
}

impl super::RunningTask {
    /// The task with closed-loop commands for the environments `drive` drives: every
    /// environment is reset again so that the first episodes hear it too.
    pub fn with_command_drive(mut self, drive: std::sync::Arc<dyn CommandDrive>) -> Self {
        self.drive = Some(drive);
        crate::vec_env::VecEnv::reset_all(&mut self);
        self
    }

    /// Starts every drive anew under `epoch` and gives each driven environment its first
    /// command of the new drive (nothing without a drive).
    pub fn restart_drives(&mut self, epoch: u64) {
        let Some(d) = self.drive.clone() else {
            return;
        };
        d.restart(epoch);
        for i in (0..crate::vec_env::VecEnv::num_envs(self)).filter(|&i| d.drives(i)) {
            let c = d.command(i, &self.drive_state(i));
            self.hear_drive(i, c);
        }
    }

    /// Environment `i`'s planar state for its drive.
    pub(super) fn drive_state(&self, i: usize) -> DriveState {
        let d = self.sim.data(i);
        let q = d.qpos();
        DriveState {
            time: self.tasks[i].steps as f64 * self.dt(),
            pose: [q[0], q[1], crate::spatial::yaw_of(&q[3..7])],
            velocity: self.base_velocity(i),
        }
    }

    /// Environment `i` hears the drive's `command`: clipped to the command ranges, the
    /// forward one as the rate limit's target when there is one, no group's P control and
    /// no resample after it.
    pub(super) fn hear_drive(&mut self, i: usize, command: [f64; 3]) {
        let t = &mut self.tasks[i];
        t.leave_command_groups();
        // The command shapes the (adjusted) reference the cached outputs were made with.
        t.cache = None;
        self.hear_command(i, command);
    }

    /// A reset environment's new drive and its first command (nothing when `i` is not
    /// driven).
    pub(super) fn start_drive(&mut self, i: usize) {
        let Some(d) = self.drive.clone().filter(|d| d.drives(i)) else {
            return;
        };
        d.start(i);
        let c = d.command(i, &self.drive_state(i));
        self.hear_drive(i, c);
    }

    /// The drive's commands of the environments in `going_on` (the others: None), asked in
    /// parallel on the batch's pool.
    pub(super) fn drive_commands(&self, going_on: &[bool]) -> Vec<Option<[f64; 3]>> {
        use rayon::prelude::*;
        let Some(d) = &self.drive else {
            return vec![None; going_on.len()];
        };
        self.sim.pool().install(|| {
            going_on
                .par_iter()
                .enumerate()
                .map(|(i, &on)| (on && d.drives(i)).then(|| d.command(i, &self.drive_state(i))))
                .collect()
        })
    }
}
