//! Resets on the reference and the stance-frame latch of the running task.
//!
//! An episode starts on a random node of its gait's two-step cycle (mirrored for the
//! second step), 3 cm above the node's height, with the phase clock set to the node's
//! time; the stance-foot frame of the outputs is latched at the reset and again whenever
//! the reference enters a new single support. A share of resets (`standing_reset_share`)
//! starts from the default standing pose at rest instead (3 cm up, joints offset by up to
//! [`STANDING_JOINT_NOISE`]), at phase 0 of the command's gait.
use super::state::EnvTask;
use super::{commands, RunningTask, REWARD_TERMS};
use crate::spatial::yaw_of;
use rand::Rng;

/// Largest offset of each actuated joint from the default pose in a standing reset (rad).
pub const STANDING_JOINT_NOISE: f64 = 0.1;

impl RunningTask {
    /// Starts a new episode in environment `i`: a command, a gait (the slowest with
    /// probability `slowest_reset_share`, else the command's), and a random node of the
    /// gait's two-step cycle as the state, 3 cm above its height.
    pub(super) fn reset_env(&mut self, i: usize) {
        let robot = self.sim.robot().clone();
        let n_gaits = self.library.gaits.len();
        let rng = &mut self.sim_rng(i);
        let draw = commands::draw(&self.config, rng);
        let slowest = rng.random_bool(self.config.slowest_reset_share);
        let resample = commands::resample_delay(&self.config, rng);
        let gi = match (slowest, self.config.reset_gait_speed) {
            (true, Some(speed)) => self.reset_gait_index(speed),
            (true, None) => 0,
            (false, _) => self.gait_index(draw.command[0]),
        };
        let share = self.config.standing_reset_share;
        let standing = share > 0.0 && rng.random_bool(share);
        let gi = if standing {
            self.gait_index(draw.command[0])
        } else {
            gi
        };
        let g = &self.library.gaits[gi.min(n_gaits - 1)];
        let (q, v, t0) = if standing {
            let mut q = robot.default_qpos.clone();
            for &a in &robot.qpos_adr {
                q[a] += rng.random_range(-STANDING_JOINT_NOISE..STANDING_JOINT_NOISE);
            }
            // 3 cm up, as the resets on the reference: a noisy ankle keeps its foot out of
            // the floor.
            q[2] += 0.03;
            (q, vec![0.0; robot.model.nv()], 0.0)
        } else {
            let nodes = g.nodes.q.len() - 1;
            let k = rng.random_range(0..2 * nodes);
            let (mirrored, node) = (k >= nodes, k % nodes);
            let mut q = g.nodes.q[node].clone();
            let mut v = g.nodes.v[node].clone();
            if mirrored {
                let (q0, v0) = (q.clone(), v.clone());
                robot.mirror.qpos(&q0, &mut q);
                robot.mirror.qvel(&v0, &mut v);
            }
            q[0] = 0.0;
            q[1] = 0.0;
            q[2] += 0.03;
            let t0 = g.nodes.t[node] + if mirrored { g.step_duration() } else { 0.0 };
            (q, v, t0)
        };
        // The replay group, drawn after every other draw of the reset.
        let replay = match (&self.config.replay, &self.recording) {
            (Some(r), Some(rec)) if r.share > 0.0 && rng.random_bool(r.share) => {
                let sequence = rng.random_range(0..rec.sequences.len());
                let start = rng.random_range(0..rec.sequences[sequence].len());
                Some(super::replay::ReplayState { sequence, start })
            }
            _ => None,
        };
        self.sim.reset(i, &q, &v);
        let mut command = draw.command;
        // A transition reset with a rate limit starts its command at the reset gait's
        // speed and ramps to the drawn one.
        let vx_target = match self.config.vx_rate_limit {
            Some(_) if slowest && !standing => {
                let [lo, hi] = self.config.vx;
                command[0] = g.speed.clamp(lo, hi);
                Some(draw.command[0])
            }
            _ => None,
        };
        let (heading_control, lateral, weave) = match replay {
            Some(_) => (false, None, None),
            None => (draw.heading_control, draw.lateral, draw.weave),
        };
        if heading_control {
            command[2] = commands::yaw_rate_command(&self.config, true, yaw_of(&q[3..7]), 0.0);
        }
        self.tasks[i] = EnvTask {
            phase_offset: t0,
            command,
            heading_control,
            lateral,
            weave,
            replay,
            next_resample: resample,
            prev_action: vec![0.0; robot.num_joints()],
            action: vec![0.0; robot.num_joints()],
            latch_key: (usize::MAX, false),
            reward_terms: vec![0.0; REWARD_TERMS.len()],
            gait: Some(gi.min(n_gaits - 1)),
            vx_target,
            ..EnvTask::default()
        };
        self.weave_commands(i);
        self.replay_commands(i, 0.0);
        // The clock starts on the reset gait and carries over into the command's.
        self.sync_gait(i);
        self.latch(i, true);
        self.start_drive(i);
    }

    /// Carries the phase clock over when the command picks another gait than the one the
    /// clock runs on: the phase stays where it is (plus one half-stride when the two gaits'
    /// first stance feet differ, so the same foot stays in stance), only its rate changes
    /// to the new gait's period. So a walk -> run transition (different periods, 1.5 s
    /// and 0.6 s) continues the step in progress instead of jumping to another part of the
    /// cycle.
    pub(super) fn sync_gait(&mut self, i: usize) {
        let gi = self.gait_index(self.tasks[i].command[0]);
        let dt = self.dt();
        let t = &self.tasks[i];
        match t.gait {
            Some(old) if old != gi => {
                let (g_old, g_new) = (&self.library.gaits[old], &self.library.gaits[gi]);
                let mut phi = t.phase(g_old, dt);
                if g_old.stance != g_new.stance {
                    phi = (phi + 0.5).rem_euclid(1.0);
                }
                let elapsed = t.steps as f64 * dt;
                let offset = phi * g_new.period() - elapsed;
                let t = &mut self.tasks[i];
                t.phase_offset = offset;
                t.gait = Some(gi);
                t.cache = None;
            }
            Some(_) => {}
            None => self.tasks[i].gait = Some(gi),
        }
    }

    /// A per-episode stream derived from the environment's own RNG state.
    pub(super) fn sim_rng(&mut self, i: usize) -> rand_pcg::Pcg64Mcg {
        let seed: u64 = self.sim.env(i).rng.clone().random();
        use rand::SeedableRng;
        rand_pcg::Pcg64Mcg::seed_from_u64(
            seed ^ self.tasks[i].steps ^ (i as u64) << 32 ^ self.sim.data(i).time().to_bits(),
        )
    }

    /// The index of the gait a forward command `vx` picks: the nearest inside the task's
    /// `vx` range ([`crate::gait::nearest_within`]).
    pub(super) fn gait_index(&self, vx: f64) -> usize {
        crate::gait::nearest_within(&self.library.gaits, vx, self.config.vx, |g| g.speed)
            .unwrap_or(0)
    }

    /// The gait a forward command `vx` picks ([`RunningTask::gait_index`]).
    pub(super) fn command_gait(&self, vx: f64) -> &crate::gait::Gait {
        &self.library.gaits[self.gait_index(vx)]
    }

    /// The index of the gait nearest `speed` over the whole library: the transition
    /// resets' gait (`reset_gait_speed`), which may lie outside the command range.
    fn reset_gait_index(&self, speed: f64) -> usize {
        let g = self.library.nearest(speed);
        self.library
            .gaits
            .iter()
            .position(|x| std::ptr::eq(x, g))
            .unwrap_or(0)
    }

    /// Latches the stance-foot frame when the reference enters a new single support.
    /// Returns whether the frame was (re)latched.
    pub(super) fn latch(&mut self, i: usize, force: bool) -> bool {
        let (domain, stance, mirrored) = match &self.tasks[i].cache {
            Some((r, _, _)) => (r.domain, r.stance, r.mirrored),
            None => {
                let t = &self.tasks[i];
                let g = self.command_gait(t.command[0]);
                let r = g.eval(
                    t.phase(g, self.dt()),
                    &self.sim.robot().mirror,
                    &self.frame_partners,
                );
                (r.domain, r.stance, r.mirrored)
            }
        };
        let key = (stance, mirrored);
        let t = &mut self.tasks[i];
        if force || (domain == 0 && key != t.latch_key) {
            let d = self.sim.data(i);
            let foot = self.sim.robot().foot_bodies[stance];
            let p = [
                d.xpos()[3 * foot],
                d.xpos()[3 * foot + 1],
                d.xpos()[3 * foot + 2],
            ];
            t.latch_pos = p;
            t.latch_yaw = yaw_of(&d.xquat()[4 * foot..4 * foot + 4]);
            t.foot_touchdown = p;
            t.latch_key = key;
            t.cache = None;
            return true;
        }
        false
    }
}
