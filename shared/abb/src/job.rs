//! Print jobs as a planner streams them to the command server: the file formats of
//! `layerguard job send`, read into [`Request`]s.
//!
//! Two formats, told apart by the first line that is neither blank nor a comment (`%` or
//! `//` or `;` at its start, as RAPID and G-code files comment):
//!
//! - **Command lines**, the OpenLMD command sequence: one request a line, `"<code> <p1> …
//!   <pn> #"` exactly as the module reads it. Allowed: the settings a job makes (6 tool,
//!   7 work object, 8 speed with four values, 9 zone, 0 ping), the queued instructions (1, 10,
//!   11, 12, 93, 94, 95, 96, 97) and the forced outputs (85, 86, 87). Refused with the line
//!   number: the queries (3, 4, 98), the session and safety codes (99, 100–103), the
//!   configurations (110, 111) and anything unknown. A job that cancels itself or closes the
//!   session is not a job.
//! - **CSV of poses**: a header naming `x,y,z,qw,qx,qy,qz,speed,laser` (in that order, other
//!   names refused), then one row a target: the TCP in the work object (mm, unit quaternion
//!   scalar first), the speed to reach it (mm/s) and whether the beam is on along the way
//!   (0 or 1). A row becomes `8 speed …` when the speed changes, then `11 … on` when the
//!   laser changes (`TriggL` switches the beam at the move's start), else `1 …` (`MoveL`).
//!   The beam is off before the first row; a job whose last row has the laser on gets a
//!   final `11` back to the same target with the laser off, so no file leaves the beam on.

use std::fmt;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use thiserror::Error;

use crate::command::{Instruction, Request, Speed, Zone, code};

/// Orientation speed the CSV format sets with each speed, deg/s (the module's `v_ori`).
pub const CSV_ORIENTATION_DEG_S: f64 = 100.0;

/// The CSV header, in order.
pub const CSV_COLUMNS: [&str; 9] = ["x", "y", "z", "qw", "qx", "qy", "qz", "speed", "laser"];

/// Why a job file cannot be read.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("line {line}: {reason}")]
pub struct JobError {
    /// 1-based line number.
    pub line: usize,
    /// What is wrong.
    pub reason: String,
}

/// A job read from a file: the requests in order, and where each came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    /// The requests to send, in order.
    pub requests: Vec<Request>,
    /// For each request, its 1-based line in the file.
    pub lines: Vec<usize>,
}

impl Job {
    /// How many move instructions (codes 1, 10, 11, 12) it queues.
    pub fn moves(&self) -> usize {
        self.requests
            .iter()
            .filter(|r| matches!(r, Request::Queue(i) if i.is_motion()))
            .count()
    }
}

impl fmt::Display for Job {
    /// The job as command lines, the first format, one request a line.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for r in &self.requests {
            let bytes = r.encode().map_err(|_| fmt::Error)?;
            writeln!(f, "{}", String::from_utf8_lossy(&bytes))?;
        }
        Ok(())
    }
}

fn is_comment(line: &str) -> bool {
    let t = line.trim();
    t.is_empty() || t.starts_with('%') || t.starts_with("//") || t.starts_with(';')
}

/// Reads a job file's text (either format).
pub fn parse_job(text: &str) -> Result<Job, JobError> {
    let first = text.lines().map(str::trim).find(|l| !is_comment(l));
    match first {
        None => Err(JobError {
            line: 1,
            reason: "the file holds no instruction".into(),
        }),
        Some(l) if l.contains(',') => parse_csv(text),
        Some(_) => parse_lines(text),
    }
}

fn error(line: usize, reason: impl Into<String>) -> JobError {
    JobError {
        line,
        reason: reason.into(),
    }
}

fn finite(line: usize, text: &str) -> Result<f64, JobError> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(error(line, format!("{text:?} is not a finite number"))),
    }
}

fn pose(line: usize, v: &[f64]) -> Result<Isometry3<f64>, JobError> {
    let q = UnitQuaternion::try_new(Quaternion::new(v[3], v[4], v[5], v[6]), 1e-6)
        .ok_or_else(|| error(line, "the orientation is a zero quaternion"))?;
    if (q.norm() - Quaternion::new(v[3], v[4], v[5], v[6]).norm()).abs() > 1e-3 {
        return Err(error(line, "the orientation is not a unit quaternion"));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(v[0], v[1], v[2]),
        q,
    ))
}

fn index(line: usize, v: f64, tables: u8) -> Result<u8, JobError> {
    if v.fract() == 0.0 && (0.0..f64::from(tables)).contains(&v) {
        Ok(v as u8)
    } else {
        Err(error(
            line,
            format!("index {v} is not one of the module's 0..{}", tables - 1),
        ))
    }
}

/// Table sizes of `SERVER_command.mod`: group (85, 95), analog (86, 96), digital (87, 97)
/// outputs and the digital inputs a job can wait for (93).
const GROUPS: u8 = 4;
const ANALOGS: u8 = 2;
const DIGITALS: u8 = 19;
const INPUTS: u8 = 6;

fn parse_lines(text: &str) -> Result<Job, JobError> {
    let mut job = Job {
        requests: Vec::new(),
        lines: Vec::new(),
    };
    for (n, raw) in text.lines().enumerate() {
        let line = n + 1;
        if is_comment(raw) {
            continue;
        }
        let fields: Vec<&str> = raw.split_whitespace().collect();
        let Some((&"#", head)) = fields.split_last() else {
            return Err(error(line, "a command line ends with \" #\""));
        };
        let Some((code_text, params)) = head.split_first() else {
            return Err(error(line, "no instruction code"));
        };
        let code: u16 = code_text
            .parse()
            .map_err(|_| error(line, format!("{code_text:?} is not an instruction code")))?;
        let v = params
            .iter()
            .map(|p| finite(line, p))
            .collect::<Result<Vec<f64>, _>>()?;
        let want = |k: usize| {
            if v.len() == k {
                Ok(())
            } else {
                Err(error(
                    line,
                    format!("code {code} takes {k} parameters, not {}", v.len()),
                ))
            }
        };
        let on = |x: f64| x != 0.0;
        let request = match code {
            code::PING => want(0).map(|()| Request::Ping)?,
            code::SET_TOOL => want(7).and_then(|()| pose(line, &v).map(Request::SetTool))?,
            code::SET_WORK_OBJECT => {
                want(7).and_then(|()| pose(line, &v).map(Request::SetWorkObject))?
            }
            code::SET_SPEED => want(4).map(|()| {
                Request::SetSpeed(Speed {
                    tcp_mm_s: v[0],
                    orientation_deg_s: v[1],
                    linear_external_mm_s: v[2],
                    rotational_external_deg_s: v[3],
                })
            })?,
            code::SET_ZONE => want(4).map(|()| {
                Request::SetZone(Zone {
                    fine: v[0] == 1.0,
                    tcp_mm: v[1],
                    orientation_mm: v[2],
                    orientation_deg: v[3],
                })
            })?,
            code::MOVE_L => want(7)
                .and_then(|()| pose(line, &v).map(|p| Request::Queue(Instruction::MoveL(p))))?,
            code::MOVE_J => want(7)
                .and_then(|()| pose(line, &v).map(|p| Request::Queue(Instruction::MoveJ(p))))?,
            code::TRIGG_L => want(8).and_then(|()| {
                pose(line, &v).map(|target| {
                    Request::Queue(Instruction::TriggL {
                        target,
                        laser_on: v[7] >= 1.0,
                    })
                })
            })?,
            code::EXTERNAL_AXIS => {
                want(3)?;
                if v[0] != 1.0 && v[0] != 2.0 {
                    return Err(error(line, "the external axis is 1 or 2"));
                }
                Request::Queue(Instruction::ExternalAxis {
                    axis: v[0] as u8,
                    position_deg: v[1],
                    speed_deg_s: v[2],
                })
            }
            code::WAIT_INPUT => want(2).and_then(|()| {
                Ok(Request::Queue(Instruction::WaitInput {
                    index: index(line, v[0], INPUTS)?,
                    on: on(v[1]),
                }))
            })?,
            code::WAIT_TIME => {
                want(1)?;
                if v[0] < 0.0 {
                    return Err(error(line, "a wait is not negative"));
                }
                Request::Queue(Instruction::WaitTime { seconds: v[0] })
            }
            code::QUEUE_GROUP_OUTPUT | code::FORCE_GROUP_OUTPUT => want(2).and_then(|()| {
                let index = index(line, v[0], GROUPS)?;
                if v[1] < 0.0 || v[1].fract() != 0.0 || v[1] > f64::from(u32::MAX) {
                    return Err(error(line, "a group value is a whole number ≥ 0"));
                }
                let value = v[1] as u32;
                Ok(if code == code::QUEUE_GROUP_OUTPUT {
                    Request::Queue(Instruction::GroupOutput { index, value })
                } else {
                    Request::ForceGroupOutput { index, value }
                })
            })?,
            code::QUEUE_ANALOG_OUTPUT | code::FORCE_ANALOG_OUTPUT => want(2).and_then(|()| {
                let index = index(line, v[0], ANALOGS)?;
                Ok(if code == code::QUEUE_ANALOG_OUTPUT {
                    Request::Queue(Instruction::AnalogOutput { index, value: v[1] })
                } else {
                    Request::ForceAnalogOutput { index, value: v[1] }
                })
            })?,
            code::QUEUE_DIGITAL_OUTPUT | code::FORCE_DIGITAL_OUTPUT => want(2).and_then(|()| {
                let index = index(line, v[0], DIGITALS)?;
                Ok(if code == code::QUEUE_DIGITAL_OUTPUT {
                    Request::Queue(Instruction::DigitalOutput {
                        index,
                        on: on(v[1]),
                    })
                } else {
                    Request::ForceDigitalOutput {
                        index,
                        on: on(v[1]),
                    }
                })
            })?,
            other => {
                return Err(error(
                    line,
                    format!(
                        "code {other} is not a job instruction (queries, close, cancel, resets \
                         and configurations are not streamed)"
                    ),
                ));
            }
        };
        if let Err(e) = request.encode() {
            return Err(error(line, e.to_string()));
        }
        job.requests.push(request);
        job.lines.push(line);
    }
    Ok(job)
}

fn parse_csv(text: &str) -> Result<Job, JobError> {
    let mut job = Job {
        requests: Vec::new(),
        lines: Vec::new(),
    };
    let mut header_seen = false;
    let mut speed: Option<f64> = None;
    let mut laser = false;
    let mut last: Option<(Isometry3<f64>, usize)> = None;
    for (n, raw) in text.lines().enumerate() {
        let line = n + 1;
        if is_comment(raw) {
            continue;
        }
        let cells: Vec<&str> = raw.split(',').map(str::trim).collect();
        if !header_seen {
            header_seen = true;
            if cells != CSV_COLUMNS {
                return Err(error(
                    line,
                    format!("the header is {}, in that order", CSV_COLUMNS.join(",")),
                ));
            }
            continue;
        }
        if cells.len() != CSV_COLUMNS.len() {
            return Err(error(
                line,
                format!("{} columns, not {}", CSV_COLUMNS.len(), cells.len()),
            ));
        }
        let v = cells
            .iter()
            .map(|c| finite(line, c))
            .collect::<Result<Vec<f64>, _>>()?;
        let target = pose(line, &v)?;
        if v[7] <= 0.0 {
            return Err(error(line, "the speed is above 0 mm/s"));
        }
        let on = match v[8] {
            0.0 => false,
            1.0 => true,
            _ => return Err(error(line, "laser is 0 or 1")),
        };
        if speed != Some(v[7]) {
            speed = Some(v[7]);
            job.requests.push(Request::SetSpeed(Speed {
                tcp_mm_s: v[7],
                orientation_deg_s: CSV_ORIENTATION_DEG_S,
                linear_external_mm_s: 0.0,
                rotational_external_deg_s: 0.0,
            }));
            job.lines.push(line);
        }
        let instruction = if on != laser {
            laser = on;
            Instruction::TriggL {
                target,
                laser_on: on,
            }
        } else {
            Instruction::MoveL(target)
        };
        let request = Request::Queue(instruction);
        if let Err(e) = request.encode() {
            return Err(error(line, e.to_string()));
        }
        job.requests.push(request);
        job.lines.push(line);
        last = Some((target, line));
    }
    match last {
        None => Err(error(1, "the file holds no row")),
        Some((target, line)) => {
            if laser {
                job.requests.push(Request::Queue(Instruction::TriggL {
                    target,
                    laser_on: false,
                }));
                job.lines.push(line);
            }
            Ok(job)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn text(r: &Request) -> String {
        String::from_utf8(r.encode().unwrap()).unwrap()
    }

    #[test]
    fn command_lines_round_trip_through_the_encoder() {
        let file = "% a layer\n8 25 100 0 0 #\n9 0 1 1 1 #\n85 1 10355 #\n\
                    11 10 20 30 0 1 0 0 1 #\n1 40 20 30 0 1 0 0 #\n10 0 0 50 1 0 0 0 #\n\
                    12 2 90 30 #\n93 3 1 #\n94 0.5 #\n95 1 0 #\n96 1 2.5 #\n97 14 0 #\n\
                    11 40 20 30 0 1 0 0 0 #\n";
        let job = parse_job(file).unwrap();
        assert_eq!(job.requests.len(), 13);
        assert_eq!(job.moves(), 5);
        assert_eq!(job.lines[0], 2);
        let out: Vec<String> = job.requests.iter().map(text).collect();
        assert_eq!(out[0], "8 25 100 0 0 #");
        assert_eq!(out[3], "11 10 20 30 0 1 0 0 1 #");
        assert_eq!(out[6], "12 2 90 30 #");
        assert_eq!(out[12], "11 40 20 30 0 1 0 0 0 #");
        // What it prints reads back to the same job.
        assert_eq!(parse_job(&job.to_string()).unwrap().requests, job.requests);
    }

    #[test]
    fn what_is_not_a_job_is_refused_with_its_line() {
        for (file, what) in [
            (
                "1 0 0 0 1 0 0 0 #\n100 #\n",
                "line 2: code 100 is not a job",
            ),
            ("3 #\n", "line 1: code 3"),
            ("99 #\n", "line 1: code 99"),
            ("1 0 0 0 1 0 0 #\n", "takes 7 parameters, not 6"),
            ("1 0 0 0 1 0 0 0\n", "ends with"),
            ("1 0 0 NaN 1 0 0 0 #\n", "not a finite number"),
            ("1 0 0 0 0 0 0 0 #\n", "zero quaternion"),
            ("1 0 0 0 2 0 0 0 #\n", "not a unit quaternion"),
            ("87 19 0 #\n", "index 19"),
            ("12 3 0 10 #\n", "axis is 1 or 2"),
            ("94 -1 #\n", "not negative"),
            ("95 1 -5 #\n", "whole number"),
            (
                "1 -123456789.123 -123456789.123 -123456789.123 0.182574 0.365148 0.547723 \
                 0.730297 #\n",
                "more than the controller's 80",
            ),
            ("\n% nothing\n", "no instruction"),
        ] {
            let err = parse_job(file).unwrap_err().to_string();
            assert!(err.contains(what), "{file:?}: {err}");
        }
    }

    #[test]
    fn a_csv_becomes_speed_trigger_and_linear_moves_and_never_leaves_the_beam_on() {
        let file = "x,y,z,qw,qx,qy,qz,speed,laser\n0,0,10,0,1,0,0,50,0\n\
                    10,0,10,0,1,0,0,25,1\n20,0,10,0,1,0,0,25,1\n";
        let job = parse_job(file).unwrap();
        let out: Vec<String> = job.requests.iter().map(text).collect();
        assert_eq!(
            out,
            [
                "8 50 100 0 0 #",
                "1 0 0 10 0 1 0 0 #",
                "8 25 100 0 0 #",
                "11 10 0 10 0 1 0 0 1 #",
                "1 20 0 10 0 1 0 0 #",
                "11 20 0 10 0 1 0 0 0 #",
            ]
        );
        assert_eq!(job.lines, [2, 2, 3, 3, 4, 4]);
        for (file, what) in [
            ("x,y,z\n", "the header is"),
            ("x,y,z,qw,qx,qy,qz,speed,laser\n1,2\n", "9 columns, not 2"),
            (
                "x,y,z,qw,qx,qy,qz,speed,laser\n0,0,0,1,0,0,0,0,1\n",
                "above 0",
            ),
            (
                "x,y,z,qw,qx,qy,qz,speed,laser\n0,0,0,1,0,0,0,5,2\n",
                "0 or 1",
            ),
            ("x,y,z,qw,qx,qy,qz,speed,laser\n", "no row"),
        ] {
            let err = parse_job(file).unwrap_err().to_string();
            assert!(err.contains(what), "{file:?}: {err}");
        }
    }
}
