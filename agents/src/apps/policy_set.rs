//! Policy sets: several exported policies behind one command interface (the walking and
//! the running policy of the paper), each with the forward-speed range it runs, and the
//! switch between neighbours with hysteresis.
//!
//! A set is a folder with `policies.toml`:
//!
//! ```toml
//! [[policy]]
//! name = "walking"
//! path = "walking/policy.pt"   # relative to the folder
//! vx = [0.0, 1.1]              # within the forward range the policy trained on
//!
//! [[policy]]
//! name = "running"
//! path = "running/policy.pt"
//! vx = [1.1, 3.7]
//!
//! [switch]
//! up = [1.2]     # policy i -> i + 1 once the commanded vx rises above up[i]
//! down = [1.0]   # policy i + 1 -> i once it falls below down[i]
//! down_speed = [1.5]  # optional: ... and the robot's forward speed is at most 1.5 m/s
//! up_speed = [0.5]    # optional: i -> i + 1 only once it is at least 0.5 m/s
//! down_hold_s = [0.5] # optional: ... and the command has stayed below down[i] 0.5 s
//! ```
//!
//! The speed gates make each handover happen in a state the receiving policy trained on:
//! a running policy commanded down keeps running at its slowest command until the robot
//! has slowed to `down_speed`, so the walking policy (trained from running resets on the
//! slowest running gait) takes over a robot near that gait's speed rather than one still
//! running at 2-3 m/s. They are judged per robot on its measured forward speed.
//!
//! The hold makes a switch down wait out a brief dip of the command: an avoidance stack
//! brakes for a wall and accelerates again within a second, and a handover to walking in
//! the dip hands the robot back to running moments later, in a state neither trained on.
//! The price is a later handover when the command is a stop.
//!
//! Policies are listed by increasing speed; `down[i] < up[i]`, and both lie strictly
//! between `vx[i].min` and `vx[i + 1].max`. The active policy sees the command clipped to
//! its own `vx` range, so between a policy's top and the switch up it is commanded its top
//! speed. A single exported file is a set of one (its trained forward range, no switch).
use crate::error::TrainError;
use crate::export::Policy;
use chase_env::Robot;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The file name of a policy set in its folder.
pub const POLICY_SET_FILE: &str = "policies.toml";

/// One entry of `policies.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyEntry {
    /// A name for tables and logs.
    pub name: String,
    /// The exported policy, relative to the set's folder.
    pub path: PathBuf,
    /// The forward commands (m/s) this policy runs: min, max.
    pub vx: [f64; 2],
}

/// The switch thresholds of `policies.toml` (m/s), one per neighbouring pair.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwitchThresholds {
    /// Policy i -> i + 1 above `up[i]`.
    pub up: Vec<f64>,
    /// Policy i + 1 -> i below `down[i]`.
    pub down: Vec<f64>,
    /// Optional gate on the down switch: policy i + 1 -> i only while the robot's measured
    /// forward speed is at most `down_speed[i]` (m/s); empty: no gate.
    #[serde(default)]
    pub down_speed: Vec<f64>,
    /// Optional gate on the up switch: policy i -> i + 1 only while the robot's measured
    /// forward speed is at least `up_speed[i]` (m/s); empty: no gate.
    #[serde(default)]
    pub up_speed: Vec<f64>,
    /// Optional hold on the down switch: policy i + 1 -> i only once the command has
    /// stayed below `down[i]` for `down_hold_s[i]` seconds without a break; empty: no hold.
    #[serde(default)]
    pub down_hold_s: Vec<f64>,
}

/// The longest `switch.down_hold_s` (s): a hold longer than any protocol's segment would
/// keep the faster policy on for good.
pub const MAX_DOWN_HOLD_S: f64 = 10.0;

/// `policies.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicySetFile {
    /// The largest change of the forward command a policy sees, per second (m/s^2): the
    /// set's driver slews the forward command toward each new one at this rate, as
    /// training slewed it (`task.vx_rate_limit`), so a client that jumps its command (an
    /// obstacle-avoidance stack braking) still hands the policies commands they trained
    /// on. None: the command passes unchanged.
    #[serde(default)]
    pub forward_rate_limit: Option<f64>,
    /// The policies, by increasing speed.
    pub policy: Vec<PolicyEntry>,
    /// The switch thresholds (empty for a set of one).
    #[serde(default)]
    pub switch: SwitchThresholds,
}

impl PolicySetFile {
    /// Checks the ranges and thresholds; on error returns (key, message).
    pub fn validate(&self) -> Result<(), (String, String)> {
        let n = self.policy.len();
        if n == 0 {
            return Err(("policy".into(), "no policies".into()));
        }
        for (i, p) in self.policy.iter().enumerate() {
            if let Some(j) = self.policy[..i].iter().position(|q| q.name == p.name) {
                return Err((
                    format!("policy[{i}].name"),
                    format!(
                        "{:?} is policy[{j}]'s name too: each policy needs its own",
                        p.name
                    ),
                ));
            }
            let [lo, hi] = p.vx;
            if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && lo < hi) {
                return Err((
                    format!("policy[{i}].vx"),
                    format!("must be finite with 0 <= min < max, got [{lo}, {hi}]"),
                ));
            }
            if i > 0 && (lo <= self.policy[i - 1].vx[0] || hi <= self.policy[i - 1].vx[1]) {
                return Err((
                    format!("policy[{i}].vx"),
                    "policies must be listed by increasing speed".into(),
                ));
            }
            // No speed between two policies' ranges that neither trained on.
            if i > 0 && lo > self.policy[i - 1].vx[1] {
                return Err((
                    format!("policy[{i}].vx"),
                    format!(
                        "starts at {lo} m/s, above policy[{}]'s end {}: the ranges must meet or overlap",
                        i - 1,
                        self.policy[i - 1].vx[1]
                    ),
                ));
            }
        }
        if let Some(r) = self.forward_rate_limit {
            if !(r.is_finite() && r > 0.0) {
                return Err((
                    "forward_rate_limit".into(),
                    format!("must be finite and > 0 m/s^2 (or absent), got {r}"),
                ));
            }
        }
        let (up, down) = (&self.switch.up, &self.switch.down);
        if up.len() != n - 1 || down.len() != n - 1 {
            return Err((
                "switch".into(),
                format!(
                    "{n} policies need {} up and {} down thresholds, got {} and {}",
                    n - 1,
                    n - 1,
                    up.len(),
                    down.len()
                ),
            ));
        }
        for (key, gate) in [
            ("switch.down_speed", &self.switch.down_speed),
            ("switch.up_speed", &self.switch.up_speed),
            ("switch.down_hold_s", &self.switch.down_hold_s),
        ] {
            if !gate.is_empty() && gate.len() != n - 1 {
                return Err((
                    key.into(),
                    format!(
                        "{n} policies need no gate or {} of them, got {}",
                        n - 1,
                        gate.len()
                    ),
                ));
            }
            // A speed gate past the set's top speed, or a hold of minutes, never opens.
            let (unit, max) = if key.ends_with("_s") {
                ("s", MAX_DOWN_HOLD_S)
            } else {
                ("m/s", self.policy[n - 1].vx[1])
            };
            if let Some(g) = gate
                .iter()
                .find(|g| !(g.is_finite() && **g >= 0.0 && **g <= max))
            {
                return Err((key.into(), format!("must be in [0, {max}] {unit}, got {g}")));
            }
        }
        for i in 0..n - 1 {
            let (lo, hi) = (self.policy[i].vx[0], self.policy[i + 1].vx[1]);
            let (u, d) = (up[i], down[i]);
            if !(u.is_finite() && d.is_finite() && lo < d && d < u && u < hi) {
                return Err((
                    format!("switch.up[{i}], switch.down[{i}]"),
                    format!(
                        "need {lo} < down < up < {hi} (between policy {i}'s min and policy {}'s max), got down {d}, up {u}",
                        i + 1
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// The switch rule of [`PolicySet::select_held`] over `n` policies: `below_s` is how long
/// the command has stayed below the active policy's down threshold.
fn select_in(
    n: usize,
    sw: &SwitchThresholds,
    active: usize,
    vx: f64,
    speed: Option<f64>,
    below_s: f64,
) -> usize {
    // Whether `speed` passes gate `i` of `g` (no speed, or no gate: it passes).
    let passes = |g: &[f64], i: usize, up: bool| {
        speed.is_none_or(|u| {
            g.get(i)
                .is_none_or(|&limit| if up { u >= limit } else { u <= limit })
        })
    };
    let mut a = active.min(n - 1);
    while a + 1 < n && vx > sw.up[a] && passes(&sw.up_speed, a, true) {
        a += 1;
    }
    let held = |i: usize| sw.down_hold_s.get(i).is_none_or(|&h| below_s >= h);
    while a > 0 && vx < sw.down[a - 1] && passes(&sw.down_speed, a - 1, false) && held(a - 1) {
        a -= 1;
    }
    a
}

/// A loaded policy set.
pub struct PolicySet {
    /// Where it was read from (names it in errors).
    pub origin: PathBuf,
    /// The entries, by increasing speed.
    pub entries: Vec<PolicyEntry>,
    /// The loaded policies, in entry order.
    pub policies: Vec<Policy>,
    /// The switch thresholds.
    pub switch: SwitchThresholds,
    /// The forward command's slew rate (m/s^2), if any (`PolicySetFile::forward_rate_limit`).
    pub forward_rate_limit: Option<f64>,
}

impl std::fmt::Debug for PolicySet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicySet")
            .field("origin", &self.origin)
            .field("entries", &self.entries)
            .field("switch", &self.switch)
            .field("forward_rate_limit", &self.forward_rate_limit)
            .finish()
    }
}

impl PolicySet {
    /// Loads a set from a folder holding `policies.toml`, from that file itself, or from
    /// one exported policy file (a set of one over its trained forward range). Every policy
    /// is loaded for `robot` (refused if made for another), and each entry's `vx` must lie
    /// within the forward range its policy trained on.
    pub fn load(path: &Path, robot: &Robot) -> Result<PolicySet, TrainError> {
        let file = if path.is_dir() {
            path.join(POLICY_SET_FILE)
        } else {
            path.to_path_buf()
        };
        let is_toml = file.extension().is_some_and(|e| e == "toml");
        if !is_toml {
            let policy = Policy::load(&file, robot)?;
            let vx = policy
                .metadata
                .deployment
                .as_ref()
                .map(|d| d.command_ranges[0])
                .ok_or_else(|| {
                    TrainError::Refused(format!(
                        "{}: the policy's metadata has no deployment record (its command range): export it again",
                        file.display()
                    ))
                })?;
            let name = file
                .parent()
                .and_then(|p| p.file_name())
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| "policy".into());
            return Ok(PolicySet {
                origin: file.clone(),
                entries: vec![PolicyEntry {
                    name,
                    path: file,
                    vx,
                }],
                policies: vec![policy],
                switch: SwitchThresholds::default(),
                forward_rate_limit: None,
            });
        }
        let text = std::fs::read_to_string(&file).map_err(TrainError::io(&file))?;
        let set: PolicySetFile = toml::from_str(&text).map_err(|e| TrainError::Config {
            path: file.display().to_string(),
            message: e.to_string(),
        })?;
        set.validate()
            .map_err(|(key, message)| TrainError::Config {
                path: file.display().to_string(),
                message: format!("key {key}: {message}"),
            })?;
        let folder = file.parent().unwrap_or(Path::new("."));
        let mut policies = vec![];
        for (i, e) in set.policy.iter().enumerate() {
            let p = folder.join(&e.path);
            let policy = Policy::load(&p, robot)?;
            if let Some(dep) = &policy.metadata.deployment {
                let [lo, hi] = dep.command_ranges[0];
                if e.vx[0] < lo - 1e-9 || e.vx[1] > hi + 1e-9 {
                    return Err(TrainError::Config {
                        path: file.display().to_string(),
                        message: format!(
                            "key policy[{i}].vx: [{}, {}] leaves the forward range [{lo}, {hi}] that {} trained on",
                            e.vx[0],
                            e.vx[1],
                            p.display()
                        ),
                    });
                }
            }
            policies.push(policy);
        }
        Ok(PolicySet {
            origin: file,
            entries: set.policy,
            policies,
            switch: set.switch,
            forward_rate_limit: set.forward_rate_limit,
        })
    }

    /// The exported file of policy `i`.
    pub fn policy_path(&self, i: usize) -> PathBuf {
        let is_toml = self.origin.extension().is_some_and(|e| e == "toml");
        match self.origin.parent() {
            Some(folder) if is_toml => folder.join(&self.entries[i].path),
            _ => self.entries[i].path.clone(),
        }
    }

    /// The policy for a first command `vx`: the first whose range holds it (else the
    /// nearest range's).
    pub fn initial(&self, vx: f64) -> usize {
        if let Some(i) = self
            .entries
            .iter()
            .position(|e| vx >= e.vx[0] && vx <= e.vx[1])
        {
            return i;
        }
        let dist = |e: &PolicyEntry| (e.vx[0] - vx).abs().min((e.vx[1] - vx).abs());
        (0..self.entries.len())
            .min_by(|&a, &b| dist(&self.entries[a]).total_cmp(&dist(&self.entries[b])))
            .unwrap_or(0)
    }

    /// The policy after `active` for the command `vx`, with hysteresis: up while `vx`
    /// exceeds the next `up` threshold, down while it is below the previous `down`.
    pub fn select(&self, active: usize, vx: f64) -> usize {
        self.select_gated(active, vx, None)
    }

    /// [`PolicySet::select`] for a robot moving forward at `speed` (m/s): with the set's
    /// speed gates, a switch down also needs `speed <= down_speed`, a switch up
    /// `speed >= up_speed` (`None`, or a set without gates: the command alone decides).
    pub fn select_gated(&self, active: usize, vx: f64, speed: Option<f64>) -> usize {
        self.select_held(active, vx, speed, f64::INFINITY)
    }

    /// [`PolicySet::select_gated`] for a command that has stayed below the active
    /// policy's down threshold for `below_s` seconds: with the set's `down_hold_s`, a
    /// switch down also needs `below_s >= down_hold_s`.
    pub fn select_held(&self, active: usize, vx: f64, speed: Option<f64>, below_s: f64) -> usize {
        select_in(self.entries.len(), &self.switch, active, vx, speed, below_s)
    }

    /// Whether `vx` lies below the down threshold of policy `active` (false for the
    /// slowest): the condition whose duration [`PolicySet::select_held`] weighs.
    pub fn below_down(&self, active: usize, vx: f64) -> bool {
        active > 0 && self.switch.down.get(active - 1).is_some_and(|&d| vx < d)
    }

    /// Makes every switch down wait `hold_s` seconds of the command below its threshold
    /// (`switch.down_hold_s` for each neighbouring pair), as a client whose brakes are
    /// transient asks (`control.gait_switch_hold_s` of the autonomy stack).
    pub fn hold_switches_down(&mut self, hold_s: f64) {
        self.switch.down_hold_s = vec![hold_s; self.entries.len().saturating_sub(1)];
    }

    /// The forward command the policy `i` sees for `vx`: clipped to its range.
    pub fn command_for(&self, i: usize, vx: f64) -> f64 {
        let [lo, hi] = self.entries[i].vx;
        vx.max(lo).min(hi)
    }

    /// The forward range the whole set runs.
    pub fn range(&self) -> [f64; 2] {
        let lo = self
            .entries
            .iter()
            .map(|e| e.vx[0])
            .fold(f64::MAX, f64::min);
        let hi = self
            .entries
            .iter()
            .map(|e| e.vx[1])
            .fold(f64::MIN, f64::max);
        [lo, hi]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two() -> PolicySetFile {
        toml::from_str(
            r#"
            [[policy]]
            name = "walking"
            path = "w.pt"
            vx = [0.0, 1.1]
            [[policy]]
            name = "running"
            path = "r.pt"
            vx = [1.1, 3.7]
            [switch]
            up = [1.2]
            down = [1.0]
            "#,
        )
        .unwrap()
    }

    #[test]
    fn thresholds_are_checked_by_key() {
        two().validate().unwrap();
        let mut bad = two();
        bad.switch.down = vec![1.3];
        let (key, msg) = bad.validate().unwrap_err();
        assert!(
            key.contains("switch") && msg.contains("down < up"),
            "{key}: {msg}"
        );
        let mut bad = two();
        bad.switch.up = vec![];
        assert_eq!(bad.validate().unwrap_err().0, "switch");
        let mut bad = two();
        bad.policy[1].vx = [0.0, 0.5];
        assert!(bad.validate().unwrap_err().0.starts_with("policy[1]"));
        let mut bad = two();
        bad.policy[0].vx = [0.0, 0.9];
        let (key, msg) = bad.validate().unwrap_err();
        assert!(
            key == "policy[1].vx" && msg.contains("meet"),
            "{key}: {msg}"
        );
        let mut bad = two();
        bad.policy[0].vx = [f64::NAN, 1.0];
        assert_eq!(bad.validate().unwrap_err().0, "policy[0].vx");
        assert!(toml::from_str::<PolicySetFile>(
            "[[policy]]\nname='a'\npath='a'\nvx=[0,1]\nspeed=2"
        )
        .is_err());
        let mut bad = two();
        bad.switch.down_speed = vec![1.5, 1.6];
        assert_eq!(bad.validate().unwrap_err().0, "switch.down_speed");
        let mut bad = two();
        bad.switch.up_speed = vec![f64::NAN];
        assert_eq!(bad.validate().unwrap_err().0, "switch.up_speed");
        for r in [0.0, -1.0, f64::INFINITY] {
            let mut bad = two();
            bad.forward_rate_limit = Some(r);
            assert_eq!(bad.validate().unwrap_err().0, "forward_rate_limit");
        }
        let f: PolicySetFile =
            toml::from_str("forward_rate_limit = 1.0\n[[policy]]\nname='a'\npath='a'\nvx=[0,1]")
                .unwrap();
        assert_eq!(f.forward_rate_limit, Some(1.0));
    }

    #[test]
    fn speed_gates_hold_a_switch_until_the_robot_has_slowed_or_sped_up() {
        let mut f = two();
        let sw = |f: &PolicySetFile, a, vx, u| select_in(2, &f.switch, a, vx, u, f64::INFINITY);
        // Without gates the command alone decides, with hysteresis.
        assert_eq!(sw(&f, 1, 0.5, Some(2.5)), 0);
        assert_eq!(sw(&f, 1, 1.1, Some(2.5)), 1);
        assert_eq!(sw(&f, 0, 1.3, Some(0.0)), 1);
        f.switch.down_speed = vec![1.5];
        f.switch.up_speed = vec![0.6];
        f.validate().unwrap();
        // Down: the running policy stays while the robot runs faster than 1.5 m/s.
        assert_eq!(sw(&f, 1, 0.5, Some(2.5)), 1);
        assert_eq!(sw(&f, 1, 0.5, Some(1.4)), 0);
        // Up: the walking policy stays until the robot walks at 0.6 m/s.
        assert_eq!(sw(&f, 0, 1.3, Some(0.3)), 0);
        assert_eq!(sw(&f, 0, 1.3, Some(0.7)), 1);
        // No measured speed: the command alone.
        assert_eq!(sw(&f, 1, 0.5, None), 0);
        // The gates never switch on their own.
        assert_eq!(sw(&f, 1, 1.1, Some(0.0)), 1);
        assert_eq!(sw(&f, 0, 1.1, Some(3.0)), 0);
    }

    #[test]
    fn a_down_hold_waits_out_a_brief_dip_of_the_command() {
        let mut f = two();
        f.switch.down_hold_s = vec![0.5];
        f.validate().unwrap();
        let sw = |a, vx, below| select_in(2, &f.switch, a, vx, Some(1.0), below);
        assert_eq!(sw(1, 0.5, 0.2), 1);
        assert_eq!(sw(1, 0.5, 0.5), 0);
        // The hold never delays a switch up, nor switches on its own.
        assert_eq!(sw(0, 1.3, 0.0), 1);
        assert_eq!(sw(1, 1.1, 9.0), 1);
        let mut bad = two();
        bad.switch.down_hold_s = vec![-1.0];
        let (key, msg) = bad.validate().unwrap_err();
        assert_eq!(key, "switch.down_hold_s");
        assert!(msg.ends_with("s, got -1"), "{msg}");
        // A hold or a speed gate that never opens is refused too.
        bad.switch.down_hold_s = vec![1e300];
        assert_eq!(bad.validate().unwrap_err().0, "switch.down_hold_s");
        let mut bad = two();
        bad.switch.up_speed = vec![3.8];
        let (key, msg) = bad.validate().unwrap_err();
        assert_eq!(key, "switch.up_speed");
        assert!(msg.contains("[0, 3.7] m/s"), "{msg}");
    }

    #[test]
    fn two_policies_of_a_set_never_share_a_name() {
        let mut bad = two();
        bad.policy[1].name = "walking".into();
        let (key, msg) = bad.validate().unwrap_err();
        assert_eq!(key, "policy[1].name");
        assert!(msg.contains("policy[0]"), "{msg}");
    }

    /// Between the thresholds the active policy is kept (hysteresis); the command is
    /// clipped to the active policy's range.
    #[test]
    fn the_switch_has_hysteresis() {
        let f = two();
        let set = PolicySet {
            origin: "policies.toml".into(),
            entries: f.policy,
            policies: vec![],
            switch: f.switch,
            forward_rate_limit: None,
        };
        assert_eq!(set.initial(0.5), 0);
        assert_eq!(set.initial(3.0), 1);
        assert_eq!(set.select(0, 1.15), 0);
        assert_eq!(set.select(0, 1.25), 1);
        assert_eq!(set.select(1, 1.05), 1);
        assert_eq!(set.select(1, 0.95), 0);
        assert_eq!(set.select(0, 3.0), 1);
        assert_eq!(set.command_for(0, 1.15), 1.1);
        assert_eq!(set.command_for(1, 1.05), 1.1);
        assert_eq!(set.range(), [0.0, 3.7]);
    }
}
