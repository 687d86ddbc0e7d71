//! The `layerguard-abb` clients against the emulator, over real TCP on loopback (port 0),
//! every wait under a timeout.

use std::net::SocketAddr;
use std::time::Duration;

use layerguard_abb::{
    ClientError, ClientOptions, CommandClient, LoggerClient, LoggerFormat, LoggerFrame, LoggerItem,
    ReplyError, Speed,
};
use layerguard_geometry::{Isometry3, Joints, PositionerAxes, UnitQuaternion, Vector3};
use layerguard_sim_robot::{Config, Emulator, JobStart, Phase, tool_path};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;
use tokio::time::timeout;

const LIMIT: Duration = Duration::from_secs(10);

fn config(start: JobStart) -> Config {
    let mut c = Config::default();
    let any_port = SocketAddr::from(([127, 0, 0, 1], 0));
    c.command.bind = any_port;
    c.logger.bind = any_port;
    c.sim_link.bind = any_port;
    c.job.start = start;
    c
}

fn options() -> ClientOptions {
    ClientOptions {
        connect_timeout: LIMIT,
        reply_timeout: LIMIT,
    }
}

/// Connects, retrying while the server is between two listening sockets (it closes its
/// listener when a client goes, as the module does, and listens again).
async fn connect(addr: SocketAddr) -> TcpStream {
    timeout(LIMIT, async {
        loop {
            match TcpStream::connect(addr).await {
                Ok(stream) => return stream,
                Err(_) => tokio::time::sleep(Duration::from_millis(10)).await,
            }
        }
    })
    .await
    .expect("the server listens again")
}

async fn client(emulator: &Emulator) -> CommandClient {
    timeout(LIMIT, async {
        loop {
            match CommandClient::connect(emulator.command_addr(), options()).await {
                Ok(client) => return client,
                Err(_) => tokio::time::sleep(Duration::from_millis(10)).await,
            }
        }
    })
    .await
    .expect("the command server listens again")
}

/// Sends raw bytes as one request and reads the reply of one receive.
async fn raw_exchange(stream: &mut TcpStream, request: &[u8]) -> Option<Vec<u8>> {
    stream.write_all(request).await.ok()?;
    let mut buf = [0u8; 128];
    match timeout(LIMIT, stream.read(&mut buf))
        .await
        .expect("a reply or a close")
    {
        Ok(n) if n > 0 => Some(buf[..n].to_vec()),
        _ => None,
    }
}

#[tokio::test]
async fn every_request_against_the_emulator() {
    let emulator = Emulator::start(config(JobStart::Hold)).await.unwrap();
    let mut robot = client(&emulator).await;
    timeout(LIMIT, robot.ping()).await.unwrap().unwrap();

    let s = emulator.snapshot();
    let joints = timeout(LIMIT, robot.get_joints()).await.unwrap().unwrap();
    for (got, want) in joints.0.iter().zip(s.sample.joints.to_degrees()) {
        assert!(
            (got - want).abs() < 1e-4,
            "{joints:?} vs {:?}",
            s.sample.joints.to_degrees()
        );
    }
    let pose = timeout(LIMIT, robot.get_cartesian())
        .await
        .unwrap()
        .unwrap();
    let tcp = s.sample.tcp_in_workpiece;
    assert!((pose.translation.vector - tcp.translation.vector).norm() < 0.01);
    assert!(pose.rotation.angle_to(&tcp.rotation) < 3e-3);

    // A tool 50 mm longer: the TCP moves 50 mm along the tool z axis.
    let tool = s.tool * Isometry3::translation(0.0, 0.0, 50.0);
    timeout(LIMIT, robot.set_tool(&tool))
        .await
        .unwrap()
        .unwrap();
    let moved = timeout(LIMIT, robot.get_cartesian())
        .await
        .unwrap()
        .unwrap();
    let along = tcp.rotation * Vector3::z() * 50.0;
    assert!((moved.translation.vector - tcp.translation.vector - along).norm() < 0.02);
    assert!((emulator.snapshot().tool.translation.vector - tool.translation.vector).norm() < 1e-3);

    // A work object shifted 100 mm along x: the TCP reads 100 mm less in x.
    let wobj = s.work_object * Isometry3::translation(100.0, 0.0, 0.0);
    timeout(LIMIT, robot.set_work_object(&wobj))
        .await
        .unwrap()
        .unwrap();
    let shifted = timeout(LIMIT, robot.get_cartesian())
        .await
        .unwrap()
        .unwrap();
    assert!((shifted.translation.vector.x - (moved.translation.vector.x - 100.0)).abs() < 0.02);

    let speed = Speed {
        tcp_mm_s: 25.0,
        orientation_deg_s: 50.0,
        linear_external_mm_s: 50.0,
        rotational_external_deg_s: 100.0,
    };
    timeout(LIMIT, robot.set_speed(speed))
        .await
        .unwrap()
        .unwrap();
    timeout(LIMIT, robot.force_group_output(1, 16384))
        .await
        .unwrap()
        .unwrap();
    timeout(LIMIT, robot.force_analog_output(0, 2.5))
        .await
        .unwrap()
        .unwrap();
    timeout(LIMIT, robot.force_digital_output(14, true))
        .await
        .unwrap()
        .unwrap();
    let s = emulator.snapshot();
    assert_eq!(s.speed, (25.0, 50.0));
    assert_eq!(s.analog["AoGTV_ExternDisk"], 2.5);
    assert_eq!(s.group["GO_FL_PotenciaLaser1"], 16384.0);
    assert!(s.digital["TdoLaserOn"]);
    assert!(s.sample.laser_on && (s.sample.laser_power - 16384.0 / 65535.0).abs() < 1e-6);

    timeout(LIMIT, robot.cancel_motion())
        .await
        .unwrap()
        .unwrap();
    timeout(LIMIT, robot.close()).await.unwrap().unwrap();
    let s = emulator
        .wait_until(LIMIT, |s| s.drops == 1)
        .await
        .expect("close drops the client");
    // Close ran FullReset; the laser-on output is not part of it.
    assert!(s.digital["TdoLaserOn"] && !s.digital["doGTV_Stop"]);

    // The server listens again.
    let mut again = client(&emulator).await;
    timeout(LIMIT, again.ping()).await.unwrap().unwrap();
    emulator.shutdown().await;
}

#[tokio::test]
async fn refused_requests_are_typed_and_keep_the_connection() {
    let emulator = Emulator::start(config(JobStart::Hold)).await.unwrap();
    let mut robot = client(&emulator).await;
    let err = timeout(LIMIT, robot.force_analog_output(5, 0.0))
        .await
        .unwrap()
        .unwrap_err();
    match err {
        ClientError::Reply(ReplyError::Refused { code: 86, raw }) => {
            assert_eq!(raw.0, b"86 0 BUFFER_OK")
        }
        other => panic!("{other:?}"),
    }
    let err = timeout(LIMIT, robot.force_digital_output(200, false))
        .await
        .unwrap()
        .unwrap_err();
    assert!(
        matches!(
            err,
            ClientError::Reply(ReplyError::Refused { code: 87, .. })
        ),
        "{err:?}"
    );
    // Still in step.
    timeout(LIMIT, robot.ping()).await.unwrap().unwrap();
    // Closed (not just dropped), so the server is listening anew when this returns.
    timeout(LIMIT, robot.close()).await.unwrap().unwrap();

    let mut raw = connect(emulator.command_addr()).await;
    assert_eq!(raw_exchange(&mut raw, b"0 1 #").await.unwrap(), b"0 0 ");
    assert_eq!(
        raw_exchange(&mut raw, b"1 0 0 0 1 0 0 #").await.unwrap(),
        b"1 0 "
    );
    assert_eq!(
        raw_exchange(&mut raw, b"04 #").await.unwrap()[..4],
        *b"4 1 "
    );
    // No '#': the previous code, refused.
    assert_eq!(raw_exchange(&mut raw, b"0").await.unwrap(), b"4 0 ");
    emulator.shutdown().await;
}

#[tokio::test]
async fn bad_requests_never_crash_the_emulator() {
    let mut c = config(JobStart::Hold);
    c.command.accept_delay_ms = 0;
    let emulator = Emulator::start(c).await.unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut raw = connect(emulator.command_addr()).await;
    let mut reconnects = 0;
    for i in 0..300 {
        let len = rng.gen_range(1..=80);
        let mut message: Vec<u8> = match i % 3 {
            // Bytes of any value.
            0 => (0..len).map(|_| rng.r#gen()).collect(),
            // Numbers, spaces and '#', the protocol's alphabet.
            1 => (0..len)
                .map(|_| b"0123456789 #.-e"[rng.gen_range(0..15)])
                .collect(),
            // Known codes with random fields.
            _ => {
                let code =
                    [0, 3, 4, 6, 7, 8, 9, 86, 87, 98, 99, 100, 101, 110][rng.gen_range(0..14)];
                let fields: Vec<String> = (0..rng.gen_range(0..13))
                    .map(|_| rng.gen_range(-99..99).to_string())
                    .collect();
                format!("{code} {} #", fields.join(" ")).into_bytes()
            }
        };
        message.truncate(80);
        if raw_exchange(&mut raw, &message).await.is_none() {
            // The module drops the client on an 11th parameter or a close; reconnect.
            reconnects += 1;
            raw = connect(emulator.command_addr()).await;
        }
    }
    assert!(reconnects > 0, "the run included drops");
    // Leave with a close: the server hangs up once it is listening anew for the next.
    assert_eq!(raw_exchange(&mut raw, b"99 #").await, None);
    let mut robot = client(&emulator).await;
    timeout(LIMIT, robot.ping()).await.unwrap().unwrap();
    emulator.shutdown().await;
}

#[tokio::test]
async fn a_second_client_waits_unserved_until_the_first_goes() {
    let emulator = Emulator::start(config(JobStart::Hold)).await.unwrap();
    let mut first = client(&emulator).await;
    timeout(LIMIT, first.ping()).await.unwrap().unwrap();

    // The second connect succeeds (the listening socket is open) but nothing answers it.
    let mut second = TcpStream::connect(emulator.command_addr()).await.unwrap();
    second.write_all(b"0 #").await.unwrap();
    let mut buf = [0u8; 16];
    assert!(
        timeout(Duration::from_millis(300), second.read(&mut buf))
            .await
            .is_err(),
        "no reply"
    );

    // The first leaves: the server closes its listener, the waiting connection is reset.
    timeout(LIMIT, first.close()).await.unwrap().unwrap();
    let after = timeout(LIMIT, second.read(&mut buf)).await.unwrap();
    assert!(matches!(after, Ok(0) | Err(_)), "{after:?}");

    let mut third = client(&emulator).await;
    timeout(LIMIT, third.ping()).await.unwrap().unwrap();
    emulator.shutdown().await;
}

/// The workpiece-frame TCP of logged joints (f32 on the wire).
fn tcp_of(config: &Config, joints_deg: [f64; 6], positioner: [f64; 2]) -> Isometry3<f64> {
    let j = Joints::from_degrees(joints_deg).unwrap();
    let axes = PositionerAxes::from_degrees(positioner[0], positioner[1]).unwrap();
    config.cell.tcp_in_workpiece(&j, &axes)
}

/// The TCP is on the default raster: at its height, within its extent, beam down.
fn on_path(tcp: &Isometry3<f64>, tolerance: f64) {
    let path = tool_path(None).unwrap();
    let w = path.waypoints();
    let p = tcp.translation.vector;
    assert!(
        (p.z - w[0].pose.translation.vector.z).abs() < tolerance,
        "{p}"
    );
    let within = |axis: usize| {
        let values = w.iter().map(|w| w.pose.translation.vector[axis]);
        let (lo, hi) = values.fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
        (lo - tolerance..=hi + tolerance).contains(&p[axis])
    };
    assert!(within(0) && within(1), "{p}");
    assert!(((tcp.rotation * Vector3::z()).z + 1.0).abs() < 1e-3);
}

#[tokio::test]
async fn raw_logger_streams_the_joints_of_the_path() {
    let config = config(JobStart::Immediately);
    let emulator = Emulator::start(config.clone()).await.unwrap();
    // As LOGGER_raw.mod: no socket in the task's first second (`WaitTime 1`).
    let early = LoggerClient::connect(emulator.logger_addr(), LoggerFormat::Raw, LIMIT).await;
    assert!(
        early.is_err(),
        "the logger took a client in its first second"
    );
    tokio::time::sleep(Duration::from_millis(1100)).await;
    let mut logger = LoggerClient::connect(emulator.logger_addr(), LoggerFormat::Raw, LIMIT)
        .await
        .unwrap();
    let mut positions = Vec::new();
    while positions.len() < 10 {
        match timeout(LIMIT, logger.next()).await.unwrap().unwrap() {
            LoggerItem::Frame(f) => {
                let LoggerFrame::Joints {
                    joints,
                    positioner_deg,
                } = f.frame
                else {
                    panic!("a raw frame");
                };
                let positioner = positioner_deg.expect("STN1 active: 32-byte frames");
                assert_eq!(positioner, [0.0, 0.0]);
                let tcp = tcp_of(&config, joints.0, positioner);
                on_path(&tcp, 0.01);
                positions.push(tcp.translation.vector);
            }
            LoggerItem::Skipped(b) => panic!("skipped {b}"),
        }
    }
    assert!(
        (positions[9] - positions[0]).norm() > 1.0,
        "the robot moves"
    );
    assert_eq!(logger.stats().skipped_bytes, 0);
    emulator.shutdown().await;
}

#[tokio::test]
async fn text_logger_alternates_pose_and_joints() {
    let mut config = config(JobStart::Immediately);
    config.logger.format = LoggerFormat::Text;
    config.logger.start_delay_ms = 0;
    let emulator = Emulator::start(config.clone()).await.unwrap();
    let mut logger = LoggerClient::connect(emulator.logger_addr(), LoggerFormat::Text, LIMIT)
        .await
        .unwrap();
    let mut kinds = Vec::new();
    let mut last_clock = -1.0;
    while kinds.len() < 8 {
        let LoggerItem::Frame(f) = timeout(LIMIT, logger.next()).await.unwrap().unwrap() else {
            panic!("skipped bytes");
        };
        match f.frame {
            LoggerFrame::TextCartesian { clock_s, pose, .. } => {
                on_path(&pose, 0.06);
                assert!(clock_s >= last_clock);
                last_clock = clock_s;
                kinds.push(0);
            }
            LoggerFrame::TextJoints {
                clock_s,
                joints,
                started,
            } => {
                assert_eq!(started.len(), 19, "{started}");
                // 0.01° joints move the TCP by up to 0.3 mm.
                on_path(&tcp_of(&config, joints.0, [0.0, 0.0]), 0.5);
                assert!(clock_s >= last_clock);
                last_clock = clock_s;
                kinds.push(1);
            }
            LoggerFrame::Joints { .. } => panic!("a raw frame on the text logger"),
        }
    }
    assert!(kinds.windows(2).all(|w| w[0] != w[1]), "{kinds:?}");
    emulator.shutdown().await;
}

/// One parsed sim link line.
#[derive(Debug, Clone, PartialEq)]
enum Line {
    Pose {
        t_ns: u64,
        p: Vector3<f64>,
        q: UnitQuaternion<f64>,
        moving: bool,
        laser_on: bool,
        power: f64,
    },
    End(u64),
}

fn parse(line: &str) -> Line {
    let f: Vec<&str> = line.split_ascii_whitespace().collect();
    match f[0] {
        "END" => {
            assert_eq!(f.len(), 2, "{line}");
            Line::End(f[1].parse().unwrap())
        }
        "POSE" => {
            assert_eq!(f.len(), 12, "{line}");
            let n = |i: usize| f[i].parse::<f64>().unwrap();
            let q = nalgebra::Quaternion::new(n(5), n(6), n(7), n(8));
            assert!((q.norm() - 1.0).abs() < 1e-6 && q.w >= 0.0, "{line}");
            Line::Pose {
                t_ns: f[1].parse().unwrap(),
                p: Vector3::new(n(2), n(3), n(4)),
                q: UnitQuaternion::from_quaternion(q),
                moving: f[9] == "1",
                laser_on: f[10] == "1",
                power: n(11),
            }
        }
        _ => panic!("unexpected line {line:?}"),
    }
}

async fn next_line(reader: &mut BufReader<TcpStream>) -> Line {
    let mut line = String::new();
    let n = timeout(LIMIT, reader.read_line(&mut line))
        .await
        .unwrap()
        .unwrap();
    assert!(n > 0 && line.ends_with('\n'), "{line:?}");
    parse(&line)
}

async fn sim_link(emulator: &Emulator) -> BufReader<TcpStream> {
    BufReader::new(TcpStream::connect(emulator.sim_link_addr()).await.unwrap())
}

#[tokio::test]
async fn cancel_motion_stops_the_tool_and_the_laser_reads_back_off() {
    let config = config(JobStart::Immediately);
    let emulator = Emulator::start(config.clone()).await.unwrap();
    let mut link = sim_link(&emulator).await;
    let mut robot = client(&emulator).await;
    // Printing: moving, laser on at the job's power.
    loop {
        if let Line::Pose {
            moving: true,
            laser_on: true,
            power,
            ..
        } = next_line(&mut link).await
        {
            assert!((power - 0.158).abs() < 1e-4);
            break;
        }
    }
    // The paper's pause on the stock IO map: laser power to 0, laser off, stop motion.
    timeout(LIMIT, robot.force_group_output(1, 0))
        .await
        .unwrap()
        .unwrap();
    timeout(LIMIT, robot.force_digital_output(14, false))
        .await
        .unwrap()
        .unwrap();
    timeout(LIMIT, robot.force_digital_output(18, false))
        .await
        .unwrap()
        .unwrap();
    timeout(LIMIT, robot.cancel_motion())
        .await
        .unwrap()
        .unwrap();

    let s = emulator.snapshot();
    assert_eq!(s.sample.phase, Phase::Cancelled);
    assert_eq!(s.group["GO_FL_PotenciaLaser1"], 0.0);
    assert!(!s.digital["TdoLaserOn"] && !s.digital["TdoPStartStat"]);
    let stopped_at = s.sample.tcp_in_workpiece;

    // The stream goes on from where the tool stopped, still.
    let mut seen = 0;
    let mut last_t = 0;
    while seen < 100 {
        let Line::Pose {
            t_ns,
            p,
            q,
            moving,
            laser_on,
            power,
        } = next_line(&mut link).await
        else {
            panic!("no END after a cancel");
        };
        if moving {
            continue; // lines sampled before the cancel
        }
        assert!(!laser_on && power == 0.0);
        assert!(
            (p - stopped_at.translation.vector).norm() < 1e-4,
            "{p} vs {stopped_at}"
        );
        assert!(q.angle_to(&stopped_at.rotation) < 1e-8);
        assert!(t_ns > last_t);
        last_t = t_ns;
        seen += 1;
    }
    // The controller reports the same stopped pose and joints.
    let joints = timeout(LIMIT, robot.get_joints()).await.unwrap().unwrap();
    for (got, want) in joints.0.iter().zip(s.sample.joints.to_degrees()) {
        assert!((got - want).abs() < 1e-4);
    }
    let later = emulator.snapshot();
    assert_eq!(later.sample.tcp_in_workpiece, stopped_at);
    emulator.shutdown().await;
}

/// A short job: the scene of `deploy/sim/` shrunk to two 20 mm passes at 100 mm/s with no
/// overrun, 0.43 s.
fn short_scene(dir: &tempfile::TempDir) -> std::path::PathBuf {
    let file = dir.path().join("short.toml");
    std::fs::write(
        &file,
        "[part]\nlength = 20.0\nwidth = 5.0\n[path]\nspeed = 100.0\noverrun = 0.0\n",
    )
    .unwrap();
    file
}

#[tokio::test]
async fn sim_link_streams_the_path_to_its_end() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = config(JobStart::Immediately);
    config.job.scene = Some(short_scene(&dir));
    let path = tool_path(config.job.scene.as_deref()).unwrap();
    assert_eq!(path.passes().len(), 2);
    let end_pose = path.pose_at(path.duration()).translation.vector;
    let emulator = Emulator::start(config.clone()).await.unwrap();
    let mut readers = vec![sim_link(&emulator).await, sim_link(&emulator).await];
    for reader in &mut readers {
        let mut previous: Option<(u64, Vector3<f64>)> = None;
        let mut lines = 0;
        let last_pose = loop {
            match next_line(reader).await {
                Line::Pose {
                    t_ns,
                    p,
                    moving,
                    laser_on,
                    ..
                } => {
                    lines += 1;
                    if let Some((t0, p0)) = previous {
                        assert!(t_ns > t0);
                        // The pose and its time agree: never faster than the path speed.
                        let dt = (t_ns - t0) as f64 * 1e-9;
                        assert!(
                            (p - p0).norm() <= path.speed() * dt + 0.05,
                            "{p0} -> {p} in {dt} s"
                        );
                    }
                    previous = Some((t_ns, p));
                    if !moving {
                        assert!(!laser_on);
                    }
                }
                Line::End(t_ns) => {
                    let (t_last, p) = previous.expect("poses before END");
                    assert!(t_ns >= t_last);
                    break p;
                }
            }
        };
        assert!(lines > 1);
        assert!(
            (last_pose - end_pose).norm() < 1e-4,
            "{last_pose} vs {end_pose}"
        );
    }
    let s = emulator.snapshot();
    assert_eq!(s.sample.phase, Phase::Done);
    assert!(!s.digital["TdoLaserOn"] && s.group["GO_FL_PotenciaLaser1"] == 0.0);

    // A client arriving after the end gets the final pose and END at once.
    let mut late = sim_link(&emulator).await;
    let Line::Pose {
        p, moving: false, ..
    } = next_line(&mut late).await
    else {
        panic!("the final pose first");
    };
    assert!((p - end_pose).norm() < 1e-4);
    assert!(matches!(next_line(&mut late).await, Line::End(_)));
    emulator.shutdown().await;
}

#[tokio::test]
async fn the_job_waits_for_robot_io_by_default() {
    let emulator = Emulator::start(config(JobStart::OnCommandClient))
        .await
        .unwrap();
    assert_eq!(emulator.snapshot().sample.phase, Phase::Waiting);
    let _robot = client(&emulator).await;
    let s = emulator
        .wait_until(LIMIT, |s| s.sample.phase == Phase::Running)
        .await
        .expect("the job starts");
    assert!(s.sample.laser_on);
    emulator.shutdown().await;
}
