//! `layerguard`: the offline jobs and the simulated cell.
//!
//! Each subcommand lives in its own module with a clap `Args` struct and a
//! `run(args) -> anyhow::Result<ExitCode>`; an error is printed with its causes and
//! ends the program with exit code 2.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod alert_inbox;
mod analyze;
mod bus;
mod calibrate;
mod certs;
mod clean;
mod dataset;
mod demo;
mod job;
mod record;
mod replay;
mod router;
mod train;

/// In-situ surface-defect identification for directed energy deposition.
#[derive(Parser)]
#[command(name = "layerguard", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Launch a whole simulated cell (emulators and the six services) and report what happened.
    Demo(demo::Args),
    /// Clean a raw workpiece-frame PCD cloud: statistical outliers, voxel grid, RANSAC.
    Clean(clean::Args),
    /// Clean and identify surface defects in a raw workpiece-frame PCD cloud.
    Analyze(analyze::Args),
    /// Write a labelled dataset of synthetic analysis windows.
    Dataset(dataset::Args),
    /// Train and compare the classifiers on a dataset, write the best model.
    Train(train::Args),
    /// Calibrate the sensor mounting.
    Calibrate(calibrate::Args),
    /// Print jobs: stream one to a controller, or print the demo's raster as one.
    Job(job::Args),
    /// Run a Zenoh router for the cell (what zenohd does).
    Router(router::Args),
    /// Make the CA and the certificates of the cell's authenticated bus (mutual TLS, ACL).
    Certs(certs::Args),
    /// Record the cell's bus into MCAP files (the bus's bytes and ROS 2 messages).
    Record(record::Args),
    /// Publish a recording back onto the bus with its timing.
    Replay(replay::Args),
    /// Listen for alert webhooks (Alertmanager, Grafana): log them, serve the newest.
    AlertInbox(alert_inbox::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Clean(a) => clean::run(a),
        Command::Analyze(a) => analyze::run(a),
        Command::Dataset(a) => dataset::run(a),
        Command::Train(a) => train::run(a),
        Command::Calibrate(a) => calibrate::run(a),
        Command::Job(a) => job::run(a),
        Command::Router(a) => router::run(a),
        Command::Certs(a) => certs::run(a),
        Command::AlertInbox(a) => alert_inbox::run(a),
        Command::Record(a) => record::run(a),
        Command::Replay(a) => replay::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", layerguard_runtime::service::error_chain(&e));
            ExitCode::from(2)
        }
    }
}

/// Writes `text` to stdout; a reader that went away (`| head`) is not an error.
fn print_stdout(text: &str) -> std::io::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => other,
    }
}

/// `GET path` on `addr` (`host:port`), the body if the answer is 200: for readiness checks
/// and reading the services' metrics.
fn http_get(addr: &str, path: &str) -> anyhow::Result<String> {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr)?;
    s.set_read_timeout(Some(std::time::Duration::from_secs(2)))?;
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )?;
    let mut text = String::new();
    s.read_to_string(&mut text)?;
    match text.split_once("\r\n\r\n") {
        Some((head, body)) if head.starts_with("HTTP/1.1 200") => Ok(body.to_owned()),
        _ => anyhow::bail!("GET {path} on {addr}: no 200 answer"),
    }
}
