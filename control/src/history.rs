//! Exact dead time for held (piecewise-constant) signals.
//!
//! A Co-Simulation input is constant between communication points, so its delayed copy is
//! piecewise constant too, switching at t_k + θ. [`HeldHistory`] stores the values with the
//! instants they were set and answers, for a step [t, t + h), the delayed values on each
//! sub-interval. Nothing is interpolated, so the delay is exact for any θ and any (variable)
//! step size.

use crate::error::DesignError;
use crate::propagate::quantize;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// History of a vector of held signals that share one dead time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeldHistory {
    delay: f64,
    initial: Vec<f64>,
    entries: VecDeque<(f64, Vec<f64>)>,
}

/// One sub-interval of a step on which the delayed signals are constant.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// Start, as an offset from the step's start time.
    pub offset: f64,
    /// Duration.
    pub duration: f64,
    /// Delayed values on the sub-interval.
    pub values: Vec<f64>,
}

impl HeldHistory {
    /// A history with dead time `delay` whose signals equal `initial` before any record.
    pub fn new(delay: f64, initial: Vec<f64>) -> Result<Self, DesignError> {
        if !(delay.is_finite() && delay >= 0.0) {
            return Err(DesignError::Parameter {
                name: "delay",
                value: delay,
                expected: "a finite dead time ≥ 0",
            });
        }
        Ok(Self {
            delay,
            initial,
            entries: VecDeque::new(),
        })
    }

    /// The dead time.
    pub fn delay(&self) -> f64 {
        self.delay
    }

    /// Records that the signals hold `values` from time `t` on. A record at the time of the
    /// last record replaces it; records must not go back in time (later ones are dropped).
    pub fn record(&mut self, t: f64, values: &[f64]) {
        while self.entries.back().is_some_and(|(tk, _)| *tk >= t) {
            self.entries.pop_back();
        }
        self.entries.push_back((t, values.to_vec()));
    }

    /// Offset of the switching instant t_k + θ from `t`, rounded to the time quantum; an
    /// offset within rounding noise of zero (|offset| ≤ 1e-9·h or a few ulp of t) is zero, so
    /// a dead time that is a whole number of steps never splits a step.
    fn offset(&self, tk: f64, t: f64, h: f64) -> f64 {
        let raw = tk + self.delay - t;
        let noise = (1e-9 * h).max(8.0 * f64::EPSILON * t.abs().max(tk.abs()).max(1.0));
        if raw.abs() <= noise {
            0.0
        } else if (raw - h).abs() <= noise {
            h
        } else {
            quantize(raw)
        }
    }

    /// Number of records whose switching instant is at or before `t + at` (records are in
    /// time order, so this is a binary search).
    fn switched_by(&self, t: f64, h: f64, at: f64) -> usize {
        self.entries
            .partition_point(|(tk, _)| self.offset(*tk, t, h) <= at)
    }

    /// The delayed values at instant `t` (right-continuous).
    pub fn delayed_at(&self, t: f64) -> Vec<f64> {
        match self.switched_by(t, 0.0, 0.0) {
            0 => self.initial.clone(),
            n => self.entries[n - 1].1.clone(),
        }
    }

    /// The sub-intervals of [t, t + h) on which the delayed values are constant.
    pub fn segments(&self, t: f64, h: f64) -> Vec<Segment> {
        let first = self.switched_by(t, h, 0.0);
        let values = match first {
            0 => self.initial.clone(),
            n => self.entries[n - 1].1.clone(),
        };
        let mut out = vec![Segment {
            offset: 0.0,
            duration: h,
            values,
        }];
        for (tk, v) in self.entries.iter().skip(first) {
            let offset = self.offset(*tk, t, h);
            if offset >= h {
                break;
            }
            let last = out.last_mut().expect("at least one segment");
            last.duration = offset - last.offset;
            out.push(Segment {
                offset,
                duration: h - offset,
                values: v.clone(),
            });
        }
        out
    }

    /// Drops records that can no longer influence the delayed values at or after `t`.
    pub fn prune(&mut self, t: f64) {
        while self.entries.len() >= 2 && self.offset(self.entries[1].0, t, 0.0) <= 0.0 {
            self.entries.pop_front();
        }
    }

    /// Number of records kept (for tests and memory accounting).
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether nothing was recorded yet.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}
