//! K-nearest-neighbours classifier with a KD tree (ours: linfa 0.8 has no KNN classifier).
//!
//! Layout: [`KnnParams`] (k, weights, search algorithm, validated by `check`), [`Knn`] (the
//! fitted model: training points and labels, plus the search index), and the private
//! [`KdTree`] over points of any dimension.
//!
//! Why our own tree instead of kiddo: kiddo fixes the dimension at compile time, and here it is
//! the number of features the Spearman selection kept, known only at training time. linfa-nn's
//! KD tree borrows its points and allocates on every query. This one owns its points in tree
//! order (one flat `Vec<f64>`), splits at the median of the widest dimension, and answers a
//! k-nearest query with a small sorted buffer reused across queries.
//!
//! Voting follows scikit-learn's `KNeighborsClassifier`: uniform or `1/d` weights; when a
//! query coincides with training points only those vote; ties go to the smallest label.

use ndarray::ArrayView2;
use serde::{Deserialize, Serialize};

use crate::{Error, Label};

/// How neighbours are weighted in the vote.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Weights {
    /// Every neighbour has one vote.
    Uniform,
    /// A neighbour's vote is the inverse of its distance.
    Distance,
}

/// How neighbours are found. Both give the same neighbours; brute force is the oracle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Algorithm {
    /// KD tree (the paper's choice).
    KdTree,
    /// Linear scan of all training points.
    Brute,
}

/// KNN hyperparameters. Defaults are the paper's optimum: k = 9, distance weights, KD tree.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KnnParams {
    /// Number of neighbours (≥ 1, at most the number of training points).
    pub k: usize,
    /// Vote weighting.
    pub weights: Weights,
    /// Neighbour search.
    pub algorithm: Algorithm,
}

impl Default for KnnParams {
    fn default() -> Self {
        Self {
            k: 9,
            weights: Weights::Distance,
            algorithm: Algorithm::KdTree,
        }
    }
}

impl KnnParams {
    /// Validates the parameters.
    pub(crate) fn validate(&self) -> Result<(), Error> {
        if self.k == 0 {
            return Err(Error::Params("KNN needs k ≥ 1".into()));
        }
        Ok(())
    }
}

/// Fitted KNN model. Serialised as its parameters, points and labels; the tree is rebuilt on
/// load (building is O(n log n) and a file cannot then hold an inconsistent index).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(try_from = "KnnRepr", into = "KnnRepr")]
pub struct Knn {
    params: KnnParams,
    classes: Vec<Label>,
    tree: KdTree,
    /// Class index (into `classes`) of each point, in tree order.
    class_of: Vec<u32>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct KnnRepr {
    params: KnnParams,
    dim: usize,
    /// Row-major training points.
    points: Vec<f64>,
    labels: Vec<Label>,
}

impl From<Knn> for KnnRepr {
    fn from(m: Knn) -> Self {
        let labels = m.class_of.iter().map(|&c| m.classes[c as usize]).collect();
        KnnRepr {
            params: m.params,
            dim: m.tree.dim,
            points: m.tree.points,
            labels,
        }
    }
}

impl TryFrom<KnnRepr> for Knn {
    type Error = Error;
    fn try_from(r: KnnRepr) -> Result<Self, Error> {
        if r.dim == 0 || r.points.len() != r.labels.len() * r.dim {
            return Err(Error::Data(format!(
                "KNN model has {} coordinates for {} labels of dimension {}",
                r.points.len(),
                r.labels.len(),
                r.dim
            )));
        }
        let x = ArrayView2::from_shape((r.labels.len(), r.dim), &r.points)
            .map_err(|e| Error::Data(e.to_string()))?;
        Knn::fit(&r.params, x, &r.labels)
    }
}

impl Knn {
    /// Fits (stores) the training set and builds the search index.
    pub fn fit(params: &KnnParams, x: ArrayView2<'_, f64>, y: &[Label]) -> Result<Self, Error> {
        params.validate()?;
        crate::check_xy(x, y)?;
        if params.k > y.len() {
            return Err(Error::Params(format!(
                "KNN k = {} exceeds the {} training points",
                params.k,
                y.len()
            )));
        }
        let classes = crate::classes_of(y);
        let (tree, order) = KdTree::build(x);
        let class_of = order
            .iter()
            .map(|&i| classes.binary_search(&y[i]).unwrap_or(0) as u32)
            .collect();
        Ok(Self {
            params: params.clone(),
            classes,
            tree,
            class_of,
        })
    }

    /// The hyperparameters it was fitted with.
    pub fn params(&self) -> &KnnParams {
        &self.params
    }

    /// Number of features it expects.
    pub fn dim(&self) -> usize {
        self.tree.dim
    }

    /// Predicts the label of every row of `x` (which must have [`Self::dim`] columns).
    pub fn predict(&self, x: ArrayView2<'_, f64>) -> Result<Vec<Label>, Error> {
        crate::check_dim(x, self.dim())?;
        let mut best = Vec::with_capacity(self.params.k + 1);
        let mut votes = vec![0.0; self.classes.len()];
        let mut q = Vec::with_capacity(self.dim());
        let mut offsets = Vec::with_capacity(self.dim());
        let mut out = Vec::with_capacity(x.nrows());
        for row in x.rows() {
            q.clear();
            q.extend(row.iter().copied());
            match self.params.algorithm {
                Algorithm::KdTree => self
                    .tree
                    .nearest(&q, self.params.k, &mut best, &mut offsets),
                Algorithm::Brute => self.tree.nearest_brute(&q, self.params.k, &mut best),
            }
            out.push(self.classes[self.vote(&best, &mut votes)]);
        }
        Ok(out)
    }

    /// Weighted vote over the neighbours `(squared distance, point)`; returns a class index.
    fn vote(&self, best: &[(f64, u32)], votes: &mut [f64]) -> usize {
        votes.iter_mut().for_each(|v| *v = 0.0);
        let exact = best.iter().any(|&(d2, _)| d2 == 0.0);
        for &(d2, p) in best {
            let w = match self.params.weights {
                Weights::Uniform => 1.0,
                Weights::Distance if exact => f64::from(u8::from(d2 == 0.0)),
                Weights::Distance => 1.0 / d2.sqrt(),
            };
            votes[self.class_of[p as usize] as usize] += w;
        }
        crate::argmax_first(votes)
    }
}

/// Points of a leaf are scanned linearly; 16 balances tree depth against scan cost.
const LEAF_SIZE: usize = 16;

#[derive(Debug, Clone)]
enum Node {
    Leaf {
        start: u32,
        end: u32,
    },
    Split {
        dim: u32,
        value: f64,
        left: u32,
        right: u32,
    },
}

/// KD tree over owned points of a run-time dimension, stored in tree order.
#[derive(Debug, Clone)]
struct KdTree {
    dim: usize,
    points: Vec<f64>,
    nodes: Vec<Node>,
}

impl KdTree {
    /// Builds the tree; returns it and, for each point in tree order, its row in `x`.
    fn build(x: ArrayView2<'_, f64>) -> (Self, Vec<usize>) {
        let dim = x.ncols();
        let mut order: Vec<usize> = (0..x.nrows()).collect();
        let mut nodes = Vec::new();
        Self::build_node(x, &mut order, 0, &mut nodes);
        let mut points = Vec::with_capacity(order.len() * dim);
        for &i in &order {
            points.extend(x.row(i).iter().copied());
        }
        (Self { dim, points, nodes }, order)
    }

    /// Builds the subtree over `order` (which starts at tree position `start`); returns its node.
    fn build_node(
        x: ArrayView2<'_, f64>,
        order: &mut [usize],
        start: usize,
        nodes: &mut Vec<Node>,
    ) -> u32 {
        let id = nodes.len() as u32;
        let end = start + order.len();
        nodes.push(Node::Leaf {
            start: start as u32,
            end: end as u32,
        });
        if order.len() <= LEAF_SIZE {
            return id;
        }
        // split the widest dimension: keeps cells compact, so pruning works
        let (mut dim, mut widest) = (0, -1.0);
        for d in 0..x.ncols() {
            let (lo, hi) = order
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &i| {
                    (lo.min(x[[i, d]]), hi.max(x[[i, d]]))
                });
            if hi - lo > widest {
                (dim, widest) = (d, hi - lo);
            }
        }
        if widest <= 0.0 {
            return id; // all points equal: nothing to split
        }
        let mid = order.len() / 2;
        order.select_nth_unstable_by(mid, |&a, &b| x[[a, dim]].total_cmp(&x[[b, dim]]));
        let value = x[[order[mid], dim]];
        let (lo, hi) = order.split_at_mut(mid);
        let left = Self::build_node(x, lo, start, nodes);
        let right = Self::build_node(x, hi, start + mid, nodes);
        nodes[id as usize] = Node::Split {
            dim: dim as u32,
            value,
            left,
            right,
        };
        id
    }

    fn point(&self, i: usize) -> &[f64] {
        &self.points[i * self.dim..(i + 1) * self.dim]
    }

    /// The `k` nearest points of `q` as `(squared distance, point)`, nearest first.
    /// `offsets` is scratch space of [`Self::dim`] values.
    fn nearest(&self, q: &[f64], k: usize, best: &mut Vec<(f64, u32)>, offsets: &mut Vec<f64>) {
        best.clear();
        offsets.clear();
        offsets.resize(self.dim, 0.0);
        if !self.nodes.is_empty() {
            self.search(0, q, k, best, 0.0, offsets);
        }
    }

    /// Visits `node`, whose cell is at squared distance at least `cell_d2` from `q`;
    /// `offsets[d]` is the part of that bound along dimension `d` (Arya & Mount's incremental
    /// distance: tighter than the distance to the last split plane alone).
    fn search(
        &self,
        node: u32,
        q: &[f64],
        k: usize,
        best: &mut Vec<(f64, u32)>,
        cell_d2: f64,
        offsets: &mut [f64],
    ) {
        match self.nodes[node as usize] {
            Node::Leaf { start, end } => {
                for i in start..end {
                    offer(best, k, sq_dist(q, self.point(i as usize)), i);
                }
            }
            Node::Split {
                dim,
                value,
                left,
                right,
            } => {
                let diff = q[dim as usize] - value;
                let (near, far) = if diff < 0.0 {
                    (left, right)
                } else {
                    (right, left)
                };
                self.search(near, q, k, best, cell_d2, offsets);
                let d = dim as usize;
                let old = offsets[d];
                let far_d2 = cell_d2 - old * old + diff * diff;
                if best.len() < k || far_d2 < best[best.len() - 1].0 {
                    offsets[d] = diff;
                    self.search(far, q, k, best, far_d2, offsets);
                    offsets[d] = old;
                }
            }
        }
    }

    fn nearest_brute(&self, q: &[f64], k: usize, best: &mut Vec<(f64, u32)>) {
        best.clear();
        for i in 0..self.points.len() / self.dim {
            offer(best, k, sq_dist(q, self.point(i)), i as u32);
        }
    }
}

/// Inserts a candidate into the sorted buffer of the `k` best so far.
#[inline]
fn offer(best: &mut Vec<(f64, u32)>, k: usize, d2: f64, i: u32) {
    if best.len() == k {
        if d2 >= best[k - 1].0 {
            return;
        }
        best.pop();
    }
    let at = best.partition_point(|&(d, _)| d <= d2);
    best.insert(at, (d2, i));
}

#[inline]
fn sq_dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random(n: usize, d: usize, seed: u64) -> Array2<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Array2::from_shape_fn((n, d), |_| rng.gen_range(-1.0..1.0))
    }

    #[test]
    fn kd_tree_finds_the_brute_force_neighbours() {
        let x = random(700, 5, 1);
        let (tree, _) = KdTree::build(x.view());
        let queries = random(100, 5, 2);
        let (mut a, mut b, mut off) = (Vec::new(), Vec::new(), Vec::new());
        for q in queries.rows() {
            let q = q.to_vec();
            for k in [1, 9, 40] {
                tree.nearest(&q, k, &mut a, &mut off);
                tree.nearest_brute(&q, k, &mut b);
                assert_eq!(a, b, "k = {k}");
                assert_eq!(a.len(), k);
            }
        }
    }

    #[test]
    fn tree_survives_duplicate_points() {
        let x = Array2::from_elem((50, 3), 0.5);
        let (tree, order) = KdTree::build(x.view());
        assert_eq!(order.len(), 50);
        let mut best = Vec::new();
        tree.nearest(&[0.5, 0.5, 0.5], 5, &mut best, &mut Vec::new());
        assert_eq!(best.len(), 5);
        assert!(best.iter().all(|&(d, _)| d == 0.0));
    }

    #[test]
    fn distance_weights_let_a_close_minority_win() {
        // two far class-1 points outvote one close class-0 point with uniform weights only
        let x = ndarray::array![[0.1], [1.0], [1.1]];
        let y = [0, 1, 1];
        let q = ndarray::array![[0.0]];
        let mut p = KnnParams {
            k: 3,
            weights: Weights::Uniform,
            algorithm: Algorithm::KdTree,
        };
        assert_eq!(
            Knn::fit(&p, x.view(), &y)
                .unwrap()
                .predict(q.view())
                .unwrap(),
            [1]
        );
        p.weights = Weights::Distance;
        assert_eq!(
            Knn::fit(&p, x.view(), &y)
                .unwrap()
                .predict(q.view())
                .unwrap(),
            [0]
        );
        // a query on a training point takes that point's label
        let on = ndarray::array![[1.0]];
        assert_eq!(
            Knn::fit(&p, x.view(), &y)
                .unwrap()
                .predict(on.view())
                .unwrap(),
            [1]
        );
    }

    #[test]
    fn k_larger_than_the_training_set_is_an_error() {
        let x = random(5, 2, 3);
        let p = KnnParams {
            k: 6,
            ..KnnParams::default()
        };
        assert!(matches!(
            Knn::fit(&p, x.view(), &[0; 5]),
            Err(Error::Params(_))
        ));
    }

    #[test]
    fn serde_round_trip_rebuilds_the_same_predictions() {
        let x = random(200, 3, 4);
        let y: Vec<Label> = x
            .rows()
            .into_iter()
            .map(|r| usize::from(r[0] > 0.0))
            .collect();
        let m = Knn::fit(&KnnParams::default(), x.view(), &y).unwrap();
        let json = serde_json::to_string(&m).unwrap();
        let back: Knn = serde_json::from_str(&json).unwrap();
        let q = random(50, 3, 5);
        assert_eq!(
            m.predict(q.view()).unwrap(),
            back.predict(q.view()).unwrap()
        );
        let bad = json.replacen("\"dim\":3", "\"dim\":4", 1);
        assert!(serde_json::from_str::<Knn>(&bad).is_err());
    }
}
