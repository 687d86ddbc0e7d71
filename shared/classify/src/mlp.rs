//! Multi-layer perceptron classifier (ours: linfa 0.8 has no neural network).
//!
//! The method of scikit-learn's `MLPClassifier`, so the paper's Table 3 settings mean the same
//! here: fully connected hidden layers, a softmax output, cross-entropy loss with an L2 penalty
//! `alpha`, Glorot-uniform initialisation, mini-batches of `min(200, n)` shuffled each epoch,
//! and either SGD (Nesterov momentum 0.9; constant, inverse-scaling or adaptive learning rate)
//! or Adam. Training stops after `max_iter` epochs or when the epoch loss has not improved by
//! `1e-4` for 10 epochs (adaptive SGD first divides its rate by 5, down to 1e-6).
//!
//! Layout: the parameter enums and [`MlpParams`], then [`Mlp`] (fitted layers) with its
//! training loop, then the two optimisers.

use ndarray::{Array1, Array2, ArrayView2, Axis};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand::{Rng, distributions::Uniform};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::{Error, Label};

/// Hidden-layer activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `f(x) = x` (the paper's optimum: the network is then a linear softmax model).
    Identity,
    /// `f(x) = 1 / (1 + e^-x)`.
    Logistic,
    /// `f(x) = tanh x`.
    Tanh,
    /// `f(x) = max(0, x)`.
    Relu,
}

/// Weight optimiser.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Solver {
    /// Stochastic gradient descent with Nesterov momentum 0.9.
    Sgd,
    /// Adam (β₁ 0.9, β₂ 0.999, ε 1e-8).
    Adam,
}

/// SGD learning-rate schedule (Adam always uses its constant initial rate).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LearningRate {
    /// The initial rate throughout.
    Constant,
    /// `rate_init / (samples seen)^0.5`.
    InvScaling,
    /// Divided by 5 whenever the loss stalls for 10 epochs.
    Adaptive,
}

/// MLP hyperparameters. Defaults are the paper's optimum (two hidden layers of 20 and 10,
/// identity activation, SGD, constant rate) with scikit-learn's defaults for the rest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlpParams {
    /// Neurons per hidden layer (each ≥ 1; may be empty: softmax regression).
    pub hidden: Vec<usize>,
    /// Hidden activation.
    pub activation: Activation,
    /// Optimiser.
    pub solver: Solver,
    /// SGD schedule.
    pub learning_rate: LearningRate,
    /// Initial learning rate, > 0 (default 1e-3).
    pub learning_rate_init: f64,
    /// L2 penalty, ≥ 0 (default 1e-4).
    pub alpha: f64,
    /// Maximum number of epochs, ≥ 1 (default 200).
    pub max_iter: usize,
}

impl Default for MlpParams {
    fn default() -> Self {
        Self {
            hidden: vec![20, 10],
            activation: Activation::Identity,
            solver: Solver::Sgd,
            learning_rate: LearningRate::Constant,
            learning_rate_init: 1e-3,
            alpha: 1e-4,
            max_iter: 200,
        }
    }
}

impl MlpParams {
    /// Validates the parameters.
    pub(crate) fn validate(&self) -> Result<(), Error> {
        if self.hidden.contains(&0) {
            return Err(Error::Params("MLP hidden layers need ≥ 1 neuron".into()));
        }
        if !(self.learning_rate_init.is_finite() && self.learning_rate_init > 0.0) {
            return Err(Error::Params("MLP learning rate must be > 0".into()));
        }
        if !(self.alpha.is_finite() && self.alpha >= 0.0) {
            return Err(Error::Params("MLP alpha must be ≥ 0".into()));
        }
        if self.max_iter == 0 {
            return Err(Error::Params("MLP max_iter must be ≥ 1".into()));
        }
        Ok(())
    }
}

const BATCH: usize = 200;
const TOL: f64 = 1e-4;
const NO_CHANGE: usize = 10;
const MOMENTUM: f64 = 0.9;

/// One fully connected layer: `out = in · w + b`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Layer {
    w: Array2<f64>,
    b: Array1<f64>,
}

impl Layer {
    fn zeros_like(&self) -> Self {
        Layer {
            w: Array2::zeros(self.w.raw_dim()),
            b: Array1::zeros(self.b.raw_dim()),
        }
    }
}

/// Fitted MLP.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(try_from = "MlpRepr", into = "MlpRepr")]
pub struct Mlp {
    activation: Activation,
    classes: Vec<Label>,
    layers: Vec<Layer>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct MlpRepr {
    activation: Activation,
    classes: Vec<Label>,
    layers: Vec<Layer>,
}

impl From<Mlp> for MlpRepr {
    fn from(m: Mlp) -> Self {
        MlpRepr {
            activation: m.activation,
            classes: m.classes,
            layers: m.layers,
        }
    }
}

impl TryFrom<MlpRepr> for Mlp {
    type Error = Error;
    fn try_from(r: MlpRepr) -> Result<Self, Error> {
        let chained = r
            .layers
            .windows(2)
            .all(|p| p[0].w.ncols() == p[1].w.nrows());
        let biases = r.layers.iter().all(|l| l.b.len() == l.w.ncols());
        let last = r.layers.last().map(|l| l.w.ncols()) == Some(r.classes.len());
        let finite = r
            .layers
            .iter()
            .all(|l| l.w.iter().chain(l.b.iter()).all(|v| v.is_finite()));
        if chained && biases && last && finite {
            Ok(Mlp {
                activation: r.activation,
                classes: r.classes,
                layers: r.layers,
            })
        } else {
            Err(Error::Data(
                "MLP layers have inconsistent shapes or non-finite weights".into(),
            ))
        }
    }
}

fn activate(a: Activation, z: &mut Array2<f64>) {
    match a {
        Activation::Identity => {}
        Activation::Logistic => z.mapv_inplace(|v| 1.0 / (1.0 + (-v).exp())),
        Activation::Tanh => z.mapv_inplace(f64::tanh),
        Activation::Relu => z.mapv_inplace(|v| v.max(0.0)),
    }
}

/// Multiplies `delta` by the activation's derivative, written in terms of its output `out`.
fn derivative(a: Activation, out: &Array2<f64>, delta: &mut Array2<f64>) {
    match a {
        Activation::Identity => {}
        Activation::Logistic => delta.zip_mut_with(out, |d, &o| *d *= o * (1.0 - o)),
        Activation::Tanh => delta.zip_mut_with(out, |d, &o| *d *= 1.0 - o * o),
        Activation::Relu => delta.zip_mut_with(out, |d, &o| {
            if o <= 0.0 {
                *d = 0.0
            }
        }),
    }
}

fn softmax_rows(z: &mut Array2<f64>) {
    for mut row in z.rows_mut() {
        let max = row.fold(f64::NEG_INFINITY, |m, &v| m.max(v));
        row.mapv_inplace(|v| (v - max).exp());
        let sum = row.sum();
        row /= sum;
    }
}

impl Mlp {
    /// Trains the network; `seed` fixes the initial weights and the batch order.
    pub fn fit(
        params: &MlpParams,
        x: ArrayView2<'_, f64>,
        y: &[Label],
        seed: u64,
    ) -> Result<Self, Error> {
        params.validate()?;
        crate::check_xy(x, y)?;
        let classes = crate::classes_of(y);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut sizes = vec![x.ncols()];
        sizes.extend(&params.hidden);
        sizes.push(classes.len());
        // scikit-learn's Glorot bound: factor 2 for logistic, 6 otherwise
        let factor = if params.activation == Activation::Logistic {
            2.0
        } else {
            6.0
        };
        let layers = sizes
            .windows(2)
            .map(|io| {
                let bound = (factor / (io[0] + io[1]) as f64).sqrt();
                let u = Uniform::new_inclusive(-bound, bound);
                Layer {
                    w: Array2::from_shape_fn((io[0], io[1]), |_| rng.sample(u)),
                    b: Array1::from_shape_fn(io[1], |_| rng.sample(u)),
                }
            })
            .collect();
        let mut model = Mlp {
            activation: params.activation,
            classes,
            layers,
        };
        let mut onehot = Array2::zeros((y.len(), model.classes.len()));
        for (i, l) in y.iter().enumerate() {
            if let Ok(c) = model.classes.binary_search(l) {
                onehot[[i, c]] = 1.0;
            }
        }
        model.train(params, x, &onehot, &mut rng)?;
        Ok(model)
    }

    /// Forward pass; returns every layer's output (the last one is the softmax).
    fn forward(&self, x: ArrayView2<'_, f64>) -> Vec<Array2<f64>> {
        let mut outs: Vec<Array2<f64>> = Vec::with_capacity(self.layers.len());
        for (i, layer) in self.layers.iter().enumerate() {
            let mut z = match outs.last() {
                Some(prev) => prev.dot(&layer.w),
                None => x.dot(&layer.w),
            } + &layer.b;
            if i + 1 == self.layers.len() {
                softmax_rows(&mut z);
            } else {
                activate(self.activation, &mut z);
            }
            outs.push(z);
        }
        outs
    }

    /// Loss of one batch and the gradients of every layer.
    fn backward(
        &self,
        x: ArrayView2<'_, f64>,
        t: ArrayView2<'_, f64>,
        alpha: f64,
    ) -> (f64, Vec<Layer>) {
        let n = x.nrows() as f64;
        let outs = self.forward(x);
        let Some(prob) = outs.last() else {
            return (0.0, Vec::new());
        };
        let ce: f64 = prob
            .iter()
            .zip(t.iter())
            .filter(|(_, t)| **t > 0.0)
            .map(|(p, _)| -p.max(1e-300).ln())
            .sum::<f64>();
        let l2: f64 = self
            .layers
            .iter()
            .map(|l| l.w.iter().map(|w| w * w).sum::<f64>())
            .sum();
        let loss = ce / n + 0.5 * alpha * l2 / n;

        let mut grads: Vec<Layer> = self.layers.iter().map(Layer::zeros_like).collect();
        let mut delta = prob - &t;
        for i in (0..self.layers.len()).rev() {
            let input_t_delta = if i == 0 {
                x.t().dot(&delta)
            } else {
                outs[i - 1].t().dot(&delta)
            };
            grads[i].w = (input_t_delta + &(&self.layers[i].w * alpha)) / n;
            grads[i].b = delta.sum_axis(Axis(0)) / n;
            if i > 0 {
                let mut back = delta.dot(&self.layers[i].w.t());
                derivative(self.activation, &outs[i - 1], &mut back);
                delta = back;
            }
        }
        (loss, grads)
    }

    fn train(
        &mut self,
        p: &MlpParams,
        x: ArrayView2<'_, f64>,
        t: &Array2<f64>,
        rng: &mut ChaCha8Rng,
    ) -> Result<(), Error> {
        let n = x.nrows();
        let batch = BATCH.min(n);
        let mut opt = Optimizer::new(p, &self.layers);
        let mut order: Vec<usize> = (0..n).collect();
        let mut best = f64::INFINITY;
        let mut stalled = 0;
        for _ in 0..p.max_iter {
            order.shuffle(rng);
            let mut epoch_loss = 0.0;
            for chunk in order.chunks(batch) {
                let m = chunk.len();
                let (xb, tb) = (x.select(Axis(0), chunk), t.select(Axis(0), chunk));
                let (loss, grads) = self.backward(xb.view(), tb.view(), p.alpha);
                if !loss.is_finite() {
                    return Err(Error::Fit(
                        "MLP loss diverged (lower the learning rate)".into(),
                    ));
                }
                epoch_loss += loss * m as f64;
                opt.step(&mut self.layers, &grads, m);
            }
            epoch_loss /= n as f64;
            if epoch_loss > best - TOL {
                stalled += 1;
            } else {
                stalled = 0;
            }
            best = best.min(epoch_loss);
            if stalled > NO_CHANGE {
                if !opt.slow_down() {
                    break;
                }
                stalled = 0;
            }
        }
        Ok(())
    }

    /// Number of features it expects.
    pub fn dim(&self) -> usize {
        self.layers.first().map_or(0, |l| l.w.nrows())
    }

    /// Predicts the most probable class of every row of `x`.
    pub fn predict(&self, x: ArrayView2<'_, f64>) -> Result<Vec<Label>, Error> {
        crate::check_dim(x, self.dim())?;
        let outs = self.forward(x);
        let Some(prob) = outs.last() else {
            return Ok(Vec::new());
        };
        Ok(prob
            .rows()
            .into_iter()
            .map(|r| self.classes[crate::argmax_first(r.as_slice().unwrap_or(&[]))])
            .collect())
    }
}

enum Optimizer {
    Sgd {
        rate: f64,
        init: f64,
        schedule: LearningRate,
        seen: usize,
        velocity: Vec<Layer>,
    },
    Adam {
        rate: f64,
        t: i32,
        m: Vec<Layer>,
        v: Vec<Layer>,
    },
}

fn for_each_param(layers: &mut [Layer], mut f: impl FnMut(usize, usize, &mut f64)) {
    for (li, l) in layers.iter_mut().enumerate() {
        for (k, w) in l.w.iter_mut().chain(l.b.iter_mut()).enumerate() {
            f(li, k, w);
        }
    }
}

fn flat(l: &Layer) -> impl Iterator<Item = &f64> {
    l.w.iter().chain(l.b.iter())
}

impl Optimizer {
    fn new(p: &MlpParams, layers: &[Layer]) -> Self {
        let zeros = || layers.iter().map(Layer::zeros_like).collect();
        match p.solver {
            Solver::Sgd => Optimizer::Sgd {
                rate: p.learning_rate_init,
                init: p.learning_rate_init,
                schedule: p.learning_rate,
                seen: 0,
                velocity: zeros(),
            },
            Solver::Adam => Optimizer::Adam {
                rate: p.learning_rate_init,
                t: 0,
                m: zeros(),
                v: zeros(),
            },
        }
    }

    fn step(&mut self, layers: &mut [Layer], grads: &[Layer], batch: usize) {
        let g: Vec<Vec<f64>> = grads.iter().map(|l| flat(l).copied().collect()).collect();
        match self {
            Optimizer::Sgd {
                rate,
                init,
                schedule,
                seen,
                velocity,
            } => {
                *seen += batch;
                if *schedule == LearningRate::InvScaling {
                    *rate = *init / (*seen as f64).powf(0.5);
                }
                let mut vel: Vec<Vec<f64>> = velocity
                    .iter()
                    .map(|l| flat(l).copied().collect())
                    .collect();
                for_each_param(layers, |li, k, w| {
                    let v = MOMENTUM * vel[li][k] - *rate * g[li][k];
                    vel[li][k] = v;
                    // Nesterov: look ahead along the new velocity
                    *w += MOMENTUM * v - *rate * g[li][k];
                });
                for_each_param(velocity, |li, k, v| *v = vel[li][k]);
            }
            Optimizer::Adam { rate, t, m, v } => {
                *t += 1;
                let (b1, b2, eps) = (0.9, 0.999, 1e-8);
                let lr = *rate * (1.0 - f64::powi(b2, *t)).sqrt() / (1.0 - f64::powi(b1, *t));
                for_each_param(m, |li, k, mk| *mk = b1 * *mk + (1.0 - b1) * g[li][k]);
                for_each_param(v, |li, k, vk| {
                    *vk = b2 * *vk + (1.0 - b2) * g[li][k] * g[li][k]
                });
                let mf: Vec<Vec<f64>> = m.iter().map(|l| flat(l).copied().collect()).collect();
                let vf: Vec<Vec<f64>> = v.iter().map(|l| flat(l).copied().collect()).collect();
                for_each_param(layers, |li, k, w| {
                    *w -= lr * mf[li][k] / (vf[li][k].sqrt() + eps);
                });
            }
        }
    }

    /// On a stalled loss: adaptive SGD divides its rate by 5 and goes on (true) until the rate
    /// falls under 1e-6; every other optimiser stops (false).
    fn slow_down(&mut self) -> bool {
        match self {
            Optimizer::Sgd {
                rate,
                schedule: LearningRate::Adaptive,
                ..
            } if *rate > 1e-6 => {
                *rate /= 5.0;
                true
            }
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    fn blobs(seed: u64) -> (Array2<f64>, Vec<Label>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let centres = [(-2.0, 0.0), (2.0, 0.0), (0.0, 2.5)];
        let mut x = Array2::zeros((150, 2));
        let mut y = Vec::new();
        for i in 0..150 {
            let c = i % 3;
            x[[i, 0]] = centres[c].0 + rng.gen_range(-0.7..0.7);
            x[[i, 1]] = centres[c].1 + rng.gen_range(-0.7..0.7);
            y.push(c);
        }
        (x, y)
    }

    #[test]
    fn gradients_match_finite_differences() {
        let (x, y) = blobs(1);
        let p = MlpParams {
            hidden: vec![4],
            activation: Activation::Tanh,
            ..MlpParams::default()
        };
        let m = Mlp::fit(
            &MlpParams {
                max_iter: 1,
                ..p.clone()
            },
            x.view(),
            &y,
            3,
        )
        .unwrap();
        let mut t = Array2::zeros((150, 3));
        for (i, &l) in y.iter().enumerate() {
            t[[i, l]] = 1.0;
        }
        let (_, grads) = m.backward(x.view(), t.view(), 0.01);
        let h = 1e-6;
        for (li, k) in [(0, 0), (0, 5), (1, 2), (1, 9)] {
            let bump = |d: f64| {
                let mut mm = m.clone();
                for_each_param(&mut mm.layers, |l, kk, w| {
                    if l == li && kk == k {
                        *w += d
                    }
                });
                mm.backward(x.view(), t.view(), 0.01).0
            };
            let numeric = (bump(h) - bump(-h)) / (2.0 * h);
            let analytic = flat(&grads[li]).nth(k).copied().unwrap();
            assert!(
                (numeric - analytic).abs() < 1e-6,
                "layer {li} param {k}: {numeric} vs {analytic}"
            );
        }
    }

    #[test]
    fn every_solver_learns_three_blobs_and_is_deterministic() {
        let (x, y) = blobs(2);
        for (solver, lr, act) in [
            (Solver::Sgd, LearningRate::Constant, Activation::Identity),
            (Solver::Sgd, LearningRate::Adaptive, Activation::Relu),
            (Solver::Adam, LearningRate::Constant, Activation::Logistic),
        ] {
            let p = MlpParams {
                solver,
                learning_rate: lr,
                activation: act,
                learning_rate_init: 0.01,
                ..MlpParams::default()
            };
            let a = Mlp::fit(&p, x.view(), &y, 7)
                .unwrap()
                .predict(x.view())
                .unwrap();
            let b = Mlp::fit(&p, x.view(), &y, 7)
                .unwrap()
                .predict(x.view())
                .unwrap();
            assert_eq!(a, b);
            let correct = a.iter().zip(&y).filter(|(p, t)| p == t).count();
            assert!(correct >= 145, "{solver:?}: {correct}/150");
        }
    }
}
