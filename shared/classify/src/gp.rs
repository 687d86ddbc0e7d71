//! Gaussian-process classifier (ours: linfa 0.8 has no Gaussian process).
//!
//! The method of scikit-learn's `GaussianProcessClassifier` with `optimizer=None`, which is the
//! paper's setting: kernel `amplitude · RBF(length_scale)` held fixed, the Laplace
//! approximation of the posterior over the latent function found by Newton's method
//! (Rasmussen & Williams, *Gaussian Processes for Machine Learning*, Algorithm 3.1), and one
//! binary classifier per class (one-vs-rest). The predictive class probability uses MacKay's
//! probit approximation `σ(μ / √(1 + π·var/8))`; the most probable class wins.
//!
//! Layout: [`GpParams`], [`Gp`] (the fitted one-vs-rest set) and the private [`Binary`]
//! (one latent posterior). A saved model holds the training points and, per class, the
//! likelihood gradient and `√W` at the mode; the Cholesky factor is recomputed on load.

use nalgebra::{DMatrix, DVector};
use ndarray::ArrayView2;
use serde::{Deserialize, Serialize};

use crate::{Error, Label};

/// GP hyperparameters. Defaults are the paper's `1.0 * RBF(1.0)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GpParams {
    /// Constant factor of the kernel (signal variance), > 0.
    pub amplitude: f64,
    /// Length scale of the RBF kernel, in standardised feature units, > 0.
    pub length_scale: f64,
}

impl Default for GpParams {
    fn default() -> Self {
        Self {
            amplitude: 1.0,
            length_scale: 1.0,
        }
    }
}

impl GpParams {
    /// Validates the parameters.
    pub(crate) fn validate(&self) -> Result<(), Error> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if ok(self.amplitude) && ok(self.length_scale) {
            Ok(())
        } else {
            Err(Error::Params(format!(
                "GP amplitude and length scale must be finite and > 0, got {} and {}",
                self.amplitude, self.length_scale
            )))
        }
    }

    fn kernel(&self, a: &[f64], b: &[f64]) -> f64 {
        let d2: f64 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
        self.amplitude * (-0.5 * d2 / (self.length_scale * self.length_scale)).exp()
    }
}

/// Newton iterations of the mode search; it converges in well under 20 on our data.
const MAX_NEWTON: usize = 100;
const NEWTON_TOL: f64 = 1e-10;

/// Fitted one-vs-rest Gaussian-process classifier.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(try_from = "GpRepr", into = "GpRepr")]
pub struct Gp {
    params: GpParams,
    classes: Vec<Label>,
    dim: usize,
    points: Vec<f64>,
    binaries: Vec<Binary>,
}

/// One latent posterior at its mode.
#[derive(Debug, Clone)]
struct Binary {
    /// `t − π(f̂)`: the predictive mean is `k*ᵀ · grad`.
    grad: DVector<f64>,
    /// `√W` at the mode.
    sw: DVector<f64>,
    /// Lower Cholesky factor of `I + √W K √W`.
    l: DMatrix<f64>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct GpRepr {
    params: GpParams,
    classes: Vec<Label>,
    dim: usize,
    points: Vec<f64>,
    grad: Vec<Vec<f64>>,
    sqrt_w: Vec<Vec<f64>>,
}

impl From<Gp> for GpRepr {
    fn from(m: Gp) -> Self {
        GpRepr {
            grad: m
                .binaries
                .iter()
                .map(|b| b.grad.as_slice().to_vec())
                .collect(),
            sqrt_w: m
                .binaries
                .iter()
                .map(|b| b.sw.as_slice().to_vec())
                .collect(),
            params: m.params,
            classes: m.classes,
            dim: m.dim,
            points: m.points,
        }
    }
}

impl TryFrom<GpRepr> for Gp {
    type Error = Error;
    fn try_from(r: GpRepr) -> Result<Self, Error> {
        r.params.validate()?;
        let n = r.points.len() / r.dim.max(1);
        let shapes_ok = r.dim > 0
            && r.points.len() == n * r.dim
            && r.grad.len() == r.classes.len()
            && r.sqrt_w.len() == r.classes.len()
            && r.grad.iter().chain(&r.sqrt_w).all(|v| v.len() == n);
        if !shapes_ok {
            return Err(Error::Data(
                "GP model arrays have inconsistent shapes".into(),
            ));
        }
        let k = gram(&r.params, &r.points, r.dim);
        let binaries = r
            .grad
            .into_iter()
            .zip(r.sqrt_w)
            .map(|(g, s)| {
                let sw = DVector::from_vec(s);
                let l = factor(&k, &sw)?;
                Ok(Binary {
                    grad: DVector::from_vec(g),
                    sw,
                    l,
                })
            })
            .collect::<Result<_, Error>>()?;
        Ok(Gp {
            params: r.params,
            classes: r.classes,
            dim: r.dim,
            points: r.points,
            binaries,
        })
    }
}

fn gram(p: &GpParams, points: &[f64], dim: usize) -> DMatrix<f64> {
    let n = points.len() / dim;
    let row = |i: usize| &points[i * dim..(i + 1) * dim];
    let mut k = DMatrix::zeros(n, n);
    for i in 0..n {
        for j in 0..=i {
            let v = p.kernel(row(i), row(j));
            k[(i, j)] = v;
            k[(j, i)] = v;
        }
    }
    k
}

/// Cholesky factor of `B = I + √W K √W` (always positive definite in exact arithmetic).
fn factor(k: &DMatrix<f64>, sw: &DVector<f64>) -> Result<DMatrix<f64>, Error> {
    let n = k.nrows();
    let b = DMatrix::from_fn(n, n, |i, j| {
        sw[i] * k[(i, j)] * sw[j] + if i == j { 1.0 } else { 0.0 }
    });
    b.cholesky()
        .map(|c| c.unpack())
        .ok_or_else(|| Error::Fit("GP: I + √W K √W is not positive definite".into()))
}

fn sigmoid(f: f64) -> f64 {
    if f >= 0.0 {
        1.0 / (1.0 + (-f).exp())
    } else {
        let e = f.exp();
        e / (1.0 + e)
    }
}

/// `log σ(z)` without overflow.
fn log_sigmoid(z: f64) -> f64 {
    if z >= 0.0 {
        -(-z).exp().ln_1p()
    } else {
        z - z.exp().ln_1p()
    }
}

impl Binary {
    /// Algorithm 3.1: the mode of `p(f | X, y)` for targets `t ∈ {0, 1}`.
    fn fit(k: &DMatrix<f64>, t: &DVector<f64>) -> Result<Self, Error> {
        let n = t.len();
        let mut f = DVector::zeros(n);
        let mut last = f64::NEG_INFINITY;
        for _ in 0..MAX_NEWTON {
            let pi = f.map(sigmoid);
            let w = pi.map(|p| p * (1.0 - p));
            let sw = w.map(f64::sqrt);
            let l = factor(k, &sw)?;
            let b = w.component_mul(&f) + (t - &pi);
            let kb = k * &b;
            let inner = l
                .solve_lower_triangular(&sw.component_mul(&kb))
                .and_then(|v| l.transpose().solve_upper_triangular(&v))
                .ok_or_else(|| Error::Fit("GP: singular triangular solve".into()))?;
            let a = &b - sw.component_mul(&inner);
            f = k * &a;
            let lik: f64 = t
                .iter()
                .zip(f.iter())
                .map(|(&ti, &fi)| log_sigmoid((2.0 * ti - 1.0) * fi))
                .sum();
            let objective = -0.5 * a.dot(&f) + lik;
            if !objective.is_finite() {
                return Err(Error::Fit("GP: the Newton objective diverged".into()));
            }
            if (objective - last).abs() < NEWTON_TOL {
                break;
            }
            last = objective;
        }
        let pi = f.map(sigmoid);
        let sw = pi.map(|p| (p * (1.0 - p)).sqrt());
        let l = factor(k, &sw)?;
        Ok(Self {
            grad: t - pi,
            sw,
            l,
        })
    }

    /// Approximate `p(class | x*)` for the columns of `ks` (`k(X, x*)`, n × m) and prior
    /// variances `kss`.
    fn probability(&self, ks: &DMatrix<f64>, kss: f64) -> Result<Vec<f64>, Error> {
        let mean = ks.transpose() * &self.grad;
        let mut scaled = ks.clone();
        for (mut row, s) in scaled.row_iter_mut().zip(self.sw.iter()) {
            row *= *s;
        }
        let v = self
            .l
            .solve_lower_triangular(&scaled)
            .ok_or_else(|| Error::Fit("GP: singular triangular solve".into()))?;
        Ok(mean
            .iter()
            .zip(v.column_iter())
            .map(|(&mu, vc)| {
                let var = (kss - vc.norm_squared()).max(0.0);
                sigmoid(mu / (1.0 + std::f64::consts::PI * var / 8.0).sqrt())
            })
            .collect())
    }
}

impl Gp {
    /// Fits one binary Laplace-approximated GP per class.
    pub fn fit(params: &GpParams, x: ArrayView2<'_, f64>, y: &[Label]) -> Result<Self, Error> {
        params.validate()?;
        crate::check_xy(x, y)?;
        let classes = crate::classes_of(y);
        if classes.len() < 2 {
            return Err(Error::Data("GP needs at least two classes".into()));
        }
        let dim = x.ncols();
        let points: Vec<f64> = x.rows().into_iter().flatten().copied().collect();
        let k = gram(params, &points, dim);
        let binaries = classes
            .iter()
            .map(|&c| {
                let t =
                    DVector::from_iterator(y.len(), y.iter().map(|&l| f64::from(u8::from(l == c))));
                Binary::fit(&k, &t)
            })
            .collect::<Result<_, Error>>()?;
        Ok(Self {
            params: params.clone(),
            classes,
            dim,
            points,
            binaries,
        })
    }

    /// Number of features it expects.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Predicts the most probable class of every row of `x`.
    pub fn predict(&self, x: ArrayView2<'_, f64>) -> Result<Vec<Label>, Error> {
        crate::check_dim(x, self.dim)?;
        let n = self.points.len() / self.dim;
        let train = |i: usize| &self.points[i * self.dim..(i + 1) * self.dim];
        let queries: Vec<Vec<f64>> = x.rows().into_iter().map(|r| r.to_vec()).collect();
        let ks = DMatrix::from_fn(n, queries.len(), |i, j| {
            self.params.kernel(train(i), &queries[j])
        });
        let probs = self
            .binaries
            .iter()
            .map(|b| b.probability(&ks, self.params.amplitude))
            .collect::<Result<Vec<_>, Error>>()?;
        Ok((0..queries.len())
            .map(|j| {
                let column: Vec<f64> = probs.iter().map(|p| p[j]).collect();
                self.classes[crate::argmax_first(&column)]
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn sigmoid_helpers_are_stable_at_the_extremes() {
        assert_eq!(sigmoid(800.0), 1.0);
        assert_eq!(sigmoid(-800.0), 0.0);
        assert!((log_sigmoid(-800.0) + 800.0).abs() < 1e-9);
        assert!(log_sigmoid(800.0).abs() < 1e-12);
        assert!((log_sigmoid(0.3) - sigmoid(0.3).ln()).abs() < 1e-12);
    }

    #[test]
    fn newton_mode_satisfies_the_fixed_point_equation() {
        // at the mode f̂ = K (t − π(f̂)) (R&W eq. 3.17); recover f̂ from the stored gradient
        let x = array![[0.0], [0.4], [1.0], [1.6], [2.0], [2.5]];
        let t = DVector::from_vec(vec![1.0, 1.0, 0.0, 1.0, 0.0, 0.0]);
        let p = GpParams::default();
        let pts: Vec<f64> = x.iter().copied().collect();
        let k = gram(&p, &pts, 1);
        let b = Binary::fit(&k, &t).unwrap();
        let f = &k * &b.grad;
        let pi = f.map(sigmoid);
        let residual = (&t - pi - &b.grad).amax();
        assert!(residual < 1e-8, "residual {residual}");
    }

    #[test]
    fn separated_clusters_are_classified() {
        let x = array![
            [0.0, 0.0],
            [0.2, 0.1],
            [0.1, 0.3],
            [3.0, 3.0],
            [3.2, 2.9],
            [2.9, 3.1],
            [0.0, 3.0],
            [0.2, 3.1]
        ];
        let y = [0, 0, 0, 1, 1, 1, 2, 2];
        let m = Gp::fit(&GpParams::default(), x.view(), &y).unwrap();
        let q = array![[0.1, 0.1], [3.0, 3.1], [0.1, 2.9]];
        assert_eq!(m.predict(q.view()).unwrap(), [0, 1, 2]);
        let back: Gp = serde_json::from_str(&serde_json::to_string(&m).unwrap()).unwrap();
        assert_eq!(back.predict(q.view()).unwrap(), [0, 1, 2]);
    }
}
