//! Sampled (discrete-time) controllers: the sample clock of a controller that samples its
//! inputs every period T from its start time and holds its outputs in between, whatever the
//! communication step.
//!
//! Sample instants are t_k = t₀ + k·T. A communication step [t, t + h) takes every instant
//! in it, in order, with the inputs at that instant (held from t, or moved along their
//! slopes when the master sends input derivatives); an instant within 10⁻⁹·T of a
//! communication point belongs to the step that starts there. The outputs between instants
//! are those of the last instant; at a communication point that is an instant not yet taken,
//! they are computed from the inputs set there (direct feedthrough at the sample), which is
//! what the step starting there then commits. So h need not be a multiple of T, nor T of h.

use crate::persist::{Persist, PersistError, Reader};

/// Most sample instants one communication step may take (a period far below the step is
/// refused by the step, not worked through for ever).
pub const MAX_SAMPLES_PER_STEP: f64 = 100_000.0;

/// How the continuous design is discretized.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Discretization {
    /// Exact zero-order hold: the continuous controller driven by its sampled, held inputs
    /// and its own held outputs, propagated exactly over each period (dead times included).
    Zoh,
    /// Bilinear (Tustin) transform of the controller's network; dead times must be whole
    /// numbers of periods.
    Tustin,
}

/// The sample clock and the held outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleClock {
    period: f64,
    start: f64,
    next: u64,
    held: Vec<f64>,
}

impl SampleClock {
    /// A clock of `period` from `start`, holding `outputs` values (all 0 until the first
    /// sample).
    pub fn new(period: f64, start: f64, outputs: usize) -> Self {
        Self {
            period,
            start,
            next: 0,
            held: vec![0.0; outputs],
        }
    }

    /// The clock a `sample_period` parameter asks for: None for 0 (the continuous
    /// controller), or why the period is unusable (the message names `sample_period`).
    pub fn for_period(period: f64, start: f64, outputs: usize) -> Result<Option<Self>, String> {
        if !(period.is_finite() && period >= 0.0) {
            return Err(format!(
                "sample_period = {period}: expected a finite period ≥ 0 (0: continuous)"
            ));
        }
        Ok((period > 0.0).then(|| Self::new(period, start, outputs)))
    }

    /// The period.
    pub fn period(&self) -> f64 {
        self.period
    }

    fn instant(&self, k: u64) -> f64 {
        self.start + k as f64 * self.period
    }

    fn tolerance(&self) -> f64 {
        1e-9 * self.period
    }

    /// Whether the next instant is due at communication point `t` (not taken yet).
    pub fn due(&self, t: f64) -> bool {
        self.instant(self.next) <= t + self.tolerance()
    }

    /// The time a sample due at communication point `t` is taken at: the clock's own instant
    /// (within the tolerance of `t`), so that the outputs computed at `t` are those the step
    /// from `t` holds; `t` when none is due.
    pub fn sample_time(&self, t: f64) -> f64 {
        if self.due(t) {
            self.instant(self.next)
        } else {
            t
        }
    }

    /// The next instant before `end` (less the tolerance), if any: take it with
    /// [`SampleClock::taken`].
    pub fn next_before(&self, end: f64) -> Option<f64> {
        let t = self.instant(self.next);
        (t < end - self.tolerance()).then_some(t)
    }

    /// The number of instants a step ending at `end` would take.
    pub fn count_before(&self, end: f64) -> f64 {
        let last = ((end - self.tolerance() - self.start) / self.period).ceil();
        (last - self.next as f64).max(0.0)
    }

    /// An error naming the period when a step to `end` would take more than
    /// [`MAX_SAMPLES_PER_STEP`] instants.
    pub fn check_step(&self, end: f64) -> Result<(), String> {
        let count = self.count_before(end);
        if count.is_finite() && count <= MAX_SAMPLES_PER_STEP {
            Ok(())
        } else {
            Err(format!(
                "sample_period = {} asks for {count} samples in this step; at most {MAX_SAMPLES_PER_STEP} are taken per communication step (a longer period or a shorter step)",
                self.period
            ))
        }
    }

    /// Records that the next instant was taken with outputs `values`.
    pub fn taken(&mut self, values: &[f64]) {
        self.held.copy_from_slice(values);
        self.next += 1;
    }

    /// The outputs held since the last instant.
    pub fn held(&self) -> &[f64] {
        &self.held
    }
}

impl Persist for SampleClock {
    fn save(&self, out: &mut Vec<f64>) {
        out.push(self.next as f64);
        out.extend_from_slice(&self.held);
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        let next = input.finite(1, "sample count")?[0];
        if !(next >= 0.0 && next.fract() == 0.0 && next < 2f64.powi(53)) {
            return Err(PersistError(format!("sample count {next} is not a count")));
        }
        let held = input.finite(self.held.len(), "held outputs")?.to_vec();
        self.next = next as u64;
        self.held = held;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instants_fall_in_the_steps_that_contain_them() {
        // Period 0.3 with steps of 0.2: instants 0, 0.3, 0.6 in the steps from 0, 0.2, 0.6.
        let mut clock = SampleClock::new(0.3, 0.0, 1);
        let mut taken = Vec::new();
        let mut t: f64 = 0.0;
        for _ in 0..4 {
            while let Some(at) = clock.next_before(t + 0.2) {
                taken.push((t, at));
                clock.taken(&[at]);
            }
            t += 0.2;
        }
        let expected = [(0.0, 0.0), (0.2, 0.3), (0.6, 0.6)];
        assert_eq!(taken.len(), 3, "{taken:?}");
        for ((a, b), (c, d)) in taken.iter().zip(expected) {
            assert!((a - c).abs() < 1e-12 && (b - d).abs() < 1e-12, "{taken:?}");
        }
    }
}
