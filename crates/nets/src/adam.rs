//! Adam on an [`Mlp`]'s parameters, one fused loop per tensor.
//!
//! candle-nn's optimiser spends a dozen tensor operations (and allocations)
//! per parameter; one pass over plain slices does the same arithmetic.

use serde::{Deserialize, Serialize};

use crate::Result;
use crate::mlp::{Grads, Mlp};
use crate::tensor::{from_vec, with_f32};

/// Adam state for one network: first and second moments of every parameter.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Adam {
    /// Learning rate.
    pub lr: f32,
    /// Decay of the first moment.
    pub beta1: f32,
    /// Decay of the second moment.
    pub beta2: f32,
    /// Denominator epsilon.
    pub eps: f32,
    /// Steps taken.
    pub t: u64,
    /// First moments, one per parameter tensor (w0, b0, w1, b1, ...).
    pub m: Vec<Vec<f32>>,
    /// Second moments.
    pub v: Vec<Vec<f32>>,
}

impl Adam {
    /// Zero moments for `net` (TensorFlow's and PyTorch's defaults but the learning rate).
    pub fn new(net: &Mlp, lr: f32) -> Self {
        let zeros: Vec<Vec<f32>> = net
            .layers
            .iter()
            .flat_map(|l| [vec![0.0; l.w.elem_count()], vec![0.0; l.b.elem_count()]])
            .collect();
        Adam {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            t: 0,
            m: zeros.clone(),
            v: zeros,
        }
    }

    /// One Adam step along `grads`: the updated copy of `net` (parameter
    /// tensors are replaced, never written in place, so readers of the old
    /// network on other threads are unaffected).
    pub fn step(&mut self, net: &Mlp, grads: &Grads) -> Result<Mlp> {
        let mut net = net.clone();
        self.t += 1;
        let t = self.t as i32;
        // Bias corrections folded into the step size, as TensorFlow does.
        let step = self.lr * (1.0 - self.beta2.powi(t)).sqrt() / (1.0 - self.beta1.powi(t));
        let (b1, b2, eps) = (self.beta1, self.beta2, self.eps);
        for (i, (layer, (gw, gb))) in net.layers.iter_mut().zip(&grads.0).enumerate() {
            for (j, (param, grad)) in [(&mut layer.w, gw), (&mut layer.b, gb)].into_iter().enumerate() {
                let (m, v) = (&mut self.m[2 * i + j], &mut self.v[2 * i + j]);
                let updated = with_f32(param, |p| {
                    with_f32(grad, |g| {
                        p.iter()
                            .zip(g)
                            .zip(m.iter_mut().zip(v.iter_mut()))
                            .map(|((&p, &g), (m, v))| {
                                *m = b1 * *m + (1.0 - b1) * g;
                                *v = b2 * *v + (1.0 - b2) * g * g;
                                p - step * *m / (v.sqrt() + eps)
                            })
                            .collect::<Vec<f32>>()
                    })
                })??;
                *param = from_vec(updated, param.dims())?;
            }
        }
        Ok(net)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mlp::Activation;
    use rand::SeedableRng;

    #[test]
    fn first_step_moves_each_parameter_by_lr_against_its_gradient() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let net = Mlp::new(&[2, 1], Activation::Linear, &mut rng).unwrap();
        let before = net.layers[0].w.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let grads = Grads(vec![(
            from_vec(vec![0.5, -2.0], &[2, 1]).unwrap(),
            from_vec(vec![0.0], &[1]).unwrap(),
        )]);
        let mut adam = Adam::new(&net, 1e-3);
        let net = adam.step(&net, &grads).unwrap();
        let after = net.layers[0].w.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        // Adam's first step is lr * sign(g) (up to eps).
        assert!((after[0] - (before[0] - 1e-3)).abs() < 1e-7);
        assert!((after[1] - (before[1] + 1e-3)).abs() < 1e-7);
        let b = net.layers[0].b.to_vec1::<f32>().unwrap()[0];
        assert_eq!(b, 0.0, "a zero gradient leaves the bias alone");
    }
}
