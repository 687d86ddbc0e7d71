//! layerguard-classify: the supervised half of defect identification. It trains and compares
//! the paper's eight classifiers on window feature vectors (section 2.4, Table 3, Figure 17),
//! saves the best as a versioned model file, and draws the paper's two figures.
//!
//! It works on plain feature matrices (rows = windows, columns = named features) and labels
//! `0..=3` (none, bulge, dent, wavy); computing the features is the identification crate's job.
//!
//! # Layout
//!
//! - [`classifier`]: [`Kind`], [`Params`] (hyperparameters, validated by `check`), [`Fitted`]
//!   (trained parameters) and [`Pipeline`] (scaling + fitted model).
//! - [`knn`], [`gp`], [`mlp`]: our own KNN (KD tree), Gaussian-process and MLP classifiers.
//! - [`tree`]: our own CART trees, random forest and AdaBoost (SAMME).
//! - [`scale`]: standardisation, fitted on training rows only.
//! - [`search`]: stratified train/test split and k-fold folds, grid search, the comparison
//!   of all families, accuracy (Eq. 6) and the confusion matrix.
//! - [`model`]: the model file (format version, model version, features, scaling,
//!   hyperparameters, trained parameters, training metadata) as JSON.
//! - [`plot`]: PNG correlation heatmap (Figure 16) and accuracy bar chart (Figure 17).
//!
//! # Where the classifiers come from
//!
//! | family | implementation |
//! |---|---|
//! | SVM | linfa-svm 0.8.1 binary SVMs, one per class (one-vs-rest, largest decision value) |
//! | KNN | ours ([`knn`]): linfa has no KNN classifier (linfa-nn is only an index) |
//! | GP | ours ([`gp`]): linfa has no Gaussian process |
//! | DT | ours ([`tree`]): linfa-trees 0.8.1 decides ties by `HashMap` order (not reproducible) and has no random splitter |
//! | NB | linfa-bayes 0.8.1 Gaussian naive Bayes |
//! | ANN | ours ([`mlp`]): linfa has no neural network |
//! | RF | ours ([`tree`]): as DT, and linfa-ensemble draws each tree's features with replacement |
//! | AB | ours ([`tree`]): as DT, and linfa-ensemble's AdaBoost resamples instead of weighting |
//!
//! Difference from the paper's scikit-learn setup: our forest draws a feature subset per tree
//! rather than per split.

//! # The shipped model
//!
//! `deploy/models/default.json` (with its figures) is rebuilt, from the repository root, by
//!
//! ```text
//! bash deploy/models/train-default.sh
//! ```
//!
//! which generates an 800-window training set (seed 1, the broad ranges) and a 200-window
//! held-out set (seed 2, from `deploy/models/holdout-ranges.json`, a generator configuration
//! training never sees) with `layerguard dataset` and runs `layerguard train --data …
//! --holdout … --seed 1 --out deploy/models/default.json`. See `deploy/models/README.md`.
//!
//! # Plots
//!
//! [`plot`] (feature `plot`, which `layerguard train` turns on) renders text with plotters' pure-Rust `ab_glyph` backend from a TrueType file
//! found at run time: `$LAYERGUARD_FONT`, else DejaVu Sans (Debian: `fonts-dejavu-core`).

pub mod classifier;
pub mod gp;
pub mod knn;
pub mod mlp;
pub mod model;
#[cfg(feature = "plot")]
pub mod plot;
pub mod scale;
pub mod search;
pub mod tree;

pub use classifier::{Fitted, Kind, Params, Pipeline, ValidParams};
pub use model::{
    ClassLocalisation, GroupScore, HoldoutInfo, LocalisationInfo, ModelFile, TrainingInfo,
};
/// The matrix crate of this API (rows = windows), for callers that do not depend on it.
pub use ndarray;
pub use search::{Comparison, ConfusionMatrix, SearchConfig, ValidSearchConfig};

use ndarray::ArrayView2;

/// A class label: 0 none, 1 bulge, 2 dent, 3 wavy (any small integers work).
pub type Label = usize;

/// The paper's class names, indexed by label.
pub const CLASS_NAMES: [&str; 4] = ["none", "bulge", "dent", "wavy"];

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A hyperparameter is out of range.
    #[error("invalid parameter: {0}")]
    Params(String),
    /// The data is empty, ragged, non-finite or of the wrong shape.
    #[error("invalid data: {0}")]
    Data(String),
    /// Training failed.
    #[error("training failed: {0}")]
    Fit(String),
    /// A model file could not be read or written.
    #[error("model file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A model file is not valid JSON of the expected shape.
    #[error("model file {path} is malformed: {reason}")]
    Malformed {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// A model file of another format version.
    #[error(
        "model file {path} has format version {found}; this build reads version {expected} (retrain with `layerguard train`)"
    )]
    FormatVersion {
        /// The file.
        path: String,
        /// Its version.
        found: u32,
        /// Ours.
        expected: u32,
    },
    /// A plot could not be drawn.
    #[error("plot {path}: {reason}")]
    Plot {
        /// The PNG file.
        path: String,
        /// What failed.
        reason: String,
    },
}

/// Checks a training set: rows, one label per row, finite values.
pub(crate) fn check_xy(x: ArrayView2<'_, f64>, y: &[Label]) -> Result<(), Error> {
    if x.nrows() == 0 || x.ncols() == 0 {
        return Err(Error::Data(format!(
            "empty training set ({} × {})",
            x.nrows(),
            x.ncols()
        )));
    }
    if x.nrows() != y.len() {
        return Err(Error::Data(format!(
            "{} rows but {} labels",
            x.nrows(),
            y.len()
        )));
    }
    check_finite(x)
}

/// Checks rows to predict: the expected number of columns, finite values.
pub(crate) fn check_dim(x: ArrayView2<'_, f64>, dim: usize) -> Result<(), Error> {
    if x.ncols() != dim {
        return Err(Error::Data(format!(
            "model expects {dim} features, got {}",
            x.ncols()
        )));
    }
    check_finite(x)
}

fn check_finite(x: ArrayView2<'_, f64>) -> Result<(), Error> {
    match x.indexed_iter().find(|(_, v)| !v.is_finite()) {
        Some(((r, c), v)) => Err(Error::Data(format!("row {r} column {c} is {v}"))),
        None => Ok(()),
    }
}

/// The distinct labels, ascending.
pub(crate) fn classes_of(y: &[Label]) -> Vec<Label> {
    let mut c = y.to_vec();
    c.sort_unstable();
    c.dedup();
    c
}

/// Index of the largest value; the first one on a tie (scikit-learn's `argmax`).
pub(crate) fn argmax_first(v: &[f64]) -> usize {
    let mut best = 0;
    for (i, x) in v.iter().enumerate() {
        if *x > v[best] {
            best = i;
        }
    }
    best
}

/// Mixes a seed with a stream number (SplitMix64 finaliser), so derived seeds are unrelated.
pub fn derive_seed(seed: u64, stream: u64) -> u64 {
    let mut z = seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
