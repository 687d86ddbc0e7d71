//! Model selection as in the paper's section 2.4: a stratified 80/20 train/test split, a grid
//! search per family scored by stratified k-fold cross-validation on the training part
//! (accuracy, Eq. 6), the best setting refitted on the whole training part and tested once.
//!
//! Layout: [`SearchConfig`]; the split and fold helpers; [`accuracy`] and
//! [`ConfusionMatrix`]; [`default_grid`] (Table 3's optima and more); [`cross_val_score`];
//! [`compare`], which runs every candidate of every family on all cores and returns a
//! [`Comparison`].
//!
//! Everything is deterministic for a seed: shuffles use ChaCha8 seeded from it, every
//! candidate sees the same folds and fold seeds, candidates are collected by index whatever
//! thread ran them, and ties go to the earlier candidate (scikit-learn's rule).

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use ndarray::{Array2, ArrayView2, Axis};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::classifier::{
    AdaBoostParams, Criterion, ForestParams, NbParams, Splitter, SvmKernel, SvmParams, TreeParams,
};
use crate::gp::GpParams;
use crate::knn::{Algorithm, KnnParams, Weights};
use crate::mlp::{Activation, LearningRate, MlpParams, Solver};
use crate::{Error, Kind, Label, Params, Pipeline, derive_seed};

/// Stack of a grid-search worker thread, bytes: reserved, touched only as deep as a fit
/// recurses.
const WORKER_STACK_BYTES: usize = 64 << 20;

/// Search settings. Defaults: 5 folds, 20 % test, seed 0, every core.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchConfig {
    /// Cross-validation folds, ≥ 2.
    pub folds: usize,
    /// Fraction of the rows held out for the test, in (0, 1).
    pub test_fraction: f64,
    /// Seed of the split, the folds and every model's randomness.
    pub seed: u64,
    /// Worker threads (0: one per core).
    pub threads: usize,
}

impl Default for SearchConfig {
    fn default() -> Self {
        Self {
            folds: 5,
            test_fraction: 0.2,
            seed: 0,
            threads: 0,
        }
    }
}

/// SearchConfig that passed [`SearchConfig::check`].
pub type ValidSearchConfig = layerguard_params::Valid<SearchConfig>;

impl SearchConfig {
    /// Validates the settings.
    pub fn check(self) -> Result<ValidSearchConfig, Error> {
        if self.folds < 2 {
            return Err(Error::Params("cross-validation needs ≥ 2 folds".into()));
        }
        if !(self.test_fraction > 0.0 && self.test_fraction < 1.0) {
            return Err(Error::Params("the test fraction must be in (0, 1)".into()));
        }
        Ok(layerguard_params::Valid::checked(self))
    }

    fn workers(&self) -> usize {
        match self.threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n,
        }
    }
}

/// Row indices of each class, each list shuffled.
fn shuffled_by_class(y: &[Label], seed: u64) -> Vec<Vec<usize>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    crate::classes_of(y)
        .into_iter()
        .map(|c| {
            let mut rows: Vec<usize> = (0..y.len()).filter(|&i| y[i] == c).collect();
            rows.shuffle(&mut rng);
            rows
        })
        .collect()
}

/// Stratified split: `(train, test)` row indices, each class split in the same proportion
/// (at least one test row per class with ≥ 2 rows). Both lists are sorted.
pub fn train_test_split(y: &[Label], test_fraction: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
    let (mut train, mut test) = (Vec::new(), Vec::new());
    for rows in shuffled_by_class(y, seed) {
        let n_test = ((rows.len() as f64 * test_fraction).round() as usize)
            .max(usize::from(rows.len() >= 2))
            .min(rows.len().saturating_sub(1));
        test.extend_from_slice(&rows[..n_test]);
        train.extend_from_slice(&rows[n_test..]);
    }
    train.sort_unstable();
    test.sort_unstable();
    (train, test)
}

/// Stratified k folds: the validation rows of each fold (positions into `y`), each class dealt
/// round-robin so every fold holds about `1/k` of it.
pub fn stratified_folds(y: &[Label], k: usize, seed: u64) -> Vec<Vec<usize>> {
    let mut folds = vec![Vec::new(); k];
    let mut next = 0;
    for rows in shuffled_by_class(y, seed) {
        for r in rows {
            folds[next % k].push(r);
            next += 1;
        }
    }
    folds.iter_mut().for_each(|f| f.sort_unstable());
    folds
}

/// Eq. 6: correct predictions over all predictions (0 for no predictions).
pub fn accuracy(truth: &[Label], pred: &[Label]) -> f64 {
    if truth.is_empty() {
        return 0.0;
    }
    truth.iter().zip(pred).filter(|(t, p)| t == p).count() as f64 / truth.len() as f64
}

/// Counts of (true class, predicted class).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConfusionMatrix {
    /// The classes of the rows and columns, ascending.
    pub classes: Vec<Label>,
    /// `counts[i][j]`: rows of class `classes[i]` predicted as `classes[j]`.
    pub counts: Vec<Vec<usize>>,
}

impl ConfusionMatrix {
    /// Tallies predictions against the truth (classes from both).
    pub fn new(truth: &[Label], pred: &[Label]) -> Self {
        let mut all = truth.to_vec();
        all.extend_from_slice(pred);
        let classes = crate::classes_of(&all);
        let mut counts = vec![vec![0; classes.len()]; classes.len()];
        for (t, p) in truth.iter().zip(pred) {
            if let (Ok(i), Ok(j)) = (classes.binary_search(t), classes.binary_search(p)) {
                counts[i][j] += 1;
            }
        }
        Self { classes, counts }
    }

    /// Accuracy from the counts (the diagonal over the total).
    pub fn accuracy(&self) -> f64 {
        let total: usize = self.counts.iter().flatten().sum();
        let right: usize = (0..self.classes.len()).map(|i| self.counts[i][i]).sum();
        if total == 0 {
            0.0
        } else {
            right as f64 / total as f64
        }
    }
}

impl std::fmt::Display for ConfusionMatrix {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = |c: Label| {
            crate::CLASS_NAMES
                .get(c)
                .map_or(c.to_string(), |s| s.to_string())
        };
        write!(f, "{:>12}", "true \\ pred")?;
        for &c in &self.classes {
            write!(f, "{:>8}", name(c))?;
        }
        writeln!(f)?;
        for (i, &c) in self.classes.iter().enumerate() {
            write!(f, "{:>12}", name(c))?;
            for n in &self.counts[i] {
                write!(f, "{n:>8}")?;
            }
            writeln!(f)?;
        }
        Ok(())
    }
}

/// The grid searched for a family: the paper's Table 3 optimum (listed first) and its
/// neighbourhood, plus the usual alternatives of each hyperparameter.
pub fn default_grid(kind: Kind) -> Vec<Params> {
    let mut grid = vec![Params::paper(kind)];
    let mut push = |p: Params| {
        if !grid.contains(&p) {
            grid.push(p);
        }
    };
    match kind {
        Kind::Svm => {
            for c in [1.0, 10.0, 100.0, 1000.0] {
                for gamma in [1e-3, 1e-2, 0.1, 1.0] {
                    push(Params::Svm(SvmParams {
                        kernel: SvmKernel::Rbf { gamma },
                        c,
                    }));
                }
                push(Params::Svm(SvmParams {
                    kernel: SvmKernel::Linear,
                    c,
                }));
            }
        }
        Kind::Knn => {
            for k in [1, 3, 5, 7, 9, 11, 15] {
                for weights in [Weights::Uniform, Weights::Distance] {
                    push(Params::Knn(KnnParams {
                        k,
                        weights,
                        algorithm: Algorithm::KdTree,
                    }));
                }
            }
        }
        Kind::GaussianProcess => {
            for amplitude in [1.0, 10.0] {
                for length_scale in [0.3, 1.0, 3.0] {
                    push(Params::GaussianProcess(GpParams {
                        amplitude,
                        length_scale,
                    }));
                }
            }
        }
        Kind::DecisionTree => {
            for splitter in [Splitter::Random, Splitter::Best] {
                for criterion in [Criterion::Gini, Criterion::Entropy] {
                    for max_depth in [Some(2), Some(3), Some(4), Some(6), Some(8), None] {
                        for min_samples_split in [2, 4, 8] {
                            push(Params::DecisionTree(TreeParams {
                                criterion,
                                splitter,
                                max_depth,
                                min_samples_split,
                                min_samples_leaf: 1,
                            }));
                        }
                    }
                }
            }
        }
        Kind::NaiveBayes => {
            for var_smoothing in [1e-9, 1e-7, 1e-5, 1e-3] {
                push(Params::NaiveBayes(NbParams { var_smoothing }));
            }
        }
        Kind::NeuralNetwork => {
            for hidden in [vec![20, 10], vec![50]] {
                for activation in [Activation::Identity, Activation::Relu, Activation::Tanh] {
                    for (solver, learning_rate, learning_rate_init) in [
                        (Solver::Sgd, LearningRate::Constant, 1e-3),
                        (Solver::Sgd, LearningRate::Adaptive, 1e-2),
                        (Solver::Adam, LearningRate::Constant, 1e-3),
                    ] {
                        push(Params::NeuralNetwork(MlpParams {
                            hidden: hidden.clone(),
                            activation,
                            solver,
                            learning_rate,
                            learning_rate_init,
                            ..MlpParams::default()
                        }));
                    }
                }
            }
        }
        Kind::RandomForest => {
            for n_estimators in [4, 10, 50] {
                for max_depth in [Some(3), Some(6), None] {
                    for min_samples_split in [2, 4] {
                        for feature_proportion in [0.5, 1.0] {
                            push(Params::RandomForest(ForestParams {
                                n_estimators,
                                tree: TreeParams {
                                    splitter: Splitter::Best,
                                    max_depth,
                                    min_samples_split,
                                    ..TreeParams::default()
                                },
                                feature_proportion,
                            }));
                        }
                    }
                }
            }
        }
        Kind::AdaBoost => {
            for n_estimators in [10, 50, 100] {
                for learning_rate in [0.5, 1.0] {
                    for max_depth in [1, 2, 3] {
                        push(Params::AdaBoost(AdaBoostParams {
                            n_estimators,
                            learning_rate,
                            max_depth,
                        }));
                    }
                }
            }
        }
    }
    grid
}

/// Mean validation accuracy over `folds` (validation rows of each fold); the scaling and the
/// model are fitted on the other folds only. Fold `i` uses seed `derive_seed(seed, i)`.
pub fn cross_val_score(
    params: &Params,
    x: ArrayView2<'_, f64>,
    y: &[Label],
    folds: &[Vec<usize>],
    seed: u64,
) -> Result<f64, Error> {
    let mut in_fold = vec![usize::MAX; y.len()];
    for (f, rows) in folds.iter().enumerate() {
        for &r in rows {
            in_fold[r] = f;
        }
    }
    let params = params.clone().check()?;
    let mut total = 0.0;
    for (f, valid) in folds.iter().enumerate() {
        let train: Vec<usize> = (0..y.len()).filter(|&i| in_fold[i] != f).collect();
        let model = Pipeline::fit(
            &params,
            rows(x, &train).view(),
            &pick(y, &train),
            derive_seed(seed, f as u64),
        )?;
        let pred = model.predict(rows(x, valid).view())?;
        total += accuracy(&pick(y, valid), &pred);
    }
    Ok(total / folds.len() as f64)
}

fn rows(x: ArrayView2<'_, f64>, idx: &[usize]) -> Array2<f64> {
    x.select(Axis(0), idx)
}

fn pick(y: &[Label], idx: &[usize]) -> Vec<Label> {
    idx.iter().map(|&i| y[i]).collect()
}

/// One grid point and how it scored.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Candidate {
    /// The hyperparameters.
    pub params: Params,
    /// Mean cross-validated accuracy, or why it could not be fitted.
    pub score: Result<f64, String>,
}

/// The outcome for one family.
#[derive(Debug, Clone)]
pub struct FamilyResult {
    /// The family.
    pub kind: Kind,
    /// Every grid point, in grid order.
    pub candidates: Vec<Candidate>,
    /// The best grid point.
    pub best: Params,
    /// Its cross-validated accuracy on the training part.
    pub cv_score: f64,
    /// Accuracy of the refitted model on the test part.
    pub test_accuracy: f64,
    /// Seconds to refit the best setting on the training part (one thread).
    pub fit_seconds: f64,
    /// Test-part confusion matrix.
    pub confusion: ConfusionMatrix,
    /// The refitted model.
    pub model: Pipeline,
}

/// What [`compare`] found.
#[derive(Debug, Clone)]
pub struct Comparison {
    /// Training rows (indices into the input).
    pub train: Vec<usize>,
    /// Test rows.
    pub test: Vec<usize>,
    /// One result per family that produced a model, in the order asked.
    pub families: Vec<FamilyResult>,
    /// Families none of whose grid points could be fitted, with the first error.
    pub failed: Vec<(Kind, String)>,
}

impl Comparison {
    /// The family to deploy: highest cross-validated score (the test part stays an unbiased
    /// estimate), then highest test accuracy, then the earlier family.
    pub fn best(&self) -> Option<&FamilyResult> {
        let mut best: Option<&FamilyResult> = None;
        for f in &self.families {
            let better =
                best.is_none_or(|b| (f.cv_score, f.test_accuracy) > (b.cv_score, b.test_accuracy));
            if better {
                best = Some(f);
            }
        }
        best
    }
}

/// Progress of [`compare`]: `done` of `total` cross-validations finished.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Finished cross-validations.
    pub done: usize,
    /// All cross-validations.
    pub total: usize,
    /// Family of the one just finished.
    pub kind: Kind,
}

/// Splits, grid-searches every family of `grids` on the training part (all cores), refits
/// each family's best on the training part and tests it. `progress` is called from the worker
/// threads after every cross-validation.
pub fn compare(
    grids: &[(Kind, Vec<Params>)],
    x: ArrayView2<'_, f64>,
    y: &[Label],
    cfg: &ValidSearchConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Comparison, Error> {
    crate::check_xy(x, y)?;
    let (train, test) = train_test_split(y, cfg.test_fraction, cfg.seed);
    let (xtr, ytr) = (rows(x, &train), pick(y, &train));
    let (xte, yte) = (rows(x, &test), pick(y, &test));
    if xtr.nrows() < cfg.folds {
        return Err(Error::Data(format!(
            "{} training rows cannot make {} folds",
            xtr.nrows(),
            cfg.folds
        )));
    }
    let folds = stratified_folds(&ytr, cfg.folds, derive_seed(cfg.seed, 1));
    let fold_seed = derive_seed(cfg.seed, 2);

    let tasks: Vec<(usize, usize)> = grids
        .iter()
        .enumerate()
        .flat_map(|(g, (_, grid))| (0..grid.len()).map(move |c| (g, c)))
        .collect();
    let scores: Mutex<Vec<Option<Result<f64, String>>>> = Mutex::new(vec![None; tasks.len()]);
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    std::thread::scope(|s| {
        for _ in 0..cfg.workers().min(tasks.len()) {
            // A tree grown to one row a leaf on heavy-tailed features recurses once per row:
            // a spawned thread's 2 MiB is not enough.
            let worker = std::thread::Builder::new().stack_size(WORKER_STACK_BYTES);
            let spawned = worker.spawn_scoped(s, || {
                loop {
                    let t = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(g, c)) = tasks.get(t) else { break };
                    let score =
                        cross_val_score(&grids[g].1[c], xtr.view(), &ytr, &folds, fold_seed)
                            .map_err(|e| e.to_string());
                    if let Ok(mut all) = scores.lock() {
                        all[t] = Some(score);
                    }
                    progress(Progress {
                        done: done.fetch_add(1, Ordering::Relaxed) + 1,
                        total: tasks.len(),
                        kind: grids[g].0,
                    });
                }
            });
            if spawned.is_err() {
                break;
            }
        }
    });
    let scores = scores
        .into_inner()
        .map_err(|_| Error::Fit("a search worker panicked".into()))?;

    let mut families = Vec::new();
    let mut failed = Vec::new();
    let mut t = 0;
    for (kind, grid) in grids {
        let candidates: Vec<Candidate> = grid
            .iter()
            .map(|p| {
                let score = scores[t].clone().unwrap_or_else(|| Err("not run".into()));
                t += 1;
                Candidate {
                    params: p.clone(),
                    score,
                }
            })
            .collect();
        let mut best: Option<(usize, f64)> = None;
        for (i, c) in candidates.iter().enumerate() {
            if let Ok(s) = c.score
                && best.is_none_or(|(_, b)| s > b)
            {
                best = Some((i, s));
            }
        }
        let Some((bi, cv_score)) = best else {
            let why = candidates
                .iter()
                .find_map(|c| c.score.clone().err())
                .unwrap_or_else(|| "empty grid".into());
            failed.push((*kind, why));
            continue;
        };
        let params = candidates[bi].params.clone();
        let (model, fit_seconds) = match (params.clone().check())
            .and_then(|p| Pipeline::fit_timed(&p, xtr.view(), &ytr, derive_seed(cfg.seed, 3)))
        {
            Ok(m) => m,
            Err(e) => {
                failed.push((*kind, e.to_string()));
                continue;
            }
        };
        let pred = model.predict(xte.view())?;
        families.push(FamilyResult {
            kind: *kind,
            best: params,
            cv_score,
            test_accuracy: accuracy(&yte, &pred),
            fit_seconds,
            confusion: ConfusionMatrix::new(&yte, &pred),
            model,
            candidates,
        });
    }
    Ok(Comparison {
        train,
        test,
        families,
        failed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels() -> Vec<Label> {
        // unbalanced: 50 / 30 / 20 / 3
        let mut y = vec![0; 50];
        y.extend([1; 30]);
        y.extend([2; 20]);
        y.extend([3; 3]);
        y
    }

    #[test]
    fn split_is_stratified_disjoint_complete_and_seeded() {
        let y = labels();
        let (train, test) = train_test_split(&y, 0.2, 9);
        assert_eq!(train.len() + test.len(), y.len());
        assert!(train.iter().all(|i| !test.contains(i)));
        let count = |rows: &[usize], c| rows.iter().filter(|&&i| y[i] == c).count();
        assert_eq!(
            [
                count(&test, 0),
                count(&test, 1),
                count(&test, 2),
                count(&test, 3)
            ],
            [10, 6, 4, 1]
        );
        assert_eq!(train_test_split(&y, 0.2, 9), (train.clone(), test.clone()));
        assert_ne!(train_test_split(&y, 0.2, 10).1, test);
    }

    #[test]
    fn folds_partition_the_rows_and_balance_each_class() {
        let y = labels();
        let folds = stratified_folds(&y, 5, 3);
        let mut all: Vec<usize> = folds.iter().flatten().copied().collect();
        all.sort_unstable();
        assert_eq!(all, (0..y.len()).collect::<Vec<_>>());
        for f in &folds {
            let zeros = f.iter().filter(|&&i| y[i] == 0).count();
            assert!((9..=11).contains(&zeros), "{zeros}");
            assert!((20..=21).contains(&f.len()));
        }
    }

    #[test]
    fn accuracy_and_confusion_agree() {
        let truth = [0, 0, 1, 1, 2, 3];
        let pred = [0, 1, 1, 1, 3, 3];
        let cm = ConfusionMatrix::new(&truth, &pred);
        assert_eq!(cm.counts[0], [1, 1, 0, 0]);
        assert_eq!(cm.counts[2], [0, 0, 0, 1]);
        assert!((accuracy(&truth, &pred) - 4.0 / 6.0).abs() < 1e-12);
        assert!((cm.accuracy() - 4.0 / 6.0).abs() < 1e-12);
        assert!(cm.to_string().contains("bulge"));
    }

    #[test]
    fn every_default_grid_starts_with_the_paper_optimum_and_is_valid() {
        for kind in Kind::ALL {
            let grid = default_grid(kind);
            assert_eq!(grid[0], Params::paper(kind));
            assert!(grid.len() >= 4, "{kind:?}");
            assert!(
                grid.iter()
                    .all(|p| p.kind() == kind && p.clone().check().is_ok())
            );
        }
    }

    /// Uniform points on a `cells × cells` checkerboard of unit squares, labelled by colour.
    fn checker(n: usize, cells: f64, seed: u64) -> (Array2<f64>, Vec<Label>) {
        use rand::Rng;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let x = Array2::from_shape_fn((n, 2), |_| rng.gen_range(0.0..cells));
        let y = x
            .rows()
            .into_iter()
            .map(|r| (r[0].floor() + r[1].floor()) as usize % 2)
            .collect();
        (x, y)
    }

    /// Two classes with the same mean and very different spreads.
    fn spreads(n: usize, seed: u64) -> (Array2<f64>, Vec<Label>) {
        use rand::Rng;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let y: Vec<Label> = (0..n).map(|i| i % 2).collect();
        let x = Array2::from_shape_fn((n, 2), |(i, _)| {
            rng.gen_range(-1.0..1.0) * if y[i] == 0 { 0.1 } else { 3.0 }
        });
        (x, y)
    }

    #[test]
    fn grid_search_picks_the_setting_the_data_was_built_for() {
        use crate::classifier::*;
        let tree = |max_depth| TreeParams {
            max_depth,
            ..TreeParams::default()
        };
        let mlp = |hidden: Vec<usize>, activation, solver, learning_rate_init| MlpParams {
            hidden,
            activation,
            solver,
            learning_rate_init,
            ..MlpParams::default()
        };
        let knn = |k| KnnParams {
            k,
            weights: Weights::Uniform,
            algorithm: Algorithm::KdTree,
        };
        // (data, grid, index of the setting that must win)
        type Case = ((Array2<f64>, Vec<Label>), Vec<Params>, usize);
        let cases: Vec<Case> = vec![
            (
                checker(200, 2.0, 1),
                vec![
                    Params::Svm(SvmParams {
                        kernel: SvmKernel::Linear,
                        c: 1.0,
                    }),
                    Params::Svm(SvmParams {
                        kernel: SvmKernel::Rbf { gamma: 1.0 },
                        c: 10.0,
                    }),
                ],
                1,
            ),
            (
                checker(400, 4.0, 2),
                vec![
                    Params::Knn(knn(101)),
                    Params::Knn(knn(1)),
                    Params::Knn(knn(61)),
                ],
                1,
            ),
            (
                checker(160, 2.0, 3),
                vec![
                    Params::GaussianProcess(GpParams {
                        amplitude: 1.0,
                        length_scale: 30.0,
                    }),
                    Params::GaussianProcess(GpParams {
                        amplitude: 1.0,
                        length_scale: 0.5,
                    }),
                ],
                1,
            ),
            (
                checker(400, 4.0, 4),
                vec![
                    Params::DecisionTree(tree(Some(1))),
                    Params::DecisionTree(tree(None)),
                    Params::DecisionTree(tree(Some(2))),
                ],
                1,
            ),
            (
                spreads(200, 5),
                vec![
                    Params::NaiveBayes(NbParams { var_smoothing: 1e3 }),
                    Params::NaiveBayes(NbParams {
                        var_smoothing: 1e-9,
                    }),
                ],
                1,
            ),
            (
                checker(200, 2.0, 6),
                vec![
                    Params::NeuralNetwork(mlp(
                        vec![20, 10],
                        Activation::Identity,
                        Solver::Sgd,
                        1e-3,
                    )),
                    Params::NeuralNetwork(mlp(vec![50], Activation::Relu, Solver::Adam, 1e-2)),
                ],
                1,
            ),
            (
                checker(400, 4.0, 7),
                vec![
                    Params::RandomForest(ForestParams {
                        n_estimators: 1,
                        tree: tree(Some(1)),
                        feature_proportion: 1.0,
                    }),
                    Params::RandomForest(ForestParams {
                        n_estimators: 10,
                        tree: tree(None),
                        feature_proportion: 1.0,
                    }),
                ],
                1,
            ),
            (
                checker(200, 2.0, 8),
                vec![
                    Params::AdaBoost(AdaBoostParams {
                        n_estimators: 10,
                        learning_rate: 1.0,
                        max_depth: 1,
                    }),
                    Params::AdaBoost(AdaBoostParams {
                        n_estimators: 10,
                        learning_rate: 1.0,
                        max_depth: 3,
                    }),
                ],
                1,
            ),
        ];
        let cfg = SearchConfig {
            folds: 3,
            seed: 11,
            ..SearchConfig::default()
        }
        .check()
        .unwrap();
        for ((x, y), grid, want) in cases {
            let kind = grid[0].kind();
            let cmp = compare(&[(kind, grid.clone())], x.view(), &y, &cfg, &|_| {}).unwrap();
            let fam = &cmp.families[0];
            assert_eq!(fam.best, grid[want], "{kind:?}: {:?}", fam.candidates);
            assert!(
                fam.cv_score > 0.8 && fam.test_accuracy > 0.8,
                "{kind:?}: {} {}",
                fam.cv_score,
                fam.test_accuracy
            );
            assert_eq!(fam.confusion.accuracy(), fam.test_accuracy);
        }
    }

    #[test]
    fn comparison_is_deterministic_and_reports_progress() {
        let (x, y) = checker(200, 2.0, 9);
        let grids: Vec<(Kind, Vec<Params>)> = [Kind::Knn, Kind::RandomForest, Kind::NeuralNetwork]
            .into_iter()
            .map(|k| (k, default_grid(k).into_iter().take(3).collect()))
            .collect();
        let cfg = SearchConfig {
            folds: 3,
            seed: 4,
            threads: 2,
            ..SearchConfig::default()
        }
        .check()
        .unwrap();
        let calls = AtomicUsize::new(0);
        let a = compare(&grids, x.view(), &y, &cfg, &|p| {
            assert_eq!(p.total, 9);
            calls.fetch_add(1, Ordering::Relaxed);
        })
        .unwrap();
        assert_eq!(calls.load(Ordering::Relaxed), 9);
        let b = compare(
            &grids,
            x.view(),
            &y,
            &SearchConfig {
                threads: 1,
                ..(*cfg).clone()
            }
            .check()
            .unwrap(),
            &|_| {},
        )
        .unwrap();
        let scores = |c: &Comparison| -> Vec<f64> {
            c.families
                .iter()
                .flat_map(|f| f.candidates.iter().map(|c| c.score.clone().unwrap_or(-1.0)))
                .collect()
        };
        assert_eq!(scores(&a), scores(&b));
        assert_eq!(a.test, b.test);
        assert!(a.best().is_some());
    }

    #[test]
    fn derived_seeds_differ() {
        assert_ne!(derive_seed(1, 0), derive_seed(1, 1));
        assert_ne!(derive_seed(1, 0), derive_seed(2, 0));
    }
}
