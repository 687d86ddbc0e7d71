//! The eight classifiers behind one enum pair: [`Params`] (what to fit) and [`Fitted`] (what
//! was fitted), plus [`Pipeline`] (the scaling and a fitted model, as used by grid search and
//! model files).
//!
//! linfa 0.8.1 supplies the SVM (binary machines; one-vs-rest here, by the largest decision
//! value, because linfa's `MultiClassModel` holds boxed trait objects, which cannot be saved)
//! and Gaussian naive Bayes. KNN, GP and MLP are ours because linfa has none; the trees,
//! forest and AdaBoost are ours because linfa's are not deterministic for a seed (see
//! [`crate::tree`]).

use std::time::Instant;

use linfa::DatasetBase;
use linfa::traits::{Fit, Predict};
use linfa_bayes::GaussianNb;
use linfa_svm::Svm;
use ndarray::{Array1, ArrayView2};
use serde::{Deserialize, Serialize};

use crate::gp::{Gp, GpParams};
use crate::knn::{Knn, KnnParams};
use crate::mlp::{Mlp, MlpParams};
use crate::scale::Standardizer;
use crate::tree::{Boosted, Forest, Tree};
// The tree families' hyperparameters live with the trees; named here with the others.
pub use crate::tree::{AdaBoostParams, Criterion, ForestParams, Splitter, TreeParams};
use crate::{Error, Label};

/// The eight classifier families of the paper, in its order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// Support vector machine.
    Svm,
    /// K nearest neighbours.
    Knn,
    /// Gaussian process.
    GaussianProcess,
    /// Decision tree.
    DecisionTree,
    /// Gaussian naive Bayes.
    NaiveBayes,
    /// Neural network (multi-layer perceptron).
    NeuralNetwork,
    /// Random forest.
    RandomForest,
    /// AdaBoost (SAMME) over decision trees.
    AdaBoost,
}

impl Kind {
    /// All kinds in the paper's order.
    pub const ALL: [Kind; 8] = [
        Kind::Svm,
        Kind::Knn,
        Kind::GaussianProcess,
        Kind::DecisionTree,
        Kind::NaiveBayes,
        Kind::NeuralNetwork,
        Kind::RandomForest,
        Kind::AdaBoost,
    ];

    /// The paper's abbreviation (Table 3, Figure 17).
    pub fn abbrev(self) -> &'static str {
        match self {
            Kind::Svm => "SVM",
            Kind::Knn => "KNN",
            Kind::GaussianProcess => "GP",
            Kind::DecisionTree => "DT",
            Kind::NaiveBayes => "NB",
            Kind::NeuralNetwork => "ANN",
            Kind::RandomForest => "RF",
            Kind::AdaBoost => "AB",
        }
    }

    /// Whether the features are standardised first: distances and gradients depend on
    /// scale; trees and naive Bayes (a variance per feature) do not.
    pub fn needs_scaling(self) -> bool {
        matches!(
            self,
            Kind::Svm | Kind::Knn | Kind::GaussianProcess | Kind::NeuralNetwork
        )
    }
}

/// SVM kernel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum SvmKernel {
    /// `k(x, x') = <x, x'>`.
    Linear,
    /// `k(x, x') = exp(−γ‖x − x'‖²)` (scikit-learn's `gamma`; linfa's `eps` is `1/γ`).
    Rbf {
        /// Kernel coefficient γ > 0.
        gamma: f64,
    },
}

/// SVM hyperparameters. Defaults are the paper's optimum: RBF, C = 100, γ = 0.001.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SvmParams {
    /// Kernel.
    pub kernel: SvmKernel,
    /// Regularisation C > 0.
    pub c: f64,
}

impl Default for SvmParams {
    fn default() -> Self {
        Self {
            kernel: SvmKernel::Rbf { gamma: 1e-3 },
            c: 100.0,
        }
    }
}

/// Gaussian naive Bayes hyperparameters. Default: the paper's (and scikit-learn's) 1e-9.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NbParams {
    /// Fraction of the largest feature variance added to every variance, ≥ 0.
    pub var_smoothing: f64,
}

impl Default for NbParams {
    fn default() -> Self {
        Self {
            var_smoothing: 1e-9,
        }
    }
}

/// What to fit: one classifier family and its hyperparameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Params {
    /// Support vector machine.
    Svm(SvmParams),
    /// K nearest neighbours.
    Knn(KnnParams),
    /// Gaussian process.
    GaussianProcess(GpParams),
    /// Decision tree.
    DecisionTree(TreeParams),
    /// Gaussian naive Bayes.
    NaiveBayes(NbParams),
    /// Multi-layer perceptron.
    NeuralNetwork(MlpParams),
    /// Random forest.
    RandomForest(ForestParams),
    /// AdaBoost.
    AdaBoost(AdaBoostParams),
}

fn positive(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

impl Params {
    /// The family.
    pub fn kind(&self) -> Kind {
        match self {
            Params::Svm(_) => Kind::Svm,
            Params::Knn(_) => Kind::Knn,
            Params::GaussianProcess(_) => Kind::GaussianProcess,
            Params::DecisionTree(_) => Kind::DecisionTree,
            Params::NaiveBayes(_) => Kind::NaiveBayes,
            Params::NeuralNetwork(_) => Kind::NeuralNetwork,
            Params::RandomForest(_) => Kind::RandomForest,
            Params::AdaBoost(_) => Kind::AdaBoost,
        }
    }

    /// The paper's default (optimal) setting of a family.
    pub fn paper(kind: Kind) -> Params {
        match kind {
            Kind::Svm => Params::Svm(SvmParams::default()),
            Kind::Knn => Params::Knn(KnnParams::default()),
            Kind::GaussianProcess => Params::GaussianProcess(GpParams::default()),
            Kind::DecisionTree => Params::DecisionTree(TreeParams::default()),
            Kind::NaiveBayes => Params::NaiveBayes(NbParams::default()),
            Kind::NeuralNetwork => Params::NeuralNetwork(MlpParams::default()),
            Kind::RandomForest => Params::RandomForest(ForestParams::default()),
            Kind::AdaBoost => Params::AdaBoost(AdaBoostParams::default()),
        }
    }

    /// Validates the hyperparameters: only checked ones are fitted.
    pub fn check(self) -> Result<ValidParams, Error> {
        self.validate()?;
        Ok(layerguard_params::Valid::checked(self))
    }

    fn validate(&self) -> Result<(), Error> {
        let bad = |what: &str| Err(Error::Params(what.into()));
        match self {
            Params::Svm(p) => {
                let gamma_ok = match p.kernel {
                    SvmKernel::Linear => true,
                    SvmKernel::Rbf { gamma } => positive(gamma),
                };
                if positive(p.c) && gamma_ok {
                    Ok(())
                } else {
                    bad("SVM needs C > 0 and γ > 0")
                }
            }
            Params::Knn(p) => p.validate(),
            Params::GaussianProcess(p) => p.validate(),
            Params::DecisionTree(p) => p.validate(),
            Params::NaiveBayes(p) => {
                if p.var_smoothing.is_finite() && p.var_smoothing >= 0.0 {
                    Ok(())
                } else {
                    bad("naive Bayes needs var_smoothing ≥ 0")
                }
            }
            Params::NeuralNetwork(p) => p.validate(),
            Params::RandomForest(p) => {
                p.tree.validate()?;
                if p.n_estimators >= 1 && p.feature_proportion > 0.0 && p.feature_proportion <= 1.0
                {
                    Ok(())
                } else {
                    bad("random forest needs ≥ 1 tree and a feature proportion in (0, 1]")
                }
            }
            Params::AdaBoost(p) => {
                if p.n_estimators >= 1 && positive(p.learning_rate) && p.max_depth >= 1 {
                    Ok(())
                } else {
                    bad("AdaBoost needs ≥ 1 estimator, learning rate > 0 and depth ≥ 1")
                }
            }
        }
    }

    /// A short human-readable form of the hyperparameters (for tables).
    pub fn describe(&self) -> String {
        match self {
            Params::Svm(p) => match p.kernel {
                SvmKernel::Linear => format!("kernel=linear C={}", p.c),
                SvmKernel::Rbf { gamma } => format!("kernel=rbf C={} gamma={gamma}", p.c),
            },
            Params::Knn(p) => format!(
                "k={} weights={:?} algorithm={:?}",
                p.k, p.weights, p.algorithm
            ),
            Params::GaussianProcess(p) => {
                format!(
                    "kernel={}*RBF({}) optimizer=none",
                    p.amplitude, p.length_scale
                )
            }
            Params::DecisionTree(p) => describe_tree(p),
            Params::NaiveBayes(p) => format!("var_smoothing={:e}", p.var_smoothing),
            Params::NeuralNetwork(p) => format!(
                "hidden={:?} activation={:?} solver={:?} lr={:?} lr_init={}",
                p.hidden, p.activation, p.solver, p.learning_rate, p.learning_rate_init
            ),
            Params::RandomForest(p) => format!(
                "n={} {} features={}",
                p.n_estimators,
                describe_tree(&p.tree),
                p.feature_proportion
            ),
            Params::AdaBoost(p) => format!(
                "n={} lr={} depth={} algorithm=SAMME",
                p.n_estimators, p.learning_rate, p.max_depth
            ),
        }
    }
}

/// Params that passed [`Params::check`].
pub type ValidParams = layerguard_params::Valid<Params>;

impl Fitted {
    /// Fits `params` on `x` (already scaled if the family needs it); `seed` drives every
    /// random choice.
    pub fn fit(
        params: &ValidParams,
        x: ArrayView2<'_, f64>,
        y: &[Label],
        seed: u64,
    ) -> Result<Fitted, Error> {
        crate::check_xy(x, y)?;
        let dim = x.ncols();
        let dataset = || DatasetBase::new(x.to_owned(), Array1::from(y.to_vec()));
        let linfa_err =
            |e: &dyn std::fmt::Display| Error::Fit(format!("{}: {e}", params.kind().abbrev()));
        Ok(match &**params {
            Params::Svm(p) => Fitted::Svm(OneVsRestSvm::fit(p, x, y)?),
            Params::Knn(p) => Fitted::Knn(Knn::fit(p, x, y)?),
            Params::GaussianProcess(p) => Fitted::GaussianProcess(Gp::fit(p, x, y)?),
            Params::DecisionTree(p) => Fitted::DecisionTree(Tree::fit(p, x, y, None, seed)?),
            Params::NaiveBayes(p) => Fitted::NaiveBayes {
                dim,
                model: GaussianNb::params()
                    .var_smoothing(p.var_smoothing)
                    .fit(&dataset())
                    .map_err(|e| linfa_err(&e))?,
            },
            Params::NeuralNetwork(p) => Fitted::NeuralNetwork(Mlp::fit(p, x, y, seed)?),
            Params::RandomForest(p) => Fitted::RandomForest(Forest::fit(p, x, y, seed)?),
            Params::AdaBoost(p) => Fitted::AdaBoost(Boosted::fit(p, x, y, seed)?),
        })
    }
}

fn describe_tree(p: &TreeParams) -> String {
    let depth = p.max_depth.map_or("none".to_string(), |d| d.to_string());
    format!(
        "criterion={:?} splitter={:?} max_depth={depth} min_split={} min_leaf={}",
        p.criterion, p.splitter, p.min_samples_split, p.min_samples_leaf
    )
    .to_lowercase()
}

/// One binary SVM per class (class against the rest); the largest decision value wins.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OneVsRestSvm {
    dim: usize,
    classes: Vec<Label>,
    machines: Vec<Svm<f64, bool>>,
}

impl OneVsRestSvm {
    fn fit(p: &SvmParams, x: ArrayView2<'_, f64>, y: &[Label]) -> Result<Self, Error> {
        let classes = crate::classes_of(y);
        if classes.len() < 2 {
            return Err(Error::Data("SVM needs at least two classes".into()));
        }
        let records = x.to_owned();
        // libsvm's tolerance: linfa's default (1e-7) costs time and no accuracy here
        let base = Svm::<f64, bool>::params()
            .eps(1e-3)
            .pos_neg_weights(p.c, p.c);
        let params = match p.kernel {
            SvmKernel::Linear => base.linear_kernel(),
            SvmKernel::Rbf { gamma } => base.gaussian_kernel(1.0 / gamma),
        };
        let machines = classes
            .iter()
            .map(|&c| {
                let targets = Array1::from_iter(y.iter().map(|&l| l == c));
                params
                    .fit(&DatasetBase::new(records.clone(), targets))
                    .map_err(|e| Error::Fit(format!("SVM: {e}")))
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            dim: x.ncols(),
            classes,
            machines,
        })
    }

    fn predict(&self, x: ArrayView2<'_, f64>) -> Vec<Label> {
        x.rows()
            .into_iter()
            .map(|row| {
                let scores: Vec<f64> = self
                    .machines
                    .iter()
                    .map(|m| m.weighted_sum(&row) - m.rho)
                    .collect();
                self.classes[crate::argmax_first(&scores)]
            })
            .collect()
    }
}

/// What was fitted: the trained parameters of one classifier.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Fitted {
    /// One-vs-rest SVM.
    Svm(OneVsRestSvm),
    /// KNN (its training set).
    Knn(Knn),
    /// One-vs-rest Laplace GP.
    GaussianProcess(Gp),
    /// Decision tree.
    DecisionTree(Tree),
    /// linfa Gaussian naive Bayes.
    NaiveBayes {
        /// Number of input features.
        dim: usize,
        /// Per-class means and variances.
        model: GaussianNb<f64, Label>,
    },
    /// Multi-layer perceptron.
    NeuralNetwork(Mlp),
    /// Random forest.
    RandomForest(Forest),
    /// AdaBoost (SAMME).
    AdaBoost(Boosted),
}

impl Fitted {
    /// The family.
    pub fn kind(&self) -> Kind {
        match self {
            Fitted::Svm(_) => Kind::Svm,
            Fitted::Knn(_) => Kind::Knn,
            Fitted::GaussianProcess(_) => Kind::GaussianProcess,
            Fitted::DecisionTree(_) => Kind::DecisionTree,
            Fitted::NaiveBayes { .. } => Kind::NaiveBayes,
            Fitted::NeuralNetwork(_) => Kind::NeuralNetwork,
            Fitted::RandomForest(_) => Kind::RandomForest,
            Fitted::AdaBoost(_) => Kind::AdaBoost,
        }
    }

    /// Number of features it expects.
    pub fn dim(&self) -> usize {
        match self {
            Fitted::Svm(m) => m.dim,
            Fitted::Knn(m) => m.dim(),
            Fitted::GaussianProcess(m) => m.dim(),
            Fitted::NeuralNetwork(m) => m.dim(),
            Fitted::DecisionTree(m) => m.dim(),
            Fitted::RandomForest(m) => m.dim(),
            Fitted::AdaBoost(m) => m.dim(),
            Fitted::NaiveBayes { dim, .. } => *dim,
        }
    }

    /// Predicts a label for every row of `x`.
    pub fn predict(&self, x: ArrayView2<'_, f64>) -> Result<Vec<Label>, Error> {
        crate::check_dim(x, self.dim())?;
        Ok(match self {
            Fitted::Svm(m) => m.predict(x),
            Fitted::Knn(m) => m.predict(x)?,
            Fitted::GaussianProcess(m) => m.predict(x)?,
            Fitted::NeuralNetwork(m) => m.predict(x)?,
            Fitted::DecisionTree(m) => m.predict_unchecked(x),
            Fitted::NaiveBayes { model, .. } => model.predict(&x).to_vec(),
            Fitted::RandomForest(m) => m.predict_unchecked(x),
            Fitted::AdaBoost(m) => m.predict_unchecked(x),
        })
    }

    /// Checks a model read from a file against the number of features it will be given, so
    /// that a damaged file fails at load instead of panicking at prediction.
    pub(crate) fn validate(&self, dim: usize) -> Result<(), Error> {
        let wrong = |what: &str| {
            Err(Error::Data(format!(
                "the {what} does not match {dim} features"
            )))
        };
        if self.dim() != dim {
            return wrong("model");
        }
        match self {
            Fitted::DecisionTree(m) => m.validate(dim),
            Fitted::RandomForest(m) => m.validate(dim),
            Fitted::AdaBoost(m) => m.validate(dim),
            // linfa keeps the shapes of these private: read them from their serialised form
            Fitted::Svm(m)
                if m.machines.is_empty()
                    || m.machines.len() != m.classes.len()
                    || m.machines.iter().any(|s| !arrays_fit(s, dim)) =>
            {
                wrong("SVM")
            }
            Fitted::NaiveBayes { model, .. } if !arrays_fit(model, dim) => {
                wrong("naive Bayes model")
            }
            _ => Ok(()),
        }
    }
}

/// True when every ndarray in the serialised `value` has `dim` as its last axis length.
fn arrays_fit(value: &impl Serialize, dim: usize) -> bool {
    fn walk(v: &serde_json::Value, dim: usize) -> bool {
        match v {
            serde_json::Value::Object(map) => match (map.get("v"), map.get("dim"), map.get("data"))
            {
                (Some(_), Some(serde_json::Value::Array(shape)), Some(_)) => {
                    shape.last().and_then(|d| d.as_u64()) == Some(dim as u64)
                }
                _ => map.values().all(|x| walk(x, dim)),
            },
            serde_json::Value::Array(items) => items.iter().all(|x| walk(x, dim)),
            _ => true,
        }
    }
    serde_json::to_value(value).is_ok_and(|v| walk(&v, dim))
}

/// A fitted model with the scaling its family needs: what grid search evaluates and a model
/// file stores.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pipeline {
    /// Standardisation fitted on the training rows (`None` for trees and naive Bayes).
    pub scaler: Option<Standardizer>,
    /// The trained classifier.
    pub fitted: Fitted,
}

impl Pipeline {
    /// Fits the scaling (if needed) and the classifier on the same rows.
    pub fn fit(
        params: &ValidParams,
        x: ArrayView2<'_, f64>,
        y: &[Label],
        seed: u64,
    ) -> Result<Self, Error> {
        if params.kind().needs_scaling() {
            let scaler = Standardizer::fit(x)?;
            let scaled = scaler.transform(x)?;
            let fitted = Fitted::fit(params, scaled.view(), y, seed)?;
            Ok(Self {
                scaler: Some(scaler),
                fitted,
            })
        } else {
            Ok(Self {
                scaler: None,
                fitted: Fitted::fit(params, x, y, seed)?,
            })
        }
    }

    /// Like [`Self::fit`], also returning the wall time of the fit in seconds.
    pub fn fit_timed(
        params: &ValidParams,
        x: ArrayView2<'_, f64>,
        y: &[Label],
        seed: u64,
    ) -> Result<(Self, f64), Error> {
        let start = Instant::now();
        let p = Self::fit(params, x, y, seed)?;
        Ok((p, start.elapsed().as_secs_f64()))
    }

    /// Predicts raw (unscaled) feature rows.
    pub fn predict(&self, x: ArrayView2<'_, f64>) -> Result<Vec<Label>, Error> {
        match &self.scaler {
            Some(s) => self.fitted.predict(s.transform(x)?.view()),
            None => self.fitted.predict(x),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::search::accuracy;
    use ndarray::Array2;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Four well-separated blobs in 3-D (one per class), `per` points each.
    fn blobs(per: usize, seed: u64) -> (Array2<f64>, Vec<Label>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let centres = [
            [0.0, 0.0, 0.0],
            [4.0, 0.0, 1.0],
            [0.0, 4.0, 2.0],
            [4.0, 4.0, 3.0],
        ];
        let mut x = Array2::zeros((4 * per, 3));
        let mut y = Vec::new();
        for i in 0..4 * per {
            let c = i % 4;
            for j in 0..3 {
                x[[i, j]] = centres[c][j] + rng.gen_range(-1.2..1.2);
            }
            y.push(c);
        }
        (x, y)
    }

    #[test]
    fn every_classifier_beats_chance_on_separable_data() {
        let (x, y) = blobs(40, 1);
        let (xt, yt) = blobs(25, 2);
        for kind in Kind::ALL {
            let model =
                Pipeline::fit(&Params::paper(kind).check().unwrap(), x.view(), &y, 3).unwrap();
            let acc = accuracy(&yt, &model.predict(xt.view()).unwrap());
            // chance is 0.25; boosted stumps (the paper's AdaBoost: scikit-learn's depth-1 base)
            // resampled as linfa does stall at about half on four classes
            let floor = if kind == Kind::AdaBoost { 0.45 } else { 0.9 };
            assert!(acc > floor, "{kind:?}: {acc}");
        }
    }

    #[test]
    fn fits_are_deterministic_for_a_seed() {
        let (x, y) = blobs(30, 4);
        let (xt, _) = blobs(30, 5);
        for kind in Kind::ALL {
            let p = Params::paper(kind).check().unwrap();
            let a = Pipeline::fit(&p, x.view(), &y, 8)
                .unwrap()
                .predict(xt.view())
                .unwrap();
            let b = Pipeline::fit(&p, x.view(), &y, 8)
                .unwrap()
                .predict(xt.view())
                .unwrap();
            assert_eq!(a, b, "{kind:?}");
        }
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let (mut x, y) = blobs(5, 6);
        for kind in Kind::ALL {
            let p = Params::paper(kind).check().unwrap();
            assert!(
                Fitted::fit(&p, x.view(), &y[1..], 0).is_err(),
                "{kind:?} ragged"
            );
            let m = Pipeline::fit(&p, x.view(), &y, 0).unwrap();
            assert!(
                m.predict(Array2::zeros((2, 2)).view()).is_err(),
                "{kind:?} width"
            );
        }
        x[[3, 1]] = f64::NAN;
        assert!(matches!(
            Fitted::fit(&Params::paper(Kind::Knn).check().unwrap(), x.view(), &y, 0),
            Err(Error::Data(_))
        ));
        let bad = Params::Svm(SvmParams {
            c: -1.0,
            ..SvmParams::default()
        });
        assert!(matches!(bad.check(), Err(Error::Params(_))));
    }
}
