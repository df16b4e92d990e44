//! Driving robots with a policy set from its files alone: each robot's active policy chosen
//! by the set's hysteresis on the forward command (and its speed gates on the robot's
//! measured forward speed), each policy's command clipped to the range it trained on, and
//! the phase clock of the trained gait nearest that command, carried across policy and
//! gait switches. The start / stop protocol and the G1 on a course use it.
//!
//! Per policy step with the command `(vx, vy, wz)`, for each robot:
//! - `a = select_gated(a, vx, u)` ([`PolicySet::select_gated`], `u` the robot's forward
//!   speed in its heading frame); the policy sees
//!   `(clip(vx, vx range of a), clip(vy, its vy range), clip(wz, its wz range))`;
//! - the gait `g` of policy `a` nearest its clipped `vx`; when `a` or `g` changes, the phase
//!   is kept, plus 0.5 when the two gaits' phase-0 touchdown feet differ;
//! - the policy step ([`PolicyStep`]), then `phi <- (phi + dt / T_g) mod 1` (the training
//!   task's clock).
use crate::deploy::{DeployStart, PolicyStep};
use crate::error::TrainError;
use crate::export::TrainedGait;
use crate::policy_set::PolicySet;
use chase_env::batch::BatchedSim;
use chase_env::gait::nearest_within;
use chase_env::spatial::{heading_velocity, yaw_of};
use chase_env::task::commands::slew;
use chase_env::Robot;

/// The state of a policy set driving a batch of robots.
pub struct SetDriver<'a> {
    set: &'a PolicySet,
    gaits: Vec<&'a [TrainedGait]>,
    ranges: Vec<[[f64; 2]; 3]>,
    /// Each robot's active policy (entry index).
    pub active: Vec<usize>,
    /// Each robot's gait of its active policy (index into its trained gaits).
    pub gait: Vec<usize>,
    /// Each robot's phase of its active gait, in [0, 1).
    pub phi: Vec<f64>,
    /// Each robot's policy switches so far.
    pub switches: Vec<usize>,
    /// Each robot's forward command after the set's slew (`PolicySet::forward_rate_limit`).
    pub forward: Vec<f64>,
    /// How long each robot's (slewed) forward command has stayed below its active
    /// policy's down threshold (s; `switch.down_hold_s`).
    below_s: Vec<f64>,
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
            active: vec![active; envs],
            gait: vec![0; envs],
            phi: vec![start.phase; envs],
            switches: vec![0; envs],
            forward: vec![first_vx; envs],
            below_s: vec![0.0; envs],
            dt,
            buffers: PolicyStep::for_policies(envs, robot.num_joints(), &set.policies),
        };
        let g = driver.nearest(active, set.command_for(active, first_vx));
        driver.gait = vec![g; envs];
        Ok((driver, start))
    }

    /// Policy step (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The trained gait of policy `policy` that the forward command `vx` picks: the nearest
    /// inside the policy's forward command range (`chase_env::gait::nearest_within`).
    fn nearest(&self, policy: usize, vx: f64) -> usize {
        nearest_within(self.gaits[policy], vx, self.ranges[policy][0], |g| g.speed)
            .expect("checked non-empty")
    }

    /// Robot `i`'s active gait.
    pub fn active_gait(&self, i: usize) -> &TrainedGait {
        &self.gaits[self.active[i]][self.gait[i]]
    }

    /// The slowest forward command robot `i`'s active policy follows (m/s): what a stop is
    /// heard as through the set's clip to the policy's forward range
    /// ([`PolicySet::command_for`]).
    pub fn forward_floor(&self, i: usize) -> f64 {
        self.set.command_for(self.active[i], 0.0).max(0.0)
    }

    /// The policy most robots run (the lower on a tie).
    pub fn most_active(&self) -> usize {
        let mut count = vec![0usize; self.set.entries.len()];
        for &a in &self.active {
            count[a] += 1;
        }
        (0..count.len())
            .max_by_key(|&p| (count[p], usize::MAX - p))
            .unwrap_or(0)
    }

    /// The most policy switches of any robot.
    pub fn max_switches(&self) -> usize {
        self.switches.iter().copied().max().unwrap_or(0)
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
    /// command the first robot's active policy saw.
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
        let envs = sim.num_envs();
        let mut seen = Vec::with_capacity(envs);
        for i in 0..envs {
            // The forward command moves toward the client's by at most rate x dt a step.
            self.forward[i] = match self.set.forward_rate_limit {
                Some(rate) => slew(self.forward[i], command[0], rate * self.dt),
                None => command[0],
            };
            let command = [self.forward[i], command[1], command[2]];
            let d = sim.data(i);
            let forward = heading_velocity(yaw_of(&d.qpos()[3..7]), d.qvel())[0];
            self.below_s[i] = if self.set.below_down(self.active[i], command[0]) {
                self.below_s[i] + self.dt
            } else {
                0.0
            };
            let next =
                self.set
                    .select_held(self.active[i], command[0], Some(forward), self.below_s[i]);
            if next != self.active[i] {
                self.below_s[i] = 0.0;
            }
            let c = self.command_for(next, command);
            let g = self.nearest(next, c[0]);
            if next != self.active[i] || g != self.gait[i] {
                let (old, new) = (self.active_gait(i), &self.gaits[next][g]);
                if new.phase_zero_touchdown != old.phase_zero_touchdown {
                    self.phi[i] = (self.phi[i] + 0.5).rem_euclid(1.0);
                }
                self.switches[i] += usize::from(next != self.active[i]);
                self.active[i] = next;
                self.gait[i] = g;
            }
            seen.push(c);
        }
        self.buffers.step_each(
            &self.set.policies,
            &self.active,
            robot,
            sim,
            &seen,
            &self.phi,
            after_substep,
        );
        for i in 0..envs {
            let period = self.active_gait(i).period;
            self.phi[i] = (self.phi[i] + self.dt / period).rem_euclid(1.0);
        }
        seen[0]
    }
}
