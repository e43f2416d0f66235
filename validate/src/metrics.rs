//! Error metrics of a recorded signal against its reference, e = reference − signal, over a
//! time window: IAE, ISE, RMSE, max |e|, overshoot, the final error and the settling time.
//!
//! [`Accumulator`] takes the samples as they are recorded (the co-simulation streams its
//! rows), so the metrics use every communication point however long the run, in constant
//! memory. Integrals use the trapezoidal rule on the communication points; where the
//! values jump at an exchange (a setpoint step, a held input), each interval uses the left
//! limit at its end ([`Accumulator::add_left`]), so the rule keeps its second order.

/// Metrics of e = reference − signal over a time window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Metrics {
    /// ∫|e| dt.
    pub iae: f64,
    /// ∫e² dt.
    pub ise: f64,
    /// sqrt(∫e² dt / window length): the time mean, so that it does not depend on where
    /// the samples fall (a communication grid or an adaptive integrator's points).
    pub rmse: f64,
    /// max |e|.
    pub max_abs: f64,
    /// Overshoot: max(signal − reference, 0), the largest excursion past the reference.
    pub overshoot: f64,
    /// The error at the end of the window.
    pub steady_state: f64,
    /// Time from the window's start until |e| stays within the settling band (the band is
    /// 2 % of the largest |reference| in the window, or the metric's own band); 0 if it
    /// never leaves it.
    pub settling_time: f64,
}

impl Metrics {
    /// The metric called `name` (see [`METRIC_NAMES`]).
    pub fn get(&self, name: &str) -> Option<f64> {
        match name {
            "iae" => Some(self.iae),
            "ise" => Some(self.ise),
            "rmse" => Some(self.rmse),
            "max_abs" => Some(self.max_abs),
            "overshoot" => Some(self.overshoot),
            "steady_state" => Some(self.steady_state),
            "settling_time" => Some(self.settling_time),
            _ => None,
        }
    }
}

/// Names accepted by [`Metrics::get`].
pub const METRIC_NAMES: [&str; 7] = [
    "iae",
    "ise",
    "rmse",
    "max_abs",
    "overshoot",
    "steady_state",
    "settling_time",
];

/// Streams samples of one metric's window.
#[derive(Debug, Clone)]
pub struct Accumulator {
    from: f64,
    to: f64,
    band: Option<f64>,
    previous: Option<(f64, f64)>,
    /// Time of the first sample in the window.
    first: f64,
    count: usize,
    iae: f64,
    ise: f64,
    sum_sq: f64,
    max_abs: f64,
    overshoot: f64,
    max_reference: f64,
    /// (time, |e|) of samples, decimated to at most [`SETTLING_SAMPLES`] kept for the
    /// settling time, which needs the band (known only at the end).
    settle: Vec<(f64, f64)>,
    stride: usize,
    seen: usize,
    last_outside: Option<f64>,
    /// The end of the interval already integrated with a left limit.
    integrated: Option<f64>,
}

/// Samples kept for the settling time when the band is not given.
const SETTLING_SAMPLES: usize = 200_000;

impl Accumulator {
    /// A window [from, to] with an optional absolute settling band.
    pub fn new(from: f64, to: f64, band: Option<f64>) -> Self {
        Self {
            from,
            to,
            band,
            previous: None,
            first: 0.0,
            count: 0,
            iae: 0.0,
            ise: 0.0,
            sum_sq: 0.0,
            max_abs: 0.0,
            overshoot: 0.0,
            max_reference: 0.0,
            settle: Vec::new(),
            stride: 1,
            seen: 0,
            last_outside: None,
            integrated: None,
        }
    }

    /// Adds the left limit (t, signal, reference) at the end of the interval since the last
    /// sample, where the next [`Accumulator::add`] at the same t may jump: the integrals of
    /// that interval use it instead of the jumped value.
    pub fn add_left(&mut self, t: f64, signal: f64, reference: f64) {
        if t < self.from || t > self.to {
            return;
        }
        let e = reference - signal;
        if let Some((tp, ep)) = self.previous {
            let dt = t - tp;
            self.iae += 0.5 * dt * (ep.abs() + e.abs());
            self.ise += 0.5 * dt * (ep * ep + e * e);
            self.integrated = Some(t);
        }
    }

    /// Adds the sample (t, signal, reference).
    pub fn add(&mut self, t: f64, signal: f64, reference: f64) {
        if t < self.from || t > self.to {
            return;
        }
        let e = reference - signal;
        if let Some((tp, ep)) = self.previous {
            if self.integrated.take() != Some(t) {
                let dt = t - tp;
                self.iae += 0.5 * dt * (ep.abs() + e.abs());
                self.ise += 0.5 * dt * (ep * ep + e * e);
            }
        }
        if self.count == 0 {
            self.first = t;
        }
        self.previous = Some((t, e));
        self.count += 1;
        self.sum_sq += e * e;
        self.max_abs = self.max_abs.max(e.abs());
        self.overshoot = self.overshoot.max(-e);
        self.max_reference = self.max_reference.max(reference.abs());
        match self.band {
            Some(band) => {
                if e.abs() > band {
                    self.last_outside = Some(t);
                }
            }
            None => {
                if self.seen.is_multiple_of(self.stride) {
                    if self.settle.len() == SETTLING_SAMPLES {
                        // Keep every other sample and halve the rate from now on.
                        let kept: Vec<(f64, f64)> =
                            self.settle.iter().step_by(2).copied().collect();
                        self.settle = kept;
                        self.stride *= 2;
                    }
                    self.settle.push((t, e.abs()));
                }
                self.seen += 1;
            }
        }
    }

    fn rmse(&self) -> f64 {
        let length = self.previous.map_or(0.0, |(t, _)| t) - self.first;
        if length > 0.0 {
            (self.ise / length).sqrt()
        } else {
            (self.sum_sq / self.count as f64).sqrt()
        }
    }

    /// The metrics, or None with fewer than two samples in the window.
    pub fn finish(&self) -> Option<Metrics> {
        if self.count < 2 {
            return None;
        }
        let last_outside = match self.band {
            Some(_) => self.last_outside,
            None => {
                let band = 0.02 * self.max_reference;
                self.settle
                    .iter()
                    .rev()
                    .find(|(_, e)| *e > band)
                    .map(|(t, _)| *t)
            }
        };
        Some(Metrics {
            iae: self.iae,
            ise: self.ise,
            rmse: self.rmse(),
            max_abs: self.max_abs,
            overshoot: self.overshoot,
            steady_state: self.previous.map_or(0.0, |(_, e)| e),
            settling_time: last_outside.map_or(0.0, |t| t - self.from),
        })
    }
}

/// Computes the metrics of `reference − signal` sampled at `time`, restricted to
/// [from, to]. Returns `None` when fewer than two samples fall in the window.
pub fn metrics(
    time: &[f64],
    signal: &[f64],
    reference: &[f64],
    from: f64,
    to: f64,
) -> Option<Metrics> {
    let mut a = Accumulator::new(from, to, None);
    for i in 0..time.len() {
        a.add(time[i], signal[i], reference[i]);
    }
    a.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_of_a_linear_error_are_exact() {
        let time: Vec<f64> = (0..=100).map(|i| i as f64 * 0.01).collect();
        let reference = vec![1.0; time.len()];
        let signal: Vec<f64> = time.iter().map(|t| 1.0 - t).collect();
        let m = metrics(&time, &signal, &reference, 0.0, 1.0).unwrap();
        assert!((m.iae - 0.5).abs() < 1e-12);
        assert!((m.ise - 1.0 / 3.0).abs() < 1e-4);
        assert!((m.max_abs - 1.0).abs() < 1e-12);
        assert_eq!(m.overshoot, 0.0, "the signal never passes the reference");
        assert!(
            (m.rmse - m.ise.sqrt()).abs() < 1e-12,
            "the window is 1 s long"
        );
        // The time mean does not depend on where the samples fall: the same error sampled
        // densely on [0, 0.1] and sparsely after.
        let uneven: Vec<f64> = (0..=100)
            .map(|i| i as f64 * 1e-3)
            .chain((11..=100).map(|i| i as f64 * 0.01))
            .collect();
        let m2 = metrics(
            &uneven,
            &uneven.iter().map(|t| 1.0 - t).collect::<Vec<_>>(),
            &vec![1.0; uneven.len()],
            0.0,
            1.0,
        )
        .unwrap();
        assert!(
            (m2.rmse - (1.0f64 / 3.0).sqrt()).abs() < 1e-4,
            "{}",
            m2.rmse
        );
        assert!((m.rmse - (1.0f64 / 3.0).sqrt()).abs() < 1e-4);
        assert!((m.steady_state - 1.0).abs() < 1e-12);
        assert!(metrics(&time, &signal, &reference, 2.0, 3.0).is_none());
        let above: Vec<f64> = time.iter().map(|t| 1.0 + 0.2 * t).collect();
        let m = metrics(&time, &above, &reference, 0.0, 1.0).unwrap();
        assert!((m.overshoot - 0.2).abs() < 1e-12);
    }

    #[test]
    fn the_settling_time_is_the_last_exit_from_the_band() {
        // e = e^{-t}: within 2 % of the reference 1 from t = ln 50 on.
        let time: Vec<f64> = (0..=10_000).map(|i| i as f64 * 1e-3).collect();
        let reference = vec![1.0; time.len()];
        let signal: Vec<f64> = time.iter().map(|t| 1.0 - (-t).exp()).collect();
        let m = metrics(&time, &signal, &reference, 0.0, 10.0).unwrap();
        assert!(
            (m.settling_time - 50f64.ln()).abs() < 2e-3,
            "{}",
            m.settling_time
        );
        let mut a = Accumulator::new(0.0, 10.0, Some(0.1));
        for i in 0..time.len() {
            a.add(time[i], signal[i], reference[i]);
        }
        assert!((a.finish().unwrap().settling_time - 10f64.ln()).abs() < 2e-3);
    }
}
