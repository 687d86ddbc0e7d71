//! `layerguard train --data DIR [--out MODEL] [--seed S]`: trains and compares the eight
//! classifiers on a dataset written by `layerguard dataset`, writes the best as a model file
//! and draws the paper's Figures 16 and 17.
//!
//! Steps: read `DIR/labels.jsonl` (one window per line: `file`, `label`, `layer_thickness`;
//! other fields are ignored); compute every window's feature vector on all cores (PCD read,
//! cleaning with the cloud crate's defaults, identification with the window's nominal layer
//! thickness); select features by Spearman correlation with the class (identify crate); grid
//! search every family with stratified k-fold cross-validation on the 80 % training part and
//! test the best of each on the other 20 % (classify crate); print the comparison and the
//! selected features; save the best family's model (highest CV score) and the PNG figures
//! `correlation.png` and `accuracy.png` beside it. `--holdout DIR2` also scores the saved
//! model on a second dataset (another seed, wider ranges) and records that in the file: its
//! accuracy, confusion matrix and misclassified windows, and the localisation check — every
//! true defect region in `labels.jsonl` that the window saw must be matched by a located region
//! of its kind within 2 mm ([`localise`]), and defect-free windows should have no located region.
//!
//! A window that cannot be read, cleaned or identified is skipped with its reason, and
//! counted in the summary; the run fails only if no window is left.

use std::collections::{BTreeMap, BTreeSet};
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use layerguard_classify::model::{ClassLocalisation, GroupScore, HoldoutInfo, LocalisationInfo};
use layerguard_classify::ndarray::{Array2, ArrayView2, Axis};
use layerguard_classify::search::{self, SearchConfig, default_grid};
use layerguard_classify::{
    CLASS_NAMES, ConfusionMatrix, Kind, ModelFile, Pipeline, TrainingInfo, plot,
};
use layerguard_cloud::{CleanParams, pcd};
use layerguard_identify::{
    FEATURE_COUNT, IdentifyParams, NAMES, PAPER_FEATURE_COUNT, RegionKind, SelectionParams,
};
use nalgebra::Point3;
use serde::Deserialize;

/// Arguments of `layerguard train`.
#[derive(clap::Args)]
pub struct Args {
    /// Dataset directory written by `layerguard dataset` (labels.jsonl and the PCD files).
    #[arg(long)]
    data: PathBuf,
    /// Where to write the best model (the figures go in the same directory).
    #[arg(long, default_value = "model.json")]
    out: PathBuf,
    /// Seed of the train/test split, the folds and the models' randomness.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Cross-validation folds.
    #[arg(long, default_value_t = 5)]
    folds: usize,
    /// Families to compare, comma-separated (svm,knn,gp,dt,nb,ann,rf,ab); default all eight.
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Consider only the paper's 12 features (Table 1) instead of all 19.
    #[arg(long)]
    paper_features: bool,
    /// Lowest Spearman score a feature needs to be kept (identify crate's default if unset).
    #[arg(long)]
    min_abs_r: Option<f64>,
    /// A second dataset (another seed, wider ranges) to score the saved model on.
    #[arg(long)]
    holdout: Option<PathBuf>,
    /// Worker threads for features and grid search (0: one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
}

/// The fields of a `labels.jsonl` line that training needs.
#[derive(Deserialize)]
struct WindowLine {
    file: String,
    label: u8,
    layer_thickness: f64,
    /// The true defect regions (a dataset without them is scored on its classes only).
    #[serde(default)]
    defects: Vec<TruthLine>,
    /// Part shape (`block`, `wall`, `cylinder`, `ring`): a group of the scores by group.
    #[serde(default)]
    part: Option<String>,
    /// The window's nuisance tags (`fan`, `tilt`, `high_noise`, ...): groups too.
    #[serde(default)]
    nuisance_tags: Vec<String>,
    /// Shape of its defect (`blob`, `pit`, `ripple`, ..., `none`): a group too.
    #[serde(default)]
    defect_shape: Option<String>,
}

impl WindowLine {
    /// The groups the window belongs to: `part:<shape>`, `nuisance:<tag>`, `defect:<shape>`.
    fn groups(&self) -> Vec<String> {
        let mut groups: Vec<String> = self.part.iter().map(|p| format!("part:{p}")).collect();
        groups.extend(self.nuisance_tags.iter().map(|t| format!("nuisance:{t}")));
        groups.extend(self.defect_shape.iter().map(|d| format!("defect:{d}")));
        groups
    }
}

/// The fields of a true defect region (`layerguard_synth::dataset::RegionLabel`) that the
/// localisation check needs.
#[derive(Deserialize)]
struct TruthLine {
    /// `bulge`, `dent` or `wavy`.
    class: String,
    /// Centre of its extent on the top, workpiece frame, mm.
    centre: [f64; 3],
    /// Size along its own axis, mm.
    length: f64,
    /// Size across it, mm.
    width: f64,
    /// Direction of its axis from workpiece x, radians.
    axis_angle: f64,
}

/// The labelled windows of a dataset directory.
fn read_labels(dir: &Path) -> anyhow::Result<Vec<WindowLine>> {
    let path = dir.join("labels.jsonl");
    let file = std::fs::File::open(&path).with_context(|| format!("opening {}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.with_context(|| format!("reading {}", path.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        let w: WindowLine = serde_json::from_str(&line)
            .with_context(|| format!("{} line {}", path.display(), i + 1))?;
        if usize::from(w.label) >= CLASS_NAMES.len() {
            bail!(
                "{} line {}: label {} is not 0–3",
                path.display(),
                i + 1,
                w.label
            );
        }
        out.push(w);
    }
    if out.is_empty() {
        bail!("{} lists no window", path.display());
    }
    Ok(out)
}

/// Clean, identify, feature vector: what `analyze` and the inspector compute for a window;
/// with the located regions and where the window saw each true region.
fn window_features(dir: &Path, w: &WindowLine, clean: &CleanParams) -> anyhow::Result<Window> {
    let path = dir.join(&w.file);
    let file = pcd::read(&path).with_context(|| format!("reading {}", path.display()))?;
    let cleaner = clean.check().context("cleaning parameters")?;
    let cleaned = match &file.rows {
        Some(profiles) => cleaner.clean_profiles(&file.cloud, profiles),
        None => cleaner.clean(&file.cloud),
    }
    .with_context(|| format!("cleaning {}", path.display()))?;
    let params = IdentifyParams::new()
        .layer_thickness(w.layer_thickness)
        .check()
        .with_context(|| format!("{}: identification parameters", w.file))?;
    let id = layerguard_identify::identify(&cleaned.cloud.points, Some(cleaned.plane), &params)
        .with_context(|| format!("identifying {}", path.display()))?;
    let located = id
        .defect_regions()
        .map(|r| Located {
            bulge: r.kind == RegionKind::Bulge,
            at: [r.centroid.x, r.centroid.y],
            area_mm2: r.area_mm2,
        })
        .collect();
    let truths = w
        .defects
        .iter()
        .map(|t| SeenTruth {
            class: t.class.clone(),
            centre: seen_centre(t, &cleaned.cloud.points),
        })
        .collect();
    Ok(Window {
        features: *id.features.values(),
        located,
        truths,
    })
}

/// Where the window saw a true region: the centre of the rectangle, in the region's own frame
/// (along its axis, across it), that bounds the window's points inside the region's extent.
/// The whole region in view gives its centre; a region the window's first or last profile
/// cuts gives the middle of the part in view. `None`: no point of the window lies on it.
fn seen_centre(t: &TruthLine, points: &[Point3<f32>]) -> Option<[f64; 2]> {
    let (sin, cos) = t.axis_angle.sin_cos();
    let (half_l, half_w) = (t.length / 2.0, t.width / 2.0);
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in points {
        let (dx, dy) = (f64::from(p.x) - t.centre[0], f64::from(p.y) - t.centre[1]);
        let (a, c) = (dx * cos + dy * sin, -dx * sin + dy * cos);
        if a.abs() <= half_l && c.abs() <= half_w {
            lo = [lo[0].min(a), lo[1].min(c)];
            hi = [hi[0].max(a), hi[1].max(c)];
        }
    }
    (lo[0] <= hi[0]).then(|| {
        let (a, c) = ((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0);
        [
            t.centre[0] + a * cos - c * sin,
            t.centre[1] + a * sin + c * cos,
        ]
    })
}

/// A located defect region, as `analyze` reports it.
struct Located {
    bulge: bool,
    /// Centroid in the workpiece frame, x and y, mm.
    at: [f64; 2],
    area_mm2: f64,
}

/// A true defect region and where the window saw it.
struct SeenTruth {
    class: String,
    centre: Option<[f64; 2]>,
}

/// One window's feature vector, located regions and true regions.
struct Window {
    features: [f64; FEATURE_COUNT],
    located: Vec<Located>,
    truths: Vec<SeenTruth>,
}

/// One window's identification, or why it has none.
type WindowResult = Result<Window, String>;

/// Feature vectors of all windows (on `threads` threads), with the failures.
struct Extracted {
    rows: Vec<[f64; FEATURE_COUNT]>,
    labels: Vec<u8>,
    /// The PCD file of each row.
    files: Vec<String>,
    /// The located and true regions of each row.
    regions: Vec<(Vec<Located>, Vec<SeenTruth>)>,
    /// The groups of each row ([`WindowLine::groups`]).
    groups: Vec<Vec<String>>,
    skipped: Vec<String>,
}

fn extract(
    dir: &Path,
    windows: &[WindowLine],
    threads: usize,
    what: &str,
) -> anyhow::Result<Extracted> {
    let bar = bar(windows.len(), &format!("features of {what}"))?;
    let clean = CleanParams::default();
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<WindowResult>>> =
        Mutex::new((0..windows.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..threads.min(windows.len()) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(w) = windows.get(i) else { break };
                    let r = window_features(dir, w, &clean).map_err(|e| format!("{e:#}"));
                    if let Ok(mut all) = results.lock() {
                        all[i] = Some(r);
                    }
                    bar.inc(1);
                }
            });
        }
    });
    bar.finish_and_clear();
    let results = results
        .into_inner()
        .map_err(|_| anyhow::anyhow!("a feature worker panicked"))?;
    let mut out = Extracted {
        rows: Vec::new(),
        labels: Vec::new(),
        files: Vec::new(),
        regions: Vec::new(),
        groups: Vec::new(),
        skipped: Vec::new(),
    };
    for (w, r) in windows.iter().zip(results) {
        match r {
            Some(Ok(f)) => {
                out.rows.push(f.features);
                out.labels.push(w.label);
                out.files.push(w.file.clone());
                out.regions.push((f.located, f.truths));
                out.groups.push(w.groups());
            }
            Some(Err(e)) => out.skipped.push(e),
            None => out.skipped.push(format!("{}: not processed", w.file)),
        }
    }
    if !out.skipped.is_empty() {
        eprintln!(
            "{what}: skipped {} of {} windows:",
            out.skipped.len(),
            windows.len()
        );
        for e in out.skipped.iter().take(10) {
            eprintln!("  {e}");
        }
    }
    if out.rows.is_empty() {
        bail!("no window of {what} could be turned into features");
    }
    Ok(out)
}

fn bar(len: usize, message: &str) -> anyhow::Result<ProgressBar> {
    let bar = ProgressBar::new(len as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{msg:>28} [{bar:40}] {pos}/{len} {elapsed_precise} (eta {eta})",
        )?
        .progress_chars("=> "),
    );
    bar.set_message(message.to_string());
    Ok(bar)
}

fn kind_of(name: &str) -> anyhow::Result<Kind> {
    Kind::ALL
        .into_iter()
        .find(|k| k.abbrev().eq_ignore_ascii_case(name.trim()))
        .with_context(|| format!("unknown classifier {name:?} (svm, knn, gp, dt, nb, ann, rf, ab)"))
}

/// The `cols` columns of `rows` as a matrix.
fn matrix(rows: &[[f64; FEATURE_COUNT]], cols: &[usize]) -> Array2<f64> {
    Array2::from_shape_fn((rows.len(), cols.len()), |(r, c)| rows[r][cols[c]])
}

/// Runs `layerguard train`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let threads = match args.threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    };
    let kinds: Vec<Kind> = if args.only.is_empty() {
        Kind::ALL.to_vec()
    } else {
        args.only
            .iter()
            .map(|n| kind_of(n))
            .collect::<anyhow::Result<_>>()?
    };
    let mut selection = SelectionParams::default();
    if let Some(r) = args.min_abs_r {
        selection = selection.min_abs_r(r);
    }
    let selection = selection.check().context("feature selection parameters")?;
    let cfg = SearchConfig {
        folds: args.folds,
        seed: args.seed,
        threads,
        ..SearchConfig::default()
    }
    .check()
    .context("search settings")?;
    let holdout_lines = args.holdout.as_deref().map(read_labels).transpose()?;

    let windows = read_labels(&args.data)?;
    let started = Instant::now();
    let data = extract(&args.data, &windows, threads, "the dataset")?;
    let extract_s = started.elapsed().as_secs_f64();
    let labels: Vec<usize> = data.labels.iter().map(|&l| usize::from(l)).collect();

    // Spearman: the class and every considered feature (Figure 16), then the selection
    let considered = if args.paper_features {
        PAPER_FEATURE_COUNT
    } else {
        FEATURE_COUNT
    };
    let columns: Vec<Vec<f64>> = (0..considered)
        .map(|j| data.rows.iter().map(|r| r[j]).collect())
        .collect();
    let column_refs: Vec<&[f64]> = columns.iter().map(Vec::as_slice).collect();
    let chosen = layerguard_identify::select_features(&column_refs, &data.labels, &selection)
        .context("feature selection")?;
    let mut selected = chosen.selected.clone();
    selected.sort_unstable();
    let names: Vec<String> = selected.iter().map(|&i| NAMES[i].to_string()).collect();

    println!(
        "dataset {}: {} windows ({} skipped), classes {:?}; features in {extract_s:.1} s on {threads} threads",
        args.data.display(),
        data.rows.len(),
        data.skipped.len(),
        count_classes(&labels)
    );
    println!(
        "selected features ({} of {considered}), by Spearman score against the class:",
        selected.len()
    );
    for &i in &chosen.selected {
        println!(
            "  {:<7} {:.3}",
            NAMES[i],
            chosen.scores[i].unwrap_or(f64::NAN)
        );
    }
    let dropped: Vec<String> = (0..considered)
        .filter(|i| !selected.contains(i))
        .map(|i| match chosen.scores[i] {
            Some(s) => format!("{} {s:.3}", NAMES[i]),
            None => format!("{} constant", NAMES[i]),
        })
        .collect();
    println!(
        "dropped: {}",
        if dropped.is_empty() {
            "none".to_string()
        } else {
            dropped.join(", ")
        }
    );

    let x = matrix(&data.rows, &selected);
    let grids: Vec<(Kind, Vec<layerguard_classify::Params>)> =
        kinds.iter().map(|&k| (k, default_grid(k))).collect();
    let total: usize = grids.iter().map(|(_, g)| g.len()).sum();
    let progress = bar(total, "grid search")?;
    let comparison = search::compare(&grids, x.view(), &labels, &cfg, &|p| {
        progress.set_message(format!("grid search ({})", p.kind.abbrev()));
        progress.inc(1);
    })
    .context("grid search")?;
    progress.finish_and_clear();

    let held = match (&args.holdout, &holdout_lines) {
        (Some(dir), Some(lines)) => Some((dir, extract(dir, lines, threads, "the held-out set")?)),
        _ => None,
    };
    let held_x = held.as_ref().map(|(_, h)| matrix(&h.rows, &selected));
    let held_y: Vec<usize> = held
        .as_ref()
        .map(|(_, h)| h.labels.iter().map(|&l| usize::from(l)).collect())
        .unwrap_or_default();

    println!(
        "\n{}-fold stratified cross-validation on {} training windows; test on the other {} (seed {})",
        cfg.folds,
        comparison.train.len(),
        comparison.test.len(),
        cfg.seed
    );
    println!(
        "{:<5} {:>6} {:>9} {:>9} {:>10} {:>8}  best hyperparameters",
        "model", "grid", "CV %", "test %", "held-out %", "fit s"
    );
    for f in &comparison.families {
        let held_acc = match &held_x {
            Some(hx) => format!(
                "{:.2}",
                search::accuracy(&held_y, &f.model.predict(hx.view())?) * 100.0
            ),
            None => "-".to_string(),
        };
        println!(
            "{:<5} {:>6} {:>9.2} {:>9.2} {:>10} {:>8.3}  {}",
            f.kind.abbrev(),
            f.candidates.len(),
            f.cv_score * 100.0,
            f.test_accuracy * 100.0,
            held_acc,
            f.fit_seconds,
            f.best.describe()
        );
    }
    for (k, why) in &comparison.failed {
        println!("{:<5} failed: {why}", k.abbrev());
    }
    let best = comparison
        .best()
        .context("no classifier could be trained")?;
    println!(
        "\nbest: {} (CV {:.2} %, test {:.2} %); test confusion matrix:\n{}",
        best.kind.abbrev(),
        best.cv_score * 100.0,
        best.test_accuracy * 100.0,
        best.confusion
    );

    let mut info = TrainingInfo {
        dataset: args.data.display().to_string(),
        windows: data.rows.len(),
        train_windows: comparison.train.len(),
        test_windows: comparison.test.len(),
        seed: cfg.seed,
        folds: cfg.folds,
        cv_score: best.cv_score,
        test_accuracy: best.test_accuracy,
        confusion: best.confusion.clone(),
        holdout: None,
        leave_one_group_out: Vec::new(),
        trained_at: layerguard_wire::time::now_rfc3339(),
        trainer: format!("layerguard-classify {}", env!("CARGO_PKG_VERSION")),
    };
    if let (Some((dir, held)), Some(hx)) = (&held, &held_x) {
        let pred = best.model.predict(hx.view())?;
        let confusion = ConfusionMatrix::new(&held_y, &pred);
        println!(
            "held-out {}: {} windows ({} skipped), accuracy {:.2} %; confusion matrix:\n{}",
            dir.display(),
            held.rows.len(),
            held.skipped.len(),
            confusion.accuracy() * 100.0,
            confusion
        );
        let wrong: Vec<String> = held
            .files
            .iter()
            .zip(held_y.iter().zip(&pred))
            .filter(|(_, (t, p))| t != p)
            .map(|(f, (&t, &p))| format!("{f} ({} as {})", CLASS_NAMES[t], CLASS_NAMES[p]))
            .collect();
        if !wrong.is_empty() {
            println!("misclassified: {}\n", wrong.join(", "));
        }
        let (localisation, missed) = localise(held, &pred);
        print_localisation(&localisation, &missed);
        let groups = group_scores(&held.groups, &held_y, &pred);
        print_groups("held-out accuracy by group, worst first:", &groups);
        info.holdout = Some(HoldoutInfo {
            dataset: dir.display().to_string(),
            windows: held.rows.len(),
            skipped: held.skipped.len(),
            accuracy: confusion.accuracy(),
            confusion,
            localisation: Some(localisation),
            groups,
        });
    }
    let best_params = best.best.clone().check().context("the best parameters")?;
    info.leave_one_group_out =
        leave_one_group_out(&best_params, x.view(), &labels, &data.groups, cfg.seed);
    print_groups(
        &format!(
            "leave one group out ({}, trained without the group, scored on it), worst first:",
            best.kind.abbrev()
        ),
        &info.leave_one_group_out,
    );
    let worst = |scores: &[GroupScore]| {
        scores
            .iter()
            .find(|s| s.windows >= MIN_GROUP)
            .map_or("-".to_string(), |s| {
                format!("{} {:.2} %", s.group, s.accuracy() * 100.0)
            })
    };
    println!(
        "headline (worst group of {MIN_GROUP}+ windows): held-out {}; left out {}",
        info.holdout
            .as_ref()
            .map_or("-".to_string(), |h| worst(&h.groups)),
        worst(&info.leave_one_group_out)
    );
    let model = ModelFile::new(names, best.best.clone(), best.model.clone(), info)?;
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    model.save(&args.out)?;
    println!(
        "model {} written to {}",
        model.model_version,
        args.out.display()
    );

    write_figures(&args.out, considered, &columns, &data.labels, &comparison)?;
    Ok(ExitCode::SUCCESS)
}

/// Fewest windows a group needs for its own score to be the headline, or to be left out.
const MIN_GROUP: usize = 8;

/// The accuracy of `pred` in every group of `groups` (per row), worst first.
fn group_scores(groups: &[Vec<String>], truth: &[usize], pred: &[usize]) -> Vec<GroupScore> {
    let mut counts: BTreeMap<&str, (usize, usize)> = BTreeMap::new();
    for ((row, &t), &p) in groups.iter().zip(truth).zip(pred) {
        for g in row {
            let c = counts.entry(g).or_default();
            c.0 += 1;
            c.1 += usize::from(t == p);
        }
    }
    let mut scores: Vec<GroupScore> = counts
        .into_iter()
        .map(|(g, (windows, correct))| GroupScore {
            group: g.to_string(),
            windows,
            correct,
        })
        .collect();
    scores.sort_by(|a, b| a.accuracy().total_cmp(&b.accuracy()));
    scores
}

/// Leave one group out: for each part shape and nuisance with [`MIN_GROUP`] windows in it and
/// outside it, `params` fitted on the rows outside and scored on the rows inside, worst
/// first. A group whose complement cannot be fitted (a class missing) is left out of the list.
fn leave_one_group_out(
    params: &layerguard_classify::ValidParams,
    x: ArrayView2<'_, f64>,
    y: &[usize],
    groups: &[Vec<String>],
    seed: u64,
) -> Vec<GroupScore> {
    let names: BTreeSet<&String> = groups
        .iter()
        .flatten()
        .filter(|g| g.starts_with("part:") || g.starts_with("nuisance:"))
        .collect();
    let mut scores = Vec::new();
    for name in names {
        let (inside, outside): (Vec<usize>, Vec<usize>) =
            (0..y.len()).partition(|&i| groups[i].contains(name));
        if inside.len() < MIN_GROUP || outside.len() < MIN_GROUP {
            continue;
        }
        let pick = |rows: &[usize]| rows.iter().map(|&i| y[i]).collect::<Vec<usize>>();
        let fitted = Pipeline::fit(
            params,
            x.select(Axis(0), &outside).view(),
            &pick(&outside),
            seed,
        )
        .and_then(|m| m.predict(x.select(Axis(0), &inside).view()));
        match fitted {
            Ok(pred) => {
                let truth = pick(&inside);
                scores.push(GroupScore {
                    group: name.clone(),
                    windows: inside.len(),
                    correct: truth.iter().zip(&pred).filter(|(t, p)| t == p).count(),
                });
            }
            Err(e) => eprintln!("leave out {name}: not fitted: {e}"),
        }
    }
    scores.sort_by(|a, b| a.accuracy().total_cmp(&b.accuracy()));
    scores
}

fn print_groups(title: &str, scores: &[GroupScore]) {
    println!("{title}");
    for s in scores {
        println!(
            "  {:<28} {:>4} / {:<4} {:>7.2} %",
            s.group,
            s.correct,
            s.windows,
            s.accuracy() * 100.0
        );
    }
}

/// Match distance of the localisation check, in the plane, mm.
const MATCH_MM: f64 = 2.0;

/// The localisation check of a scored dataset (`predicted`: the model's class of each row).
///
/// A true bulge or dent region is matched when a located region of its kind (identification's
/// `defect_regions`, what `analyze` reports) has its centroid within [`MATCH_MM`] of where the
/// window saw the region ([`seen_centre`]). A wavy region has no single located region: it is
/// matched when the window is classified wavy and the area-weighted centroid of all its located
/// regions lies within [`MATCH_MM`]. Returns the record and the misses, one line each.
fn localise(data: &Extracted, predicted: &[usize]) -> (LocalisationInfo, Vec<String>) {
    let mut classes: Vec<ClassLocalisation> = ["bulge", "dent", "wavy"]
        .iter()
        .map(|c| ClassLocalisation {
            class: c.to_string(),
            regions: 0,
            matched: 0,
            max_distance_mm: 0.0,
        })
        .collect();
    let (mut not_in_view, mut none_with_regions) = (0, 0);
    let mut missed = Vec::new();
    let wavy = CLASS_NAMES.iter().position(|c| *c == "wavy");
    for (((located, truths), file), (&label, &pred)) in data
        .regions
        .iter()
        .zip(&data.files)
        .zip(data.labels.iter().zip(predicted))
    {
        if label == 0 && !located.is_empty() {
            none_with_regions += 1;
        }
        for t in truths {
            let Some(line) = classes.iter_mut().find(|c| c.class == t.class) else {
                continue;
            };
            let Some([x, y]) = t.centre else {
                not_in_view += 1;
                continue;
            };
            line.regions += 1;
            let distance = if t.class == "wavy" {
                let area: f64 = located.iter().map(|r| r.area_mm2).sum();
                (Some(pred) == wavy && area > 0.0).then(|| {
                    let cx = located.iter().map(|r| r.area_mm2 * r.at[0]).sum::<f64>() / area;
                    let cy = located.iter().map(|r| r.area_mm2 * r.at[1]).sum::<f64>() / area;
                    (cx - x).hypot(cy - y)
                })
            } else {
                located
                    .iter()
                    .filter(|r| r.bulge == (t.class == "bulge"))
                    .map(|r| (r.at[0] - x).hypot(r.at[1] - y))
                    .reduce(f64::min)
            };
            match distance {
                Some(d) if d <= MATCH_MM => {
                    line.matched += 1;
                    line.max_distance_mm = line.max_distance_mm.max(d);
                }
                Some(d) => missed.push(format!("{file} ({}: nearest {d:.1} mm)", t.class)),
                None => missed.push(format!("{file} ({}: none located)", t.class)),
            }
        }
    }
    (
        LocalisationInfo {
            within_mm: MATCH_MM,
            classes,
            not_in_view,
            none_windows_with_regions: none_with_regions,
        },
        missed,
    )
}

fn print_localisation(l: &LocalisationInfo, missed: &[String]) {
    println!(
        "localisation: true regions in view matched by a located region of their kind within {} mm",
        l.within_mm
    );
    for c in &l.classes {
        println!(
            "  {:<6} {:>4} / {:<4} (farthest match {:.2} mm)",
            c.class, c.matched, c.regions, c.max_distance_mm
        );
    }
    println!(
        "  all    {:.2} %; {} regions not in view; {} defect-free windows with a located region",
        l.fraction() * 100.0,
        l.not_in_view,
        l.none_windows_with_regions
    );
    if !missed.is_empty() {
        println!("not matched: {}\n", missed.join(", "));
    }
}

fn count_classes(labels: &[usize]) -> Vec<(String, usize)> {
    let mut counts = vec![0; CLASS_NAMES.len()];
    for &l in labels {
        counts[l] += 1;
    }
    CLASS_NAMES
        .iter()
        .zip(counts)
        .map(|(n, c)| (n.to_string(), c))
        .collect()
}

/// Figures 16 and 17 beside the model; skipped with a warning when no font is installed.
fn write_figures(
    out: &Path,
    considered: usize,
    columns: &[Vec<f64>],
    labels: &[u8],
    comparison: &search::Comparison,
) -> anyhow::Result<()> {
    let Some(font) = plot::find_font() else {
        eprintln!(
            "warning: no font found (apt-get install fonts-dejavu-core, or set LAYERGUARD_FONT to a .ttf): figures not written"
        );
        return Ok(());
    };
    plot::use_font(&font)?;
    let dir = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let class: Vec<f64> = labels.iter().map(|&l| f64::from(l)).collect();
    let mut all: Vec<&[f64]> = vec![&class];
    all.extend(columns.iter().map(Vec::as_slice));
    let matrix: Vec<Vec<f64>> = layerguard_identify::spearman_matrix(&all)
        .context("correlation matrix")?
        .into_iter()
        .map(|row| row.into_iter().map(|r| r.unwrap_or(f64::NAN)).collect())
        .collect();
    let mut names = vec!["Class".to_string()];
    names.extend(NAMES[..considered].iter().map(|s| s.to_string()));
    let heat = dir.join("correlation.png");
    plot::correlation_heatmap(
        &heat,
        "Spearman correlation of the features and the class",
        &names,
        &matrix,
    )?;
    let bars: Vec<plot::Bar> = comparison
        .families
        .iter()
        .map(|f| plot::Bar {
            name: f.kind.abbrev().to_string(),
            test_accuracy: f.test_accuracy,
            cv_score: f.cv_score,
        })
        .collect();
    let acc = dir.join("accuracy.png");
    plot::accuracy_chart(&acc, "Accuracy of the trained classifiers", &bars)?;
    println!(
        "figures written to {} and {}",
        heat.display(),
        acc.display()
    );
    Ok(())
}
