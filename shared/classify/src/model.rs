//! The model file: one JSON object holding everything needed to classify a window and to know
//! where the model came from.
//!
//! Fields, in file order: `format_version` (of this layout, [`FORMAT_VERSION`]),
//! `model_version` (names this trained model: family, training time, seed), `features` (the
//! names of the input columns, in order), `class_names`, `params` (hyperparameters),
//! `training` ([`TrainingInfo`]: dataset, seed, CV score, test accuracy, confusion matrix,
//! date) and last, because it is the bulk, `pipeline` (the scaling and the trained
//! parameters).
//!
//! Loading reads `format_version` first, so a file of another layout gets a clear
//! [`Error::FormatVersion`] rather than a field-level parse error; then the whole file, with
//! unknown fields rejected; then the shapes are checked against the feature list.

use std::path::Path;

use ndarray::{Array2, ArrayView2};
use serde::{Deserialize, Serialize};

use crate::search::ConfusionMatrix;
use crate::{Error, Label, Params, Pipeline};

/// Version of the file layout this build reads and writes.
pub const FORMAT_VERSION: u32 = 1;

/// Where a model came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingInfo {
    /// The dataset trained on (a directory or a name).
    pub dataset: String,
    /// Windows in the dataset.
    pub windows: usize,
    /// Windows in the training part.
    pub train_windows: usize,
    /// Windows in the test part.
    pub test_windows: usize,
    /// Seed of the split, folds and model randomness.
    pub seed: u64,
    /// Cross-validation folds.
    pub folds: usize,
    /// Mean cross-validated accuracy of these hyperparameters on the training part.
    pub cv_score: f64,
    /// Accuracy of this model on the test part.
    pub test_accuracy: f64,
    /// Its test-part confusion matrix.
    pub confusion: ConfusionMatrix,
    /// Its score on a second, held-out dataset, when one was given.
    pub holdout: Option<HoldoutInfo>,
    /// Leave-one-group-out scores on the training dataset: for each group (a part shape, a
    /// nuisance), the chosen hyperparameters fitted on the windows outside it and scored on
    /// the windows in it (files written before it have none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub leave_one_group_out: Vec<GroupScore>,
    /// When it was trained, RFC 3339 UTC.
    pub trained_at: String,
    /// What trained it (`layerguard-classify <version>`).
    pub trainer: String,
}

/// A model's score on a dataset it never saw (another seed, wider ranges).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoldoutInfo {
    /// The dataset.
    pub dataset: String,
    /// Windows scored.
    pub windows: usize,
    /// Windows that could not be turned into features.
    pub skipped: usize,
    /// Accuracy (Eq. 6).
    pub accuracy: f64,
    /// Confusion matrix.
    pub confusion: ConfusionMatrix,
    /// How well the located regions matched the true defect regions (files written before it
    /// have none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub localisation: Option<LocalisationInfo>,
    /// Accuracy by group of windows (part shape, nuisance, defect shape), worst first (files
    /// written before it have none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub groups: Vec<GroupScore>,
}

/// The accuracy of a model on one group of windows: `part:wall`, `nuisance:fan`,
/// `defect:pit`, ...
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroupScore {
    /// `<axis>:<value>`.
    pub group: String,
    /// Windows in the group.
    pub windows: usize,
    /// Of those, classified right.
    pub correct: usize,
}

impl GroupScore {
    /// Correct over windows (1 for an empty group).
    pub fn accuracy(&self) -> f64 {
        if self.windows == 0 {
            1.0
        } else {
            self.correct as f64 / self.windows as f64
        }
    }
}

/// The localisation check of a held-out set: every true defect region the window saw should
/// be matched by a located region of its kind within `within_mm` (in the plane).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocalisationInfo {
    /// Match distance, mm.
    pub within_mm: f64,
    /// True regions in view, per class (`bulge`, `dent`, `wavy`), with how many were matched.
    pub classes: Vec<ClassLocalisation>,
    /// True regions the window did not see at all (no point of it inside their extent).
    pub not_in_view: usize,
    /// Defect-free windows in which a defect region was located anyway.
    pub none_windows_with_regions: usize,
}

/// One class's line of [`LocalisationInfo`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassLocalisation {
    /// `bulge`, `dent` or `wavy`.
    pub class: String,
    /// True regions in view.
    pub regions: usize,
    /// Of those, matched within `within_mm`.
    pub matched: usize,
    /// Largest distance of a matched region, mm.
    pub max_distance_mm: f64,
}

impl LocalisationInfo {
    /// Matched regions over regions in view, all classes (1 when there is none).
    pub fn fraction(&self) -> f64 {
        let (n, m) = self
            .classes
            .iter()
            .fold((0, 0), |(n, m), c| (n + c.regions, m + c.matched));
        if n == 0 { 1.0 } else { m as f64 / n as f64 }
    }
}

/// A saved model.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    /// Layout version ([`FORMAT_VERSION`]).
    pub format_version: u32,
    /// Identifies this trained model, e.g. `knn-20261213T120000Z-s1`.
    pub model_version: String,
    /// Names of the input features, in column order.
    pub features: Vec<String>,
    /// Class names, indexed by label.
    pub class_names: Vec<String>,
    /// The hyperparameters.
    pub params: Params,
    /// Provenance.
    pub training: TrainingInfo,
    /// The scaling and the trained parameters.
    pub pipeline: Pipeline,
}

#[derive(Deserialize)]
struct Header {
    format_version: u32,
}

impl ModelFile {
    /// Assembles a model file; `training.trained_at` fixes the model version's timestamp.
    pub fn new(
        features: Vec<String>,
        params: Params,
        pipeline: Pipeline,
        training: TrainingInfo,
    ) -> Result<Self, Error> {
        let stamp: String = training
            .trained_at
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .collect();
        let model_version = format!(
            "{}-{stamp}-s{}",
            params.kind().abbrev().to_lowercase(),
            training.seed
        );
        let file = Self {
            format_version: FORMAT_VERSION,
            model_version,
            features,
            class_names: crate::CLASS_NAMES.iter().map(|s| s.to_string()).collect(),
            params,
            training,
            pipeline,
        };
        file.validate()?;
        Ok(file)
    }

    /// Parses a model file's text; `origin` names it in errors.
    pub fn from_json(text: &str, origin: &str) -> Result<Self, Error> {
        let malformed = |e: serde_json::Error| Error::Malformed {
            path: origin.to_string(),
            reason: e.to_string(),
        };
        let header: Header = serde_json::from_str(text).map_err(malformed)?;
        if header.format_version != FORMAT_VERSION {
            return Err(Error::FormatVersion {
                path: origin.to_string(),
                found: header.format_version,
                expected: FORMAT_VERSION,
            });
        }
        let file: ModelFile = serde_json::from_str(text).map_err(malformed)?;
        file.validate().map_err(|e| Error::Malformed {
            path: origin.to_string(),
            reason: e.to_string(),
        })?;
        Ok(file)
    }

    /// Reads and checks a model file.
    pub fn load(path: &Path) -> Result<Self, Error> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_json(&text, &path.display().to_string())
    }

    /// Writes the file (to a temporary sibling first, then renamed, so a reader never sees
    /// half a model).
    pub fn save(&self, path: &Path) -> Result<(), Error> {
        let io = |source| Error::Io {
            path: path.display().to_string(),
            source,
        };
        let text = serde_json::to_string_pretty(self).map_err(|e| Error::Malformed {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, text + "\n").map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    fn validate(&self) -> Result<(), Error> {
        let dim = self.features.len();
        if dim == 0 {
            return Err(Error::Data("the model lists no features".into()));
        }
        if self.params.kind() != self.pipeline.fitted.kind() {
            return Err(Error::Data(
                "the hyperparameters and the trained model are of different families".into(),
            ));
        }
        if let Some(s) = &self.pipeline.scaler {
            s.validate()?;
            if s.dim() != dim {
                return Err(Error::Data(format!(
                    "the scaling has {} columns for {dim} features",
                    s.dim()
                )));
            }
        }
        self.pipeline.fitted.validate(dim)
    }

    /// Positions of this model's features in a list of available feature names.
    pub fn columns(&self, available: &[&str]) -> Result<Vec<usize>, Error> {
        self.features
            .iter()
            .map(|f| {
                available.iter().position(|a| a == f).ok_or_else(|| {
                    Error::Data(format!(
                        "the model needs feature {f}, which is not available"
                    ))
                })
            })
            .collect()
    }

    /// Classifies rows whose columns are exactly [`Self::features`].
    pub fn predict(&self, x: ArrayView2<'_, f64>) -> Result<Vec<Label>, Error> {
        self.pipeline.predict(x)
    }

    /// Classifies one window's features, in [`Self::features`] order.
    pub fn predict_one(&self, features: &[f64]) -> Result<Label, Error> {
        let x = ArrayView2::from_shape((1, features.len()), features)
            .map_err(|e| Error::Data(e.to_string()))?;
        self.predict(x)?
            .first()
            .copied()
            .ok_or_else(|| Error::Data("no prediction".into()))
    }

    /// Classifies rows whose columns are named by `names` (any superset of the model's
    /// features, in any order), e.g. the full feature vector of the identification crate.
    pub fn predict_named(
        &self,
        names: &[&str],
        x: ArrayView2<'_, f64>,
    ) -> Result<Vec<Label>, Error> {
        if x.ncols() != names.len() {
            return Err(Error::Data(format!(
                "{} names for {} columns",
                names.len(),
                x.ncols()
            )));
        }
        let cols = self.columns(names)?;
        let picked = Array2::from_shape_fn((x.nrows(), cols.len()), |(r, c)| x[[r, cols[c]]]);
        self.predict(picked.view())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Kind;
    use crate::search::accuracy;
    use ndarray::Array2;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn data(seed: u64) -> (Array2<f64>, Vec<Label>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut x = Array2::zeros((120, 3));
        let mut y = Vec::new();
        for i in 0..120 {
            let c = i % 4;
            for j in 0..3 {
                x[[i, j]] = (c as f64) * if j == 0 { 2.0 } else { 0.5 } + rng.gen_range(-0.6..0.6);
            }
            y.push(c);
        }
        (x, y)
    }

    fn saved(kind: Kind) -> ModelFile {
        let (x, y) = data(1);
        let params = Params::paper(kind);
        let pipeline = Pipeline::fit(&params.clone().check().unwrap(), x.view(), &y, 5).unwrap();
        let pred = pipeline.predict(x.view()).unwrap();
        let info = TrainingInfo {
            dataset: "synthetic".into(),
            windows: 120,
            train_windows: 120,
            test_windows: 0,
            seed: 5,
            folds: 5,
            cv_score: 0.9,
            test_accuracy: accuracy(&y, &pred),
            confusion: ConfusionMatrix::new(&y, &pred),
            holdout: None,
            leave_one_group_out: vec![GroupScore {
                group: "part:wall".into(),
                windows: 10,
                correct: 9,
            }],
            trained_at: "2026-12-31T23:59:59Z".into(),
            trainer: "test".into(),
        };
        ModelFile::new(
            vec!["MaxBH".into(), "%B".into(), "ARD".into()],
            params,
            pipeline,
            info,
        )
        .unwrap()
    }

    #[test]
    fn every_family_round_trips_through_a_file_with_the_same_predictions() {
        let dir = tempfile::tempdir().unwrap();
        let (q, _) = data(2);
        for kind in Kind::ALL {
            let m = saved(kind);
            let path = dir.path().join(format!("{kind:?}.json"));
            m.save(&path).unwrap();
            let back = ModelFile::load(&path).unwrap();
            assert_eq!(back.model_version, m.model_version);
            assert_eq!(back.training, m.training);
            assert_eq!(
                back.predict(q.view()).unwrap(),
                m.predict(q.view()).unwrap(),
                "{kind:?}"
            );
        }
        assert_eq!(saved(Kind::Knn).model_version, "knn-20261231T235959Z-s5");
    }

    #[test]
    fn the_held_out_record_keeps_its_localisation_and_older_records_load_without() {
        let mut m = saved(Kind::DecisionTree);
        let holdout = HoldoutInfo {
            dataset: "held".into(),
            windows: 3,
            skipped: 0,
            accuracy: 1.0,
            confusion: m.training.confusion.clone(),
            localisation: Some(LocalisationInfo {
                within_mm: 2.0,
                classes: vec![
                    ClassLocalisation {
                        class: "bulge".into(),
                        regions: 3,
                        matched: 3,
                        max_distance_mm: 0.4,
                    },
                    ClassLocalisation {
                        class: "wavy".into(),
                        regions: 1,
                        matched: 0,
                        max_distance_mm: 0.0,
                    },
                ],
                not_in_view: 0,
                none_windows_with_regions: 0,
            }),
            groups: vec![GroupScore {
                group: "nuisance:fan".into(),
                windows: 4,
                correct: 3,
            }],
        };
        assert_eq!(
            holdout.localisation.as_ref().map(|l| l.fraction()),
            Some(0.75)
        );
        m.training.holdout = Some(holdout);
        let text = serde_json::to_string(&m).unwrap();
        let back = ModelFile::from_json(&text, "test").unwrap();
        assert_eq!(back.training, m.training);
        // The same record without the localisation, as the first trainer wrote it.
        let mut value: serde_json::Value = serde_json::from_str(&text).unwrap();
        if let Some(h) = value["training"]["holdout"].as_object_mut() {
            h.remove("localisation");
            h.remove("groups");
        }
        if let Some(t) = value["training"].as_object_mut() {
            t.remove("leave_one_group_out");
        }
        let old = ModelFile::from_json(&value.to_string(), "test").unwrap();
        assert!(old.training.leave_one_group_out.is_empty());
        let old = old.training.holdout.expect("held-out record");
        assert_eq!(old.localisation, None);
        assert!(old.groups.is_empty());
    }

    #[test]
    fn named_prediction_picks_the_model_columns() {
        let m = saved(Kind::DecisionTree);
        let (q, _) = data(3);
        // the same columns, shuffled among extra ones
        let names = ["junk", "ARD", "MaxBH", "%B"];
        let wide = Array2::from_shape_fn((q.nrows(), 4), |(r, c)| match c {
            0 => 99.0,
            1 => q[[r, 2]],
            2 => q[[r, 0]],
            _ => q[[r, 1]],
        });
        assert_eq!(
            m.predict_named(&names, wide.view()).unwrap(),
            m.predict(q.view()).unwrap()
        );
        assert!(m.predict_named(&["MaxBH", "%B"], q.view()).is_err());
        let first: Vec<f64> = q.row(0).to_vec();
        assert_eq!(
            m.predict_one(&first).unwrap(),
            m.predict(q.view()).unwrap()[0]
        );
        assert!(m.predict_one(&first[..2]).is_err());
    }

    #[test]
    fn bad_model_files_are_clear_errors() {
        let m = saved(Kind::Knn);
        let text = serde_json::to_string(&m).unwrap();
        let err = |t: &str| ModelFile::from_json(t, "m.json").unwrap_err();

        let other = text.replacen("\"format_version\":1", "\"format_version\":7", 1);
        let e = err(&other);
        assert!(
            matches!(
                e,
                Error::FormatVersion {
                    found: 7,
                    expected: 1,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("format version 7"));

        assert!(matches!(
            err(&text[..text.len() / 2]),
            Error::Malformed { .. }
        ));
        assert!(matches!(err("[1, 2]"), Error::Malformed { .. }));
        assert!(matches!(err(""), Error::Malformed { .. }));
        let extra = text.replacen("{", "{\"surprise\":0,", 1);
        assert!(matches!(err(&extra), Error::Malformed { .. }));
        // a feature list that disagrees with the trained model
        let fewer = text.replacen("\"MaxBH\",", "", 1);
        assert!(matches!(err(&fewer), Error::Malformed { .. }));

        let missing = ModelFile::load(Path::new("/nonexistent/model.json")).unwrap_err();
        assert!(matches!(missing, Error::Io { .. }));
    }

    #[test]
    fn damaged_linfa_models_fail_at_load() {
        // a file whose feature list, scaling and declared width agree with each other but not
        // with the arrays inside the linfa model
        for (kind, variant) in [(Kind::Svm, "svm"), (Kind::NaiveBayes, "naive_bayes")] {
            let mut v = serde_json::to_value(saved(kind)).unwrap();
            v["features"].as_array_mut().unwrap().pop();
            if let Some(s) = v["pipeline"]["scaler"].as_object_mut() {
                s["mean"].as_array_mut().unwrap().pop();
                s["std"].as_array_mut().unwrap().pop();
            }
            v["pipeline"]["fitted"][variant]["dim"] = 2.into();
            let e = ModelFile::from_json(&v.to_string(), "m.json").unwrap_err();
            assert!(
                e.to_string().contains("does not match 2 features"),
                "{kind:?}: {e}"
            );
        }
    }

    #[test]
    fn an_svm_with_no_machines_fails_at_load() {
        // `machines: []` with `classes: []` agree in length; prediction would index nothing.
        let mut v = serde_json::to_value(saved(Kind::Svm)).unwrap();
        v["pipeline"]["fitted"]["svm"]["machines"] = serde_json::json!([]);
        v["pipeline"]["fitted"]["svm"]["classes"] = serde_json::json!([]);
        assert!(ModelFile::from_json(&v.to_string(), "m.json").is_err());
    }
}
