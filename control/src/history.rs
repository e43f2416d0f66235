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

    /// Offsets in (0, h) at which the delayed values switch during [t, t + h).
    pub fn breakpoints(&self, t: f64, h: f64) -> Vec<f64> {
        let first = self.switched_by(t, h, 0.0);
        self.entries
            .iter()
            .skip(first)
            .map(|(tk, _)| self.offset(*tk, t, h))
            .take_while(|o| *o < h)
            .collect()
    }

    /// The delayed values on the sub-interval of [t, t + h) that starts at `offset` (one of
    /// 0 and the [`HeldHistory::breakpoints`] of any history).
    pub fn values_at(&self, t: f64, h: f64, offset: f64) -> Vec<f64> {
        match self.switched_by(t, h, offset) {
            0 => self.initial.clone(),
            n => self.entries[n - 1].1.clone(),
        }
    }

    /// Number of delayed channels.
    pub fn channels(&self) -> usize {
        self.initial.len()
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
