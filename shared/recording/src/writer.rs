//! The recorder's file side: bus messages in, MCAP files out.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use layerguard_ros2::{RosType, to_ros};
use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions, Writer};

use crate::OWN_ENCODING;

/// Why a recording could not be written.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be made or written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The MCAP writer refused.
    #[error("MCAP writer on {path}: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: mcap::McapError,
    },
}

/// How to record.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordOptions {
    /// The first file. Later ones (after a split) are `<stem>_1.mcap`, `<stem>_2.mcap`, ...
    pub path: PathBuf,
    /// Start a new file once this many bytes are written; `None`: never.
    pub split_bytes: Option<u64>,
    /// Start a new file after this long; `None`: never.
    pub split_after: Option<Duration>,
    /// Uncompressed bytes per chunk before it is closed.
    pub chunk_bytes: u64,
    /// A chunk is closed at least this often (what a killed recorder can lose).
    pub flush_every: Duration,
    /// Write the ROS 2 channels too.
    pub ros: bool,
}

impl RecordOptions {
    /// One file at `path`, 4 MiB chunks closed at least every second, with ROS 2 channels.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self {
            path: path.into(),
            split_bytes: None,
            split_after: None,
            chunk_bytes: 4 << 20,
            flush_every: Duration::from_secs(1),
            ros: true,
        }
    }
}

/// Counts of a recording so far.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    /// Bus messages recorded.
    pub messages: u64,
    /// ROS 2 messages written beside them.
    pub ros_messages: u64,
    /// Bus messages whose ROS form could not be made (they do not decode as their key's
    /// message); their own bytes are recorded all the same.
    pub ros_errors: u64,
    /// Bytes written to the files.
    pub bytes: u64,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// Counts what goes through it: the file's size while the MCAP writer owns the file.
struct Counted {
    inner: BufWriter<File>,
    written: Arc<AtomicU64>,
}

impl Write for Counted {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.written.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl Seek for Counted {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        let at = self.inner.seek(pos)?;
        self.written.fetch_max(at, Ordering::Relaxed);
        Ok(at)
    }
}

struct Open {
    path: PathBuf,
    writer: Writer<Counted>,
    written: Arc<AtomicU64>,
    /// Channel id by topic.
    channels: BTreeMap<String, u16>,
    /// Schema id by ROS type.
    schemas: BTreeMap<RosType, u16>,
    sequence: u32,
    started: Instant,
    flushed: Instant,
}

/// Writes a cell's bus messages into MCAP files.
pub struct Recorder {
    opts: RecordOptions,
    open: Option<Open>,
    stats: Stats,
    closed_bytes: u64,
}

impl Recorder {
    /// Creates the first file.
    pub fn create(opts: RecordOptions) -> Result<Self, RecordError> {
        let mut r = Self {
            opts,
            open: None,
            stats: Stats::default(),
            closed_bytes: 0,
        };
        let first = r.opts.path.clone();
        r.open = Some(r.start(&first)?);
        Ok(r)
    }

    fn start(&mut self, path: &Path) -> Result<Open, RecordError> {
        let io = |source| RecordError::Io {
            path: path.to_path_buf(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let file = File::create(path).map_err(io)?;
        let written = Arc::new(AtomicU64::new(0));
        let writer = WriteOptions::new()
            .profile(if self.opts.ros { "ros2" } else { "" })
            .library(concat!("layerguard ", env!("CARGO_PKG_VERSION")))
            .compression(Some(Compression::Lz4))
            .chunk_size(Some(self.opts.chunk_bytes))
            .create(Counted {
                inner: BufWriter::with_capacity(1 << 20, file),
                written: written.clone(),
            })
            .map_err(|source| RecordError::Mcap {
                path: path.to_path_buf(),
                source,
            })?;
        self.stats.files.push(path.to_path_buf());
        let now = Instant::now();
        Ok(Open {
            path: path.to_path_buf(),
            writer,
            written,
            channels: BTreeMap::new(),
            schemas: BTreeMap::new(),
            sequence: 0,
            started: now,
            flushed: now,
        })
    }

    /// The counts so far.
    pub fn stats(&self) -> Stats {
        let mut s = self.stats.clone();
        s.bytes = self.closed_bytes + self.open.as_ref().map_or(0, |o| o.writer_bytes());
        s
    }

    /// Records one message as it was received on `key` at `log_time_ns`.
    pub fn write(
        &mut self,
        key: &str,
        log_time_ns: u64,
        payload: &[u8],
    ) -> Result<(), RecordError> {
        self.rotate_if_due()?;
        let ros = if self.opts.ros {
            match layerguard_wire::keys::split(key) {
                Some((cell, path)) => match to_ros(cell, path, payload) {
                    Ok(m) => m,
                    Err(_) => {
                        self.stats.ros_errors += 1;
                        Vec::new()
                    }
                },
                None => Vec::new(),
            }
        } else {
            Vec::new()
        };
        let Some(open) = self.open.as_mut() else {
            return Ok(());
        };
        open.put(key, None, log_time_ns, payload)?;
        self.stats.messages += 1;
        for m in &ros {
            open.put(&m.topic, Some(m.ty), log_time_ns, &m.cdr)?;
        }
        self.stats.ros_messages += ros.len() as u64;
        if open.flushed.elapsed() >= self.opts.flush_every {
            open.flush()?;
        }
        Ok(())
    }

    /// Closes the open chunk if it has waited `flush_every`: call it when nothing arrives,
    /// so a quiet bus still has its last messages on disk.
    pub fn tick(&mut self) -> Result<(), RecordError> {
        match self.open.as_mut() {
            Some(o) if o.flushed.elapsed() >= self.opts.flush_every => o.flush(),
            _ => Ok(()),
        }
    }

    fn rotate_if_due(&mut self) -> Result<(), RecordError> {
        let Some(open) = self.open.as_ref() else {
            return Ok(());
        };
        let by_size = self
            .opts
            .split_bytes
            .is_some_and(|b| open.writer_bytes() >= b);
        let by_time = self
            .opts
            .split_after
            .is_some_and(|d| open.started.elapsed() >= d);
        if !(by_size || by_time) {
            return Ok(());
        }
        self.close_open()?;
        let n = self.stats.files.len();
        let stem = self
            .opts
            .path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "recording".into());
        let next = self.opts.path.with_file_name(format!("{stem}_{n}.mcap"));
        self.open = Some(self.start(&next)?);
        Ok(())
    }

    fn close_open(&mut self) -> Result<(), RecordError> {
        if let Some(mut o) = self.open.take() {
            o.writer.finish().map_err(|source| RecordError::Mcap {
                path: o.path.clone(),
                source,
            })?;
            let mut inner = o.writer.into_inner();
            inner.flush().map_err(|source| RecordError::Io {
                path: o.path.clone(),
                source,
            })?;
            self.closed_bytes += o.written.load(Ordering::Relaxed);
        }
        Ok(())
    }

    /// Writes the summary and closes the file: the recording is complete and indexed.
    pub fn finish(mut self) -> Result<Stats, RecordError> {
        self.close_open()?;
        let mut s = self.stats.clone();
        s.bytes = self.closed_bytes;
        Ok(s)
    }
}

impl Open {
    /// Bytes handed to the file so far (the open chunk is not yet among them).
    fn writer_bytes(&self) -> u64 {
        self.written.load(Ordering::Relaxed)
    }

    fn mcap(&self, source: mcap::McapError) -> RecordError {
        RecordError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    fn channel(&mut self, topic: &str, ty: Option<RosType>) -> Result<u16, RecordError> {
        if let Some(id) = self.channels.get(topic) {
            return Ok(*id);
        }
        let (schema, encoding) = match ty {
            Some(t) => {
                let id = match self.schemas.get(&t) {
                    Some(id) => *id,
                    None => {
                        let id = self
                            .writer
                            .add_schema(&t.name(), "ros2msg", t.schema().as_bytes())
                            .map_err(|e| self.mcap(e))?;
                        self.schemas.insert(t, id);
                        id
                    }
                };
                (id, "cdr")
            }
            None => (0, OWN_ENCODING),
        };
        let mut meta = BTreeMap::new();
        if ty.is_none() {
            meta.insert(
                "protocol_version".to_owned(),
                layerguard_wire::PROTOCOL_VERSION.to_string(),
            );
        }
        let id = self
            .writer
            .add_channel(schema, topic, encoding, &meta)
            .map_err(|e| self.mcap(e))?;
        self.channels.insert(topic.to_owned(), id);
        Ok(id)
    }

    fn put(
        &mut self,
        topic: &str,
        ty: Option<RosType>,
        log_time_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let channel_id = self.channel(topic, ty)?;
        self.sequence = self.sequence.wrapping_add(1);
        let header = MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| self.mcap(e))
    }

    fn flush(&mut self) -> Result<(), RecordError> {
        self.flushed = Instant::now();
        self.writer.flush().map_err(|e| self.mcap(e))
    }
}
