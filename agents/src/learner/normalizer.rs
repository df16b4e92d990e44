//! Empirical observation normalization (as rsl_rl's `EmpiricalNormalization`): each input
//! is shifted and scaled by the running mean and standard deviation of everything the
//! rollouts have shown it,
//!
//! x_hat = (x - mu) / (sigma + eps),  eps = 1e-2,
//!
//! so that inputs of very different scales (joint velocities in rad/s, heights in m, unit
//! phase clocks) reach the first layer on one scale. The statistics are non-trainable
//! variables of the networks' `VarStore`: a checkpoint saves them, a resume restores them
//! exactly, and an exported policy's trace carries them (it takes the raw observation).
//!
//! Update (Chan et al.'s parallel merge of a batch of `m` rows with mean `mu_b` and
//! population variance `var_b` into `n` seen so far):
//!
//! delta = mu_b - mu,  N = n + m,
//! mu <- mu + delta m / N,
//! var <- (var n + var_b m + delta^2 n m / N) / N.
use tch::{nn, Kind, Tensor};

/// The constant added to the standard deviation (rsl_rl's): an input that never varies
/// is shifted, not blown up.
pub const EPS: f64 = 1e-2;

/// Running statistics of one observation vector.
#[derive(Debug)]
pub struct Normalizer {
    /// Running mean, `[dim]`.
    pub mean: Tensor,
    /// Running population variance, `[dim]`.
    pub var: Tensor,
    /// Rows seen so far, `[1]` (a tensor so that it is saved with the networks).
    pub count: Tensor,
}

impl Normalizer {
    /// The identity (mean 0, variance 1, nothing seen) under `p`.
    pub fn new(p: &nn::Path, dim: i64) -> Normalizer {
        Normalizer {
            mean: p.zeros_no_train("mean", &[dim]),
            var: p.ones_no_train("var", &[dim]),
            count: p.zeros_no_train("count", &[1]),
        }
    }

    /// `(x - mu) / (sigma + eps)` row by row.
    pub fn apply(&self, x: &Tensor) -> Tensor {
        (x - &self.mean) / (self.var.sqrt() + EPS)
    }

    /// Merges the rows of `batch` (`[rows, dim]`, any leading shape flattened) into the
    /// statistics. A first batch replaces the identity.
    pub fn update(&mut self, batch: &Tensor) {
        let dim = self.mean.size()[0];
        tch::no_grad(|| {
            let x = batch.reshape([-1, dim]).to_kind(Kind::Float);
            let m = x.size()[0] as f64;
            if m == 0.0 {
                return;
            }
            let n = self.count.double_value(&[0]);
            let mean_b = x.mean_dim(0, false, Kind::Float);
            let var_b = x.var_dim(0, false, false);
            let total = n + m;
            let delta = &mean_b - &self.mean;
            let mean = &self.mean + &delta * (m / total);
            let var = (&self.var * n + var_b * m + delta.square() * (n * m / total)) / total;
            self.mean.copy_(&mean);
            self.var.copy_(&var);
            let _ = self.count.fill_(total);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Batches merged one by one give the statistics of all their rows at once, and the
    /// normalized rows have mean 0 and a standard deviation just under 1.
    #[test]
    fn merged_batches_give_the_statistics_of_all_rows() {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let mut norm = Normalizer::new(&vs.root(), 3);
        let x = Tensor::randn([600, 3], (Kind::Float, tch::Device::Cpu))
            * Tensor::from_slice(&[0.1f32, 3.0, 40.0])
            + Tensor::from_slice(&[5.0f32, -2.0, 0.0]);
        // Identity before any data.
        let same = (norm.apply(&x) * (1.0 + EPS) - &x).abs().max();
        assert!(same.double_value(&[]) < 1e-3, "{same}");
        for k in 0..3 {
            norm.update(&x.narrow(0, 200 * k, 200));
        }
        assert_eq!(norm.count.double_value(&[0]), 600.0);
        let mean_all = x.mean_dim(0, false, Kind::Float);
        let var_all = x.var_dim(0, false, false);
        let dm = (&norm.mean - &mean_all).abs().max().double_value(&[]);
        let dv = ((&norm.var - &var_all) / &var_all)
            .abs()
            .max()
            .double_value(&[]);
        assert!(dm < 1e-4 && dv < 1e-4, "mean {dm}, var {dv}");
        let y = norm.apply(&x);
        let ym = y
            .mean_dim(0, false, Kind::Float)
            .abs()
            .max()
            .double_value(&[]);
        let ys = y.std_dim(0, false, false);
        assert!(ym < 1e-4, "mean {ym}");
        for (j, s) in Vec::<f64>::try_from(&ys).unwrap().into_iter().enumerate() {
            assert!(s < 1.0 && s > 0.85, "input {j}: std {s}");
        }
        // An empty batch changes nothing.
        norm.update(&Tensor::zeros([0, 3], (Kind::Float, tch::Device::Cpu)));
        assert_eq!(norm.count.double_value(&[0]), 600.0);
    }
}
