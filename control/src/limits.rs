//! Actuator limits: a magnitude range and a rate limit on a controller output, and the
//! limiter that turns the controller's raw output into the applied one.
//!
//! In a sampled loop the applied value at a communication point t is the raw value clamped to
//! [u_min, u_max] and to within rate_max·(t − t_last) of the value applied at the previous
//! point t_last. Over the step [t, t + h] the applied value ramps at the raw slope clamped to
//! ±rate_max and to the slope that reaches a bound at t + h, so the ramp never leaves the
//! range. Where no limit binds, the applied value and slope are the raw ones bit for bit.

use crate::persist::{Persist, PersistError, Reader};

/// Magnitude and rate limits of one output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Lowest value.
    pub u_min: f64,
    /// Highest value.
    pub u_max: f64,
    /// Largest |du/dt| (per second).
    pub rate_max: f64,
}

impl Limits {
    /// No limits (the largest finite range and rate).
    pub const NONE: Limits = Limits {
        u_min: f64::MIN,
        u_max: f64::MAX,
        rate_max: f64::MAX,
    };

    /// Why the limits are unusable, if they are: NaN, u_min > u_max, or rate_max ≤ 0.
    pub fn problem(&self) -> Option<String> {
        if self.u_min.is_nan() || self.u_max.is_nan() || self.u_min > self.u_max {
            return Some(format!(
                "u_min = {} and u_max = {}; expected u_min ≤ u_max",
                self.u_min, self.u_max
            ));
        }
        if self.rate_max.is_nan() || self.rate_max <= 0.0 {
            return Some(format!("rate_max = {}; expected > 0", self.rate_max));
        }
        None
    }
}

/// The limiter's memory: the value applied at the last communication point and the last
/// step size.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Limiter {
    last: Option<(f64, f64)>,
    step: f64,
}

impl Limiter {
    /// The value applied at `t` for the raw value `u`.
    pub fn value(&self, limits: &Limits, t: f64, u: f64) -> f64 {
        let mut v = u;
        if let Some((t_last, u_last)) = self.last {
            let room = limits.rate_max * (t - t_last).max(0.0);
            if room.is_finite() {
                v = v.clamp(u_last - room, u_last + room);
            }
        }
        v.clamp(limits.u_min, limits.u_max)
    }

    /// The slope the applied value `applied` ramps at over a step of `h` (the last step's size
    /// when `h` is None, none before the first) for the raw slope `slope`.
    pub fn slope(&self, limits: &Limits, applied: f64, slope: f64, h: Option<f64>) -> f64 {
        let mut s = slope.clamp(-limits.rate_max, limits.rate_max);
        let h = h.unwrap_or(self.step);
        if h > 0.0 {
            let (up, down) = ((limits.u_max - applied) / h, (limits.u_min - applied) / h);
            if up.is_finite() && s > up {
                s = up;
            }
            if down.is_finite() && s < down {
                s = down;
            }
        }
        s
    }

    /// Records that `applied` was applied from `t` over a step of `h`.
    pub fn record(&mut self, t: f64, applied: f64, h: f64) {
        self.last = Some((t, applied));
        self.step = h;
    }
}

/// The inputs applied at `t` for the raw vector `raw` under per-input `limits`, keeping the
/// direction of the move: each input's range is its magnitude range intersected with its
/// rate limit around the value applied last, and the applied vector is
/// `last + α·(raw − last)` with the largest α ∈ [0, 1] that keeps every input in its range
/// (so a decoupling controller's input direction survives saturation). Before any value was
/// applied, each input is clamped on its own. Where nothing binds, `out` is `raw` bit for
/// bit; the return value is α.
pub fn limit_vector(
    limits: &[Limits],
    limiters: &[Limiter],
    t: f64,
    raw: &[f64],
    out: &mut [f64],
) -> f64 {
    let range = |j: usize| -> (f64, f64) {
        let l = &limits[j];
        let (mut lo, mut hi) = (l.u_min, l.u_max);
        if let Some((t_last, u_last)) = limiters[j].last {
            let room = l.rate_max * (t - t_last).max(0.0);
            if room.is_finite() {
                lo = lo.max(u_last - room);
                hi = hi.min(u_last + room);
            }
        }
        (lo, hi.max(lo))
    };
    let mut alpha: f64 = 1.0;
    for (j, &u) in raw.iter().enumerate() {
        let (lo, hi) = range(j);
        let Some((_, last)) = limiters[j].last else {
            continue;
        };
        let anchor = last.clamp(lo, hi);
        let a = if u > hi && u != anchor {
            (hi - anchor) / (u - anchor)
        } else if u < lo && u != anchor {
            (lo - anchor) / (u - anchor)
        } else {
            1.0
        };
        alpha = alpha.min(a.clamp(0.0, 1.0));
    }
    for (j, (&u, o)) in raw.iter().zip(out.iter_mut()).enumerate() {
        let (lo, hi) = range(j);
        *o = match limiters[j].last {
            _ if alpha == 1.0 && (lo..=hi).contains(&u) => u,
            Some((_, last)) => {
                let anchor = last.clamp(lo, hi);
                (anchor + alpha * (u - anchor)).clamp(lo, hi)
            }
            None => u.clamp(lo, hi),
        };
    }
    alpha
}

/// The slopes the applied inputs `applied` ramp at over a step of `h` (the last step's size
/// when None) for the raw `slopes`: the vector scaled by the largest β ∈ [0, 1] that keeps
/// every slope within ±rate_max and every ramp inside its range at the step's end. Where
/// nothing binds, `out` is `slopes` bit for bit; returns β.
pub fn limit_slopes(
    limits: &[Limits],
    limiters: &[Limiter],
    applied: &[f64],
    slopes: &[f64],
    h: Option<f64>,
    out: &mut [f64],
) -> f64 {
    let mut beta: f64 = 1.0;
    for (j, (&u, &s)) in applied.iter().zip(slopes).enumerate() {
        let l = &limits[j];
        let step = h.unwrap_or(limiters[j].step);
        let mut hi = l.rate_max;
        let mut lo = -l.rate_max;
        if step > 0.0 {
            let (up, down) = ((l.u_max - u) / step, (l.u_min - u) / step);
            if up.is_finite() {
                hi = hi.min(up);
            }
            if down.is_finite() {
                lo = lo.max(down);
            }
        }
        let b = if s > hi {
            hi.max(0.0) / s
        } else if s < lo {
            lo.min(0.0) / s
        } else {
            1.0
        };
        beta = beta.min(b.clamp(0.0, 1.0));
    }
    for (o, &s) in out.iter_mut().zip(slopes) {
        *o = if beta == 1.0 { s } else { beta * s };
    }
    beta
}

impl Persist for Limiter {
    fn save(&self, out: &mut Vec<f64>) {
        match self.last {
            Some((t, u)) => out.extend_from_slice(&[1.0, t, u]),
            None => out.extend_from_slice(&[0.0, 0.0, 0.0]),
        }
        out.push(self.step);
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        let flag = input.flag("limiter flag")?;
        let values = input.finite(3, "limiter state")?;
        let (t, u, step) = (values[0], values[1], values[2]);
        if step < 0.0 {
            return Err(PersistError(format!("limiter step {step} < 0")));
        }
        *self = Limiter {
            last: flag.then_some((t, u)),
            step,
        };
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const L: Limits = Limits {
        u_min: 0.0,
        u_max: 1.0,
        rate_max: 2.0,
    };

    #[test]
    fn values_inside_the_limits_pass_bit_for_bit() {
        let mut l = Limiter::default();
        for (t, u) in [(0.0, 0.3), (0.1, 0.1 + 0.2), (0.2, 0.45)] {
            let v = l.value(&L, t, u);
            assert_eq!(v.to_bits(), u.to_bits());
            assert_eq!(l.slope(&L, v, 0.7, Some(0.1)).to_bits(), 0.7f64.to_bits());
            l.record(t, v, 0.1);
        }
        assert_eq!(Limiter::default().value(&Limits::NONE, 0.0, 1e300), 1e300);
    }

    #[test]
    fn magnitude_and_rate_limits_bind() {
        let mut l = Limiter::default();
        assert_eq!(l.value(&L, 0.0, 5.0), 1.0);
        assert_eq!(l.value(&L, 0.0, -5.0), 0.0);
        l.record(0.0, 0.2, 0.1);
        // Within 0.1 s the rate limit allows 0.2.
        assert!((l.value(&L, 0.1, 0.9) - 0.4).abs() < 1e-15);
        assert!((l.value(&L, 0.1, -0.9) - 0.0).abs() < 1e-15);
        // A ramp is held to ±rate_max and stops at the bound at the step's end.
        assert_eq!(l.slope(&L, 0.5, 10.0, Some(0.1)), 2.0);
        assert!((l.slope(&L, 0.95, 1.0, Some(0.1)) - 0.5).abs() < 1e-12);
        assert!((l.slope(&L, 0.0, -1.0, Some(0.1)) - 0.0).abs() < 1e-15);
        // Without h, the last step's size.
        assert!((l.slope(&L, 0.95, 1.0, None) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_vector_keeps_its_direction_when_one_input_saturates() {
        let limits = [L, L];
        let mut limiters = [Limiter::default(); 2];
        let mut out = [0.0; 2];
        // Nothing applied yet: each input clamped on its own.
        limit_vector(&limits, &limiters, 0.0, &[2.0, 0.5], &mut out);
        assert_eq!(out, [1.0, 0.5]);
        let wide = [Limits {
            rate_max: f64::MAX,
            ..L
        }; 2];
        for (l, u) in limiters.iter_mut().zip([0.2, 0.2]) {
            l.record(0.0, u, 0.1);
        }
        // From (0.2, 0.2) towards (1.8, 0.6): u1 reaches 1.0 at α = 0.5, u2 moves half way.
        let alpha = limit_vector(&wide, &limiters, 0.1, &[1.8, 0.6], &mut out);
        assert!((alpha - 0.5).abs() < 1e-15);
        assert!(
            (out[0] - 1.0).abs() < 1e-15 && (out[1] - 0.4).abs() < 1e-15,
            "{out:?}"
        );
        // Inside the box: the raw vector bit for bit.
        assert_eq!(
            limit_vector(&wide, &limiters, 0.1, &[0.1 + 0.2, 0.7], &mut out),
            1.0
        );
        assert_eq!(out, [0.1 + 0.2, 0.7]);
        // Slopes scaled together: the first would leave the range within the step.
        let beta = limit_slopes(
            &wide,
            &limiters,
            &[0.9, 0.5],
            &[2.0, 1.0],
            Some(0.1),
            &mut out,
        );
        assert!((beta - 0.5).abs() < 1e-12);
        assert!((out[0] - 1.0).abs() < 1e-12 && (out[1] - 0.5).abs() < 1e-12);
    }

    #[test]
    fn bad_limits_are_named() {
        let bad = Limits {
            u_min: 1.0,
            u_max: 0.0,
            rate_max: 1.0,
        };
        assert!(bad.problem().unwrap().contains("u_min"));
        let bad = Limits {
            rate_max: 0.0,
            ..Limits::NONE
        };
        assert!(bad.problem().unwrap().contains("rate_max"));
        assert!(Limits::NONE.problem().is_none());
    }

    #[test]
    fn the_state_round_trips() {
        let mut l = Limiter::default();
        l.record(1.5, 0.25, 0.01);
        let mut out = Vec::new();
        l.save(&mut out);
        let mut back = Limiter::default();
        back.load(&mut Reader::new(&out)).unwrap();
        assert_eq!(back, l);
    }
}
