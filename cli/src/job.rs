//! `layerguard job`: print jobs for an OpenLMD controller.
//!
//! - `job send FILE --controller HOST:PORT` (or `--raster SCENE`, the layer `job raster`
//!   prints) streams a job to the command server the way a
//!   planner does: one request at a time, each sent when the previous one was answered.
//!   An instruction answered `BUFFER_FULL` (the 48-slot motion ring is full) is sent again
//!   after `--retry-ms`, so the ring stays full without being overrun and no instruction is
//!   lost. With `--cell` and `--connect`, it also watches the cell's bus and stops streaming
//!   at the first reply robot-io publishes for a safe command (a pause, laser off or stop):
//!   a paused print must not be resumed by the rest of its job. At the end it waits for the
//!   robot to stand still (two `get cartesian` replies `--settle-ms` apart agree), so closing
//!   the session (whose `FullReset` cancels motion) does not cut the job's last moves.
//! - `job raster --scene FILE` prints the emulator's built-in raster over a scene's part as a
//!   job file (command lines): the job the demo streams.
//!
//! The file formats are `layerguard_abb::job`'s.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use layerguard_abb::client::ClientOptions;
use layerguard_abb::{ClientError, CommandClient, Job, ReplyError, parse_job};
use layerguard_runtime::config::ZenohMode;
use layerguard_runtime::{ZenohConfig, open_session};
use layerguard_wire::CellId;

/// `layerguard job`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: JobCommand,
}

#[derive(clap::Subcommand)]
enum JobCommand {
    /// Stream a job file to a controller's command server.
    Send(SendArgs),
    /// Print the built-in raster over a scene's part as a job file.
    Raster(RasterArgs),
}

/// `layerguard job send`.
#[derive(clap::Args)]
pub struct SendArgs {
    /// The job: OpenLMD command lines (`<code> <params> #`) or a CSV of poses.
    #[arg(required_unless_present = "raster", conflicts_with = "raster")]
    file: Option<PathBuf>,
    /// Instead of a file, the built-in raster over this scene's part (`job raster`).
    #[arg(long, value_name = "SCENE")]
    raster: Option<PathBuf>,
    /// The laser power of `--raster`, as the group output's value.
    #[arg(long, value_name = "VALUE", default_value_t = 10355)]
    power: u32,
    /// The command server, `host:port`.
    #[arg(long, value_name = "HOST:PORT", default_value = "127.0.0.1:5000")]
    controller: String,
    /// Wait before sending an instruction again that found the ring full, ms.
    #[arg(long, value_name = "MS", default_value_t = 20)]
    retry_ms: u64,
    /// Stand-still check at the end: the TCP the same over this long, ms.
    #[arg(long, value_name = "MS", default_value_t = 500)]
    settle_ms: u64,
    /// The cell whose robot-io replies stop the job (with --connect).
    #[arg(long, value_name = "ID", requires = "connect")]
    cell: Option<String>,
    /// The cell's Zenoh router (with --cell).
    #[arg(long, value_name = "ENDPOINT", requires = "cell")]
    connect: Option<String>,
    /// Directory of `layerguard certs`: joins the bus as `planner` over mutual TLS.
    #[arg(long, value_name = "DIR", requires = "connect")]
    certs: Option<PathBuf>,
    /// Only read and check the file; print what would be sent.
    #[arg(long)]
    dry_run: bool,
}

/// `layerguard job raster`.
#[derive(clap::Args)]
pub struct RasterArgs {
    /// A scene file (`deploy/sim/*.toml`); without it, the emulator's default part.
    #[arg(long, value_name = "FILE")]
    scene: Option<PathBuf>,
    /// The laser power, as the group output's value.
    #[arg(long, value_name = "VALUE", default_value_t = 10355)]
    power: u32,
}

/// Runs `layerguard job`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        JobCommand::Send(a) => send(a),
        JobCommand::Raster(a) => raster(a),
    }
}

fn raster_job(scene: Option<&Path>, power: u32) -> anyhow::Result<Job> {
    let path = layerguard_sim_robot::path::tool_path(scene)?;
    Ok(layerguard_sim_robot::path::job_of_path(&path, power)?)
}

fn raster(args: RasterArgs) -> anyhow::Result<ExitCode> {
    let job = raster_job(args.scene.as_deref(), args.power)?;
    crate::print_stdout(&job.to_string())?;
    Ok(ExitCode::SUCCESS)
}

/// What a streamed job came to.
#[derive(Debug, Default)]
struct Streamed {
    sent: usize,
    full_retries: u64,
    stopped_by_cell: bool,
}

fn send(args: SendArgs) -> anyhow::Result<ExitCode> {
    layerguard_runtime::service::init_tracing();
    let (job, source) = match (&args.file, &args.raster) {
        (Some(file), _) => {
            let text = std::fs::read_to_string(file)
                .with_context(|| format!("cannot read {}", file.display()))?;
            let job = parse_job(&text).with_context(|| format!("{}", file.display()))?;
            (job, file.display().to_string())
        }
        (None, scene) => (
            raster_job(scene.as_deref(), args.power)?,
            "the raster".to_string(),
        ),
    };
    if args.dry_run {
        crate::print_stdout(&job.to_string())?;
        return Ok(ExitCode::SUCCESS);
    }
    // Zenoh needs the multi-thread scheduler.
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    rt.block_on(async move {
        let stop = Arc::new(AtomicBool::new(false));
        let _session = match (&args.cell, &args.connect) {
            (Some(cell), Some(router)) => Some(watch_replies(cell, router, args.certs.clone(), stop.clone()).await?),
            _ => None,
        };
        let start = Instant::now();
        let mut client = CommandClient::connect(args.controller.as_str(), ClientOptions::default())
            .await
            .with_context(|| format!("no command server at {}", args.controller))?;
        let mut streamed = Streamed::default();
        let retry = Duration::from_millis(args.retry_ms.max(1));
        'job: for (request, line) in job.requests.iter().zip(&job.lines) {
            loop {
                if stop.load(Ordering::SeqCst) {
                    streamed.stopped_by_cell = true;
                    break 'job;
                }
                match client.acknowledged(request).await {
                    Ok(()) => break,
                    Err(ClientError::Reply(ReplyError::BufferFull { .. })) => {
                        streamed.full_retries += 1;
                        tokio::time::sleep(retry).await;
                    }
                    Err(e) => {
                        return Err(anyhow::Error::new(e)
                            .context(format!("line {line} of {source}")));
                    }
                }
            }
            streamed.sent += 1;
        }
        if streamed.stopped_by_cell {
            println!(
                "job stopped by the cell after {} of {} requests ({} BUFFER_FULL retries, {:.1} s): a safe command was executed",
                streamed.sent,
                job.requests.len(),
                streamed.full_retries,
                start.elapsed().as_secs_f64()
            );
            // The session stays as it is: closing it would run FullReset on top of the pause.
            return Ok(ExitCode::from(1));
        }
        settle(&mut client, Duration::from_millis(args.settle_ms), &stop).await?;
        println!(
            "job sent: {} requests, {} moves, {} BUFFER_FULL retries, {:.1} s",
            streamed.sent,
            job.moves(),
            streamed.full_retries,
            start.elapsed().as_secs_f64()
        );
        if let Err(e) = client.close().await {
            tracing::warn!("Closing the session: {e}.");
        }
        Ok(ExitCode::SUCCESS)
    })
}

/// Waits until two `get cartesian` replies `every` apart agree (the ring has run out).
async fn settle(
    client: &mut CommandClient,
    every: Duration,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let mut before = client.get_cartesian().await?;
    loop {
        tokio::time::sleep(every).await;
        if stop.load(Ordering::SeqCst) {
            return Ok(());
        }
        let now = client.get_cartesian().await?;
        if (now.translation.vector - before.translation.vector).norm() < 1e-3
            && now.rotation.angle_to(&before.rotation) < 1e-4
        {
            return Ok(());
        }
        before = now;
    }
}

/// Sets `stop` at the first command reply robot-io publishes on the cell's bus.
async fn watch_replies(
    cell: &str,
    router: &str,
    certs: Option<PathBuf>,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<zenoh::Session> {
    let cell = CellId::new(cell)?;
    let cfg = ZenohConfig {
        mode: ZenohMode::Client,
        connect: vec![router.to_owned()],
        certs,
        ..ZenohConfig::default()
    };
    let session = open_session(&cfg, "planner").await?;
    session
        .declare_subscriber(cell.robot_reply())
        .callback(move |_| {
            if !stop.swap(true, Ordering::SeqCst) {
                tracing::warn!("robot-io executed a safe command: the job stops streaming.");
            }
        })
        .background()
        .await
        .map_err(|e| anyhow::anyhow!("job subscription: {e}"))?;
    Ok(session)
}
