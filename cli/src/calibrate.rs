//! `layerguard calibrate`: calibrate the sensor mounting.
//!
//! One subcommand so far, `hand-eye`: the profiler's mount `T_S^T` (the sensor frame in the
//! TCP frame) from a JSON input file, by Tsai–Lenz on pose pairs or by least squares on
//! sphere scans; the work is `layerguard_geometry::handeye`, this module reads, reports and
//! writes the files.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use layerguard_geometry::PoseRecord;
use layerguard_geometry::handeye::{self, Calibration, Residuals, SphereInput, TsaiInput};

/// The file formats, shown by `layerguard calibrate hand-eye --help`.
const FORMATS: &str = r#"FILES: JSON, unknown keys are errors. POSE is
  {"translation_mm": [x, y, z], "quaternion_wxyz": [w, x, y, z]}   (w first, as RAPID's q1..q4)

--method tsai: at least 3 stations; "tcp" is the TCP pose in a frame fixed to the target
(robot base or world), "target_in_sensor" the target pose the sensor measured there.
The TCP must rotate between stations (at least 5°) about at least two axes.
  {"pairs": [{"tcp": POSE, "target_in_sensor": POSE}, ...],
   "params": {"min_rotation_deg": 5.0, "min_axis_spread_deg": 10.0}}        (params optional)

--method sphere: a sphere of known radius scanned by the line profiler from at least 5
TCP poses (frame fixed to the sphere); "profile" holds the (x, z) points in mm of the
sensor's laser plane y = 0 (sphere points only); "initial_sensor_in_tcp" is a rough
mount (within some 20 mm and 10°). Spread the sphere over the field of view, cut it a
few mm off its equator on both sides, rotate the tool about two axes.
  {"sphere_radius_mm": 12.7, "initial_sensor_in_tcp": POSE,
   "scans": [{"tcp": POSE, "profile": [[x, z], ...]}, ...],
   "params": {"min_scans": 5, "min_points_per_scan": 20, "min_rotation_deg": 5.0,
              "min_axis_spread_deg": 10.0, "arc_radius_tolerance": 0.05,
              "max_iterations": 100, "tolerance": 1e-12}}                    (params optional)

OUTPUT (to --output, or standard output):
  {"method": "tsai" | "sphere", "sensor_in_tcp": POSE,
   "residuals": {"kind": "motion", "motions", "rotation_rms_deg", "rotation_max_deg",
                 "translation_rms_mm", "translation_max_mm"}
              | {"kind": "sphere", "scans", "points", "rms_mm", "max_mm", "iterations"},
   "sphere_centre_mm": [x, y, z]}                                   (sphere method only)

Degenerate input (too few poses, rotations about one axis only, too few points in a scan,
a sphere never hit, a profile that is not an arc of the sphere) is refused with the reason."#;

/// Arguments of `layerguard calibrate`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Find the profiler mount T_S^T (sensor frame in the TCP frame) from pose pairs or sphere scans.
    #[command(after_long_help = FORMATS)]
    HandEye(HandEyeArgs),
}

#[derive(clap::Args)]
struct HandEyeArgs {
    /// Tsai–Lenz on pose pairs (AX = XB), or least squares on scans of a sphere.
    #[arg(long, value_enum)]
    method: MethodArg,
    /// The input file (JSON, see --help).
    #[arg(long)]
    input: PathBuf,
    /// Where to write the calibration (JSON); standard output if absent.
    #[arg(long)]
    output: Option<PathBuf>,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum MethodArg {
    Tsai,
    Sphere,
}

/// Runs `layerguard calibrate`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        Command::HandEye(a) => hand_eye(&a),
    }
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> anyhow::Result<T> {
    let text = fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {} as {what}", path.display()))
}

fn hand_eye(args: &HandEyeArgs) -> anyhow::Result<ExitCode> {
    let calibration = match args.method {
        MethodArg::Tsai => {
            let input: TsaiInput = read_json(&args.input, "a Tsai–Lenz input (pose pairs)")?;
            (input.params.check()).and_then(|p| handeye::tsai_lenz(&input.pairs, &p))
        }
        MethodArg::Sphere => {
            let input: SphereInput = read_json(&args.input, "a sphere-scan input")?;
            (input.params.check()).and_then(|p| {
                handeye::sphere(
                    &input.scans,
                    input.sphere_radius_mm,
                    &input.initial_sensor_in_tcp,
                    &p,
                )
            })
        }
    }
    .with_context(|| format!("calibration from {} refused", args.input.display()))?;
    eprintln!("{}", summary(&calibration));
    let mut json =
        serde_json::to_string_pretty(&calibration).context("writing the calibration as JSON")?;
    json.push('\n');
    match &args.output {
        Some(path) => {
            fs::write(path, json).with_context(|| format!("writing {}", path.display()))?
        }
        None => std::io::stdout()
            .write_all(json.as_bytes())
            .context("writing to standard output")?,
    }
    Ok(ExitCode::SUCCESS)
}

/// One line for the operator: the mount and how well it fits.
fn summary(c: &Calibration) -> String {
    let r = PoseRecord::from_isometry(&c.sensor_in_tcp);
    let [x, y, z] = r.translation_mm;
    let [qw, qx, qy, qz] = r.quaternion_wxyz;
    let fit = match &c.residuals {
        Residuals::Motion {
            motions,
            rotation_rms_deg,
            translation_rms_mm,
            ..
        } => {
            format!("{motions} motions, rms {rotation_rms_deg:.4}° and {translation_rms_mm:.4} mm")
        }
        Residuals::Sphere {
            scans,
            points,
            rms_mm,
            max_mm,
            ..
        } => {
            format!("{scans} scans, {points} points, rms {rms_mm:.4} mm, max {max_mm:.4} mm")
        }
    };
    format!(
        "sensor in TCP: translation [{x:.3}, {y:.3}, {z:.3}] mm, quaternion (w, x, y, z) \
         [{qw:.6}, {qx:.6}, {qy:.6}, {qz:.6}]; {fit}"
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use layerguard_geometry::handeye::PosePair;
    use layerguard_geometry::{Isometry3, Translation3, UnitQuaternion, Vector3};

    fn temp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!(
            "layerguard-calibrate-{}-{name}",
            std::process::id()
        ))
    }

    /// Stations rotating about x, y and z in turn around a fixed target.
    fn pairs(x: &Isometry3<f64>, n: usize) -> Vec<PosePair> {
        let target = Isometry3::translation(1600.0, 0.0, 900.0);
        (0..n)
            .map(|k| {
                let k = k as f64;
                let r = UnitQuaternion::from_euler_angles(
                    0.3 * (k * 1.3).sin(),
                    0.3 * (k * 0.7).cos(),
                    0.5 * k,
                );
                let tcp = Isometry3::from_parts(
                    Translation3::new(1600.0 + 10.0 * k, -5.0 * k, 1250.0),
                    r,
                );
                PosePair {
                    tcp,
                    target_in_sensor: x.inverse() * tcp.inverse() * target,
                }
            })
            .collect()
    }

    #[test]
    fn tsai_file_in_calibration_file_out() {
        let x = Isometry3::from_parts(
            Translation3::new(80.0, -20.0, -300.0),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
        let (input, output) = (temp("tsai-in.json"), temp("tsai-out.json"));
        let file = TsaiInput {
            pairs: pairs(&x, 6),
            params: Default::default(),
        };
        fs::write(&input, serde_json::to_string(&file).expect("json")).expect("write input");
        let args = HandEyeArgs {
            method: MethodArg::Tsai,
            input: input.clone(),
            output: Some(output.clone()),
        };
        assert_eq!(hand_eye(&args).expect("calibrates"), ExitCode::SUCCESS);
        let cal: Calibration =
            serde_json::from_str(&fs::read_to_string(&output).expect("output")).expect("parses");
        assert!((cal.sensor_in_tcp.translation.vector - x.translation.vector).norm() < 1e-6);
        assert!(cal.sensor_in_tcp.rotation.angle_to(&x.rotation) < 1e-8);
        let text = fs::read_to_string(&output).expect("output");
        assert!(
            text.contains("\"quaternion_wxyz\"") && text.contains("\"kind\": \"motion\""),
            "{text}"
        );
        let _ = (fs::remove_file(&input), fs::remove_file(&output));
    }

    #[test]
    fn degenerate_and_malformed_inputs_fail_with_the_reason() {
        let x = Isometry3::translation(50.0, 0.0, 100.0);
        let input = temp("tsai-two.json");
        let file = TsaiInput {
            pairs: pairs(&x, 2),
            params: Default::default(),
        };
        fs::write(&input, serde_json::to_string(&file).expect("json")).expect("write input");
        let args = HandEyeArgs {
            method: MethodArg::Tsai,
            input: input.clone(),
            output: None,
        };
        let err = format!("{:#}", hand_eye(&args).expect_err("refused"));
        assert!(
            err.contains("refused") && err.contains("at least 3"),
            "{err}"
        );

        fs::write(&input, r#"{"pairs": [], "parameters": {}}"#).expect("write input");
        let err = format!("{:#}", hand_eye(&args).expect_err("refused"));
        assert!(
            err.contains("parsing") && err.contains("unknown field"),
            "{err}"
        );

        let sphere = HandEyeArgs {
            method: MethodArg::Sphere,
            input: input.clone(),
            output: None,
        };
        let err = format!("{:#}", hand_eye(&sphere).expect_err("refused"));
        assert!(err.contains("sphere-scan input"), "{err}");
        let _ = fs::remove_file(&input);
        let missing = HandEyeArgs {
            method: MethodArg::Tsai,
            input: temp("absent.json"),
            output: None,
        };
        assert!(format!("{:#}", hand_eye(&missing).expect_err("refused")).contains("reading"));
    }
}
