//! The motion ring of `SERVER_command.mod` and `SERVER_motion.mod`: the command task queues
//! job instructions (codes 1, 10, 11, 12, 93, 94, 95, 96, 97) into it; the motion task runs
//! them in order.
//!
//! In the modules the ring is the arrays indexed by `n_cartesian_command` (the next slot to
//! fill) and `n_cartesian_motion` (the slot being run), both from 1 to 49 and wrapping. It is
//! full when the command index is one behind the motion index, so it holds at most
//! [`SLOTS`] = 48 instructions, the one being run included (the motion index moves on only
//! when it is done). A full ring answers `BUFFER_FULL` to every queued instruction *and to
//! the forced outputs 85, 86 and 87*, which then do nothing. Cancel motion (100) and
//! `FullReset` set the command index to the motion index: the ring is empty, and the motion
//! task's cancel handler stops the robot.
//!
//! This file holds the ring and what each slot carries; [`crate::controller`] runs it.

use std::collections::VecDeque;
use std::time::Instant;

use layerguard_abb::server::Queued;

/// Instructions the ring holds, the one being run included.
pub const SLOTS: usize = 48;

/// Digital inputs of code 93's table (`WaitDI` in `SERVER_motion.mod`), by index.
pub const DIGITAL_INPUTS: [&str; 6] = [
    "Di_FL_EstadBy",
    "Di_FL_ErrorLaserApagado",
    "TdiExtActiv",
    "TdiLaserOn",
    "TdiLaserAsig",
    "TdiLaserReady",
];

/// One queued instruction with the speed in force when it was queued
/// (`cartesian_speed{n} := currentSpeed`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slot {
    /// What to run.
    pub instruction: Queued,
    /// `v_tcp`, mm/s.
    pub v_tcp: f32,
    /// `v_ori`, deg/s.
    pub v_ori: f32,
    /// `v_reax`, deg/s.
    pub v_reax: f32,
    /// When it was queued.
    pub queued_at: Instant,
}

/// The ring: at most [`SLOTS`] instructions, the front one being run.
#[derive(Debug, Default, Clone)]
pub struct Ring {
    slots: VecDeque<Slot>,
}

impl Ring {
    /// Whether a queued instruction or a forced output would be refused `BUFFER_FULL`.
    pub fn is_full(&self) -> bool {
        self.slots.len() >= SLOTS
    }

    /// Instructions in the ring, the one being run included.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Whether the ring is empty.
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Queues `slot`; `false` (nothing queued) when the ring is full.
    pub fn push(&mut self, slot: Slot) -> bool {
        if self.is_full() {
            return false;
        }
        self.slots.push_back(slot);
        true
    }

    /// The instruction being run or next to run.
    pub fn front(&self) -> Option<&Slot> {
        self.slots.front()
    }

    /// The front instruction is done: the motion index moves on.
    pub fn pop(&mut self) -> Option<Slot> {
        self.slots.pop_front()
    }

    /// Cancel: the command index set to the motion index.
    pub fn clear(&mut self) {
        self.slots.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ring_holds_48_and_refuses_the_49th() {
        let mut ring = Ring::default();
        let slot = Slot {
            instruction: Queued::WaitTime(1.0),
            v_tcp: 25.0,
            v_ori: 100.0,
            v_reax: 0.0,
            queued_at: Instant::now(),
        };
        for _ in 0..48 {
            assert!(ring.push(slot));
        }
        assert!(ring.is_full());
        assert!(!ring.push(slot));
        assert_eq!(ring.len(), 48);
        ring.pop();
        assert!(ring.push(slot));
        ring.clear();
        assert!(ring.is_empty() && !ring.is_full());
    }
}
