//! Tests of the window generator: labels agree with the clouds, for every preset and for
//! the new shapes, tilts and nuisances.

use std::collections::HashSet;

use super::*;

fn windows(params: &DatasetParams) -> Vec<Window> {
    let scanner = params.check().expect("params");
    (0..params.n)
        .map(|i| generate_window(params, &scanner, i).expect("window"))
        .collect()
}

/// Checks what every window must satisfy, whatever its ranges.
fn check_window(i: usize, w: &Window, ranges: &Ranges) {
    let l = &w.label;
    assert_eq!(
        DefectClass::from_label(l.label).map(DefectClass::name),
        Some(l.class.as_str())
    );
    assert_eq!(l.points, w.cloud.len());
    assert!(
        l.points <= ranges.max_points,
        "window {i}: {} points",
        l.points
    );
    let half = l.layer_thickness / 2.0;
    assert!(
        l.nuisances.texture_bound <= ranges.texture_fraction[1] * half + 1e-12,
        "window {i}: texture {}",
        l.nuisances.texture_bound
    );
    assert!(
        l.nuisance_tags
            .iter()
            .all(|t| NUISANCE_TAGS.contains(&t.as_str()))
    );
    if l.label == 0 {
        assert!(l.defects.is_empty());
        assert_eq!(l.defect_shape, "none");
    }
    for d in &l.defects {
        assert_eq!(
            d.class, l.class,
            "window {i}: a {} region in a {} window",
            d.class, l.class
        );
        assert_eq!(d.truth.kind.name(), l.defect_shape, "window {i}");
        assert!(
            d.truth.peak_deviation.abs()
                >= ranges.peak_layers[0].min(ranges.ripple_layers[0]) * 2.0 * half * (1.0 - 1e-9),
            "window {i}: peak {}",
            d.truth.peak_deviation
        );
        assert!(d.truth.peak_deviation.abs() > half, "window {i}");
        assert_eq!(d.visible_points, d.visible_above + d.visible_below);
        assert!(d.visible_points >= ranges.min_visible_points);
        match d.class.as_str() {
            "bulge" => assert_eq!(d.visible_below, 0, "window {i}"),
            "dent" => assert_eq!(d.visible_above, 0, "window {i}"),
            _ => assert!(
                2 * d.visible_above >= ranges.min_visible_points
                    && 2 * d.visible_below >= ranges.min_visible_points,
                "window {i}: {} above, {} below",
                d.visible_above,
                d.visible_below
            ),
        }
    }
    // The substrate is in view too.
    let plane = l.reference_plane.expect("a plane");
    let substrate = w
        .cloud
        .points
        .iter()
        .filter(|p| {
            let d = plane[0] * f64::from(p.x)
                + plane[1] * f64::from(p.y)
                + plane[2] * f64::from(p.z)
                + plane[3];
            (d + l.top_z).abs() < 0.1
        })
        .count();
    assert!(substrate > 100, "window {i}: no substrate");
}

#[test]
fn every_kind_appears_with_its_label_and_labels_are_unambiguous() {
    let params = DatasetParams::new(12, 42);
    let ranges = params.resolved_ranges();
    let mut kinds = HashSet::new();
    for (i, w) in windows(&params).iter().enumerate() {
        check_window(i, w, &ranges);
        let l = &w.label;
        assert!((0.2..=0.3).contains(&l.layer_thickness));
        assert!(
            (50_000..=200_000).contains(&l.points),
            "window {i}: {} points",
            l.points
        );
        let half = l.layer_thickness / 2.0;
        assert!(l.nuisances.texture_bound <= 0.5 * half + 1e-12);
        assert_eq!(l.reference_plane, Some([0.0, 0.0, 1.0, -l.top_z]));
        for d in &l.defects {
            kinds.insert(d.truth.kind);
            assert!(
                d.truth.peak_deviation.abs() >= 2.9 * half,
                "window {i}: peak {}",
                d.truth.peak_deviation
            );
            // The cloud really shows it: points near the peak, at the peak's height.
            let near = w
                .cloud
                .points
                .iter()
                .filter(|p| {
                    (f64::from(p.x) - d.truth.peak.x).hypot(f64::from(p.y) - d.truth.peak.y) < 0.5
                        && (f64::from(p.z) - d.truth.peak.z).abs() < 0.1
                })
                .count();
            assert!(
                near > 5,
                "window {i}: {near} points at the {:?} peak",
                d.truth.kind
            );
        }
    }
    let expected: HashSet<DefectKind> = ranges
        .bulge_kinds
        .iter()
        .chain(&ranges.dent_kinds)
        .chain(&ranges.wavy_kinds)
        .copied()
        .collect();
    assert_eq!(kinds, expected, "kinds seen: {kinds:?}");
}

#[test]
fn wide_windows_keep_the_labels_unambiguous() {
    let params = DatasetParams::new(8, 7).wide(true);
    let ranges = params.resolved_ranges();
    for (i, w) in windows(&params).iter().enumerate() {
        check_window(i, w, &ranges);
        let l = &w.label;
        let half = l.layer_thickness / 2.0;
        assert!(l.nuisances.texture_bound <= 0.65 * half + 1e-12);
        assert!(
            l.defects
                .iter()
                .all(|d| d.truth.peak_deviation.abs() >= 2.39 * half)
        );
    }
}

#[test]
fn broad_windows_hold_every_kind_and_keep_the_labels_unambiguous() {
    let params = DatasetParams::new(24, 5).ranges(RangesChoice::Preset(Preset::Broad));
    let ranges = params.resolved_ranges();
    let mut kinds = HashSet::new();
    let mut tags = HashSet::new();
    for (i, w) in windows(&params).iter().enumerate() {
        check_window(i, w, &ranges);
        let l = &w.label;
        kinds.extend(l.defects.iter().map(|d| d.truth.kind));
        tags.extend(l.nuisance_tags.iter().cloned());
        let height = f64::from(l.layers) * l.layer_thickness;
        assert!(
            (3.0 - l.layer_thickness..=20.0 + l.layer_thickness).contains(&height),
            "window {i}: {height} mm high"
        );
        let spacing = l.scan.profile_spacing;
        assert!(
            (0.02 - 1e-9..=0.2 + 1e-9).contains(&spacing),
            "window {i}: {spacing}"
        );
    }
    assert_eq!(kinds.len(), DefectKind::ALL.len(), "kinds seen: {kinds:?}");
    assert!(tags.len() >= 10, "tags seen: {tags:?}");
}

#[test]
fn windows_are_deterministic_per_seed_and_index() {
    let params = DatasetParams::new(2, 9).ranges(RangesChoice::Preset(Preset::Broad));
    let scanner = params.check().expect("params");
    let a = generate_window(&params, &scanner, 1).expect("window");
    let b = generate_window(&params, &scanner, 1).expect("window");
    assert_eq!(a, b);
    let c = generate_window(&params, &scanner, 0).expect("window");
    assert_ne!(a.cloud, c.cloud);
}

/// Ranges that give only wavy windows of mixed pairs (and none windows in between).
fn only(kind: DefectKind) -> Ranges {
    let mut r = Ranges::broad();
    match kind.class() {
        DefectClass::Bulge => r.bulge_kinds = vec![kind],
        DefectClass::Dent => r.dent_kinds = vec![kind],
        _ => r.wavy_kinds = vec![kind],
    }
    r
}

#[test]
fn a_mixed_pair_makes_a_wavy_window_with_both_signs() {
    let params =
        DatasetParams::new(8, 21).ranges(RangesChoice::Custom(Box::new(only(DefectKind::Mixed))));
    let ranges = params.resolved_ranges();
    let scanner = params.check().expect("params");
    for i in [3, 7] {
        let w = generate_window(&params, &scanner, i).expect("window");
        check_window(i, &w, &ranges);
        let l = &w.label;
        assert_eq!((l.label, l.class.as_str()), (3, "wavy"));
        assert_eq!(l.defect_shape, "mixed");
        let [d] = l.defects.as_slice() else {
            panic!("window {i}: {} regions", l.defects.len())
        };
        assert_eq!(d.truth.kind, DefectKind::Mixed);
        assert!(d.truth.max_deviation > l.layer_thickness / 2.0);
        assert!(d.truth.min_deviation < -l.layer_thickness / 2.0);
        assert!(d.visible_above >= 50 && d.visible_below >= 50);
        // The scene's config holds it as one defect.
        assert!(matches!(
            w.scene.defects.as_slice(),
            [crate::config::DefectConfig::Mixed { .. }]
        ));
    }
}

#[test]
fn flat_blobs_and_pits_fit_thin_walls_and_rings() {
    // Walls 2–4 mm wide and rings with 2–4 mm walls only.
    for (kind, index) in [(DefectKind::FlatBlob, 1), (DefectKind::Pit, 2)] {
        let ranges = Ranges {
            shape_weights: [0.0, 1.0, 0.0, 1.0],
            wall_width: [2.0, 4.0],
            ring_wall: [2.0, 4.0],
            ..only(kind)
        };
        let params =
            DatasetParams::new(12, 3).ranges(RangesChoice::Custom(Box::new(ranges.clone())));
        let scanner = params.check().expect("params");
        let mut parts = HashSet::new();
        for round in 0..3 {
            let i = index + 4 * round;
            let w = generate_window(&params, &scanner, i).expect("window");
            check_window(i, &w, &ranges);
            let l = &w.label;
            parts.insert(l.part.clone());
            let wall = match l.part.as_str() {
                "ring" => l.geometry.length / 2.0 - l.geometry.inner_radius,
                _ => l.geometry.width,
            };
            assert!(wall <= 4.0 + 1e-9);
            for d in &l.defects {
                assert_eq!(d.truth.kind, kind);
                assert!(
                    d.truth.width < wall,
                    "window {i}: {} on {wall}",
                    d.truth.width
                );
            }
        }
        assert!(!parts.is_empty());
    }
}

#[test]
fn a_tilted_window_keeps_its_plane_and_truth_consistent() {
    let ranges = Ranges {
        tilt_deg: [2.5, 3.0],
        shape_weights: [1.0, 0.0, 0.0, 0.0],
        block_length: [30.0, 40.0],
        block_width: [25.0, 30.0],
        outlier_fraction: [0.0, 0.0],
        streaks: [0, 0],
        mixed_pixel_chance: 0.0,
        ..only(DefectKind::Blob)
    };
    let params = DatasetParams::new(2, 11).ranges(RangesChoice::Custom(Box::new(ranges.clone())));
    let scanner = params.check().expect("params");
    for i in [0, 1] {
        let w = generate_window(&params, &scanner, i).expect("window");
        check_window(i, &w, &ranges);
        let l = &w.label;
        let n = &l.nuisances;
        let tilt = n.tilt_about_x_deg.hypot(n.tilt_about_y_deg);
        assert!((2.5..=3.0 + 1e-9).contains(&tilt), "tilt {tilt}");
        assert!(l.nuisance_tags.contains(&"tilt".to_owned()));
        let [a, b, c, d] = l.reference_plane.expect("plane");
        // Its normal leans by the tilt (small angles add nearly in quadrature).
        let lean = c.acos().to_degrees();
        assert!((lean - tilt).abs() < 0.01, "lean {lean}, tilt {tilt}");
        // It passes through the top's centre at top_z.
        let g = &l.geometry;
        assert!((a * g.centre.x + b * g.centre.y + c * l.top_z + d).abs() < 1e-9);
        let above = |p: &Point3<f64>| a * p.x + b * p.y + c * p.z + d;
        // The top's interior lies on the plane: far below and above the threshold, untilted
        // heights would be off by tan(tilt) x distance, up to a millimetre.
        let scene = Scene::new(&w.scene).expect("scene");
        let bound = n.texture_bound + 6.0 * n.noise_sigma + 1e-3;
        let margin = n.rolloff_width + 0.5;
        let mut on_top = 0;
        for p in &w.cloud.points {
            let p = Point3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z));
            let q = scene.to_scene_frame(&p);
            let (u, v) = g.to_part(&Point2::new(q.x, q.y));
            if g.footprint().inward_distance(u, v) > margin
                && scene.defect_deviation(&Point2::new(q.x, q.y)) == 0.0
                && (q.z - g.top_z).abs() < 1.0
            {
                on_top += 1;
                assert!(
                    above(&p).abs() < bound,
                    "window {i}: {} off the plane at {p}",
                    above(&p)
                );
            }
        }
        assert!(on_top > 10_000, "{on_top} points on the top");
        // The truth peak is the blob's height above the plane, on the surface.
        for r in &l.defects {
            let h = above(&r.truth.peak);
            assert!(
                (h - r.truth.peak_deviation).abs() <= n.texture_bound + 1e-9,
                "peak {h} vs {}",
                r.truth.peak_deviation
            );
            let near = w
                .cloud
                .points
                .iter()
                .filter(|p| {
                    let p = Point3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z));
                    (p - r.truth.peak).norm() < 0.3
                })
                .count();
            assert!(near > 3, "window {i}: {near} points at the peak");
        }
    }
}

#[test]
fn older_labels_still_parse() {
    let params = DatasetParams::new(2, 1).ranges(RangesChoice::Preset(Preset::Broad));
    let scanner = params.check().expect("params");
    let label = generate_window(&params, &scanner, 1).expect("window").label;
    let mut value = serde_json::to_value(&label).expect("json");
    let object = value.as_object_mut().expect("object");
    for key in ["reference_plane", "defect_shape", "nuisance_tags"] {
        object.remove(key);
    }
    for (table, keys) in [
        (
            "scan",
            &[
                "path",
                "profile_spacing",
                "across",
                "flipped",
                "reverse",
                "yaw_rate_deg_s",
                "arc_radius",
                "dropped_profiles",
            ][..],
        ),
        (
            "nuisances",
            &[
                "tilt_about_x_deg",
                "tilt_about_y_deg",
                "mixed_pixels",
                "dropout_probability",
                "dropout_length",
            ][..],
        ),
        ("geometry", &["corner_radius", "inner_radius"][..]),
    ] {
        let t = object
            .get_mut(table)
            .and_then(|t| t.as_object_mut())
            .expect("table");
        for key in keys {
            t.remove(*key);
        }
    }
    for d in object
        .get_mut("defects")
        .and_then(|d| d.as_array_mut())
        .expect("defects")
    {
        let d = d.as_object_mut().expect("region");
        d.remove("visible_above");
        d.remove("visible_below");
    }
    let old: WindowLabel = serde_json::from_value(value).expect("an old label parses");
    assert_eq!(old.file, label.file);
    assert!(old.nuisance_tags.is_empty() && old.reference_plane.is_none());
}

#[test]
fn bad_params_are_refused() {
    assert!(DatasetParams::new(0, 1).check().is_err());
    assert!(
        DatasetParams {
            points_per_profile: 100,
            ..DatasetParams::new(1, 1)
        }
        .check()
        .is_err()
    );
    assert!(
        DatasetParams {
            profile_rate: 0.0,
            ..DatasetParams::new(1, 1)
        }
        .check()
        .is_err()
    );
    let bad = Ranges {
        wavy_kinds: vec![DefectKind::Pit],
        ..Ranges::broad()
    };
    assert!(
        DatasetParams::new(1, 1)
            .ranges(RangesChoice::Custom(Box::new(bad)))
            .check()
            .is_err()
    );
}
