//! Driving robots with a policy set from its files alone: the active policy chosen by the
//! set's hysteresis on the forward command, each policy's command clipped to the range it
//! trained on, and the phase clock of the trained gait nearest that command, carried
//! across policy and gait switches. The start / stop protocol and the G1 on a course use it.
//!
//! Per policy step with the command `(vx, vy, wz)`:
//! - `a = select(a, vx)` ([`PolicySet::select`]); the policy sees
//!   `(clip(vx, vx range of a), clip(vy, its vy range), clip(wz, its wz range))`;
//! - the gait `g` of policy `a` nearest its clipped `vx`; when `a` or `g` changes, the phase
//!   is kept, plus 0.5 when the two gaits' phase-0 touchdown feet differ;
//! - the policy step ([`PolicyStep`]), then `phi <- (phi + dt / T_g) mod 1` (the training
//!   task's clock).
use crate::deploy::{nearest_by_speed, DeployStart, PolicyStep};
use crate::error::TrainError;
use crate::export::TrainedGait;
use crate::policy_set::PolicySet;
use chase_env::batch::BatchedSim;
use chase_env::Robot;

/// The state of a policy set driving a batch of robots.
pub struct SetDriver<'a> {
    set: &'a PolicySet,
    gaits: Vec<&'a [TrainedGait]>,
    ranges: Vec<[[f64; 2]; 3]>,
    /// The active policy (entry index).
    pub active: usize,
    /// The active policy's gait (index into its trained gaits).
    pub gait: usize,
    /// Phase of the active gait, in [0, 1).
    pub phi: f64,
    /// Policy switches so far.
    pub switches: usize,
    dt: f64,
    buffers: PolicyStep,
}

impl<'a> SetDriver<'a> {
    /// Checks that every policy of `set` observes the same layout at the same rate and lists
    /// its trained gaits and command ranges, and starts on the policy for the first forward
    /// command `first_vx`; returns the driver for `envs` robots and that policy's running
    /// start nearest its command.
    pub fn new(
        set: &'a PolicySet,
        robot: &Robot,
        first_vx: f64,
        envs: usize,
    ) -> Result<(SetDriver<'a>, DeployStart), TrainError> {
        let layout = &set.policies[0].metadata.observation;
        if let Some(p) = set
            .policies
            .iter()
            .find(|p| &p.metadata.observation != layout)
        {
            return Err(TrainError::Refused(format!(
                "{}: the policies observe different layouts (config {} vs {})",
                set.origin.display(),
                set.policies[0].metadata.config_hash,
                p.metadata.config_hash
            )));
        }
        let dt = set.policies[0].metadata.policy_dt;
        if let Some(p) = set.policies.iter().find(|p| p.metadata.policy_dt != dt) {
            return Err(TrainError::Refused(format!(
                "{}: the policies run at different rates ({} s vs {} s)",
                set.origin.display(),
                dt,
                p.metadata.policy_dt
            )));
        }
        let (mut gaits, mut ranges) = (vec![], vec![]);
        for (e, p) in set.entries.iter().zip(&set.policies) {
            match p.metadata.deployment.as_ref() {
                Some(d) if !d.gaits.is_empty() => {
                    gaits.push(&d.gaits[..]);
                    ranges.push(d.command_ranges);
                }
                _ => {
                    return Err(TrainError::Refused(format!(
                    "{}: policy {} lists no trained gait (no deployment record): export it again",
                    set.origin.display(),
                    e.name
                )))
                }
            }
        }
        let active = set.initial(first_vx);
        let start = DeployStart::new(
            &set.policies[active],
            robot,
            set.command_for(active, first_vx),
        )?;
        let mut driver = SetDriver {
            set,
            gaits,
            ranges,
            active,
            gait: 0,
            phi: start.phase,
            switches: 0,
            dt,
            buffers: PolicyStep::new(envs, robot.num_joints()),
        };
        driver.gait = driver.nearest(active, set.command_for(active, first_vx));
        Ok((driver, start))
    }

    /// Policy step (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The trained gait of policy `policy` nearest the forward command `vx`.
    fn nearest(&self, policy: usize, vx: f64) -> usize {
        nearest_by_speed(self.gaits[policy], vx, |g| g.speed).expect("checked non-empty")
    }

    /// The active gait.
    pub fn active_gait(&self) -> &TrainedGait {
        &self.gaits[self.active][self.gait]
    }

    /// The command the policy `policy` sees for the set-level `command`: each component
    /// clipped to the range it trained on (the forward one to its entry's range).
    pub fn command_for(&self, policy: usize, command: [f64; 3]) -> [f64; 3] {
        let r = &self.ranges[policy];
        // max/min, not clamp: a hand-edited range with lo > hi must not panic.
        [
            self.set.command_for(policy, command[0]),
            command[1].max(r[1][0]).min(r[1][1]),
            command[2].max(r[2][0]).min(r[2][1]),
        ]
    }

    /// One policy step of every robot of `sim` with the set-level `command`; returns the
    /// command the active policy saw.
    pub fn step(&mut self, robot: &Robot, sim: &mut BatchedSim, command: [f64; 3]) -> [f64; 3] {
        self.step_observed(robot, sim, command, &|_, _, _| {})
    }

    /// [`SetDriver::step`] with `after_substep` called after every physics step.
    pub fn step_observed(
        &mut self,
        robot: &Robot,
        sim: &mut BatchedSim,
        command: [f64; 3],
        after_substep: &(dyn Fn(usize, &mujoco_sys::Model, &mujoco_sys::Data) + Sync),
    ) -> [f64; 3] {
        let next = self.set.select(self.active, command[0]);
        let seen = self.command_for(next, command);
        let g = self.nearest(next, seen[0]);
        if next != self.active || g != self.gait {
            let (old, new) = (self.active_gait(), &self.gaits[next][g]);
            if new.phase_zero_touchdown != old.phase_zero_touchdown {
                self.phi = (self.phi + 0.5).rem_euclid(1.0);
            }
            self.switches += usize::from(next != self.active);
            self.active = next;
            self.gait = g;
        }
        self.buffers.step_observed(
            &self.set.policies[self.active],
            robot,
            sim,
            seen,
            self.phi,
            after_substep,
        );
        self.phi = (self.phi + self.dt / self.active_gait().period).rem_euclid(1.0);
        seen
    }
}
