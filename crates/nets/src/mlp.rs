//! A multilayer perceptron with a hand-written backward pass.
//!
//! candle's autograd differentiates every matmul with respect to both of its
//! operands, weights of frozen networks and raw inputs included; DDPG needs
//! far less (no critic weight gradients in the actor update, no input
//! gradients at the first layer). The explicit backward computes exactly what
//! is asked for, which halves the work of an update.

use candle_core::{DType, Device, Tensor};
use rand::Rng;

use crate::Result;
use crate::tensor::{bias_map, column_sums, from_vec, relu_grad, with_f32};

/// Output non-linearity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Activation {
    /// No output non-linearity (critic).
    Linear,
    /// tanh (actor: actions in [-1, 1]).
    Tanh,
}

/// One affine layer: `y = x W + b`, with `W` stored as (inputs, outputs).
#[derive(Clone, Debug)]
pub struct Layer {
    /// Weights, (inputs, outputs).
    pub w: Tensor,
    /// Bias, (outputs,).
    pub b: Tensor,
}

/// An MLP: ReLU between layers, `out` after the last.
#[derive(Clone, Debug)]
pub struct Mlp {
    /// The layers, input first.
    pub layers: Vec<Layer>,
    /// Output non-linearity.
    pub out: Activation,
}

/// What the forward pass keeps for the backward pass.
pub struct Trace {
    /// Input of every layer (the network input, then post-ReLU activations).
    inputs: Vec<Tensor>,
    /// The network output (after `out`).
    pub output: Tensor,
}

/// Gradients of the loss with respect to each layer's (W, b).
pub struct Grads(pub Vec<(Tensor, Tensor)>);

/// An [`Mlp`] as plain numbers, for checkpoints and messages.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MlpState {
    /// Layer sizes, input first.
    pub sizes: Vec<usize>,
    /// Output non-linearity.
    pub out: Activation,
    /// Per layer: weights (row-major, inputs x outputs) then bias.
    pub params: Vec<(Vec<f32>, Vec<f32>)>,
}

impl Mlp {
    /// Xavier-uniform weights (limit `sqrt(6 / (fan_in + fan_out))`), zero biases.
    pub fn new<R: Rng>(sizes: &[usize], out: Activation, rng: &mut R) -> Result<Self> {
        assert!(sizes.len() >= 2, "an MLP needs an input and an output size");
        let layers = sizes
            .windows(2)
            .map(|s| {
                let (fan_in, fan_out) = (s[0], s[1]);
                let limit = (6.0 / (fan_in + fan_out) as f32).sqrt();
                let w: Vec<f32> = (0..fan_in * fan_out).map(|_| rng.random_range(-limit..limit)).collect();
                Ok(Layer {
                    w: from_vec(w, &[fan_in, fan_out])?,
                    b: Tensor::zeros(fan_out, DType::F32, &Device::Cpu)?,
                })
            })
            .collect::<Result<_>>()?;
        Ok(Mlp { layers, out })
    }

    /// Layer sizes, input first.
    pub fn sizes(&self) -> Vec<usize> {
        let mut s = vec![self.layers[0].w.dims()[0]];
        s.extend(self.layers.iter().map(|l| l.w.dims()[1]));
        s
    }

    /// Input width.
    pub fn input_dim(&self) -> usize {
        self.layers[0].w.dims()[0]
    }

    /// Output of the network for a batch `x` of shape (batch, inputs).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.forward_trace(x)?.output)
    }

    /// Forward pass that keeps what [`Mlp::backward`] needs.
    pub fn forward_trace(&self, x: &Tensor) -> Result<Trace> {
        let mut inputs = Vec::with_capacity(self.layers.len());
        let mut h = x.clone();
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            let z = h.matmul(&l.w)?;
            inputs.push(h);
            h = if i < last {
                bias_map(&z, &l.b, |v| v.max(0.0))?
            } else {
                match self.out {
                    Activation::Linear => bias_map(&z, &l.b, |v| v)?,
                    Activation::Tanh => bias_map(&z, &l.b, f32::tanh)?,
                }
            };
        }
        Ok(Trace { inputs, output: h })
    }

    /// Back-propagates `d_out` (dLoss/dOutput). Weight gradients are computed
    /// when `weights` is true; the input gradient when `input` is true.
    pub fn backward(
        &self,
        trace: &Trace,
        d_out: &Tensor,
        weights: bool,
        input: bool,
    ) -> Result<(Option<Grads>, Option<Tensor>)> {
        let mut delta = match self.out {
            Activation::Linear => d_out.clone(),
            // d tanh(z) / dz = 1 - tanh(z)^2
            Activation::Tanh => (d_out * (1.0 - trace.output.sqr()?)?)?,
        };
        let mut grads = Vec::with_capacity(self.layers.len());
        for i in (0..self.layers.len()).rev() {
            let x = &trace.inputs[i];
            if weights {
                grads.push((x.t()?.matmul(&delta)?, column_sums(&delta)?));
            }
            if i == 0 && !input {
                break;
            }
            let dx = delta.matmul(&self.layers[i].w.t()?)?;
            // ReLU: the layer input is the previous post-ReLU activation.
            delta = if i > 0 { relu_grad(&dx, x)? } else { dx };
        }
        grads.reverse();
        Ok((weights.then_some(Grads(grads)), input.then_some(delta)))
    }

    /// `self = (1 - tau) * self + tau * online`, parameter by parameter.
    pub fn polyak_from(&mut self, online: &Mlp, tau: f32) -> Result<()> {
        for (t, o) in self.layers.iter_mut().zip(&online.layers) {
            t.w = lerp(&t.w, &o.w, tau)?;
            t.b = lerp(&t.b, &o.b, tau)?;
        }
        Ok(())
    }

    /// Named parameters, `prefix.{i}.w` and `prefix.{i}.b`.
    pub fn named_tensors(&self, prefix: &str) -> Vec<(String, Tensor)> {
        self.layers
            .iter()
            .enumerate()
            .flat_map(|(i, l)| {
                [
                    (format!("{prefix}.{i}.w"), l.w.clone()),
                    (format!("{prefix}.{i}.b"), l.b.clone()),
                ]
            })
            .collect()
    }

    /// The parameters as plain vectors.
    pub fn to_state(&self) -> Result<MlpState> {
        let params = self
            .layers
            .iter()
            .map(|l| Ok((with_f32(&l.w, <[f32]>::to_vec)?, with_f32(&l.b, <[f32]>::to_vec)?)))
            .collect::<Result<_>>()?;
        Ok(MlpState {
            sizes: self.sizes(),
            out: self.out,
            params,
        })
    }

    /// Rebuilds a network from [`Mlp::to_state`]; `None` if the shapes disagree.
    pub fn from_state(state: &MlpState) -> Result<Option<Mlp>> {
        if state.sizes.len() != state.params.len() + 1 {
            return Ok(None);
        }
        let mut layers = Vec::with_capacity(state.params.len());
        for (s, (w, b)) in state.sizes.windows(2).zip(&state.params) {
            if w.len() != s[0] * s[1] || b.len() != s[1] {
                return Ok(None);
            }
            layers.push(Layer {
                w: from_vec(w.clone(), &[s[0], s[1]])?,
                b: from_vec(b.clone(), &[s[1]])?,
            });
        }
        Ok(Some(Mlp { layers, out: state.out }))
    }

    /// Total number of parameters.
    pub fn num_params(&self) -> usize {
        self.layers.iter().map(|l| l.w.elem_count() + l.b.elem_count()).sum()
    }
}

fn lerp(target: &Tensor, online: &Tensor, tau: f32) -> Result<Tensor> {
    let out = with_f32(target, |t| {
        with_f32(online, |o| {
            t.iter().zip(o).map(|(t, o)| t + tau * (o - t)).collect::<Vec<f32>>()
        })
    })??;
    from_vec(out, target.dims())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn loss_of(net: &Mlp, x: &Tensor) -> f32 {
        // L = sum(y * c) with fixed c, so dL/dy = c.
        let y = net.forward(x).unwrap();
        let c = Tensor::arange(0f32, y.elem_count() as f32, &Device::Cpu)
            .unwrap()
            .reshape(y.dims())
            .unwrap();
        (y * (c * 0.01).unwrap())
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
    }

    #[test]
    fn backward_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for out in [Activation::Linear, Activation::Tanh] {
            let net = Mlp::new(&[5, 7, 6, 3], out, &mut rng).unwrap();
            // From the seeded generator: candle's `randn` is unseeded, and an
            // input that puts a ReLU within `eps` of its kink fails the check.
            let x: Vec<f32> = (0..20).map(|_| rng.random_range(-1.5f32..1.5)).collect();
            let x = from_vec(x, &[4, 5]).unwrap();
            let trace = net.forward_trace(&x).unwrap();
            let c = (Tensor::arange(0f32, 12.0, &Device::Cpu)
                .unwrap()
                .reshape((4, 3))
                .unwrap()
                * 0.01)
                .unwrap();
            let (grads, dx) = net.backward(&trace, &c, true, true).unwrap();
            let grads = grads.unwrap();
            let eps = 1e-3;
            // Check a few weights of each layer.
            for (li, (gw, _)) in grads.0.iter().enumerate() {
                let gw = gw.flatten_all().unwrap().to_vec1::<f32>().unwrap();
                for k in [0, 3, gw.len() - 1] {
                    let mut plus = net.clone();
                    let mut w = plus.layers[li].w.flatten_all().unwrap().to_vec1::<f32>().unwrap();
                    w[k] += eps;
                    plus.layers[li].w = from_vec(w.clone(), net.layers[li].w.dims()).unwrap();
                    let mut minus = net.clone();
                    w[k] -= 2.0 * eps;
                    minus.layers[li].w = from_vec(w, net.layers[li].w.dims()).unwrap();
                    let numeric = (loss_of(&plus, &x) - loss_of(&minus, &x)) / (2.0 * eps);
                    assert!(
                        (numeric - gw[k]).abs() < 2e-3,
                        "{out:?} layer {li} w[{k}]: {numeric} vs {}",
                        gw[k]
                    );
                }
            }
            // And the input gradient.
            let dx = dx.unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let xs = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            for k in [0, 7, 19] {
                let mut p = xs.clone();
                p[k] += eps;
                let mut m = xs.clone();
                m[k] -= eps;
                let numeric = (loss_of(&net, &from_vec(p, &[4, 5]).unwrap())
                    - loss_of(&net, &from_vec(m, &[4, 5]).unwrap()))
                    / (2.0 * eps);
                assert!(
                    (numeric - dx[k]).abs() < 2e-3,
                    "{out:?} dx[{k}]: {numeric} vs {}",
                    dx[k]
                );
            }
        }
    }

    #[test]
    fn xavier_init_respects_its_limit() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let net = Mlp::new(&[28, 256, 256, 256, 4], Activation::Tanh, &mut rng).unwrap();
        assert_eq!(net.sizes(), vec![28, 256, 256, 256, 4]);
        let w = net.layers[1].w.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let limit = (6.0f32 / 512.0).sqrt();
        assert!(w.iter().all(|x| x.abs() <= limit));
        let mean_abs = w.iter().map(|x| x.abs()).sum::<f32>() / w.len() as f32;
        assert!(
            (mean_abs - limit / 2.0).abs() < 0.01 * limit,
            "uniform: mean |w| = limit / 2"
        );
        assert_eq!(net.num_params(), 28 * 256 + 256 + 2 * (256 * 256 + 256) + 256 * 4 + 4);
    }

    #[test]
    fn state_round_trips() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let net = Mlp::new(&[3, 4, 2], Activation::Tanh, &mut rng).unwrap();
        let back = Mlp::from_state(&net.to_state().unwrap()).unwrap().unwrap();
        assert_eq!(back.to_state().unwrap(), net.to_state().unwrap());
        let mut bad = net.to_state().unwrap();
        bad.params[0].0.pop();
        assert!(Mlp::from_state(&bad).unwrap().is_none());
    }

    #[test]
    fn polyak_on_known_numbers() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut target = Mlp::new(&[1, 1], Activation::Linear, &mut rng).unwrap();
        let mut online = target.clone();
        target.layers[0].w = from_vec(vec![1.0], &[1, 1]).unwrap();
        online.layers[0].w = from_vec(vec![3.0], &[1, 1]).unwrap();
        target.polyak_from(&online, 0.05).unwrap();
        let w = target.layers[0].w.flatten_all().unwrap().to_vec1::<f32>().unwrap()[0];
        assert!((w - (0.95 * 1.0 + 0.05 * 3.0)).abs() < 1e-6, "{w}");
    }
}
