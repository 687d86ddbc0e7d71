//! The sensor behind a small trait, [`Sensor`], with three drivers: the real sensor over
//! GigE Vision ([`crate::gige::GigeSensor`], through aravis), the profiler emulator's
//! TCP link ([`EmulatorSensor`]: the scanCONTROL buffer layout in the emulator's own
//! framing, reconnecting with backoff) and the replay of a recording ([`ReplaySensor`], at
//! real time or faster).

use std::fs::File;
use std::future::Future;
use std::io::BufReader;
use std::path::PathBuf;
use std::time::Duration;

use layerguard_scancontrol::{EmulatorClient, RecordingReader, Transmission};

/// One raw profile buffer as the sensor sent it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawBuffer {
    /// Host wall-clock ns when it arrived (for a replay: when it arrived while recording).
    pub arrival_ns: u64,
    /// The bytes, in the sensor's layout.
    pub bytes: Vec<u8>,
}

/// What the sensor is set to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorStatus {
    /// How its profiles arrive (model, points per profile, profile configuration or
    /// container rows); a [`RawBuffer`] holds one profile.
    pub transmission: Transmission,
    /// Profiles per second.
    pub rate_hz: f64,
    /// Shutter close to the buffer leaving the sensor.
    pub latency: Duration,
}

/// What a sensor reports.
#[derive(Debug)]
pub enum SensorEvent {
    /// A buffer.
    Buffer(RawBuffer),
    /// (Re)connected and configured.
    Configured(SensorStatus),
    /// The link dropped or could not be made; retried after the backoff.
    Lost(String),
    /// A replay reached its end.
    End,
    /// What a GigE Vision stream recovered and lost since its last report.
    Transport(crate::gige::TransportCounts),
}

/// A profile source.
pub trait Sensor: Send {
    /// The next event. Cancel-safe.
    fn next(&mut self) -> impl Future<Output = SensorEvent> + Send;
}

/// The profiler emulator's stream (see `layerguard_scancontrol::protocol`).
pub struct EmulatorSensor {
    addr: String,
    points: u16,
    rate_hz: f64,
    client: Option<EmulatorClient>,
    backoff: (Duration, Duration),
    delay: Duration,
    retry: bool,
}

impl EmulatorSensor {
    /// A sensor at `addr`, set to `points` per profile at `rate_hz`; reconnects after
    /// `initial` doubling up to `max`.
    pub fn new(addr: String, points: u16, rate_hz: f64, initial: Duration, max: Duration) -> Self {
        Self {
            addr,
            points,
            rate_hz,
            client: None,
            backoff: (initial, max),
            delay: initial,
            retry: false,
        }
    }
}

impl Sensor for EmulatorSensor {
    async fn next(&mut self) -> SensorEvent {
        if let Some(c) = &mut self.client {
            return match c.next_profile().await {
                Ok(p) => SensorEvent::Buffer(RawBuffer {
                    arrival_ns: p.arrival_ns,
                    bytes: p.buffer,
                }),
                Err(e) => {
                    self.client = None;
                    SensorEvent::Lost(e.to_string())
                }
            };
        }
        if self.retry {
            tokio::time::sleep(self.delay).await;
            self.delay = (self.delay * 2).min(self.backoff.1);
        }
        self.retry = true;
        let configured = async {
            let mut c = EmulatorClient::connect(self.addr.as_str()).await?;
            c.set_points(self.points).await?;
            c.set_rate(self.rate_hz).await?;
            let s = c.start().await?;
            Ok::<_, layerguard_scancontrol::ClientError>((c, s))
        };
        match tokio::time::timeout(Duration::from_secs(5), configured).await {
            Ok(Ok((c, s))) => {
                self.client = Some(c);
                self.delay = self.backoff.0;
                SensorEvent::Configured(SensorStatus {
                    transmission: Transmission::Profile(s.layout),
                    rate_hz: s.rate_hz,
                    latency: Duration::from_micros(u64::from(s.latency_us)),
                })
            }
            Ok(Err(e)) => SensorEvent::Lost(format!("{}: {e}", self.addr)),
            Err(_) => SensorEvent::Lost(format!("{}: no answer within 5 s", self.addr)),
        }
    }
}

/// A recording played back, paced by its arrival times divided by `speed` (0: as fast as
/// possible). The buffers keep their recorded arrival times, so the acquisition stamps are
/// those of the recording: replay reproduces the same profiles.
pub struct ReplaySensor {
    reader: RecordingReader<BufReader<File>>,
    speed: f64,
    rate_hz: f64,
    announced: bool,
    done: bool,
    clock: Option<(tokio::time::Instant, u64)>,
}

impl ReplaySensor {
    /// Opens `file`; `rate_hz` is what the sensor ran at (reported only).
    pub fn open(
        file: &PathBuf,
        speed: f64,
        rate_hz: f64,
    ) -> Result<Self, layerguard_scancontrol::RecordingError> {
        let f = File::open(file)?;
        let reader = RecordingReader::new(BufReader::new(f))?;
        Ok(Self {
            reader,
            speed,
            rate_hz,
            announced: false,
            done: false,
            clock: None,
        })
    }
}

impl Sensor for ReplaySensor {
    async fn next(&mut self) -> SensorEvent {
        if !self.announced {
            self.announced = true;
            return SensorEvent::Configured(SensorStatus {
                transmission: Transmission::Profile(*self.reader.layout()),
                rate_hz: self.rate_hz,
                latency: self.reader.latency(),
            });
        }
        if self.done {
            return SensorEvent::End;
        }
        let mut bytes = Vec::new();
        match self.reader.read_into(&mut bytes) {
            Ok(Some(arrival_ns)) => {
                if self.speed > 0.0 {
                    let (t0, a0) = *self
                        .clock
                        .get_or_insert((tokio::time::Instant::now(), arrival_ns));
                    let due = Duration::from_secs_f64(
                        arrival_ns.saturating_sub(a0) as f64 * 1e-9 / self.speed,
                    );
                    tokio::time::sleep_until(t0 + due).await;
                }
                SensorEvent::Buffer(RawBuffer { arrival_ns, bytes })
            }
            Ok(None) => {
                self.done = true;
                SensorEvent::End
            }
            Err(e) => {
                // A truncated or damaged recording ends the replay; what was read stands.
                self.done = true;
                SensorEvent::Lost(format!("recording: {e}"))
            }
        }
    }
}
