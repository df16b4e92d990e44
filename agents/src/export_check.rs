//! The acceptance rule of an export (`chase export`): the reloaded TorchScript file must
//! reproduce the in-training actor mean. Kept apart from [`crate::export`] for now; it
//! belongs next to the exporter and is to be merged into it.
use crate::play::ExportAgreement;
use crate::train::TrainError;
use std::path::Path;

/// Largest accepted |exported(obs) - actor_mean(obs)| over the compared observations and
/// joints: float32 round-off of the same network, far below any behavioural difference.
pub const MAX_ACTION_DIFF: f64 = 1e-5;

/// Refuses the export written to `exported` when its actions differ from the in-training
/// actor mean by more than [`MAX_ACTION_DIFF`] (an error naming the file and the difference).
pub fn check_agreement(agreement: &ExportAgreement, exported: &Path) -> Result<(), TrainError> {
    if agreement.max_abs_diff > MAX_ACTION_DIFF {
        return Err(TrainError::Other(format!(
            "{}: exported actions differ from the actor mean by {:.2e} (> {MAX_ACTION_DIFF:e})",
            exported.display(),
            agreement.max_abs_diff
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn agreement(max_abs_diff: f64) -> ExportAgreement {
        ExportAgreement {
            rows: 1,
            max_abs_diff,
            observations: vec![],
            actor_mean: vec![],
        }
    }

    #[test]
    fn a_difference_above_the_tolerance_is_refused() {
        let p = Path::new("run/policy.pt");
        assert!(check_agreement(&agreement(0.0), p).is_ok());
        assert!(check_agreement(&agreement(MAX_ACTION_DIFF), p).is_ok());
        let e = check_agreement(&agreement(3e-5), p)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "run/policy.pt: exported actions differ from the actor mean by 3.00e-5 (> 1e-5)"
        );
    }
}
