//! CART decision trees, and the random forest and AdaBoost built on them (ours, not
//! linfa-trees / linfa-ensemble).
//!
//! Why: linfa-trees 0.8.1 keeps class counts in `HashMap`s with random iteration order, so a
//! tie between classes in a leaf, or between equally good splits, is decided differently from
//! one run to the next: the same seed gave different cross-validation scores here. It also
//! has no `splitter = random`, the paper's optimum. linfa-ensemble 0.8.1 draws each forest
//! tree's features with replacement (even at proportion 1 a tree misses about a third of
//! them) and its AdaBoost resamples by weight instead of weighting.
//!
//! The methods are scikit-learn's: a split `x[f] ≤ threshold` chosen by the largest weighted
//! Gini or entropy decrease, over all midpoints (`Best`) or over one uniform random threshold
//! per feature (`Random`); nodes stop at `max_depth`, below `min_samples_split`, when pure or
//! when no split leaves `min_samples_leaf` on both sides; a leaf predicts its weighted
//! majority, the smallest label on a tie. The forest bags trees (rows with replacement, a
//! feature subset without); AdaBoost is SAMME with sample weights.
//!
//! Layout: [`Tree`] (fit, predict, checks of a loaded tree), then [`Forest`] and [`Boosted`].

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use ndarray::ArrayView2;

use crate::{Error, Label, derive_seed};

/// Split quality of a tree.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Criterion {
    /// Gini impurity.
    Gini,
    /// Entropy (information gain).
    Entropy,
}

/// How a tree node picks its split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Splitter {
    /// The best threshold of every feature.
    Best,
    /// One uniform random threshold per feature, the best of those (the paper's optimum).
    Random,
}

/// Decision-tree hyperparameters. Defaults are the paper's optimum: Gini, random splitter,
/// depth 4, minimum split 2, minimum leaf 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TreeParams {
    /// Split quality.
    pub criterion: Criterion,
    /// Split search.
    pub splitter: Splitter,
    /// Maximum depth (`None`: grow until pure).
    pub max_depth: Option<usize>,
    /// Minimum samples to split a node, ≥ 2.
    pub min_samples_split: usize,
    /// Minimum samples in a leaf, ≥ 1 (default 1).
    pub min_samples_leaf: usize,
}

impl Default for TreeParams {
    fn default() -> Self {
        Self {
            criterion: Criterion::Gini,
            splitter: Splitter::Random,
            max_depth: Some(4),
            min_samples_split: 2,
            min_samples_leaf: 1,
        }
    }
}

impl TreeParams {
    pub(crate) fn validate(&self) -> Result<(), Error> {
        if self.min_samples_split < 2 || self.min_samples_leaf < 1 || self.max_depth == Some(0) {
            return Err(Error::Params(
                "tree needs min_samples_split ≥ 2, min_samples_leaf ≥ 1, max_depth ≥ 1".into(),
            ));
        }
        Ok(())
    }
}

/// Random-forest hyperparameters. Defaults are the paper's optimum: 4 trees of depth 3,
/// Gini, minimum split 4, every feature offered to every tree.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForestParams {
    /// Number of trees, ≥ 1.
    pub n_estimators: usize,
    /// The trees' parameters.
    pub tree: TreeParams,
    /// Fraction of the features drawn (without replacement) for each tree, in (0, 1]
    /// (scikit-learn draws per split instead).
    pub feature_proportion: f64,
}

impl Default for ForestParams {
    fn default() -> Self {
        Self {
            n_estimators: 4,
            tree: TreeParams {
                splitter: Splitter::Best,
                max_depth: Some(3),
                min_samples_split: 4,
                ..TreeParams::default()
            },
            feature_proportion: 1.0,
        }
    }
}

/// AdaBoost (SAMME) hyperparameters. Defaults are the paper's optimum: 10 estimators, with
/// scikit-learn's base learner (a depth-1 stump) and learning rate 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaBoostParams {
    /// Maximum number of boosting rounds, ≥ 1.
    pub n_estimators: usize,
    /// Shrinkage of each learner's weight, > 0.
    pub learning_rate: f64,
    /// Depth of the base trees, ≥ 1.
    pub max_depth: usize,
}

impl Default for AdaBoostParams {
    fn default() -> Self {
        Self {
            n_estimators: 10,
            learning_rate: 1.0,
            max_depth: 1,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum Node {
    Leaf {
        /// Index into the tree's classes.
        class: u32,
    },
    Split {
        feature: u32,
        threshold: f64,
        left: u32,
        right: u32,
    },
}

/// A fitted decision tree.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tree {
    dim: usize,
    classes: Vec<Label>,
    nodes: Vec<Node>,
}

/// What a node search needs besides the rows.
struct Builder<'a> {
    p: &'a TreeParams,
    x: ArrayView2<'a, f64>,
    /// Class index of each row.
    y: Vec<usize>,
    w: &'a [f64],
    k: usize,
    rng: ChaCha8Rng,
    nodes: Vec<Node>,
}

fn impurity(c: Criterion, counts: &[f64], total: f64) -> f64 {
    if total <= 0.0 {
        return 0.0;
    }
    match c {
        Criterion::Gini => {
            1.0 - counts
                .iter()
                .map(|n| (n / total) * (n / total))
                .sum::<f64>()
        }
        Criterion::Entropy => -counts
            .iter()
            .filter(|&&n| n > 0.0)
            .map(|n| (n / total) * (n / total).log2())
            .sum::<f64>(),
    }
}

struct Split {
    feature: usize,
    threshold: f64,
    decrease: f64,
}

impl Builder<'_> {
    fn totals(&self, rows: &[usize]) -> Vec<f64> {
        let mut t = vec![0.0; self.k];
        for &r in rows {
            t[self.y[r]] += self.w[r];
        }
        t
    }

    fn build(&mut self, rows: &mut [usize], depth: usize) -> u32 {
        let id = self.nodes.len() as u32;
        let totals = self.totals(rows);
        let leaf = Node::Leaf {
            class: crate::argmax_first(&totals) as u32,
        };
        self.nodes.push(leaf);
        let pure = totals.iter().filter(|&&t| t > 0.0).count() <= 1;
        if pure
            || rows.len() < self.p.min_samples_split
            || self.p.max_depth.is_some_and(|d| depth >= d)
        {
            return id;
        }
        let Some(split) = self.best_split(rows, &totals) else {
            return id;
        };
        // stable partition keeps the row order, hence the result, independent of the search
        let (mut left, mut right): (Vec<usize>, Vec<usize>) = rows
            .iter()
            .partition(|&&r| self.x[[r, split.feature]] <= split.threshold);
        if left.is_empty() || right.is_empty() {
            return id;
        }
        let l = self.build(&mut left, depth + 1);
        let r = self.build(&mut right, depth + 1);
        self.nodes[id as usize] = Node::Split {
            feature: split.feature as u32,
            threshold: split.threshold,
            left: l,
            right: r,
        };
        id
    }

    fn best_split(&mut self, rows: &[usize], totals: &[f64]) -> Option<Split> {
        let (x, y, w, k, crit) = (self.x, &self.y, self.w, self.k, self.p.criterion);
        let (splitter, min_leaf) = (self.p.splitter, self.p.min_samples_leaf);
        let rng = &mut self.rng;
        let total: f64 = totals.iter().sum();
        let parent = impurity(crit, totals, total);
        let mut best: Option<Split> = None;
        let mut consider = |feature: usize, threshold: f64, left: &[f64], n_left: usize| {
            if n_left < min_leaf || rows.len() - n_left < min_leaf {
                return;
            }
            let wl: f64 = left.iter().sum();
            let right: Vec<f64> = totals.iter().zip(left).map(|(t, l)| t - l).collect();
            let wr = total - wl;
            let child = (wl * impurity(crit, left, wl) + wr * impurity(crit, &right, wr)) / total;
            let decrease = parent - child;
            if best.as_ref().is_none_or(|b| decrease > b.decrease) {
                best = Some(Split {
                    feature,
                    threshold,
                    decrease,
                });
            }
        };
        let mut features: Vec<usize> = (0..x.ncols()).collect();
        if splitter == Splitter::Random {
            features.shuffle(rng);
        }
        let mut sorted = rows.to_vec();
        for f in features {
            let value = |r: usize| x[[r, f]];
            let mut left = vec![0.0; k];
            match splitter {
                Splitter::Best => {
                    sorted.sort_by(|&a, &b| value(a).total_cmp(&value(b)));
                    for i in 0..sorted.len() - 1 {
                        left[y[sorted[i]]] += w[sorted[i]];
                        let (a, b) = (value(sorted[i]), value(sorted[i + 1]));
                        if b > a {
                            // The midpoint of two neighbouring floats rounds to `b`, which
                            // would send every row left (scikit-learn takes `a` then too).
                            let mid = a + (b - a) / 2.0;
                            consider(f, if mid < b { mid } else { a }, &left, i + 1);
                        }
                    }
                }
                Splitter::Random => {
                    let (lo, hi) = rows
                        .iter()
                        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &r| {
                            (lo.min(value(r)), hi.max(value(r)))
                        });
                    if hi > lo {
                        let threshold = rng.gen_range(lo..hi);
                        let mut n_left = 0;
                        for &r in rows {
                            if value(r) <= threshold {
                                left[y[r]] += w[r];
                                n_left += 1;
                            }
                        }
                        consider(f, threshold, &left, n_left);
                    }
                }
            }
        }
        best
    }
}

impl Tree {
    /// Fits a tree; `weights` (one per row, ≥ 0) default to 1; `seed` drives the random
    /// splitter.
    pub fn fit(
        p: &TreeParams,
        x: ArrayView2<'_, f64>,
        y: &[Label],
        weights: Option<&[f64]>,
        seed: u64,
    ) -> Result<Self, Error> {
        crate::check_xy(x, y)?;
        let ones;
        let w = match weights {
            Some(w) if w.len() == y.len() && w.iter().all(|v| v.is_finite() && *v >= 0.0) => w,
            Some(_) => {
                return Err(Error::Data(
                    "tree sample weights must be finite, ≥ 0, one per row".into(),
                ));
            }
            None => {
                ones = vec![1.0; y.len()];
                &ones
            }
        };
        let classes = crate::classes_of(y);
        let mut b = Builder {
            p,
            // reborrowed so that every field of the builder shares one (local) lifetime
            x: x.view(),
            y: y.iter()
                .map(|l| classes.binary_search(l).unwrap_or(0))
                .collect(),
            w,
            k: classes.len(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            nodes: Vec::new(),
        };
        let mut rows: Vec<usize> = (0..y.len()).collect();
        b.build(&mut rows, 0);
        Ok(Self {
            dim: x.ncols(),
            classes,
            nodes: b.nodes,
        })
    }

    /// Number of features it expects.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Depth of the deepest leaf (0 for a single leaf).
    pub fn depth(&self) -> usize {
        fn walk(nodes: &[Node], i: u32) -> usize {
            match nodes[i as usize] {
                Node::Leaf { .. } => 0,
                Node::Split { left, right, .. } => 1 + walk(nodes, left).max(walk(nodes, right)),
            }
        }
        walk(&self.nodes, 0)
    }

    fn predict_row(&self, row: impl Fn(usize) -> f64) -> Label {
        let mut i = 0;
        loop {
            match self.nodes[i] {
                Node::Leaf { class } => return self.classes[class as usize],
                Node::Split {
                    feature,
                    threshold,
                    left,
                    right,
                } => {
                    i = if row(feature as usize) <= threshold {
                        left
                    } else {
                        right
                    } as usize
                }
            }
        }
    }

    /// Predicts every row of `x` (already checked: [`Self::dim`] finite columns).
    pub(crate) fn predict_unchecked(&self, x: ArrayView2<'_, f64>) -> Vec<Label> {
        x.rows()
            .into_iter()
            .map(|r| self.predict_row(|f| r[f]))
            .collect()
    }

    /// Predicts the columns `features` of every row of `x`.
    fn predict_columns(&self, x: ArrayView2<'_, f64>, features: &[usize]) -> Vec<Label> {
        x.rows()
            .into_iter()
            .map(|r| self.predict_row(|f| r[features[f]]))
            .collect()
    }

    /// Checks a tree read from a file: children after their parent (so the walk ends), indices
    /// in range, classes known.
    pub(crate) fn validate(&self, dim: usize) -> Result<(), Error> {
        let n = self.nodes.len() as u32;
        let ok = self.dim == dim
            && n > 0
            && self.nodes.iter().enumerate().all(|(i, node)| match *node {
                Node::Leaf { class } => (class as usize) < self.classes.len(),
                Node::Split {
                    feature,
                    threshold,
                    left,
                    right,
                } => {
                    (feature as usize) < dim
                        && threshold.is_finite()
                        && left > i as u32
                        && right > i as u32
                        && left < n
                        && right < n
                }
            });
        if ok {
            Ok(())
        } else {
            Err(Error::Data(format!(
                "a decision tree is damaged or does not take {dim} features"
            )))
        }
    }
}

/// A fitted random forest: trees on bootstrap rows and feature subsets, majority vote.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Forest {
    dim: usize,
    classes: Vec<Label>,
    trees: Vec<Tree>,
    /// The columns each tree sees, ascending.
    features: Vec<Vec<usize>>,
}

impl Forest {
    /// Bags `p.n_estimators` trees: `n` rows drawn with replacement and
    /// `⌈feature_proportion · d⌉` features drawn without, per tree.
    pub fn fit(
        p: &ForestParams,
        x: ArrayView2<'_, f64>,
        y: &[Label],
        seed: u64,
    ) -> Result<Self, Error> {
        crate::check_xy(x, y)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (n, d) = x.dim();
        let take = ((d as f64 * p.feature_proportion).ceil() as usize).clamp(1, d);
        let mut trees = Vec::with_capacity(p.n_estimators);
        let mut features = Vec::with_capacity(p.n_estimators);
        for _ in 0..p.n_estimators {
            let rows: Vec<usize> = (0..n).map(|_| rng.gen_range(0..n)).collect();
            let mut cols = rand::seq::index::sample(&mut rng, d, take).into_vec();
            cols.sort_unstable();
            let sub =
                ndarray::Array2::from_shape_fn((n, cols.len()), |(r, c)| x[[rows[r], cols[c]]]);
            let labels: Vec<Label> = rows.iter().map(|&r| y[r]).collect();
            trees.push(Tree::fit(&p.tree, sub.view(), &labels, None, rng.r#gen())?);
            features.push(cols);
        }
        Ok(Self {
            dim: d,
            classes: crate::classes_of(y),
            trees,
            features,
        })
    }

    /// Number of features it expects.
    pub fn dim(&self) -> usize {
        self.dim
    }

    pub(crate) fn predict_unchecked(&self, x: ArrayView2<'_, f64>) -> Vec<Label> {
        let votes = self
            .trees
            .iter()
            .zip(&self.features)
            .map(|(t, f)| (t.predict_columns(x, f), 1.0));
        weighted_vote(&self.classes, x.nrows(), votes)
    }

    pub(crate) fn validate(&self, dim: usize) -> Result<(), Error> {
        let ok =
            self.dim == dim && !self.trees.is_empty() && self.trees.len() == self.features.len();
        if !ok {
            return Err(Error::Data("the random forest is damaged".into()));
        }
        for (t, f) in self.trees.iter().zip(&self.features) {
            if f.iter().any(|&c| c >= dim) {
                return Err(Error::Data(
                    "a forest tree reads a column out of range".into(),
                ));
            }
            t.validate(f.len())?;
        }
        Ok(())
    }
}

/// A fitted AdaBoost (SAMME) ensemble: weighted vote of its trees.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Boosted {
    dim: usize,
    classes: Vec<Label>,
    trees: Vec<Tree>,
    weights: Vec<f64>,
}

impl Boosted {
    /// SAMME (Zhu et al. 2009, scikit-learn's `algorithm="SAMME"`): each round fits a tree of
    /// depth `max_depth` to the weighted rows, gives it `α = rate · (ln((1−e)/e) + ln(K−1))`
    /// for its weighted error `e`, and multiplies the weights of the rows it got wrong by
    /// `e^α`. Stops early on a perfect tree; a tree no better than chance ends the boosting
    /// (and is an error if it is the first).
    pub fn fit(
        p: &AdaBoostParams,
        x: ArrayView2<'_, f64>,
        y: &[Label],
        seed: u64,
    ) -> Result<Self, Error> {
        crate::check_xy(x, y)?;
        let classes = crate::classes_of(y);
        let k = classes.len() as f64;
        if classes.len() < 2 {
            return Err(Error::Data("AdaBoost needs at least two classes".into()));
        }
        let base = TreeParams {
            splitter: Splitter::Best,
            max_depth: Some(p.max_depth),
            ..TreeParams::default()
        };
        let n = y.len();
        let mut w = vec![1.0 / n as f64; n];
        let (mut trees, mut weights) = (Vec::new(), Vec::new());
        for round in 0..p.n_estimators {
            let tree = Tree::fit(&base, x, y, Some(&w), derive_seed(seed, round as u64))?;
            let pred = tree.predict_unchecked(x);
            let total: f64 = w.iter().sum();
            let error: f64 = w
                .iter()
                .zip(pred.iter().zip(y))
                .filter(|(_, (p, t))| p != t)
                .map(|(w, _)| w)
                .sum::<f64>()
                / total;
            if error <= 0.0 {
                trees.push(tree);
                weights.push(1.0);
                break;
            }
            if error >= 1.0 - 1.0 / k {
                if trees.is_empty() {
                    return Err(Error::Fit(format!(
                        "AdaBoost: the first tree is no better than chance (weighted error {error:.3})"
                    )));
                }
                break;
            }
            let alpha = p.learning_rate * (((1.0 - error) / error).ln() + (k - 1.0).ln());
            for (wi, (pi, ti)) in w.iter_mut().zip(pred.iter().zip(y)) {
                if pi != ti {
                    *wi *= alpha.exp();
                }
            }
            let sum: f64 = w.iter().sum();
            w.iter_mut().for_each(|v| *v /= sum);
            trees.push(tree);
            weights.push(alpha);
        }
        Ok(Self {
            dim: x.ncols(),
            classes,
            trees,
            weights,
        })
    }

    /// Number of features it expects.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of trees kept (fewer than asked when boosting stopped early).
    pub fn len(&self) -> usize {
        self.trees.len()
    }

    /// Whether it holds no tree (never true of a fitted model).
    pub fn is_empty(&self) -> bool {
        self.trees.is_empty()
    }

    pub(crate) fn predict_unchecked(&self, x: ArrayView2<'_, f64>) -> Vec<Label> {
        let votes = self
            .trees
            .iter()
            .zip(&self.weights)
            .map(|(t, &a)| (t.predict_unchecked(x), a));
        weighted_vote(&self.classes, x.nrows(), votes)
    }

    pub(crate) fn validate(&self, dim: usize) -> Result<(), Error> {
        if self.dim != dim || self.trees.is_empty() || self.trees.len() != self.weights.len() {
            return Err(Error::Data("the AdaBoost ensemble is damaged".into()));
        }
        self.trees.iter().try_for_each(|t| t.validate(dim))
    }
}

/// Sums `weight` per predicted class for each row; the smallest label wins a tie.
fn weighted_vote(
    classes: &[Label],
    rows: usize,
    votes: impl Iterator<Item = (Vec<Label>, f64)>,
) -> Vec<Label> {
    let mut tally = vec![vec![0.0; classes.len()]; rows];
    for (pred, w) in votes {
        for (row, label) in tally.iter_mut().zip(&pred) {
            if let Ok(c) = classes.binary_search(label) {
                row[c] += w;
            }
        }
    }
    tally
        .iter()
        .map(|t| classes[crate::argmax_first(t)])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn best_split_is_the_midpoint_of_the_class_boundary() {
        let x = array![[1.0, 5.0], [2.0, 1.0], [3.0, 4.0], [10.0, 2.0], [11.0, 3.0]];
        let y = [0, 0, 0, 1, 1];
        let best = TreeParams {
            splitter: Splitter::Best,
            ..TreeParams::default()
        };
        let t = Tree::fit(&best, x.view(), &y, None, 0).unwrap();
        match t.nodes[0] {
            Node::Split {
                feature, threshold, ..
            } => assert_eq!((feature, threshold), (0, 6.5)),
            _ => panic!("root is a leaf"),
        }
        assert_eq!(t.depth(), 1);
        assert_eq!(
            t.predict_unchecked(array![[6.4, 0.0], [6.6, 0.0]].view()),
            [0, 1]
        );
    }

    #[test]
    fn neighbouring_floats_split_between_them() {
        // The midpoint of 1 and the next float up rounds to the upper one: the split must
        // still send the lower row left, not every row (which recursed without end).
        let up = f64::from_bits(1.0f64.to_bits() + 1);
        let x = array![[1.0], [up], [up]];
        let y = [0, 1, 1];
        let best = TreeParams {
            splitter: Splitter::Best,
            max_depth: None,
            ..TreeParams::default()
        };
        let t = Tree::fit(&best, x.view(), &y, None, 0).unwrap();
        assert_eq!(t.depth(), 1);
        assert_eq!(t.predict_unchecked(x.view()), [0, 1, 1]);
    }

    #[test]
    fn gini_and_entropy_of_known_counts() {
        assert!((impurity(Criterion::Gini, &[1.0, 1.0], 2.0) - 0.5).abs() < 1e-12);
        assert!((impurity(Criterion::Entropy, &[1.0, 1.0], 2.0) - 1.0).abs() < 1e-12);
        assert_eq!(impurity(Criterion::Gini, &[3.0, 0.0], 3.0), 0.0);
    }

    #[test]
    fn limits_are_respected_and_ties_go_to_the_smaller_label() {
        let x = array![[0.0], [1.0], [2.0], [3.0]];
        let y = [1, 0, 1, 0];
        let stump = TreeParams {
            max_depth: Some(0),
            ..TreeParams::default()
        };
        let t = Tree::fit(&stump, x.view(), &y, None, 0).unwrap();
        assert_eq!(t.nodes.len(), 1);
        assert_eq!(t.predict_unchecked(x.view()), [0; 4]);
        let leafy = TreeParams {
            max_depth: None,
            min_samples_leaf: 2,
            ..TreeParams::default()
        };
        let t = Tree::fit(&leafy, x.view(), &y, None, 0).unwrap();
        assert!(t.depth() <= 1);
        // weights move the majority
        let t = Tree::fit(&stump, x.view(), &y, Some(&[3.0, 1.0, 1.0, 1.0]), 0).unwrap();
        assert_eq!(t.predict_unchecked(x.view()), [1; 4]);
    }

    #[test]
    fn random_splitter_still_separates_and_depends_on_the_seed() {
        let x = ndarray::Array2::from_shape_fn((200, 2), |(i, j)| {
            ((i * 37 + j * 11) % 200) as f64 / 10.0
        });
        let y: Vec<Label> = x
            .rows()
            .into_iter()
            .map(|r| usize::from(r[0] > 7.0))
            .collect();
        let p = TreeParams {
            splitter: Splitter::Random,
            max_depth: None,
            ..TreeParams::default()
        };
        let a = Tree::fit(&p, x.view(), &y, None, 1).unwrap();
        assert_eq!(a.predict_unchecked(x.view()), y);
        let b = Tree::fit(&p, x.view(), &y, None, 2).unwrap();
        let thresholds = |t: &Tree| -> Vec<f64> {
            t.nodes
                .iter()
                .filter_map(|n| match n {
                    Node::Split { threshold, .. } => Some(*threshold),
                    Node::Leaf { .. } => None,
                })
                .collect()
        };
        assert_ne!(thresholds(&a), thresholds(&b));
        assert_eq!(
            thresholds(&a),
            thresholds(&Tree::fit(&p, x.view(), &y, None, 1).unwrap())
        );
    }

    #[test]
    fn boosting_stops_on_a_perfect_tree_and_refuses_chance() {
        let x = array![[0.0], [1.0], [2.0], [3.0]];
        let p = AdaBoostParams::default();
        let m = Boosted::fit(&p, x.view(), &[0, 0, 1, 1], 0).unwrap();
        assert_eq!(m.len(), 1);
        // XOR along one axis: no stump beats chance
        let xor = array![[0.0, 0.0], [0.0, 1.0], [1.0, 0.0], [1.0, 1.0]];
        assert!(matches!(
            Boosted::fit(&p, xor.view(), &[0, 1, 1, 0], 0),
            Err(Error::Fit(_))
        ));
    }

    #[test]
    fn damaged_trees_are_refused() {
        let x = array![[0.0], [1.0], [2.0], [3.0]];
        let mut t = Tree::fit(&TreeParams::default(), x.view(), &[0, 0, 1, 1], None, 0).unwrap();
        assert!(t.validate(1).is_ok());
        assert!(t.validate(2).is_err());
        if let Node::Split { left, .. } = &mut t.nodes[0] {
            *left = 0; // a cycle
        }
        assert!(t.validate(1).is_err());
    }
}
