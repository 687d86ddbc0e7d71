//! The emulated sensor head: ray-casts one profile from the TCP pose of its acquisition
//! instant and encodes it as the scanCONTROL's buffer, counter and timestamps included.
//! Synchronous and free of I/O; the server paces it.

use std::sync::Arc;

use layerguard_geometry::Isometry3;
use layerguard_scancontrol::codec::{EncodeError, encode_into};
use layerguard_scancontrol::trailer::CycleTime;
use layerguard_scancontrol::{BufferLayout, RawRecord, Trailer};
use layerguard_synth::{LineScanner, LineScannerParams, Profile, Scene};
use rand::SeedableRng;
use rand::rngs::SmallRng;

use crate::EmulatorError;

/// The sensor's own clock: it counts from power-up (a host instant), optionally at a
/// slightly wrong rate, and wraps every 128 s in the trailer, as the real one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorClock {
    /// Host time of power-up, ns since the UNIX epoch.
    pub power_up_host_ns: u64,
    /// Rate error of the sensor clock, ppm (positive runs fast).
    pub drift_ppm: f64,
}

impl SensorClock {
    /// The sensor clock's reading (ns since power-up) at host time `host_ns`.
    pub fn sensor_ns(&self, host_ns: u64) -> u64 {
        let since = host_ns.saturating_sub(self.power_up_host_ns);
        (since as f64 * (1.0 + self.drift_ppm * 1e-6)) as u64
    }
}

// Record fields the pipeline does not use, set to what a matte metal surface gives.
const WIDTH_PX: u16 = 5;
const INTENSITY: u16 = 600;
const THRESHOLD: u16 = 128;

/// One emulated scanCONTROL head over a scene.
pub struct EmulatedSensor {
    scene: Arc<Scene>,
    params: LineScannerParams,
    scanner: LineScanner,
    layout: BufferLayout,
    mount: Isometry3<f64>,
    clock: SensorClock,
    exposure_ns: u64,
    counter: u32,
    rng: SmallRng,
    profile: Profile,
    records: Vec<RawRecord>,
}

impl EmulatedSensor {
    /// A head with the scene's scanner parameters, at the layout's points per profile.
    pub fn new(
        scene: Arc<Scene>,
        params: LineScannerParams,
        layout: BufferLayout,
        mount: Isometry3<f64>,
        clock: SensorClock,
        exposure_ns: u64,
        seed: u64,
    ) -> Result<Self, EmulatorError> {
        let scanner = params.clone().points(u32::from(layout.points())).check()?;
        Ok(EmulatedSensor {
            scene,
            params,
            scanner,
            layout,
            mount,
            clock,
            exposure_ns,
            counter: 0,
            rng: SmallRng::seed_from_u64(seed),
            profile: Profile::default(),
            records: Vec::with_capacity(usize::from(layout.points())),
        })
    }

    /// The buffer layout the head encodes.
    pub fn layout(&self) -> &BufferLayout {
        &self.layout
    }

    /// Changes points per profile (the layout's configuration kind is kept).
    pub fn set_layout(&mut self, layout: BufferLayout) -> Result<(), EmulatorError> {
        self.scanner = self
            .params
            .clone()
            .points(u32::from(layout.points()))
            .check()?;
        self.layout = layout;
        Ok(())
    }

    /// Profiles acquired so far (the next trailer's counter, before the 2^24 wrap).
    pub fn acquired(&self) -> u32 {
        self.counter
    }

    /// Acquires the profile whose exposure is centred on host time `t_ns`, with the TCP
    /// at `tcp_in_workpiece` (`T_T^W`), and appends the sensor's buffer bytes to `out`.
    /// Fails only if the scanner's points and the layout disagree, which
    /// [`EmulatedSensor::set_layout`] prevents.
    pub fn acquire(
        &mut self,
        t_ns: u64,
        tcp_in_workpiece: &Isometry3<f64>,
        out: &mut Vec<u8>,
    ) -> Result<(), EncodeError> {
        let sensor_pose = tcp_in_workpiece * self.mount;
        self.scanner
            .scan_into(&self.scene, &sensor_pose, &mut self.rng, &mut self.profile);
        let layout = &self.layout;
        self.records.clear();
        self.records.extend(self.profile.points.iter().map(|p| {
            p.and_then(|(x, z)| RawRecord::from_mm(layout, x, z))
                .map_or(RawRecord::EMPTY, |r| RawRecord {
                    width: WIDTH_PX,
                    intensity: INTENSITY,
                    threshold: THRESHOLD,
                    ..r
                })
        }));
        let half = self.exposure_ns / 2;
        let open = CycleTime::from_nanos(self.clock.sensor_ns(t_ns.saturating_sub(half)));
        let close = CycleTime::from_nanos(self.clock.sensor_ns(t_ns + half));
        let trailer = Trailer::new(self.counter, open, close);
        encode_into(layout, &self.records, &trailer, out)?;
        self.counter = self.counter.wrapping_add(1);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use layerguard_geometry::{Translation3, UnitQuaternion, Vector3};
    use layerguard_scancontrol::{ClockMapper, Reflection, SensorModel, decode};
    use layerguard_synth::SceneConfig;

    const T0: u64 = 1_780_000_000_000_000_000;

    /// A bare plate without outliers or streaks: only the sensor's own noise is left.
    fn flat_plate(sigma: f64) -> (Arc<Scene>, LineScannerParams) {
        let text = format!(
            "[nuisances]\noutlier_fraction = 0.0\nstreaks = 0\n[scanner]\nnoise_sigma = {sigma}\n"
        );
        let config = SceneConfig::from_toml_str(&text).unwrap();
        (Arc::new(Scene::new(&config).unwrap()), config.scanner)
    }

    fn tool_down_at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        )
    }

    fn mount() -> Isometry3<f64> {
        crate::EmulatorConfig::default().mount
    }

    #[test]
    fn a_flat_plate_at_a_known_height_decodes_to_that_height_within_the_noise() {
        let sigma = 0.01;
        let (scene, params) = flat_plate(sigma);
        let layout = BufferLayout::layerguard(SensorModel::Sc29xx50, 1280).unwrap();
        let clock = SensorClock {
            power_up_host_ns: T0 - 7_000_000_000,
            drift_ppm: 0.0,
        };
        let mut head =
            EmulatedSensor::new(scene, params, layout, mount(), clock, 100_000, 3).unwrap();
        // TCP 12 mm above the plate, 8 mm off centre, turned 30° about the vertical: the
        // sensor (85 mm above the TCP) sees the plate 97 mm away.
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 30f64.to_radians());
        let tcp = Isometry3::from_parts(Translation3::new(8.0, -5.0, 0.0), turn)
            * tool_down_at(0.0, 0.0, 12.0);
        let mut buf = Vec::new();
        let mut clock_map = ClockMapper::new(Default::default());
        for k in 0..5u64 {
            let t = T0 + k * 500_000;
            buf.clear();
            head.acquire(t, &tcp, &mut buf).unwrap();
            let p = decode(&layout, Reflection::FIRST, &buf).unwrap();
            assert_eq!(p.trailer.profile_counter(), k as u32);
            let valid: Vec<_> = p.points.iter().flatten().collect();
            // All but the two points under the trailer see the plate.
            assert_eq!(valid.len(), 1278);
            let mean = valid.iter().map(|q| q.z_mm).sum::<f64>() / valid.len() as f64;
            assert!(
                (mean - 97.0).abs() < 4.0 * sigma / (valid.len() as f64).sqrt() + 0.001,
                "mean {mean}"
            );
            for q in &valid {
                assert!((q.z_mm - 97.0).abs() < 6.0 * sigma + 0.001, "z {}", q.z_mm);
            }
            // The line spans the measuring field's width at 97 mm, x increasing.
            assert!(valid.windows(2).all(|w| w[0].x_mm < w[1].x_mm));
            let span = valid[valid.len() - 1].x_mm - valid[0].x_mm;
            assert!((span - 50.6).abs() < 0.5, "span {span}");
            // The trailer's clock maps back to the acquisition instant, late by the
            // (constant, unobservable) 300 µs transport latency, to within a clock tick.
            let stamp = clock_map.map(&p.trailer, t + 50_000 + 300_000);
            assert!(
                stamp.acquisition_ns.abs_diff(t + 300_000) < 100,
                "stamp {} vs {t}",
                stamp.acquisition_ns
            );
        }
    }

    #[test]
    fn the_counter_and_the_sensor_clock_run_as_the_real_ones() {
        let (scene, params) = flat_plate(0.0);
        let layout = BufferLayout::layerguard(SensorModel::Sc29xx50, 160).unwrap();
        let clock = SensorClock {
            power_up_host_ns: T0,
            drift_ppm: 0.0,
        };
        let mut head =
            EmulatedSensor::new(scene, params, layout, mount(), clock, 200_000, 3).unwrap();
        let mut buf = Vec::new();
        // 130 s after power-up the clock has wrapped once: it reads 2 s (± the exposure).
        let tcp = tool_down_at(0.0, 0.0, 10.0);
        head.acquire(T0 + 130_000_000_000, &tcp, &mut buf).unwrap();
        let p = decode(&layout, Reflection::FIRST, &buf).unwrap();
        assert!(p.trailer.shutter_open().as_nanos().abs_diff(1_999_900_000) < 41);
        assert!(p.trailer.shutter_close().as_nanos().abs_diff(2_000_100_000) < 41);
        head.set_layout(layout.with_points(320).unwrap()).unwrap();
        buf.clear();
        head.acquire(T0 + 131_000_000_000, &tcp, &mut buf).unwrap();
        assert_eq!(buf.len(), 320 * 8);
        assert_eq!(
            decode(head.layout(), Reflection::FIRST, &buf)
                .unwrap()
                .trailer
                .profile_counter(),
            1
        );
        assert!(
            (SensorClock {
                power_up_host_ns: 0,
                drift_ppm: 100.0
            }
            .sensor_ns(1_000_000_000) as i64
                - 1_000_100_000)
                .abs()
                < 2
        );
    }
}
