//! The real binary: killed and restarted under a reconnecting logger client, and stopped
//! cleanly by SIGTERM. Every wait under a timeout.

use std::net::SocketAddr;
use std::process::Stdio;
use std::time::Duration;

use layerguard_abb::{
    Backoff, ClientOptions, CommandClient, LoggerEvent, LoggerFormat, ReconnectingLogger,
    wall_clock_ns,
};
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};
use tokio::time::timeout;

const LIMIT: Duration = Duration::from_secs(15);

struct Addrs {
    command: SocketAddr,
    logger: SocketAddr,
    sim_link: SocketAddr,
}

/// Starts the emulator on the given ports and reads its `listening:` line.
async fn spawn(command: u16, logger: u16, sim_link: u16) -> (Child, Addrs) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_layerguard-robot-emulator"))
        .args(["--command-port", &command.to_string()])
        .args(["--logger-port", &logger.to_string()])
        .args(["--sim-link-port", &sim_link.to_string()])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .kill_on_drop(true)
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut line = String::new();
    timeout(LIMIT, BufReader::new(stdout).read_line(&mut line))
        .await
        .unwrap()
        .unwrap();
    let addr = |key: &str| -> SocketAddr {
        let field = line
            .split_whitespace()
            .find_map(|f| f.strip_prefix(key))
            .unwrap_or_else(|| panic!("{line}"));
        field.parse().unwrap()
    };
    let addrs = Addrs {
        command: addr("command="),
        logger: addr("logger="),
        sim_link: addr("sim_link="),
    };
    (child, addrs)
}

#[tokio::test]
async fn a_reconnecting_logger_survives_the_emulator_killed_and_restarted() {
    let (mut first, addrs) = spawn(0, 0, 0).await;
    let backoff = Backoff {
        initial: Duration::from_millis(50),
        max: Duration::from_millis(200),
    };
    let mut logger =
        ReconnectingLogger::new(addrs.logger.to_string(), LoggerFormat::Raw, backoff, LIMIT);

    let mut frames = 0;
    while frames < 3 {
        match timeout(LIMIT, logger.next_event()).await.unwrap() {
            // Refused in the logger's first second, as LOGGER_raw.mod (WaitTime 1).
            LoggerEvent::ConnectFailed { retry_in, .. } => assert!(retry_in <= backoff.max),
            LoggerEvent::Connected { peer } => assert_eq!(peer, addrs.logger),
            LoggerEvent::Frame(_) => frames += 1,
            other => panic!("{other:?}"),
        }
    }

    first.start_kill().unwrap();
    timeout(LIMIT, first.wait()).await.unwrap().unwrap();
    let killed_ns = wall_clock_ns();
    loop {
        match timeout(LIMIT, logger.next_event()).await.unwrap() {
            // Frames already on their way before the kill.
            LoggerEvent::Frame(f) => assert!(f.received_ns <= killed_ns),
            LoggerEvent::Disconnected { .. } => break,
            other => panic!("{other:?}"),
        }
    }

    let (mut second, again) = spawn(
        addrs.command.port(),
        addrs.logger.port(),
        addrs.sim_link.port(),
    )
    .await;
    assert_eq!(again.logger, addrs.logger);
    let mut reconnected = false;
    loop {
        match timeout(LIMIT, logger.next_event()).await.unwrap() {
            LoggerEvent::ConnectFailed { retry_in, .. } => assert!(retry_in <= backoff.max),
            LoggerEvent::Connected { .. } => reconnected = true,
            LoggerEvent::Frame(f) => {
                assert!(reconnected, "no frame before the reconnection is reported");
                assert!(f.received_ns > killed_ns);
                break;
            }
            other => panic!("{other:?}"),
        }
    }
    // The restarted command server answers too.
    let options = ClientOptions {
        connect_timeout: LIMIT,
        reply_timeout: LIMIT,
    };
    let mut robot = CommandClient::connect(again.command, options)
        .await
        .unwrap();
    timeout(LIMIT, robot.ping()).await.unwrap().unwrap();

    second.start_kill().unwrap();
    timeout(LIMIT, second.wait()).await.unwrap().unwrap();
}

#[tokio::test]
async fn sigterm_stops_the_emulator_cleanly_with_clients_connected() {
    let (mut child, addrs) = spawn(0, 0, 0).await;
    let options = ClientOptions {
        connect_timeout: LIMIT,
        reply_timeout: LIMIT,
    };
    let mut robot = CommandClient::connect(addrs.command, options)
        .await
        .unwrap();
    timeout(LIMIT, robot.ping()).await.unwrap().unwrap();
    let _link = tokio::net::TcpStream::connect(addrs.sim_link)
        .await
        .unwrap();

    let pid = child.id().unwrap().to_string();
    let kill = Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .await
        .unwrap();
    assert!(kill.success());
    let status = timeout(LIMIT, child.wait()).await.unwrap().unwrap();
    assert!(status.success(), "{status}");
    // The server went with it.
    assert!(timeout(LIMIT, robot.ping()).await.unwrap().is_err());
}
