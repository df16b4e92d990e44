//! Fuzz-style property tests of the loaders: malformed clips, training configs, gait
//! libraries, courses, autonomy stack configs, robot configs and exported-policy metadata
//! give an error, never a panic or an abort. Each property runs 64 cases (a few seconds in
//! all). Where a mutation may leave a valid file (a deleted key with a default, a changed
//! number), the property is that the loader returns without panicking and, for a gait
//! library it accepts, that evaluating the gaits does not panic either.
use chase_agents::export::{read_metadata, PolicyMetadata};
use chase_agents::train::TrainConfig;
use chase_autonomy::course::{Course, CourseKind};
use chase_autonomy::runner::StackConfig;
use chase_env::config::{repo_root, RobotConfig};
use chase_env::gait::GaitLibrary;
use chase_env::Robot;
use chase_retarget::clip::{Clip, CLIP_COLUMNS};
use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn robot() -> &'static Robot {
    static ROBOT: OnceLock<Robot> = OnceLock::new();
    ROBOT.get_or_init(|| Robot::load_default().expect("the default robot builds"))
}

/// A scratch file, unique per test and case counter.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("chase-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: 64,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

// ------------------------------------------------------------------ value mutations

/// What a mutation does at the chosen place of a document.
#[derive(Debug, Clone, Copy)]
enum Mutation {
    /// A number or boolean becomes a string, a string a number, a table or array a number:
    /// always a type error.
    FlipType,
    /// A numeric value becomes NaN, +inf or -inf (TOML only): validation refuses every
    /// non-finite value.
    NonFinite(u8),
    /// A key is removed or an array loses its second half.
    Delete,
    /// A number becomes a huge, tiny, zero or negative one.
    Extreme(u8),
    /// An unknown key is added to a table: every config rejects unknown keys.
    UnknownKey,
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        Just(Mutation::FlipType),
        (0u8..3).prop_map(Mutation::NonFinite),
        Just(Mutation::Delete),
        (0u8..5).prop_map(Mutation::Extreme),
        Just(Mutation::UnknownKey),
    ]
}

/// Does this mutation always make a file invalid?
fn always_invalid(m: Mutation) -> bool {
    matches!(
        m,
        Mutation::FlipType | Mutation::NonFinite(_) | Mutation::UnknownKey
    )
}

fn extreme(k: u8) -> f64 {
    [1e300, -1e300, 0.0, -1.0, 1e-300][k as usize % 5]
}

/// Every node of a TOML document (a path of keys / indices) with its kind.
fn toml_nodes(v: &toml::Value, path: &mut Vec<String>, out: &mut Vec<(Vec<String>, char)>) {
    let kind = match v {
        toml::Value::Table(_) => 't',
        toml::Value::Array(_) => 'a',
        toml::Value::Integer(_) | toml::Value::Float(_) => 'n',
        toml::Value::String(_) => 's',
        _ => 'o',
    };
    out.push((path.clone(), kind));
    match v {
        toml::Value::Table(t) => {
            for (k, c) in t {
                path.push(k.clone());
                toml_nodes(c, path, out);
                path.pop();
            }
        }
        toml::Value::Array(a) => {
            for (i, c) in a.iter().enumerate() {
                path.push(i.to_string());
                toml_nodes(c, path, out);
                path.pop();
            }
        }
        _ => {}
    }
}

fn toml_at<'a>(v: &'a mut toml::Value, path: &[String]) -> &'a mut toml::Value {
    path.iter().fold(v, |v, k| match v {
        toml::Value::Table(t) => t.get_mut(k).unwrap(),
        toml::Value::Array(a) => &mut a[k.parse::<usize>().unwrap()],
        _ => unreachable!(),
    })
}

/// Applies `m` to the `pick`-th fitting node; returns false when no node fits.
fn mutate_toml(doc: &mut toml::Value, m: Mutation, pick: usize) -> bool {
    let mut nodes = vec![];
    toml_nodes(doc, &mut vec![], &mut nodes);
    let fits = |&(ref p, k): &(Vec<String>, char)| match m {
        Mutation::FlipType => !p.is_empty() && k != 'o',
        Mutation::NonFinite(_) | Mutation::Extreme(_) => k == 'n',
        Mutation::Delete => !p.is_empty(),
        Mutation::UnknownKey => k == 't',
    };
    let nodes: Vec<_> = nodes.iter().filter(|n| fits(n)).collect();
    if nodes.is_empty() {
        return false;
    }
    let (path, kind) = nodes[pick % nodes.len()];
    match m {
        Mutation::FlipType => {
            *toml_at(doc, path) = match kind {
                's' => toml::Value::Integer(7),
                _ => toml::Value::String("fuzz".into()),
            }
        }
        Mutation::NonFinite(k) => {
            *toml_at(doc, path) =
                toml::Value::Float([f64::NAN, f64::INFINITY, f64::NEG_INFINITY][k as usize])
        }
        Mutation::Extreme(k) => {
            let v = toml_at(doc, path);
            *v = match v {
                toml::Value::Integer(_) => {
                    toml::Value::Integer([i64::MAX, i64::MIN, 0, -1, 1 << 40][k as usize % 5])
                }
                _ => toml::Value::Float(extreme(k)),
            }
        }
        Mutation::Delete => {
            let (last, parent) = path.split_last().unwrap();
            match toml_at(doc, parent) {
                toml::Value::Table(t) => {
                    t.remove(last);
                }
                toml::Value::Array(a) => a.truncate(a.len() / 2),
                _ => unreachable!(),
            }
        }
        Mutation::UnknownKey => {
            if let toml::Value::Table(t) = toml_at(doc, path) {
                t.insert("fuzz_unknown_key".into(), toml::Value::Integer(1));
            }
        }
    }
    true
}

/// Every node of a JSON document outside the free-form records (`provenance`, `report`,
/// `robot_config`, which hold any JSON), with its kind.
fn json_nodes(v: &serde_json::Value, path: &mut Vec<String>, out: &mut Vec<(Vec<String>, char)>) {
    if path
        .iter()
        .any(|k| matches!(k.as_str(), "provenance" | "report" | "robot_config"))
    {
        return;
    }
    let kind = match v {
        serde_json::Value::Object(_) => 't',
        serde_json::Value::Array(_) => 'a',
        serde_json::Value::Number(_) => 'n',
        serde_json::Value::String(_) => 's',
        _ => 'o',
    };
    out.push((path.clone(), kind));
    match v {
        serde_json::Value::Object(t) => {
            for (k, c) in t {
                path.push(k.clone());
                json_nodes(c, path, out);
                path.pop();
            }
        }
        serde_json::Value::Array(a) => {
            for (i, c) in a.iter().enumerate() {
                path.push(i.to_string());
                json_nodes(c, path, out);
                path.pop();
            }
        }
        _ => {}
    }
}

fn json_at<'a>(v: &'a mut serde_json::Value, path: &[String]) -> &'a mut serde_json::Value {
    path.iter().fold(v, |v, k| match v {
        serde_json::Value::Object(t) => t.get_mut(k).unwrap(),
        serde_json::Value::Array(a) => &mut a[k.parse::<usize>().unwrap()],
        _ => unreachable!(),
    })
}

/// Applies `m` (NaN cannot be written in JSON: `NonFinite` writes 1e999, out of range
/// for a double) to the `pick`-th fitting node; returns the text, or None when none fits.
fn mutate_json(doc: &serde_json::Value, m: Mutation, pick: usize) -> Option<String> {
    let mut doc = doc.clone();
    let mut nodes = vec![];
    json_nodes(&doc, &mut vec![], &mut nodes);
    let fits = |&(ref p, k): &(Vec<String>, char)| match m {
        Mutation::FlipType => !p.is_empty() && k != 'o',
        Mutation::NonFinite(_) | Mutation::Extreme(_) => k == 'n',
        Mutation::Delete => !p.is_empty(),
        Mutation::UnknownKey => k == 't',
    };
    let nodes: Vec<_> = nodes.iter().filter(|n| fits(n)).collect();
    if nodes.is_empty() {
        return None;
    }
    let (path, kind) = nodes[pick % nodes.len()];
    const MARK: &str = "\"__fuzz_out_of_range__\"";
    match m {
        Mutation::FlipType => {
            *json_at(&mut doc, path) = match kind {
                's' => serde_json::json!(7),
                _ => serde_json::json!("fuzz"),
            }
        }
        Mutation::NonFinite(_) => {
            *json_at(&mut doc, path) = serde_json::json!("__fuzz_out_of_range__")
        }
        Mutation::Extreme(k) => *json_at(&mut doc, path) = serde_json::json!(extreme(k)),
        Mutation::Delete => {
            let (last, parent) = path.split_last().unwrap();
            match json_at(&mut doc, parent) {
                serde_json::Value::Object(t) => {
                    t.remove(last);
                }
                serde_json::Value::Array(a) => a.truncate(a.len() / 2),
                _ => unreachable!(),
            }
        }
        Mutation::UnknownKey => {
            if let serde_json::Value::Object(t) = json_at(&mut doc, path) {
                t.insert("fuzz_unknown_key".into(), serde_json::json!(1));
            }
        }
    }
    Some(serde_json::to_string(&doc).unwrap().replace(MARK, "1e999"))
}

/// Loads a mutated config file; an always-invalid mutation must be refused, naming the
/// file.
fn check_toml<T: std::fmt::Debug, E: std::fmt::Display>(
    base: &str,
    m: Mutation,
    pick: usize,
    file: &Path,
    load: impl Fn(&Path) -> Result<T, E>,
) -> Result<(), TestCaseError> {
    let mut doc: toml::Value = toml::from_str(base).unwrap();
    if !mutate_toml(&mut doc, m, pick) {
        return Ok(());
    }
    std::fs::write(file, toml::to_string(&doc).unwrap()).unwrap();
    match load(file) {
        Ok(v) => prop_assert!(
            !always_invalid(m),
            "{m:?} accepted:\n{}\n-> {v:?}",
            std::fs::read_to_string(file).unwrap()
        ),
        Err(e) => prop_assert!(
            e.to_string().contains(&file.display().to_string()),
            "the error does not name the file: {e}"
        ),
    }
    Ok(())
}

// ------------------------------------------------------------------ the loaders

proptest! {
    #![proptest_config(config())]

    /// Clips with a bad row somewhere (wrong column count, a cell that is not a finite
    /// number, a root quaternion that is not unit), or no rows, are refused with the line.
    #[test]
    fn malformed_clips_are_refused(
        good_before in 0usize..4,
        good_after in 0usize..3,
        kind in 0u8..4,
        columns in 0usize..60,
        col in 0usize..CLIP_COLUMNS,
        token in prop::sample::select(vec!["nan", "inf", "-inf", "1e400", "", "abc", "0x10", "1.2.3", " ", "--1"]),
        scale in 0.0f64..0.9,
    ) {
        let good = {
            let mut r = vec!["0.1".to_string(); CLIP_COLUMNS];
            r[3] = "0".into();
            r[4] = "0".into();
            r[5] = "0".into();
            r[6] = "1".into();
            r.join(",")
        };
        let bad = match kind {
            0 => {
                // Never 36 columns, never none (an empty line is skipped).
                let n = if columns == CLIP_COLUMNS { CLIP_COLUMNS + 1 } else { columns.max(1) };
                vec!["0"; n].join(",")
            }
            1 => {
                let mut r: Vec<String> = good.split(',').map(String::from).collect();
                r[col] = token.to_string();
                r.join(",")
            }
            2 => {
                let mut r: Vec<String> = good.split(',').map(String::from).collect();
                r[6] = format!("{scale}");
                r.join(",")
            }
            _ => String::new(),
        };
        // Kind 3: no rows at all (blank lines only, which are skipped).
        let mut lines = if kind == 3 { vec![String::new(); good_before] } else { vec![good.clone(); good_before] };
        let bad_line = lines.len() + 1;
        lines.push(bad.clone());
        if kind != 3 {
            lines.extend(std::iter::repeat_n(good, good_after));
        }
        let file = scratch("clip.csv");
        std::fs::write(&file, lines.join("\n")).unwrap();
        let r = Clip::load(&file, robot());
        // A blank line is skipped: with only blank lines the clip is empty.
        prop_assert!(r.is_err(), "accepted a clip with line {bad_line} {bad:?}");
        let e = r.unwrap_err().to_string();
        prop_assert!(e.contains(&file.display().to_string()), "{e}");
        if kind != 3 && !bad.trim().is_empty() {
            prop_assert!(e.contains(&format!("line {bad_line}")), "{e}");
        }
    }

    /// Training configs: any mutation of a committed one loads or is refused, never
    /// panics; type errors, non-finite values and unknown keys are refused.
    #[test]
    fn mutated_training_configs(
        which in 0usize..3,
        m in mutation(),
        pick in any::<usize>(),
    ) {
        let name = ["running_kinematic", "running_36_honest", "walking"][which];
        let base = std::fs::read_to_string(repo_root().join(format!("configs/train/{name}.toml"))).unwrap();
        check_toml(&base, m, pick, &scratch("train.toml"), TrainConfig::load)?;
    }

    /// Robot configs (from a file, as `--robot` reads them).
    #[test]
    fn mutated_robot_configs(m in mutation(), pick in any::<usize>()) {
        let base = std::fs::read_to_string(RobotConfig::default_path()).unwrap();
        check_toml(&base, m, pick, &scratch("robot.toml"), RobotConfig::load)?;
    }

    /// Courses, from generated ones of every kind.
    #[test]
    fn mutated_courses(kind in 0usize..4, seed in 0u64..4, m in mutation(), pick in any::<usize>()) {
        let kind = [CourseKind::Slalom, CourseKind::Gap, CourseKind::Wall, CourseKind::Mixed][kind];
        let base = Course::generate(kind, seed).to_toml();
        check_toml(&base, m, pick, &scratch("course.toml"), Course::load)?;
    }

    /// Autonomy stack configs.
    #[test]
    fn mutated_stack_configs(m in mutation(), pick in any::<usize>()) {
        let base = std::fs::read_to_string(repo_root().join("configs/autonomy/stack.toml")).unwrap();
        check_toml(&base, m, pick, &scratch("stack.toml"), StackConfig::load)?;
    }

    /// Gait libraries: a synthetic library with a field changed, deleted, an array
    /// truncated, a number out of range, or the text cut short. A library that loads is
    /// evaluated over its phases without a panic.
    #[test]
    fn mutated_gait_libraries(m in mutation(), pick in any::<usize>(), cut in 0.0f64..1.0) {
        static BASE: OnceLock<serde_json::Value> = OnceLock::new();
        let base = BASE.get_or_init(|| {
            let lib = chase_env::synthetic_gait::synthetic_library(robot(), &[2.0, 3.0]);
            serde_json::to_value(&lib).unwrap()
        });
        let file = scratch("library.json");
        let Some(text) = mutate_json(base, m, pick) else { return Ok(()) };
        // Every other case also cuts the text short: never valid JSON.
        let truncated = pick % 2 == 0;
        let text = if truncated {
            let n = ((text.len() - 1) as f64 * cut) as usize;
            let n = (0..=n).rev().find(|&i| text.is_char_boundary(i)).unwrap_or(0);
            text[..n].to_string()
        } else {
            text
        };
        std::fs::write(&file, &text).unwrap();
        match GaitLibrary::load(&file, robot()) {
            Ok(lib) => {
                // Unknown keys are refused in the library's own records, but its
                // provenance and each gait's report are free-form JSON records, where a
                // new key is accepted: the property allows an accepted unknown key.
                prop_assert!(
                    !truncated && (!always_invalid(m) || matches!(m, Mutation::UnknownKey)),
                    "{m:?} accepted"
                );
                let partners = lib.frame_partners();
                for g in &lib.gaits {
                    for k in 0..8 {
                        let r = g.eval(k as f64 / 8.0, &robot().mirror, &partners);
                        prop_assert_eq!(r.joints.len(), lib.joint_names.len());
                    }
                }
            }
            Err(e) => prop_assert!(e.to_string().contains(&file.display().to_string()), "{e}"),
        }
    }

    /// Exported-policy metadata (the JSON record inside the TorchScript archive, read and
    /// checked before libtorch loads the module), from a committed policy's.
    #[test]
    fn mutated_policy_metadata(m in mutation(), pick in any::<usize>()) {
        static BASE: OnceLock<serde_json::Value> = OnceLock::new();
        let base = BASE.get_or_init(|| {
            let meta = read_metadata(&repo_root().join("checkpoints/running-36-honest/policy.pt")).unwrap();
            serde_json::to_value(&meta).unwrap()
        });
        let Some(text) = mutate_json(base, m, pick) else { return Ok(()) };
        let r = serde_json::from_str::<PolicyMetadata>(&text)
            .map_err(|e| e.to_string())
            .and_then(|meta| meta.check(robot(), "<fuzz>").map_err(|e| e.to_string()));
        if r.is_ok() {
            prop_assert!(!always_invalid(m), "{m:?} accepted");
        }
    }
}
