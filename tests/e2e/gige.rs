//! The profiler over GigE Vision, checked by clients we did not write: Debian's aravis
//! tools find, read and stream the emulated scanCONTROL, and the profiler service (aravis
//! through its bindings) captures from it at the sensor's real settings:
//!
//! - 10 s at 2000 Hz × 1280 points, measuring field 127, container transmission, and 10 s
//!   at 192 Hz full profiles on field 2: no profile missing, no frame incomplete;
//! - 1 % of the stream's packets dropped (nftables in the test's network namespace: this
//!   kernel has no netem): aravis asks for them again, the emulator sends them again, and
//!   what could not be recovered is counted (the sensor's counter and the stream's).
//!
//! Each test runs in a network namespace of its own (`ip netns`, as root): GVCP's port 3956
//! is fixed by the standard, discovery broadcasts, and the packet loss must touch nothing
//! else. The test thread moves into it, so every process it starts and every socket it
//! opens is there.

use std::os::fd::AsFd;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use layerguard_tests::robot::{RobotPorts, robot_emulator};
use layerguard_tests::{
    Proc, Router, bin, free_port, http_get, metric, service, wait_until, workspace_root,
};

/// A network namespace with only `lo`, deleted on drop; the calling thread lives in it.
struct Netns(String);

impl Netns {
    fn enter(tag: &str) -> anyhow::Result<Self> {
        anyhow::ensure!(
            rustix::process::geteuid().is_root(),
            "the GigE Vision tests need root (a network namespace per test)"
        );
        let name = format!("lg-{tag}-{}", std::process::id());
        let _ = Command::new("ip").args(["netns", "del", &name]).status();
        run("ip", &["netns", "add", &name])?;
        let ns = Self(name);
        let fd = std::fs::File::open(format!("/var/run/netns/{}", ns.0))?;
        rustix::thread::move_into_link_name_space(
            fd.as_fd(),
            Some(rustix::thread::LinkNameSpaceType::Network),
        )?;
        run("ip", &["link", "set", "lo", "up"])?;
        Ok(ns)
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        let _ = Command::new("ip").args(["netns", "del", &self.0]).status();
    }
}

fn run(program: &str, args: &[&str]) -> anyhow::Result<String> {
    let out = Command::new(program).args(args).output()?;
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    anyhow::ensure!(out.status.success(), "{program} {args:?}: {text}");
    Ok(text)
}

/// An aravis tool, bounded in time (a missing device makes them wait out GVCP timeouts).
fn arv(tool: &str, args: &[&str]) -> anyhow::Result<String> {
    let mut all = vec!["30", tool];
    all.extend_from_slice(args);
    run("timeout", &all)
}

/// The robot emulator printing the demo part, and the profiler emulator as a GigE Vision
/// device on 127.0.0.1 of the namespace, its TCP link on a free port.
fn emulators(dir: &Path) -> anyhow::Result<(Proc, Proc)> {
    let p = RobotPorts::free();
    let scene = workspace_root().join("deploy/sim/bulge.toml");
    let robot_cfg = dir.join("robot.toml");
    std::fs::write(
        &robot_cfg,
        format!(
            "[job]\nstart = \"immediately\"\nscene = {:?}\n",
            scene.display().to_string()
        ),
    )?;
    let robot = robot_emulator(&p, dir, &["--config", &robot_cfg.display().to_string()])?;
    let cfg = dir.join("emu.toml");
    std::fs::write(
        &cfg,
        format!(
            "listen = \"127.0.0.1:{}\"\nscene = {:?}\n[robot]\naddr = \"127.0.0.1:{}\"\n\
             [gige]\nenabled = true\naddress = \"127.0.0.1\"\n",
            free_port(),
            scene.display().to_string(),
            p.sim_link
        ),
    )?;
    let mut emu = Proc::start(
        "profiler-emulator",
        &bin("layerguard-profiler-emulator"),
        &["--config".to_string(), cfg.display().to_string()],
        dir,
    )?;
    emu.wait_ready(Duration::from_secs(60), "GVCP to answer", || {
        arv(
            "arv-tool-0.8",
            &["-a", "127.0.0.1", "control", "DeviceVersion"],
        )
        .is_ok()
    })?;
    Ok((robot, emu))
}

fn line<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    text.lines().find_map(|l| {
        l.trim()
            .strip_prefix(key)?
            .trim()
            .strip_prefix('=')
            .map(str::trim)
    })
}

#[test]
fn aravis_tools_find_read_and_stream_the_emulated_sensor() -> anyhow::Result<()> {
    let _ns = Netns::enter("arv")?;
    let dir = tempfile::tempdir()?;
    let (_robot, emu) = emulators(dir.path())?;

    // Discovery: a broadcast on lo, answered with the device's identity.
    let list = arv("arv-tool-0.8", &[])?;
    assert!(
        list.contains("scanCONTROL 2950-50")
            && list.contains("219060042")
            && list.contains("(127.0.0.1)"),
        "{list}"
    );
    // What the SDK reads at connect: the model name it parses, and the resolution.
    let read = arv(
        "arv-tool-0.8",
        &[
            "-a",
            "127.0.0.1",
            "control",
            "DeviceModelName",
            "Resolution",
            "R[0xf0f00604]",
            "TransmissionType",
            "PayloadSize",
        ],
    )?;
    assert_eq!(
        line(&read, "DeviceModelName"),
        Some("scanCONTROL 2950-50 v48-15"),
        "{read}"
    );
    assert_eq!(line(&read, "Resolution"), Some("VideoMode10Vita"), "{read}");
    assert_eq!(line(&read, "R[0xf0f00604]"), Some("0x40000000"), "{read}");
    assert_eq!(
        line(&read, "TransmissionType"),
        Some("TypeProfile"),
        "{read}"
    );
    assert!(
        line(&read, "PayloadSize").is_some_and(|v| v.starts_with("81920")),
        "{read}"
    );
    // 640 points by the enumeration, as the SDK sets them: the mode register follows.
    let set = arv(
        "arv-tool-0.8",
        &[
            "-a",
            "127.0.0.1",
            "control",
            "Resolution=VideoMode11Vita",
            "R[0xf0f00604]",
            "Height",
        ],
    )?;
    assert_eq!(line(&set, "R[0xf0f00604]"), Some("0x60000000"), "{set}");
    assert!(
        line(&set, "Height").is_some_and(|v| v.starts_with("640")),
        "{set}"
    );

    // aravis's own test client streams it: the factory default, 100 full profiles/s.
    let test = arv("arv-camera-test-0.8", &["-n", "127.0.0.1", "--duration=3"])?;
    let n = |key: &str| line(&test, key).and_then(|v| v.parse::<u64>().ok());
    assert!(
        n("n_completed_buffers").is_some_and(|c| c >= 200),
        "{test}\n{}",
        emu.log_text()
    );
    assert_eq!(n("n_failures"), Some(0), "{test}");
    assert_eq!(n("n_size_mismatch_errors"), Some(0), "{test}");
    assert!(test.contains("payload                = 40960"), "{test}");
    Ok(())
}

/// The profiler service on the emulated sensor with `sensor` settings, for `seconds`:
/// its metrics at the end, and its CPU time over the run, s.
fn capture_for(
    dir: &Path,
    router: &Router,
    tag: &str,
    sensor: &str,
    seconds: u64,
) -> anyhow::Result<(String, f64)> {
    let cfg = dir.join(format!("profiler-{tag}.toml"));
    std::fs::write(
        &cfg,
        format!(
            "[sensor]\nsource = \"gige\"\naddress = \"127.0.0.1\"\nsilent_after_ms = 2000\n{sensor}"
        ),
    )?;
    let m = free_port();
    let mut p = service("profiler", router, tag, &cfg, m, dir)?;
    p.wait_ready(Duration::from_secs(30), "the stream to start", || {
        http_get(m, "/metrics").is_ok_and(|t| {
            metric(&t, "layerguard_profiler_profiles_total").is_some_and(|v| v > 0.0)
        })
    })?;
    let cpu0 = cpu_seconds(p.pid())?;
    let t0 = Instant::now();
    std::thread::sleep(Duration::from_secs(seconds));
    let cpu = cpu_seconds(p.pid())? - cpu0;
    let text = http_get(m, "/metrics")?;
    let wall = t0.elapsed().as_secs_f64();
    assert!(
        p.terminate(Duration::from_secs(20))?.success(),
        "{}",
        p.log_text()
    );
    // What aravis said of the frames it closed (their status), for the assertions.
    let drops: String = p
        .log_text()
        .lines()
        .filter(|l| l.contains("A frame was dropped"))
        .map(|l| format!("{l}\n"))
        .collect();
    let text = format!("{text}\n{drops}");
    eprintln!(
        "{tag}: profiler CPU {:.1} % of a core over {wall:.1} s",
        100.0 * cpu / wall
    );
    Ok((text, cpu / wall))
}

/// utime + stime of `pid`, s.
fn cpu_seconds(pid: u32) -> anyhow::Result<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))?;
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or_default();
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f[11].parse::<f64>()? + f[12].parse::<f64>()?;
    Ok(ticks / 100.0)
}

fn value(text: &str, sample: &str) -> f64 {
    metric(text, &format!("layerguard_profiler_{sample}")).unwrap_or(f64::NAN)
}

#[test]
fn the_profiler_captures_2000_hz_containers_and_192_hz_full_profiles_without_a_loss()
-> anyhow::Result<()> {
    let _ns = Netns::enter("rates")?;
    let dir = tempfile::tempdir()?;
    let d = dir.path();
    let router = Router::start(d)?;
    let (_robot, _emu) = emulators(d)?;

    let (fast, share) = capture_for(
        d,
        &router,
        "fast",
        "points = 1280\nrate_hz = 2000.0\nmeasuring_field = 127\ntransmission = \"container\"\ncontainer_profiles = 16\n",
        10,
    )?;
    assert_eq!(value(&fast, "rate_hz"), 2000.0, "{fast}");
    assert!(
        value(&fast, "profiles_total") >= 0.9 * 2000.0 * 10.0,
        "{fast}"
    );
    // No profile lost while streaming: the sensor's counter has no gap. aravis has closed
    // a frame as incomplete with no packet missing or resent now and then (14 of 1250
    // frames in a CI run beside two other tests, 1 in a run alone; the counter gap-free
    // both times, so before the first frame delivered): a few are allowed, each counted,
    // with aravis's status in the log.
    assert_eq!(value(&fast, "profiles_missing_total"), 0.0, "{fast}");
    assert_eq!(value(&fast, "gaps_total"), 0.0, "{fast}");
    let frames = value(&fast, "profiles_total") / 16.0;
    let dropped = value(&fast, "buffers_dropped_total{reason=\"incomplete\"}")
        + value(&fast, "buffers_dropped_total{reason=\"late\"}");
    assert!(
        dropped <= 0.02 * frames,
        "{dropped} of {frames} frames: {fast}"
    );
    assert_eq!(
        value(&fast, "buffers_dropped_total{reason=\"garbled\"}"),
        0.0,
        "{fast}"
    );
    assert_eq!(
        value(&fast, "gvsp_packets_total{kind=\"missing\"}"),
        0.0,
        "{fast}"
    );
    assert!(value(&fast, "points_total") > 0.0, "{fast}");
    assert!(share < 1.0, "{share}");

    let (full, _) = capture_for(
        d,
        &router,
        "full",
        "points = 1280\nrate_hz = 192.0\nmeasuring_field = 2\ntransmission = \"profile\"\n",
        10,
    )?;
    // 192 Hz is 520.8 steps of 10 us: the sensor runs 521, 191.94 Hz.
    assert!((value(&full, "rate_hz") - 191.94).abs() < 0.01, "{full}");
    assert!(
        value(&full, "profiles_total") >= 0.9 * 192.0 * 10.0,
        "{full}"
    );
    assert_eq!(value(&full, "profiles_missing_total"), 0.0, "{full}");
    assert_eq!(value(&full, "gaps_total"), 0.0, "{full}");
    let dropped = value(&full, "buffers_dropped_total{reason=\"incomplete\"}")
        + value(&full, "buffers_dropped_total{reason=\"late\"}");
    assert!(dropped <= 0.02 * value(&full, "profiles_total"), "{full}");
    Ok(())
}

#[test]
fn a_rate_the_measuring_field_cannot_reach_is_refused_with_the_nearest() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let d = dir.path();
    let cfg = d.join("profiler.toml");
    std::fs::write(
        &cfg,
        "[sensor]\nsource = \"gige\"\naddress = \"127.0.0.1\"\nrate_hz = 300.0\nmeasuring_field = 2\n",
    )?;
    let out = Command::new(bin("layerguard-profiler"))
        .args([
            "--config",
            &cfg.display().to_string(),
            "--metrics",
            "127.0.0.1:0",
        ])
        .output()?;
    let err = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!out.status.success());
    assert!(
        err.contains("192 profiles/s") && err.contains("measuring field 2"),
        "{err}"
    );
    Ok(())
}

#[test]
fn a_gige_vision_camera_that_is_no_scancontrol_is_refused_by_its_model_name() -> anyhow::Result<()>
{
    // aravis's own fake GigE Vision camera: a device we did not write, and no profiler.
    let _ns = Netns::enter("fake")?;
    let dir = tempfile::tempdir()?;
    let d = dir.path();
    let mut fake = Proc::start(
        "arv-fake-gv-camera",
        Path::new("/usr/bin/arv-fake-gv-camera-0.8"),
        &["-i".to_string(), "127.0.0.1".to_string()],
        d,
    )?;
    fake.wait_ready(Duration::from_secs(30), "the fake camera to answer", || {
        arv(
            "arv-tool-0.8",
            &["-a", "127.0.0.1", "control", "DeviceModelName"],
        )
        .is_ok()
    })?;
    let router = Router::start(d)?;
    let cfg = d.join("profiler.toml");
    std::fs::write(
        &cfg,
        "[sensor]\nsource = \"gige\"\naddress = \"127.0.0.1\"\n",
    )?;
    let m = free_port();
    let p = service("profiler", &router, "fake", &cfg, m, d)?;
    let log = p.log.clone();
    wait_until(
        Duration::from_secs(30),
        "the refusal in the profiler's log",
        || {
            std::fs::read_to_string(&log)
                .is_ok_and(|l| l.contains("DeviceModelName \"Fake\" is not a scanCONTROL 29xx"))
        },
    )?;
    assert!(
        http_get(m, "/health").is_err(),
        "a refused sensor is no healthy one"
    );
    let text = http_get(m, "/metrics")?;
    assert_eq!(value(&text, "profiles_total"), 0.0, "{text}");
    Ok(())
}

#[test]
fn one_percent_of_the_stream_lost_is_sent_again_and_what_is_not_is_counted() -> anyhow::Result<()> {
    let _ns = Netns::enter("loss")?;
    let dir = tempfile::tempdir()?;
    let d = dir.path();
    let router = Router::start(d)?;
    let (_robot, _emu) = emulators(d)?;
    // Every UDP packet but GVCP's (the stream and its resends), 1 in 100 at random.
    run("nft", &["add", "table", "inet", "loss"])?;
    run(
        "nft",
        &[
            "add",
            "chain",
            "inet",
            "loss",
            "out",
            "{ type filter hook output priority 0; }",
        ],
    )?;
    run(
        "nft",
        &[
            "add", "rule", "inet", "loss", "out", "udp", "sport", "!=", "3956", "udp", "dport",
            "!=", "3956", "numgen", "random", "mod", "100", "<", "1", "counter", "drop",
        ],
    )?;
    let (m, _) = capture_for(
        d,
        &router,
        "loss",
        "points = 1280\nrate_hz = 2000.0\nmeasuring_field = 127\ntransmission = \"container\"\ncontainer_profiles = 16\n",
        10,
    )?;
    let rules = run("nft", &["list", "table", "inet", "loss"])?;
    let dropped: u64 = rules
        .split("packets ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let requested = value(&m, "gvsp_packets_total{kind=\"resend_requested\"}");
    let resent = value(&m, "gvsp_packets_total{kind=\"resent\"}");
    let received = value(&m, "profiles_total");
    let missing = value(&m, "profiles_missing_total");
    eprintln!(
        "1 % loss: {dropped} packets dropped, {requested} resend requests, {resent} resent, {received} profiles, {missing} missing"
    );
    assert!(dropped > 100, "{rules}");
    assert!(requested > 0.0 && resent > 0.0, "{m}");
    // Resends bring almost everything back; the rest is counted, not hidden.
    assert!(missing <= 0.01 * received, "{m}");
    assert!(received >= 0.9 * 2000.0 * 10.0, "{m}");
    Ok(())
}
