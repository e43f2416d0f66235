//! Exact dead time for signals that are held or ramp over each step.
//!
//! A Co-Simulation input is constant (or, with input derivatives, a ramp) between
//! communication points, so its delayed copy is piecewise constant (or piecewise linear)
//! too, switching at t_k + θ. A [`DelayLine`] keeps the records (t_k, value, slope) in a
//! ring buffer: memory is bounded by θ/h records, recording and lookup are O(1) per step,
//! and a steady step allocates nothing (the buffer only grows while the first θ of a run
//! fills it). Nothing is interpolated, so the delay is exact for any θ and any (variable)
//! step size.

use crate::error::DesignError;
use crate::persist::{Persist, PersistError, Reader};
use crate::propagate::quantize;

/// The records of a vector of signals that share one dead time.
#[derive(Debug, Clone, PartialEq)]
pub struct DelayLine {
    delay: f64,
    channels: usize,
    /// The indices, in the vectors given to [`DelayLine::record`], of the channels kept
    /// (empty: every one, in order).
    sources: Vec<usize>,
    /// Length of the vectors given to `record` and `reset_to`.
    width: usize,
    initial: Vec<f64>,
    times: Vec<f64>,
    values: Vec<f64>,
    slopes: Vec<f64>,
    head: usize,
    len: usize,
}

impl DelayLine {
    /// A line with dead time `delay` whose signals equal `initial` before any record.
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
            channels: initial.len(),
            sources: Vec::new(),
            width: initial.len(),
            initial,
            times: Vec::new(),
            values: Vec::new(),
            slopes: Vec::new(),
            head: 0,
            len: 0,
        })
    }

    /// A line at rest that keeps only the entries `sources` (ascending, distinct) of the
    /// `width`-long vectors it is given: a dead time that only some inputs pass through
    /// stores and delays only those.
    pub fn selecting(delay: f64, width: usize, sources: Vec<usize>) -> Result<Self, DesignError> {
        if sources.windows(2).any(|w| w[0] >= w[1]) || sources.iter().any(|s| *s >= width) {
            return Err(DesignError::Degenerate {
                element: "dead time".into(),
                why: "selected channels must be distinct, ascending and inside the input vector",
            });
        }
        let mut line = Self::new(delay, vec![0.0; sources.len()])?;
        line.sources = sources;
        line.width = width;
        Ok(line)
    }

    /// The channels' values before the first record.
    pub fn initial(&self) -> &[f64] {
        &self.initial
    }

    /// For each channel, its index in the vectors given to `record` (identity when the line
    /// keeps every entry).
    pub fn source_indices(&self) -> Vec<usize> {
        if self.sources.is_empty() {
            (0..self.channels).collect()
        } else {
            self.sources.clone()
        }
    }

    /// Length of the vectors [`DelayLine::record`] and [`DelayLine::reset_to`] take.
    pub fn width(&self) -> usize {
        self.width
    }

    /// The dead time.
    pub fn delay(&self) -> f64 {
        self.delay
    }

    /// Number of delayed channels.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Number of records kept (for tests and memory accounting).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing was recorded yet.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Forgets every record and makes the signals equal `values` (laid out as for
    /// [`DelayLine::record`]) for all past time (a line at steady state).
    pub fn reset_to(&mut self, values: &[f64]) {
        if self.sources.is_empty() {
            self.initial.copy_from_slice(values);
        } else {
            for (slot, &k) in self.initial.iter_mut().zip(&self.sources) {
                *slot = values[k];
            }
        }
        self.len = 0;
        self.head = 0;
    }

    /// Ring-buffer slot of record `i` (i < capacity: a subtraction, not a division).
    fn slot(&self, i: usize) -> usize {
        let s = self.head + i;
        let cap = self.times.len();
        if s >= cap {
            s - cap
        } else {
            s
        }
    }

    fn grow(&mut self) {
        let cap = (2 * self.times.len()).max(4);
        let c = self.channels;
        let mut times = vec![0.0; cap];
        let mut values = vec![0.0; cap * c];
        let mut slopes = vec![0.0; cap * c];
        for i in 0..self.len {
            let s = self.slot(i);
            times[i] = self.times[s];
            values[i * c..(i + 1) * c].copy_from_slice(&self.values[s * c..(s + 1) * c]);
            slopes[i * c..(i + 1) * c].copy_from_slice(&self.slopes[s * c..(s + 1) * c]);
        }
        self.times = times;
        self.values = values;
        self.slopes = slopes;
        self.head = 0;
    }

    /// Records that the signals are `values`, rising at `slopes` (empty: held), from time `t`
    /// on. A record at or after `t` is replaced (time never goes back within a run).
    pub fn record(&mut self, t: f64, values: &[f64], slopes: &[f64]) {
        debug_assert_eq!(values.len(), self.width);
        while self.len > 0 && self.times[self.slot(self.len - 1)] >= t {
            self.len -= 1;
        }
        if self.len == self.times.len() {
            self.grow();
        }
        let s = self.slot(self.len);
        let c = self.channels;
        self.times[s] = t;
        if self.sources.is_empty() {
            // One pass for both (a line carries a few channels: no library copy calls).
            let (v, d) = (
                &mut self.values[s * c..(s + 1) * c],
                &mut self.slopes[s * c..(s + 1) * c],
            );
            for k in 0..c {
                v[k] = values[k];
                d[k] = slopes.get(k).copied().unwrap_or(0.0);
            }
        } else {
            for (i, &k) in self.sources.iter().enumerate() {
                self.values[s * c + i] = values[k];
                self.slopes[s * c + i] = slopes.get(k).copied().unwrap_or(0.0);
            }
        }
        self.len += 1;
    }

    /// Offset of record `i`'s switching instant t_i + θ from `t`, rounded to the time quantum;
    /// an offset within rounding noise of zero or of `h` (a few ulp of the times involved) is
    /// zero or `h`, so a dead time that is a whole number of steps never splits a step. The
    /// noise bound does not depend on `h`, so an instant and the step that starts there
    /// always agree on which record is in force.
    fn offset(&self, i: usize, t: f64, h: f64) -> f64 {
        let tk = self.times[self.slot(i)];
        let raw = tk + self.delay - t;
        // A few ulp of the times involved (a sum bounds their largest; cheaper than max).
        let noise = 16.0 * f64::EPSILON * (t.abs() + tk.abs() + self.delay + 1.0);
        if raw.abs() <= noise {
            0.0
        } else if (raw - h).abs() <= noise {
            h
        } else {
            quantize(raw)
        }
    }

    /// The record in force at `t + at` during the step [t, t + h) and its offset (None: the
    /// initial values).
    fn active(&self, t: f64, h: f64, at: f64) -> Option<(usize, f64)> {
        let mut found = None;
        for i in 0..self.len {
            let o = self.offset(i, t, h);
            if o <= at {
                found = Some((i, o));
            } else {
                break;
            }
        }
        found
    }

    /// Writes the delayed values and slopes at `t + at` during the step [t, t + h) (`at` is 0
    /// or one of the breakpoints of any line) into `values` and `slopes`; returns whether any
    /// slope is non-zero.
    pub fn values_at(
        &self,
        t: f64,
        h: f64,
        at: f64,
        values: &mut [f64],
        slopes: &mut [f64],
    ) -> bool {
        let c = self.channels;
        match self.active(t, h, at) {
            None => {
                values.copy_from_slice(&self.initial);
                slopes.fill(0.0);
                false
            }
            Some((i, offset)) => {
                let s = self.slot(i);
                let elapsed = at - offset;
                let (v, d) = (
                    &self.values[s * c..(s + 1) * c],
                    &self.slopes[s * c..(s + 1) * c],
                );
                // A line carries one or two channels far more often than more: at a width
                // known here the copies are moves, not library calls.
                match c {
                    1 => delayed_fixed::<1>(v, d, elapsed, values, slopes),
                    2 => delayed_fixed::<2>(v, d, elapsed, values, slopes),
                    _ => delayed(v, d, elapsed, values, slopes),
                }
            }
        }
    }

    /// The delayed values and slopes at the instant `t` (right-continuous).
    pub fn at_instant(&self, t: f64, values: &mut [f64], slopes: &mut [f64]) {
        self.values_at(t, 0.0, 0.0, values, slopes);
    }

    /// Appends the offsets in (0, h) at which the delayed values switch during [t, t + h).
    /// A switch within 1e-9·h of either end is not a breakpoint: it takes effect at that end
    /// (a shift of at most 1e-9·h, far below any step error). Times accumulated as t += h
    /// drift by many ulp from the exact grid, and would otherwise split a step into a sliver
    /// and a remainder of ever new lengths.
    pub fn breakpoints(&self, t: f64, h: f64, out: &mut Vec<f64>) {
        let sliver = 1e-9 * h;
        for i in 0..self.len {
            let o = self.offset(i, t, h);
            if o <= sliver {
                continue;
            }
            if o >= h - sliver {
                break;
            }
            out.push(o);
        }
    }

    /// Drops records that can no longer influence the delayed values at or after `t`.
    pub fn prune(&mut self, t: f64) {
        while self.len >= 2 && self.offset(1, t, 0.0) <= 0.0 {
            self.head = self.slot(1);
            self.len -= 1;
        }
    }
}

/// Writes the values `v` moved along their slopes `d` for `elapsed` into `values` (a held
/// one exactly, not as v + 0·elapsed) and the slopes into `slopes`; returns whether any
/// slope is non-zero.
#[inline(always)]
fn delayed(v: &[f64], d: &[f64], elapsed: f64, values: &mut [f64], slopes: &mut [f64]) -> bool {
    let mut ramp = false;
    for ((value, slope), (vk, dk)) in values
        .iter_mut()
        .zip(slopes.iter_mut())
        .zip(v.iter().zip(d))
    {
        *value = if *dk == 0.0 {
            *vk
        } else {
            ramp = true;
            vk + dk * elapsed
        };
        *slope = *dk;
    }
    ramp
}

/// [`delayed`] for exactly `C` channels.
#[inline(always)]
fn delayed_fixed<const C: usize>(
    v: &[f64],
    d: &[f64],
    elapsed: f64,
    values: &mut [f64],
    slopes: &mut [f64],
) -> bool {
    let (Some(v), Some(d), Some(values), Some(slopes)) = (
        v.first_chunk::<C>(),
        d.first_chunk::<C>(),
        values.first_chunk_mut::<C>(),
        slopes.first_chunk_mut::<C>(),
    ) else {
        return delayed(v, d, elapsed, values, slopes);
    };
    delayed(v, d, elapsed, values, slopes)
}

impl Persist for DelayLine {
    fn save(&self, out: &mut Vec<f64>) {
        out.push(self.len as f64);
        out.extend_from_slice(&self.initial);
        let c = self.channels;
        for i in 0..self.len {
            let s = self.slot(i);
            out.push(self.times[s]);
            out.extend_from_slice(&self.values[s * c..(s + 1) * c]);
            out.extend_from_slice(&self.slopes[s * c..(s + 1) * c]);
        }
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        let c = self.channels;
        let per = 1 + 2 * c;
        let max = input.remaining().saturating_sub(1 + c) / per;
        let len = input.count(max, "dead-time records")?;
        let initial = input.finite(c, "dead-time initial values")?.to_vec();
        let mut times = Vec::with_capacity(len.max(4));
        let mut values = Vec::with_capacity(len.max(4) * c);
        let mut slopes = Vec::with_capacity(len.max(4) * c);
        for _ in 0..len {
            let t = input.number("dead-time record time")?;
            if times.last().is_some_and(|last| *last >= t) {
                return Err(PersistError(format!(
                    "dead-time record times must increase ({t} after {})",
                    times.last().copied().unwrap_or(t)
                )));
            }
            times.push(t);
            values.extend_from_slice(input.finite(c, "dead-time record values")?);
            slopes.extend_from_slice(input.finite(c, "dead-time record slopes")?);
        }
        let cap = len.max(4);
        times.resize(cap, 0.0);
        values.resize(cap * c, 0.0);
        slopes.resize(cap * c, 0.0);
        self.initial = initial;
        self.times = times;
        self.values = values;
        self.slopes = slopes;
        self.head = 0;
        self.len = len;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn memory_stays_bounded_by_the_delay_over_the_step() {
        let mut line = DelayLine::new(0.35, vec![0.0]).unwrap();
        let h = 0.01;
        for k in 0..10_000 {
            let t = k as f64 * h;
            line.record(t, &[k as f64], &[]);
            line.prune(t + h);
        }
        assert!(line.len() <= 37, "{} records for θ/h = 35", line.len());
    }

    #[test]
    fn a_ramp_is_delayed_exactly() {
        let mut line = DelayLine::new(0.25, vec![0.0]).unwrap();
        line.record(0.0, &[1.0], &[2.0]);
        let (mut v, mut s) = ([0.0], [0.0]);
        line.values_at(0.1, 0.5, 0.0, &mut v, &mut s);
        assert_eq!((v[0], s[0]), (0.0, 0.0), "before the switch");
        let mut points = Vec::new();
        line.breakpoints(0.1, 0.5, &mut points);
        assert_eq!(points.len(), 1);
        let at = points[0];
        assert!((at - 0.15).abs() < 1e-12);
        line.values_at(0.1, 0.5, at, &mut v, &mut s);
        assert_eq!((v[0], s[0]), (1.0, 2.0));
        line.at_instant(0.5, &mut v, &mut s);
        assert!((v[0] - (1.0 + 2.0 * 0.25)).abs() < 1e-12);
    }

    #[test]
    fn a_saved_line_loads_back_and_forged_counts_are_refused() {
        let mut line = DelayLine::new(1.0, vec![0.5, 0.1]).unwrap();
        for k in 0..7 {
            line.record(k as f64 * 0.3, &[k as f64, -1.0], &[0.1, 0.0]);
        }
        let mut saved = Vec::new();
        line.save(&mut saved);
        let mut other = DelayLine::new(1.0, vec![0.0, 0.0]).unwrap();
        other.load(&mut Reader::new(&saved)).unwrap();
        let mut again = Vec::new();
        other.save(&mut again);
        assert_eq!(saved, again);
        let mut forged = saved.clone();
        forged[0] = 1e9;
        let before = other.clone();
        assert!(other.load(&mut Reader::new(&forged)).is_err());
        assert_eq!(other, before, "a failed load changes nothing");
    }
}
