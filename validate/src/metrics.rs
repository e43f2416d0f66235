//! Error metrics of a recorded trace: IAE, ISE, RMSE and max |e|.

/// Metrics of e = reference − signal over a time window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Metrics {
    /// ∫|e| dt (trapezoidal rule on the communication points).
    pub iae: f64,
    /// ∫e² dt (trapezoidal rule).
    pub ise: f64,
    /// sqrt(mean(e²)) over the samples.
    pub rmse: f64,
    /// max |e|.
    pub max_abs: f64,
    /// Overshoot: max(signal − reference, 0), the largest excursion past the reference.
    pub overshoot: f64,
}

impl Metrics {
    /// The metric called `name` (iae, ise, rmse, max_abs).
    pub fn get(&self, name: &str) -> Option<f64> {
        match name {
            "iae" => Some(self.iae),
            "ise" => Some(self.ise),
            "rmse" => Some(self.rmse),
            "max_abs" => Some(self.max_abs),
            "overshoot" => Some(self.overshoot),
            _ => None,
        }
    }
}

/// Names accepted by [`Metrics::get`].
pub const METRIC_NAMES: [&str; 5] = ["iae", "ise", "rmse", "max_abs", "overshoot"];

/// Computes the metrics of `reference − signal` sampled at `time`, restricted to
/// [from, to]. Returns `None` when fewer than two samples fall in the window.
pub fn metrics(
    time: &[f64],
    signal: &[f64],
    reference: &[f64],
    from: f64,
    to: f64,
) -> Option<Metrics> {
    let idx: Vec<usize> = (0..time.len())
        .filter(|&i| time[i] >= from && time[i] <= to)
        .collect();
    if idx.len() < 2 {
        return None;
    }
    let e = |i: usize| reference[i] - signal[i];
    let (mut iae, mut ise, mut sum_sq, mut max_abs, mut overshoot) =
        (0.0, 0.0, 0.0, 0.0f64, 0.0f64);
    for w in idx.windows(2) {
        let (a, b) = (w[0], w[1]);
        let dt = time[b] - time[a];
        iae += 0.5 * dt * (e(a).abs() + e(b).abs());
        ise += 0.5 * dt * (e(a).powi(2) + e(b).powi(2));
    }
    for &i in &idx {
        sum_sq += e(i).powi(2);
        max_abs = max_abs.max(e(i).abs());
        overshoot = overshoot.max(-e(i));
    }
    Some(Metrics {
        iae,
        ise,
        rmse: (sum_sq / idx.len() as f64).sqrt(),
        max_abs,
        overshoot,
    })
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
        let mean_sq: f64 = time.iter().map(|t| t * t).sum::<f64>() / time.len() as f64;
        assert!((m.rmse - mean_sq.sqrt()).abs() < 1e-12);
        assert!(metrics(&time, &signal, &reference, 2.0, 3.0).is_none());
        let above: Vec<f64> = time.iter().map(|t| 1.0 + 0.2 * t).collect();
        let m = metrics(&time, &above, &reference, 0.0, 1.0).unwrap();
        assert!((m.overshoot - 0.2).abs() < 1e-12);
    }
}
