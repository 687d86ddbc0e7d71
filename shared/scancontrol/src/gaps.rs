//! Gap detection from the trailer's 24-bit profile counter.
//!
//! The sensor numbers every profile it acquires, whether or not the host receives it
//! (the SDK examples count lost profiles the same way). The step from one received
//! counter to the next, modulo 2^24, is read as:
//!
//! - 1: the next profile;
//! - 2 ..= 2^23: `step − 1` profiles missing (a gap);
//! - 0: the same profile again (repeated);
//! - above 2^23: the counter went backwards — the acquisition restarted (or a stale
//!   buffer arrived); counted as a restart, not as 8 million lost profiles.
//!
//! At 2000 profiles/s the counter wraps every 2.3 hours, and a real gap of 2^23 profiles
//! would be 70 minutes of silence: a service would have called the sensor dead long before.

use crate::trailer::COUNTER_MODULUS;

/// Largest counter step still read as a forward gap.
pub const MAX_FORWARD_STEP: u32 = COUNTER_MODULUS / 2;

/// What one counter value says about the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CounterStep {
    /// The first profile seen.
    First,
    /// The profile after the previous one.
    Next,
    /// This many profiles were lost before this one.
    Missing(u32),
    /// The same counter as the previous profile.
    Repeated,
    /// The counter went backwards; counting starts again from this profile.
    Restarted,
}

/// Running totals of the profile counter.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct GapCounter {
    last: Option<u32>,
    received: u64,
    missing: u64,
    gaps: u64,
    repeated: u64,
    restarts: u64,
}

impl GapCounter {
    /// A counter that has seen no profile.
    pub fn new() -> Self {
        GapCounter::default()
    }

    /// Records one received profile's counter (taken modulo 2^24).
    pub fn observe(&mut self, counter: u32) -> CounterStep {
        let counter = counter % COUNTER_MODULUS;
        self.received += 1;
        let step = match self.last {
            None => CounterStep::First,
            Some(last) => match (counter + COUNTER_MODULUS - last) % COUNTER_MODULUS {
                0 => CounterStep::Repeated,
                1 => CounterStep::Next,
                d if d <= MAX_FORWARD_STEP => CounterStep::Missing(d - 1),
                _ => CounterStep::Restarted,
            },
        };
        match step {
            CounterStep::Missing(n) => {
                self.missing += u64::from(n);
                self.gaps += 1;
            }
            CounterStep::Repeated => self.repeated += 1,
            CounterStep::Restarted => self.restarts += 1,
            CounterStep::First | CounterStep::Next => {}
        }
        self.last = Some(counter);
        step
    }

    /// Profiles received.
    pub fn received(&self) -> u64 {
        self.received
    }
    /// Profiles lost in gaps.
    pub fn missing(&self) -> u64 {
        self.missing
    }
    /// Gaps (runs of lost profiles).
    pub fn gaps(&self) -> u64 {
        self.gaps
    }
    /// Profiles received again with the previous profile's counter.
    pub fn repeated(&self) -> u64 {
        self.repeated
    }
    /// Times the counter went backwards.
    pub fn restarts(&self) -> u64 {
        self.restarts
    }
    /// Counter of the last profile received.
    pub fn last(&self) -> Option<u32> {
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_profile_is_counted() {
        let mut g = GapCounter::new();
        let steps: Vec<_> = [10, 11, 13, 14, 20].iter().map(|&c| g.observe(c)).collect();
        assert_eq!(
            steps,
            [
                CounterStep::First,
                CounterStep::Next,
                CounterStep::Missing(1),
                CounterStep::Next,
                CounterStep::Missing(5)
            ]
        );
        assert_eq!((g.received(), g.missing(), g.gaps()), (5, 6, 2));
    }

    #[test]
    fn the_wrap_at_2_pow_24_is_not_a_gap() {
        let mut g = GapCounter::new();
        g.observe(COUNTER_MODULUS - 2);
        assert_eq!(g.observe(COUNTER_MODULUS - 1), CounterStep::Next);
        assert_eq!(g.observe(0), CounterStep::Next);
        assert_eq!(g.observe(2), CounterStep::Missing(1));
        assert_eq!(g.missing(), 1);
    }

    #[test]
    fn repeats_and_restarts_are_told_apart_from_gaps() {
        let mut g = GapCounter::new();
        g.observe(500);
        assert_eq!(g.observe(500), CounterStep::Repeated);
        assert_eq!(g.observe(3), CounterStep::Restarted);
        assert_eq!(g.observe(4), CounterStep::Next);
        assert_eq!((g.missing(), g.repeated(), g.restarts()), (0, 1, 1));
        // Brute force over steps around the boundary: every step has one reading.
        for d in [MAX_FORWARD_STEP - 1, MAX_FORWARD_STEP, MAX_FORWARD_STEP + 1] {
            let mut g = GapCounter::new();
            g.observe(COUNTER_MODULUS - 5);
            let s = g.observe((COUNTER_MODULUS - 5 + d) % COUNTER_MODULUS);
            if d <= MAX_FORWARD_STEP {
                assert_eq!(s, CounterStep::Missing(d - 1));
            } else {
                assert_eq!(s, CounterStep::Restarted);
            }
        }
    }
}
