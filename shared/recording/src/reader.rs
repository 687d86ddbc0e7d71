//! The replay's file side: the recorded bus messages of an MCAP file, in the order they
//! were recorded, read as a stream (a recording can be larger than memory).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::OWN_ENCODING;

/// Why a recording could not be read (to its end).
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be opened or read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file ends inside a record, or without the MCAP footer: a recorder was killed.
    /// Everything before it was read.
    #[error(
        "{path} ends after {messages} recorded messages without the MCAP footer (a recorder killed while writing): what it holds up to there was read"
    )]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Messages read before the end.
        messages: u64,
    },
    /// The bytes are not MCAP, or a record is corrupt.
    #[error("{path} is not a readable MCAP file: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: mcap::McapError,
    },
}

/// One recorded bus message.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Recorded {
    /// The Zenoh key it was published on.
    pub key: String,
    /// When the recorder received it, ns since the UNIX epoch.
    pub log_time_ns: u64,
    /// Its bytes as they crossed the bus.
    pub payload: Vec<u8>,
}

/// Reads the bus messages of one recording (the ROS 2 channels are skipped: they are made
/// from the bus messages).
pub struct Playback {
    path: PathBuf,
    file: File,
    reader: LinearReader,
    /// Key of each bus channel, by channel id.
    channels: BTreeMap<u16, String>,
    messages: u64,
    done: bool,
}

impl Playback {
    /// Opens a recording.
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let file = File::open(path).map_err(|source| ReadError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
            // A message is at most a window (tens of MB); a record length beyond 1 GiB is a
            // corrupt file, not one to allocate for.
            reader: LinearReader::new_with_options(
                LinearReaderOptions::default().with_record_length_limit(1 << 30),
            ),
            channels: BTreeMap::new(),
            messages: 0,
            done: false,
        })
    }

    /// Messages read so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// The next bus message, `None` at the end of a complete file. A file a killed recorder
    /// left ends with [`ReadError::Truncated`] after its last whole chunk.
    pub fn next_message(&mut self) -> Result<Option<Recorded>, ReadError> {
        if self.done {
            return Ok(None);
        }
        loop {
            let Some(event) = self.reader.next_event() else {
                self.done = true;
                return Ok(None);
            };
            let event = match event {
                Ok(e) => e,
                Err(mcap::McapError::UnexpectedEof) => {
                    self.done = true;
                    return Err(ReadError::Truncated {
                        path: self.path.clone(),
                        messages: self.messages,
                    });
                }
                Err(source) => {
                    self.done = true;
                    return Err(ReadError::Mcap {
                        path: self.path.clone(),
                        source,
                    });
                }
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let n = self.file.read(self.reader.insert(need)).map_err(|source| {
                        ReadError::Io {
                            path: self.path.clone(),
                            source,
                        }
                    })?;
                    self.reader.notify_read(n);
                }
                LinearReadEvent::Record { opcode, data } => {
                    let record =
                        mcap::parse_record(opcode, data).map_err(|source| ReadError::Mcap {
                            path: self.path.clone(),
                            source,
                        })?;
                    match record {
                        Record::Channel(c) if c.message_encoding == OWN_ENCODING => {
                            self.channels.insert(c.id, c.topic);
                        }
                        Record::Message { header, data } => {
                            if let Some(key) = self.channels.get(&header.channel_id) {
                                self.messages += 1;
                                return Ok(Some(Recorded {
                                    key: key.clone(),
                                    log_time_ns: header.log_time,
                                    payload: data.into_owned(),
                                }));
                            }
                        }
                        _ => {}
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;
    use crate::{RecordOptions, Recorder};
    use layerguard_wire::encode;
    use layerguard_wire::msg::{Alert, AlertKind, Header, Severity};

    fn alert(seq: u64) -> Vec<u8> {
        encode(&Alert {
            header: Header { stamp_ns: seq, seq },
            severity: Severity::Info,
            kind: AlertKind::PipelineUp,
            message: format!("alert {seq}"),
        })
    }

    #[test]
    fn what_is_recorded_reads_back_in_order_byte_for_byte() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("r.mcap");
        let mut rec = Recorder::create(RecordOptions::new(&path)).expect("create");
        for i in 0..50 {
            rec.write("layerguard/c1/alerts", 1_000 + i, &alert(i))
                .expect("write");
        }
        // A message that is not one: recorded as it came, counted as without a ROS form.
        rec.write("layerguard/c1/alerts", 2_000, &[9, 9])
            .expect("write");
        let stats = rec.finish().expect("finish");
        assert_eq!(
            (stats.messages, stats.ros_messages, stats.ros_errors),
            (51, 50, 1)
        );
        let mut p = Playback::open(&path).expect("open");
        for i in 0..50 {
            let m = p.next_message().expect("read").expect("a message");
            assert_eq!(m.key, "layerguard/c1/alerts");
            assert_eq!((m.log_time_ns, m.payload), (1_000 + i, alert(i)));
        }
        assert_eq!(
            p.next_message().expect("read").map(|m| m.payload),
            Some(vec![9, 9])
        );
        assert!(p.next_message().expect("the end").is_none());
    }

    #[test]
    fn a_file_cut_after_its_last_closed_chunk_reads_up_to_there() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("r.mcap");
        let mut opts = RecordOptions::new(&path);
        opts.flush_every = Duration::ZERO;
        let mut rec = Recorder::create(opts).expect("create");
        for i in 0..20 {
            rec.write("layerguard/c1/alerts", i, &alert(i))
                .expect("write");
        }
        rec.finish().expect("finish");
        let whole = std::fs::read(&path).expect("read");
        // Cut inside the summary, then inside a chunk: each reads what is whole before it.
        for cut in [whole.len() - 30, whole.len() / 2] {
            std::fs::write(&path, &whole[..cut]).expect("write");
            let mut p = Playback::open(&path).expect("open");
            let mut n = 0;
            let end = loop {
                match p.next_message() {
                    Ok(Some(m)) => {
                        assert_eq!(m.payload, alert(n));
                        n += 1;
                    }
                    other => break other,
                }
            };
            assert!(matches!(end, Err(ReadError::Truncated { .. })), "{end:?}");
            assert!(n > 0 && n <= 20, "{n} messages before the cut at {cut}");
            if cut > whole.len() / 2 {
                assert_eq!(n, 20, "a cut in the summary loses no message");
            }
        }
    }

    #[test]
    fn a_recording_splits_by_size_into_numbered_files() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("r.mcap");
        let mut opts = RecordOptions::new(&path);
        opts.split_bytes = Some(2_000);
        opts.flush_every = Duration::ZERO;
        let mut rec = Recorder::create(opts).expect("create");
        for i in 0..200 {
            rec.write("layerguard/c1/alerts", i, &alert(i))
                .expect("write");
        }
        let stats = rec.finish().expect("finish");
        assert!(stats.files.len() > 2, "{:?}", stats.files);
        assert_eq!(stats.files[1], dir.path().join("r_1.mcap"));
        let mut n = 0;
        for f in &stats.files {
            let mut p = Playback::open(f).expect("open");
            while let Some(m) = p.next_message().expect("complete file") {
                assert_eq!(m.payload, alert(n));
                n += 1;
            }
        }
        assert_eq!(n, 200, "no message lost between the files");
    }
}
