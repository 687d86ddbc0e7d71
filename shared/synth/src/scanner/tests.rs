//! Tests of the ray caster against brute-force marching of the scene's height field.

use nalgebra::{Point2, Translation3, UnitQuaternion};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::config::{
    DefectConfig, NuisanceConfig, PartConfig, PartShape, SceneConfig, TiltConfig, TopConfig,
};
use crate::path::{RasterParams, RasterPath, sensor_mount};

fn quiet() -> NuisanceConfig {
    NuisanceConfig {
        outlier_fraction: 0.0,
        streaks: 0,
        ..NuisanceConfig::default()
    }
}

/// A sensor looking straight down from `height` above `(x, y)`, turned by `yaw` about the
/// vertical and then tilted by `tilt` about the horizontal axis at angle `tilt_axis`.
fn looking_down(
    x: f64,
    y: f64,
    height: f64,
    yaw: f64,
    tilt: f64,
    tilt_axis: f64,
) -> Isometry3<f64> {
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
    let axis = nalgebra::Unit::new_normalize(Vector3::new(tilt_axis.cos(), tilt_axis.sin(), 0.0));
    let tilt = UnitQuaternion::from_axis_angle(&axis, tilt);
    Isometry3::from_parts(Translation3::new(x, y, height), tilt * yaw * down)
}

#[test]
fn a_flat_plate_at_a_known_pose_is_measured_at_its_height() {
    let scanner = LineScannerParams::default().check().expect("scanner");
    let sigma = scanner.params().noise_sigma;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    // The bare plate (z = 0), and the top of a wide block with its texture off (z = 12).
    let plate = Scene::new(&SceneConfig {
        nuisances: quiet(),
        ..SceneConfig::default()
    })
    .expect("plate");
    let block = Scene::new(&SceneConfig {
        part: Some(PartConfig {
            length: Some(90.0),
            width: Some(90.0),
            layers: 48,
            ..PartConfig::default()
        }),
        top: TopConfig {
            scallop_height: 0.0,
            roughness: 0.0,
            rolloff_width: 0.0,
            ..TopConfig::default()
        },
        nuisances: quiet(),
        ..SceneConfig::default()
    })
    .expect("block");
    for (scene, height) in [(&plate, 0.0), (&block, 12.0)] {
        let pose = looking_down(5.0, -3.0, height + 95.0, 0.5, 10f64.to_radians(), 0.3);
        let profile = scanner.scan(scene, &pose, &mut rng);
        assert_eq!(profile.points.len(), 1280);
        assert_eq!(
            profile.valid(),
            1280,
            "a flat surface in range is seen everywhere"
        );
        let zs: Vec<f64> = profile.transformed(&pose).map(|p| p.z).collect();
        let mean = zs.iter().sum::<f64>() / zs.len() as f64;
        let worst = zs.iter().map(|z| (z - height).abs()).fold(0.0, f64::max);
        // Noise is along the ray, at most 10° + 9° off vertical: its z part is a little less.
        assert!(worst < 5.0 * sigma, "worst {worst}");
        assert!(
            (mean - height).abs() < 4.0 * sigma / (zs.len() as f64).sqrt(),
            "mean {mean}"
        );
        let spread = (zs.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / zs.len() as f64).sqrt();
        assert!(
            spread > 0.8 * sigma && spread < 1.1 * sigma,
            "spread {spread}"
        );
    }
}

#[test]
fn points_and_field_follow_the_sensor() {
    let scanner = LineScannerParams::default().check().expect("scanner");
    assert_eq!(scanner.points(), 1280);
    assert!(
        (scanner.width_at(70.0) - 42.0).abs() < 1e-9
            && (scanner.width_at(120.0) - 58.0).abs() < 1e-9
    );
    for p in [160, 320, 640, 1280] {
        assert_eq!(
            LineScannerParams::default()
                .points(p)
                .check()
                .expect("valid")
                .points(),
            p as usize
        );
    }
    for bad in [
        LineScannerParams::default().points(100),
        LineScannerParams::default().points(1440),
        LineScannerParams::default().noise_sigma(f64::NAN),
        LineScannerParams {
            width_far: 40.0,
            ..LineScannerParams::default()
        },
        LineScannerParams {
            z_far: 60.0,
            ..LineScannerParams::default()
        },
        LineScannerParams {
            camera_baseline: 0.0,
            ..LineScannerParams::default()
        },
    ] {
        assert!(bad.check().is_err(), "{bad:?}");
    }
}

#[test]
fn scan_is_deterministic_and_scan_into_reuses_the_buffer() {
    let scene = Scene::new(&SceneConfig {
        part: Some(PartConfig::default()),
        ..SceneConfig::default()
    })
    .expect("scene");
    let scanner = LineScannerParams::default().check().expect("scanner");
    let pose = looking_down(0.0, 0.0, 105.0, 0.2, 0.05, 1.0);
    let a = scanner.scan(&scene, &pose, &mut ChaCha8Rng::seed_from_u64(9));
    let mut b = Profile {
        points: vec![None; 3],
    };
    scanner.scan_into(&scene, &pose, &mut ChaCha8Rng::seed_from_u64(9), &mut b);
    assert_eq!(a, b);
    let c = scanner.scan(&scene, &pose, &mut ChaCha8Rng::seed_from_u64(10));
    assert_ne!(a, c, "noise comes from the rng");
}

#[test]
fn a_bad_pose_gives_no_points_and_no_panic() {
    let scene = Scene::new(&SceneConfig {
        part: Some(PartConfig::default()),
        ..SceneConfig::default()
    })
    .expect("scene");
    let scanner = LineScannerParams::default().check().expect("scanner");
    let nan = Isometry3::from_parts(
        Translation3::new(f64::NAN, 0.0, 100.0),
        UnitQuaternion::identity(),
    );
    assert_eq!(
        scanner
            .scan(&scene, &nan, &mut ChaCha8Rng::seed_from_u64(0))
            .valid(),
        0
    );
    // Looking up at the sky.
    let up = Isometry3::translation(0.0, 0.0, 20.0);
    assert_eq!(
        scanner
            .scan(&scene, &up, &mut ChaCha8Rng::seed_from_u64(0))
            .valid(),
        0
    );
}

#[test]
fn the_camera_is_shadowed_beside_a_tall_part_on_its_own_side_only() {
    // A 10 mm block; the line 2 mm past either end of it. The default mount puts the camera
    // 40 mm towards -u of the line, so past the +u end the block hides the plate behind it.
    let scene = Scene::new(&SceneConfig {
        part: Some(PartConfig::default()),
        nuisances: quiet(),
        ..SceneConfig::default()
    })
    .expect("scene");
    let g = *scene.part().expect("part");
    let scanner = LineScannerParams::default()
        .noise_sigma(0.0)
        .check()
        .expect("scanner");
    let path = RasterPath::over_top(&g, &RasterParams::default()).expect("path");
    let mount = sensor_mount(0.0, 95.0 - 10.0);
    let tool = path.pose_at(0.0);
    let at = |u: f64| {
        let p = g.to_workpiece(u, 0.0);
        Isometry3::from_parts(
            Translation3::new(p.x, p.y, tool.translation.z),
            tool.rotation,
        ) * mount
    };
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let past_plus = scanner.scan(&scene, &at(22.0), &mut rng);
    let past_minus = scanner.scan(&scene, &at(-22.0), &mut rng);
    assert_eq!(
        past_minus.valid(),
        1280,
        "nothing stands between the plate and the camera"
    );
    let missing = 1280 - past_plus.valid();
    // The block is 25 of the ~52 mm of line at depth 105 wide: about half the points.
    assert!((500..=700).contains(&missing), "{missing} shadowed");
}

/// Brute force: the first ray sample inside the material, refined by bisection, and a
/// sampled camera segment.
fn oracle(scanner: &LineScanner, scene: &Scene, pose: &Isometry3<f64>, i: usize) -> Option<f64> {
    let s = scanner.slopes[i];
    let apex = pose * Point3::new(0.0, 0.0, scanner.z_apex);
    let d = pose.rotation * Vector3::new(s, 0.0, 1.0);
    let floor = -scene.substrate.thickness;
    let inside = |p: Point3<f64>| {
        scene
            .surface_height(&Point2::new(p.x, p.y))
            .is_some_and(|h| p.z <= h && p.z >= floor)
    };
    let (lo, hi) = (scanner.mu_near, scanner.mu_far);
    if inside(apex + lo * d) {
        return None;
    }
    let ceiling = scene
        .part
        .as_ref()
        .map_or(0.0, |p| p.geometry.top_z + p.dev_max)
        + 0.01;
    let step = 0.004 / d.norm();
    let mut m = lo;
    let hit = loop {
        let next = m + step;
        if next > hi {
            break None;
        }
        let z = (apex + next * d).z;
        if z <= ceiling && z >= floor - 0.01 && inside(apex + next * d) {
            let (mut a, mut b) = (m, next);
            for _ in 0..50 {
                let mid = 0.5 * (a + b);
                if inside(apex + mid * d) {
                    b = mid
                } else {
                    a = mid
                }
            }
            break Some(b);
        }
        m = next;
    }?;
    let p = apex + hit * d;
    let seg = pose * scanner.camera - p;
    let ds = 0.004 / seg.norm();
    let mut t = ds;
    while t <= 1.0 && (p + t * seg).z <= ceiling {
        let q = p + t * seg;
        if scene
            .surface_height(&Point2::new(q.x, q.y))
            .is_some_and(|h| q.z < h - 1e-7 && q.z >= floor)
        {
            return None;
        }
        t += ds;
    }
    Some(hit + scanner.z_apex)
}

#[test]
fn rays_agree_with_brute_force_marching() {
    let config = SceneConfig {
        seed: 5,
        part: Some(PartConfig {
            yaw_deg: 25.0,
            center_x: 4.0,
            center_y: -2.0,
            ..PartConfig::default()
        }),
        top: TopConfig {
            roughness: 0.02,
            ..TopConfig::default()
        },
        nuisances: quiet(),
        defects: vec![
            DefectConfig::Blob {
                u: -10.0,
                v: 4.0,
                length: 5.0,
                width: 4.0,
                angle_deg: 30.0,
                height: 0.9,
            },
            DefectConfig::Trench {
                u: 8.0,
                v: -6.25,
                length: 12.0,
                width: 2.5,
                depth: 0.6,
                arc: false,
            },
            DefectConfig::CollapsedEdge {
                angle_deg: 95.0,
                length: 10.0,
                width: 3.0,
                depth: 0.6,
                inner: false,
            },
            DefectConfig::Ripple {
                u: 10.0,
                v: 4.0,
                length: 14.0,
                width: 7.0,
                wavelength: 6.0,
                amplitude: 0.4,
                phase_deg: 0.0,
                angle_deg: 0.0,
                arc: false,
            },
            DefectConfig::Pit {
                u: -12.0,
                v: -5.0,
                length: 4.0,
                width: 3.0,
                angle_deg: 0.0,
                depth: 0.6,
            },
        ],
        ..SceneConfig::default()
    };
    agree_with_brute_force(&config, 77, 4.0, -2.0);
}

/// Casts 24 profiles from random poses over the part centred near `(x, y)` and checks a
/// tenth of their rays against [`oracle`]; every outcome (seen, shadowed, missed, marched)
/// must occur.
fn agree_with_brute_force(config: &SceneConfig, seed: u64, x: f64, y: f64) {
    let scene = Scene::new(config).expect("scene");
    let part = scene.part.as_ref().expect("part");
    let top = part.geometry.top_z;
    let scanner = LineScannerParams::default()
        .points(640)
        .noise_sigma(0.0)
        .check()
        .expect("scanner");
    let to_scene = scene.tilt.map_or_else(Isometry3::identity, |t| t.to_scene);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut rays, mut seen, mut shadowed, mut missed, mut marched) = (0, 0, 0, 0, 0);
    for k in 0..24 {
        // Most poses as a robot scans; the last few tilted far enough to need the march.
        let max_tilt: f64 = if k < 20 { 25.0 } else { 55.0 };
        let pose = looking_down(
            x + rng.gen_range(-28.0..28.0),
            y + rng.gen_range(-28.0..28.0),
            top + 95.0 + rng.gen_range(-15.0..15.0),
            rng.gen_range(0.0..std::f64::consts::TAU),
            rng.gen_range(0.0..max_tilt).to_radians(),
            rng.gen_range(0.0..std::f64::consts::TAU),
        );
        let profile = scanner.scan(&scene, &pose, &mut rng);
        // The oracle works in the scene frame; depths along a ray are the same in both.
        let in_scene = to_scene * pose;
        for i in (0..640).step_by(8) {
            rays += 1;
            let d = in_scene.rotation * Vector3::new(scanner.slopes[i], 0.0, 1.0);
            if part.slope * (d.x * d.x + d.y * d.y).sqrt() >= -d.z * CONTRACTION_LIMIT {
                marched += 1;
            }
            let expected = oracle(&scanner, &scene, &in_scene, i);
            let got = profile.points[i].map(|(_, z)| z);
            match (expected, got) {
                (Some(e), Some(g)) => {
                    assert!(
                        (e - g).abs() < 2e-4,
                        "pose {k} ray {i}: depth {g}, brute force {e}"
                    );
                    seen += 1;
                }
                (None, None) => {
                    // Tell shadows from misses for the coverage counts below.
                    if scanner
                        .cast(&scene, &scanner.frame(&scene, &pose), scanner.slopes[i])
                        .is_some()
                    {
                        shadowed += 1;
                    } else {
                        missed += 1;
                    }
                }
                _ => panic!("pose {k} ray {i}: caster {got:?}, brute force {expected:?}"),
            }
        }
    }
    eprintln!("{rays} rays: {seen} seen, {shadowed} shadowed, {missed} missed, {marched} marched");
    assert!(
        seen > rays / 2 && shadowed > 10 && missed > 10 && marched > 10,
        "{rays} rays: {seen} seen, {shadowed} shadowed, {missed} missed, {marched} marched"
    );
}

#[test]
fn rays_agree_with_brute_force_on_rings_rounded_blocks_and_tilted_scenes() {
    let ring = SceneConfig {
        seed: 6,
        part: Some(PartConfig {
            shape: PartShape::Ring,
            radius: Some(16.0),
            inner_radius: Some(11.0),
            yaw_deg: 10.0,
            center_x: -3.0,
            center_y: 2.0,
            ..PartConfig::default()
        }),
        top: TopConfig {
            roughness: 0.02,
            ..TopConfig::default()
        },
        nuisances: quiet(),
        defects: vec![
            DefectConfig::Ridge {
                u: 0.0,
                v: 13.5,
                length: 12.0,
                width: 2.5,
                height: 0.6,
                arc: true,
            },
            DefectConfig::Pit {
                u: 0.0,
                v: -13.5,
                length: 4.0,
                width: 2.5,
                angle_deg: 0.0,
                depth: 0.5,
            },
            DefectConfig::CollapsedEdge {
                angle_deg: 200.0,
                length: 8.0,
                width: 2.0,
                depth: 0.5,
                inner: true,
            },
        ],
        ..SceneConfig::default()
    };
    agree_with_brute_force(&ring, 78, -3.0, 2.0);
    let rounded = SceneConfig {
        seed: 7,
        part: Some(PartConfig {
            length: Some(36.0),
            width: Some(22.0),
            corner_radius: Some(8.0),
            yaw_deg: -35.0,
            ..PartConfig::default()
        }),
        nuisances: quiet(),
        defects: vec![
            DefectConfig::FlatBlob {
                u: 5.0,
                v: 2.0,
                length: 8.0,
                width: 6.0,
                angle_deg: 20.0,
                height: 0.5,
                flank: 0.4,
            },
            DefectConfig::Mixed {
                u: -8.0,
                v: -3.0,
                angle_deg: 60.0,
                separation: 6.0,
                bulge_length: 4.0,
                bulge_width: 3.0,
                height: 0.4,
                dent_length: 5.0,
                dent_width: 3.0,
                dent_angle_deg: 90.0,
                depth: 0.4,
            },
        ],
        ..SceneConfig::default()
    };
    agree_with_brute_force(&rounded, 79, 0.0, 0.0);
    let tilted = SceneConfig {
        tilt: TiltConfig {
            about_x_deg: 2.0,
            about_y_deg: -2.5,
        },
        ..rounded
    };
    agree_with_brute_force(&tilted, 80, 0.0, 0.0);
}

#[test]
fn mixed_pixels_fill_step_edges_and_dropouts_cut_runs() {
    // A 10 mm block scanned square across its +v edge: the line crosses from the top to the
    // plate. Mixed pixels put points at heights between the two, next to the edge only.
    let scene_with = |nuisances: NuisanceConfig| {
        Scene::new(&SceneConfig {
            part: Some(PartConfig::default()),
            nuisances,
            ..SceneConfig::default()
        })
        .expect("scene")
    };
    let scanner = LineScannerParams::default()
        .noise_sigma(0.0)
        .check()
        .expect("scanner");
    // Looking straight down at (0, 12.5): half the line on the top, half on the plate.
    let pose = looking_down(
        0.0,
        12.5,
        10.0 + 95.0,
        std::f64::consts::FRAC_PI_2,
        0.0,
        0.0,
    );
    let between = |scene: &Scene, seed: u64| {
        let p = scanner.scan(scene, &pose, &mut ChaCha8Rng::seed_from_u64(seed));
        let mid: Vec<Point3<f64>> = p
            .transformed(&pose)
            .filter(|q| q.z > 0.5 && q.z < 9.0)
            .collect();
        (p, mid)
    };
    let (clean, mid) = between(&scene_with(quiet()), 1);
    assert!(mid.is_empty(), "no point between top and plate: {mid:?}");
    let mixed = scene_with(NuisanceConfig {
        mixed_pixels: 1.0,
        ..quiet()
    });
    let mut seen = 0;
    for seed in 0..20 {
        let (p, mid) = between(&mixed, seed);
        assert_eq!(
            p.valid(),
            clean.valid(),
            "mixing moves points, it drops none"
        );
        // At most the two points beside the edge, and at the edge.
        assert!(mid.len() <= 2, "{mid:?}");
        for q in &mid {
            assert!((q.y - 12.5).abs() < 0.2, "{q}");
        }
        seen += mid.len();
    }
    assert!(seen >= 20, "{seen} mixed pixels in 20 profiles");

    let dropping = scene_with(NuisanceConfig {
        dropout_probability: 1.0,
        dropout_length: 50,
        ..quiet()
    });
    for seed in 0..20 {
        let p = scanner.scan(&dropping, &pose, &mut ChaCha8Rng::seed_from_u64(seed));
        let missing = clean.valid() - p.valid();
        assert!((1..=50).contains(&missing), "{missing} missing");
        // One run.
        let runs = p
            .points
            .windows(2)
            .filter(|w| w[0].is_some() && w[1].is_none())
            .count();
        assert!(runs <= 2, "{runs} runs");
    }
}
