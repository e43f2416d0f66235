//! The exact response of a first- or second-order lag with dead time to a sampled input held
//! between samples (zero-order hold): the model a step test is fitted with.
//!
//! The input v_k = u_k − u_0 holds from t_k to t_{k+1} (and 0 before t_0: the plant is at
//! rest at the operating point); the dead time shifts every switching instant to t_k + θ.
//! Between switching instants the lag's states follow the closed-form solution for a constant
//! input, so the response is exact at any sample spacing and any dead time (no interpolation,
//! no integration error).

/// The poles of the rational part: one time constant or two (any order, equal allowed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Lags {
    /// 1/(T s + 1).
    First(f64),
    /// 1/((T1 s + 1)(T2 s + 1)).
    Second(f64, f64),
}

/// (e^{-d/T1} − e^{-d/T2})·T1/(T1 − T2), computed without cancellation when T1 ≈ T2
/// (it tends to (d/T2)·e^{-d/T2}).
fn coupling(d: f64, t1: f64, t2: f64) -> f64 {
    let e2 = (-d / t2).exp();
    let delta = t1 - t2;
    let c = d / (t1 * t2);
    let x = c * delta;
    let ratio = if x.abs() < 1e-8 {
        c * (1.0 + 0.5 * x)
    } else {
        x.exp_m1() / delta
    };
    t1 * e2 * ratio
}

impl Lags {
    /// Advances the states `x` over `d` seconds with the input held at `v`.
    fn advance(&self, x: &mut [f64; 2], d: f64, v: f64) {
        if d <= 0.0 {
            return;
        }
        match *self {
            Lags::First(t) => x[0] = v + (x[0] - v) * (-d / t).exp(),
            Lags::Second(t1, t2) => {
                let (a, b) = (x[0] - v, x[1] - v);
                x[0] = v + a * (-d / t1).exp();
                x[1] = v + b * (-d / t2).exp() + a * coupling(d, t1, t2);
            }
        }
    }

    fn output(&self, x: &[f64; 2]) -> f64 {
        match self {
            Lags::First(_) => x[0],
            Lags::Second(..) => x[1],
        }
    }
}

/// Writes into `out` the unit-gain response e^{-θs}·lags to `v` (held from each sample to
/// the next, zero before the first) at the sample instants `t` (increasing). `delay` may be
/// negative (an input that lags the output): the response is then the same shifted function.
pub fn unit_response(lags: Lags, delay: f64, t: &[f64], v: &[f64], out: &mut [f64]) {
    debug_assert!(t.len() == v.len() && t.len() == out.len());
    let Some(&first) = t.first() else {
        return;
    };
    let mut x = [0.0; 2];
    // Input value in force, the index of the next switching instant, and the current time.
    let (mut value, mut next) = (0.0, 0usize);
    let mut now = first.min(first + delay);
    for (j, &tj) in t.iter().enumerate() {
        while next < t.len() && t[next] + delay <= tj {
            let switch = t[next] + delay;
            lags.advance(&mut x, switch - now, value);
            now = switch;
            value = v[next];
            next += 1;
        }
        lags.advance(&mut x, tj - now, value);
        now = tj;
        out[j] = lags.output(&x);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_order_step_is_the_textbook_curve() {
        let t: Vec<f64> = (0..200).map(|k| 0.1 * k as f64).collect();
        let v: Vec<f64> = t
            .iter()
            .map(|&t| if t >= 1.0 - 1e-12 { 2.0 } else { 0.0 })
            .collect();
        let mut y = vec![0.0; t.len()];
        unit_response(Lags::First(3.0), 0.75, &t, &v, &mut y);
        for (k, &tk) in t.iter().enumerate() {
            let since = tk - 1.0 - 0.75;
            let expected = if since > 0.0 {
                2.0 * (1.0 - (-since / 3.0).exp())
            } else {
                0.0
            };
            assert!(
                (y[k] - expected).abs() < 1e-12,
                "t = {tk}: {} vs {expected}",
                y[k]
            );
        }
    }

    #[test]
    fn second_order_step_matches_the_partial_fractions_and_the_double_pole_limit() {
        let t: Vec<f64> = (0..300).map(|k| 0.05 * k as f64).collect();
        let v = vec![1.0; t.len()];
        for (t1, t2) in [(2.0, 0.5), (0.5, 2.0), (1.0, 1.0), (1.0, 1.0 + 1e-10)] {
            let mut y = vec![0.0; t.len()];
            unit_response(Lags::Second(t1, t2), 0.3, &t, &v, &mut y);
            for (k, &tk) in t.iter().enumerate() {
                let s: f64 = tk - 0.3;
                let expected: f64 = if s <= 0.0 {
                    0.0
                } else if (t1 - t2).abs() < 1e-6 {
                    1.0 - (1.0 + s / t1) * (-s / t1).exp()
                } else {
                    1.0 - (t1 * (-s / t1).exp() - t2 * (-s / t2).exp()) / (t1 - t2)
                };
                assert!((y[k] - expected).abs() < 1e-9, "{t1} {t2} t = {tk}");
            }
        }
    }
}
