//! The actor's observation history: the policy input is the actor frame of this step
//! followed by the frames of the `H` previous policy steps, newest first,
//!
//! `o_t = [f_t, f_{t-1}, ..., f_{t-H}]`, of size `A (H + 1)` for an actor frame of `A`
//! numbers ([`super::ACTOR_OBS`]).
//!
//! A frame is stored as the policy saw it (noise included). An episode younger than `H`
//! steps has fewer frames: the missing ones repeat its oldest (at the first step, `f_0`
//! fills every slot). `H = 0` is the single-frame observation of the paper's actor.
//!
//! The history is the policy's only view of how its state moves over more than one step:
//! the actor observes no linear velocity, and one frame leaves the lateral velocity to be
//! read from the joint velocities alone.

/// Size of the stacked observation of `history` past frames of `frame` numbers each.
pub const fn stacked_size(frame: usize, history: usize) -> usize {
    frame * (history + 1)
}

/// Writes the past part of a stacked observation: `out` (of `history` frames of
/// `frame.len()` numbers) gets the frames of `past` (newest first, at most `history`),
/// the slots `past` lacks repeating its oldest frame, or `frame` (the current one) when
/// `past` is empty.
pub fn write_past(frame: &[f32], past: &[f32], history: usize, out: &mut [f32]) {
    let a = frame.len();
    debug_assert_eq!(out.len(), a * history);
    let have = (past.len() / a).min(history);
    out[..have * a].copy_from_slice(&past[..have * a]);
    let fill = if have == 0 {
        frame
    } else {
        &past[(have - 1) * a..have * a]
    };
    for slot in out[have * a..].chunks_exact_mut(a) {
        slot.copy_from_slice(fill);
    }
}

/// Puts `frame` in front of `past` (newest first) and keeps at most `history` frames.
pub fn push(past: &mut Vec<f32>, frame: &[f32], history: usize) {
    if history == 0 {
        past.clear();
        return;
    }
    let a = frame.len();
    past.splice(0..0, frame.iter().copied());
    past.truncate(a * history);
}

/// The actor's frame histories of a batch of robots, for a driver outside the task (the
/// deployed protocols): one [`push`] per policy step, a robot's history cleared when it
/// starts again.
#[derive(Debug, Clone)]
pub struct FrameHistory {
    frame: usize,
    history: usize,
    past: Vec<Vec<f32>>,
}

impl FrameHistory {
    /// Empty histories of `history` frames of `frame` numbers for `robots` robots.
    pub fn new(robots: usize, frame: usize, history: usize) -> FrameHistory {
        FrameHistory {
            frame,
            history,
            past: vec![Vec::with_capacity(frame * history); robots],
        }
    }

    /// Frames kept per robot.
    pub fn history(&self) -> usize {
        self.history
    }

    /// Writes robot `i`'s stacked observation of `h <= history` past frames behind
    /// `frame` into `out` (of [`stacked_size`]`(frame, h)` numbers).
    pub fn stack(&self, i: usize, frame: &[f32], h: usize, out: &mut [f32]) {
        assert!(
            h <= self.history,
            "{h} frames asked of a history of {}",
            self.history
        );
        debug_assert_eq!(frame.len(), self.frame);
        let (now, past) = out.split_at_mut(self.frame);
        now.copy_from_slice(frame);
        write_past(frame, &self.past[i], h, past);
    }

    /// Records robot `i`'s frame of this step.
    pub fn push(&mut self, i: usize, frame: &[f32]) {
        push(&mut self.past[i], frame, self.history);
    }

    /// Forgets robot `i`'s frames (a new episode).
    pub fn clear(&mut self, i: usize) {
        self.past[i].clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_stack_newest_first_and_a_young_episode_repeats_its_oldest() {
        let mut h = FrameHistory::new(1, 2, 3);
        let mut out = vec![0.0; stacked_size(2, 3)];
        h.stack(0, &[1.0, 1.5], 3, &mut out);
        assert_eq!(out, [1.0, 1.5, 1.0, 1.5, 1.0, 1.5, 1.0, 1.5]);
        h.push(0, &[1.0, 1.5]);
        h.push(0, &[2.0, 2.5]);
        h.stack(0, &[3.0, 3.5], 3, &mut out);
        assert_eq!(out, [3.0, 3.5, 2.0, 2.5, 1.0, 1.5, 1.0, 1.5]);
        h.push(0, &[3.0, 3.5]);
        h.push(0, &[4.0, 4.5]);
        h.stack(0, &[5.0, 5.5], 3, &mut out);
        assert_eq!(out, [5.0, 5.5, 4.0, 4.5, 3.0, 3.5, 2.0, 2.5]);
        // A policy with a shorter history reads the newest frames only.
        let mut short = vec![0.0; stacked_size(2, 1)];
        h.stack(0, &[5.0, 5.5], 1, &mut short);
        assert_eq!(short, [5.0, 5.5, 4.0, 4.5]);
        h.clear(0);
        h.stack(0, &[6.0, 6.5], 3, &mut out);
        assert_eq!(out, [6.0, 6.5, 6.0, 6.5, 6.0, 6.5, 6.0, 6.5]);
    }

    #[test]
    fn no_history_keeps_nothing() {
        let mut past = vec![];
        push(&mut past, &[1.0, 2.0], 0);
        assert!(past.is_empty());
        assert_eq!(stacked_size(74, 0), 74);
    }
}
