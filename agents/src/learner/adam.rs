//! Adam with its moments as named tensors, so a checkpoint holds the optimizer exactly
//! (tch's built-in optimizer keeps its state inside libtorch, out of reach of a save).
//!
//! m <- b1 m + (1 - b1) g,  v <- b2 v + (1 - b2) g^2,
//! p <- p - lr (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps),
//! after scaling all gradients by min(1, max_norm / |g|_2).
use tch::{nn, Tensor};

/// The optimizer over a `VarStore`'s trainable variables, in name order.
pub struct Adam {
    names: Vec<String>,
    params: Vec<Tensor>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    /// Steps taken.
    pub t: i64,
    beta1: f64,
    beta2: f64,
    eps: f64,
}

impl Adam {
    /// Zero moments for every trainable variable of `vs`.
    pub fn new(vs: &nn::VarStore) -> Adam {
        let mut vars: Vec<(String, Tensor)> = vs
            .variables()
            .into_iter()
            .filter(|(_, t)| t.requires_grad())
            .collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let (names, params): (Vec<String>, Vec<Tensor>) = vars.into_iter().unzip();
        let m = params.iter().map(|p| p.zeros_like()).collect();
        let v = params.iter().map(|p| p.zeros_like()).collect();
        Adam {
            names,
            params,
            m,
            v,
            t: 0,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }

    /// Moves the moments to `device`, after the parameters have moved there (the
    /// parameter tensors are the VarStore's, moved in place).
    pub fn to_device(&mut self, device: tch::Device) {
        for t in self.m.iter_mut().chain(self.v.iter_mut()) {
            *t = t.to_device(device);
        }
    }

    /// Zeroes the gradients.
    pub fn zero_grad(&mut self) {
        for p in &mut self.params {
            p.zero_grad();
        }
    }

    /// `loss.backward()`, gradient-norm clipping, one Adam step at `lr`.
    pub fn backward_step(&mut self, loss: &Tensor, lr: f64, max_grad_norm: f64) {
        self.zero_grad();
        loss.backward();
        tch::no_grad(|| {
            let sq: f64 = self
                .params
                .iter()
                .map(|p| {
                    let g = p.grad();
                    if g.defined() {
                        g.pow_tensor_scalar(2)
                            .sum(tch::Kind::Double)
                            .double_value(&[])
                    } else {
                        0.0
                    }
                })
                .sum();
            let scale = if max_grad_norm > 0.0 {
                (max_grad_norm / (sq.sqrt() + 1e-6)).min(1.0)
            } else {
                1.0
            };
            self.t += 1;
            let (b1, b2) = (self.beta1, self.beta2);
            let c1 = 1.0 - b1.powi(self.t as i32);
            let c2 = 1.0 - b2.powi(self.t as i32);
            for ((p, m), v) in self.params.iter_mut().zip(&mut self.m).zip(&mut self.v) {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                let g = &g * scale;
                let _ = m.g_mul_scalar_(b1).g_add_(&(&g * (1.0 - b1)));
                let _ = v
                    .g_mul_scalar_(b2)
                    .g_add_(&(g.pow_tensor_scalar(2) * (1.0 - b2)));
                let step = (&*m / c1) / ((&*v / c2).sqrt() + self.eps) * lr;
                let _ = p.g_sub_(&step);
            }
        });
    }

    /// The moments and step count as named tensors, for a checkpoint.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = vec![("t".to_string(), Tensor::from_slice(&[self.t]))];
        for (i, n) in self.names.iter().enumerate() {
            out.push((format!("m.{n}"), self.m[i].shallow_clone()));
            out.push((format!("v.{n}"), self.v[i].shallow_clone()));
        }
        out
    }

    /// Restores `state()` output; returns an error naming a missing tensor.
    pub fn load_state(&mut self, named: &[(String, Tensor)]) -> Result<(), MissingState> {
        let get = |k: &str| {
            named
                .iter()
                .find(|(n, _)| n == k)
                .map(|(_, t)| t.shallow_clone())
                .ok_or_else(|| MissingState(k.to_string()))
        };
        self.t = get("t")?.int64_value(&[0]);
        tch::no_grad(|| -> Result<(), MissingState> {
            for (i, n) in self.names.iter().enumerate() {
                self.m[i].copy_(&get(&format!("m.{n}"))?);
                self.v[i].copy_(&get(&format!("v.{n}"))?);
            }
            Ok(())
        })
    }
}

/// A checkpoint's optimizer state lacks a tensor.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("optimizer state has no {0:?}")]
pub struct MissingState(pub String);
