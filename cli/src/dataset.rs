//! `layerguard dataset`: writes a labelled set of synthetic analysis windows (binary PCD,
//! `labels.jsonl`, `dataset.json`) with `layerguard_synth::dataset`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use layerguard_synth::dataset::{DatasetParams, RangesChoice, write_dataset};

/// Arguments of `layerguard dataset`.
#[derive(clap::Args)]
pub struct Args {
    /// Directory to write into (created if missing; must be empty if it exists).
    #[arg(long)]
    out: PathBuf,
    /// Number of windows (classes cycle none, bulge, dent, wavy).
    #[arg(long)]
    n: usize,
    /// Seed: one seed always gives the same files.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Parameter ranges: `broad` (every part, scan geometry, sensor effect and defect shape
    /// the generator has: the training default), `standard` (the paper's process window),
    /// `wide` (the first held-out ranges), or a JSON file of ranges (any field of
    /// `layerguard_synth::dataset::Ranges`; `"base"` names the preset the others come from).
    #[arg(long, default_value = "broad", conflicts_with = "wide")]
    ranges: String,
    /// The same as `--ranges wide`.
    #[arg(long)]
    wide: bool,
    /// Points per profile (160 to 1280 in steps of 160).
    #[arg(long, default_value_t = 640)]
    points: u32,
    /// Profiles kept per second of scanning (the sensor's rate decimated), for ranges that
    /// draw no profile spacing (`standard`, `wide`); `broad` draws a spacing per window.
    #[arg(long, default_value_t = 125.0)]
    profile_rate: f64,
}

/// Runs `layerguard dataset`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if args.out.exists() {
        let mut entries = std::fs::read_dir(&args.out)
            .with_context(|| format!("cannot read {}", args.out.display()))?;
        if entries.next().is_some() {
            anyhow::bail!(
                "{} is not empty; give a new or empty directory",
                args.out.display()
            );
        }
    }
    let name = if args.wide {
        "wide"
    } else {
        args.ranges.as_str()
    };
    // The error's own message says what is wrong (its source would repeat it).
    let ranges = RangesChoice::from_arg(name).map_err(|e| {
        anyhow::anyhow!(
            "--ranges {name}: {e} (give standard, wide, broad or a JSON file of ranges)"
        )
    })?;
    let params = DatasetParams {
        points_per_profile: args.points,
        profile_rate: args.profile_rate,
        ..DatasetParams::new(args.n, args.seed)
    }
    .ranges(ranges);
    params.check().context("invalid dataset parameters")?;
    let bar = ProgressBar::new(args.n as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} windows, {elapsed} (eta {eta})")
            .context("progress bar template")?,
    );
    let info = write_dataset(&args.out, &params, |done| bar.set_position(done as u64))
        .with_context(|| format!("writing the dataset into {}", args.out.display()))?;
    bar.finish_and_clear();
    let [none, bulge, dent, wavy] = info.windows_per_class;
    println!(
        "Wrote {} windows ({none} none, {bulge} bulge, {dent} dent, {wavy} wavy; {} points) \
         from the {name} ranges to {}.",
        args.n,
        info.points,
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
