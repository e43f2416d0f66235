//! Adaptive integration of ẋ = F(x) over one communication step with the inputs held: the
//! Dormand-Prince 5(4) embedded Runge-Kutta pair with error control (Hairer, Nørsett & Wanner,
//! *Solving ODEs I*, §II.4-5), so that the accuracy is set by the tolerance, not by the
//! communication step. Every call is bounded (at most `max_steps` internal steps) and
//! non-finite states are refused, so a co-simulation can neither hang nor run on NaN.

/// Error tolerances and limits of the integrator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerance {
    /// Relative tolerance per component.
    pub rtol: f64,
    /// Absolute tolerance per component.
    pub atol: f64,
    /// Most internal steps (accepted and rejected) per call: the effort budget of one
    /// communication step.
    pub max_steps: usize,
}

impl Default for Tolerance {
    fn default() -> Self {
        Self {
            rtol: 1e-10,
            atol: 1e-12,
            max_steps: 200_000,
        }
    }
}

/// Why an integration step failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IntegrationError {
    /// The state or its derivative became NaN or infinite.
    #[error("the state became non-finite at t + {at} (x = {state:?}); the model left its domain")]
    NonFinite {
        /// Time into the step.
        at: f64,
        /// The last finite state.
        state: Vec<f64>,
    },
    /// More internal steps than allowed (a stiff or exploding model).
    #[error(
        "more than {0} internal steps in one communication step (stiff or unbounded dynamics)"
    )]
    TooManySteps(usize),
    /// The tolerance is not usable.
    #[error("tolerance rtol = {rtol}, atol = {atol} is invalid: both must be positive and finite")]
    BadTolerance {
        /// rtol.
        rtol: f64,
        /// atol.
        atol: f64,
    },
}

/// Stage coefficients (the system is autonomous over a step: inputs are held).
const A: [[f64; 6]; 7] = [
    [0.0; 6],
    [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
];
/// Fifth-order weights (the last row of A, first-same-as-last).
const B5: [f64; 7] = [
    35.0 / 384.0,
    0.0,
    500.0 / 1113.0,
    125.0 / 192.0,
    -2187.0 / 6784.0,
    11.0 / 84.0,
    0.0,
];
/// Fourth-order weights.
const B4: [f64; 7] = [
    5179.0 / 57600.0,
    0.0,
    7571.0 / 16695.0,
    393.0 / 640.0,
    -92097.0 / 339200.0,
    187.0 / 2100.0,
    1.0 / 40.0,
];

/// What one call of [`Integrator::advance`] did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stats {
    /// Internal steps accepted.
    pub accepted: usize,
    /// Internal steps rejected by the error control.
    pub rejected: usize,
    /// The last accepted internal step.
    pub last_step: f64,
    /// The step the error control proposes next: the suggestion for a following call (where
    /// the last step was shortened to end on the call's end, the step it had proposed).
    pub next_step: f64,
}

/// The Dormand-Prince 5(4) integrator with its work buffers: once sized for a state
/// dimension, a call allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct Integrator {
    k: [Vec<f64>; 7],
    stage: Vec<f64>,
    x: Vec<f64>,
    x5: Vec<f64>,
}

impl Integrator {
    fn size(&mut self, n: usize) {
        if self.x.len() != n {
            for k in &mut self.k {
                k.resize(n, 0.0);
            }
            self.stage.resize(n, 0.0);
            self.x.resize(n, 0.0);
            self.x5.resize(n, 0.0);
        }
    }

    /// Advances `x` by `h` along ẋ = `field`(τ, x) (τ from 0 to h; `field` writes ẋ into its
    /// last argument), taking at most `tol.max_steps` internal steps; `first_step` is a
    /// suggestion (0 lets the integrator choose). On error `x` is unchanged.
    pub fn advance(
        &mut self,
        mut field: impl FnMut(f64, &[f64], &mut [f64]),
        x: &mut [f64],
        h: f64,
        first_step: f64,
        tol: &Tolerance,
    ) -> Result<Stats, IntegrationError> {
        let first = first_step_of(tol, h, first_step)?;
        let n = x.len();
        self.size(n);
        let finite = |v: &[f64]| v.iter().all(|c| c.is_finite());
        self.x.copy_from_slice(x);
        let mut t = 0.0;
        field(0.0, &self.x, &mut self.k[0]);
        if !finite(&self.k[0]) || !finite(&self.x) {
            return Err(IntegrationError::NonFinite {
                at: 0.0,
                state: x.to_vec(),
            });
        }
        let mut dt = first;
        let mut stats = Stats {
            last_step: dt,
            ..Stats::default()
        };
        let mut proposed = dt;
        while t < h {
            if stats.accepted + stats.rejected >= tol.max_steps {
                return Err(IntegrationError::TooManySteps(tol.max_steps));
            }
            let last = t + dt >= h * (1.0 - 1e-14);
            if last {
                proposed = dt;
                dt = h - t;
            }
            for (s, c) in C.iter().enumerate().skip(1) {
                match s {
                    1 => stage_state::<1>(&self.k, &self.x, dt, &mut self.stage),
                    2 => stage_state::<2>(&self.k, &self.x, dt, &mut self.stage),
                    3 => stage_state::<3>(&self.k, &self.x, dt, &mut self.stage),
                    4 => stage_state::<4>(&self.k, &self.x, dt, &mut self.stage),
                    5 => stage_state::<5>(&self.k, &self.x, dt, &mut self.stage),
                    _ => stage_state::<6>(&self.k, &self.x, dt, &mut self.stage),
                }
                let tau = t + dt * c;
                field(tau, &self.stage, &mut self.k[s]);
            }
            // The fifth-order solution is the last stage (first same as last: B5 is the
            // last row of A and B5[6] = 0), so only the error estimate is summed here.
            self.x5.copy_from_slice(&self.stage);
            let err = error_sum(&self.k, &self.x, &self.x5, dt, tol);
            let err = (err / n.max(1) as f64).sqrt();
            if !err.is_finite() || !finite(&self.x5) {
                stats.rejected += 1;
                dt *= 0.25;
                if dt < h * 1e-14 {
                    return Err(IntegrationError::NonFinite {
                        at: t,
                        state: self.x.clone(),
                    });
                }
                continue;
            }
            if err <= 1.0 {
                t = if last { h } else { t + dt };
                std::mem::swap(&mut self.x, &mut self.x5);
                // First same as last: the last stage's derivative starts the next step (the
                // old first stage's buffer is rewritten before it is read again).
                self.k.swap(0, 6);
                stats.accepted += 1;
                stats.last_step = dt;
                let grow = if err == 0.0 {
                    5.0
                } else {
                    (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
                };
                dt *= grow;
                stats.next_step = if last { proposed.max(dt) } else { dt };
            } else {
                stats.rejected += 1;
                dt *= (0.9 * err.powf(-0.2)).clamp(0.1, 1.0);
            }
        }
        x.copy_from_slice(&self.x);
        Ok(stats)
    }
}

/// The first internal step of a call over `h` for the caller's `suggestion` (at most h;
/// without one, h/100 but at least min(h, 1e-6)), once the tolerance is found usable.
pub(crate) fn first_step_of(
    tol: &Tolerance,
    h: f64,
    suggestion: f64,
) -> Result<f64, IntegrationError> {
    if !(tol.rtol > 0.0 && tol.atol > 0.0 && tol.rtol.is_finite() && tol.atol.is_finite()) {
        return Err(IntegrationError::BadTolerance {
            rtol: tol.rtol,
            atol: tol.atol,
        });
    }
    Ok(if suggestion > 0.0 {
        suggestion.min(h)
    } else {
        (h * 0.01).max(h.min(1e-6))
    })
}

/// Most internal steps one communication step of a nonlinear FMU may take.
pub const MAX_BUDGET: usize = 100_000;

/// The internal-step budget of a nonlinear FMU's steps at one relative tolerance: an advance
/// over h of dynamics whose fastest time scale is τ may take 1000 + 10·(h/τ)·rtol^(−1/5)
/// internal steps (the DP5 step at rtol is about τ·rtol^(1/5)). rtol^(−1/5) is computed once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Budget {
    rtol: f64,
    root: f64,
}

impl Budget {
    /// The budget at relative tolerance `rtol`.
    pub fn new(rtol: f64) -> Self {
        Self {
            rtol,
            root: rtol.powf(-0.2),
        }
    }

    /// The relative tolerance.
    pub fn rtol(&self) -> f64 {
        self.rtol
    }

    /// The steps allowed over `h` at time scale `scale`; None beyond [`MAX_BUDGET`].
    pub fn steps(&self, h: f64, scale: f64) -> Option<usize> {
        let need = 1000.0 + 10.0 * (h / scale) * self.root;
        (need.is_finite() && need <= MAX_BUDGET as f64).then_some(need.ceil() as usize)
    }
}

/// The error estimate's weights B5 − B4.
const ERROR: [f64; 7] = [
    B5[0] - B4[0],
    B5[1] - B4[1],
    B5[2] - B4[2],
    B5[3] - B4[3],
    B5[4] - B4[4],
    B5[5] - B4[5],
    B5[6] - B4[6],
];

/// The first `n` components of each of the first `S` vectors of `k` (a plain loop: built
/// with `array::from_fn`, each element was a call in the innermost step loop).
#[inline(always)]
pub(crate) fn first_n<const S: usize>(k: &[Vec<f64>], n: usize) -> [&[f64]; S] {
    let mut out: [&[f64]; S] = [&[]; S];
    for (o, v) in out.iter_mut().zip(k) {
        *o = &v[..n];
    }
    out
}

/// The state at stage `S`: x + dt·Σ_{j<S} A[S][j]·k_j per component, the terms summed in
/// stage order from zero (`S` fixed at compile time, so the coefficients are constants and
/// the loop over stages unrolls).
fn stage_state<const S: usize>(k: &[Vec<f64>; 7], x: &[f64], dt: f64, out: &mut [f64]) {
    let n = out.len();
    let row = &A[S];
    let ks: [&[f64]; S] = first_n(k, n);
    let x = &x[..n];
    for i in 0..n {
        let mut acc = 0.0;
        for j in 0..S {
            acc += row[j] * ks[j][i];
        }
        out[i] = x[i] + dt * acc;
    }
}

/// Σ_i (dt·e_i / scale_i)² with e = Σ_s ERROR[s]·k_s (summed in stage order from zero) and
/// scale_i = atol + rtol·max(|x_i|, |x5_i|).
fn error_sum(k: &[Vec<f64>; 7], x: &[f64], x5: &[f64], dt: f64, tol: &Tolerance) -> f64 {
    let n = x.len();
    let ks: [&[f64]; 7] = first_n(k, n);
    let x5 = &x5[..n];
    let mut err = 0.0;
    for i in 0..n {
        let mut e = 0.0;
        for (s, d) in ERROR.iter().enumerate() {
            e += d * ks[s][i];
        }
        let scale = tol.atol + tol.rtol * x[i].abs().max(x5[i].abs());
        err += (dt * e / scale).powi(2);
    }
    err
}

/// Stage times as fractions of the internal step.
const C: [f64; 7] = [0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0, 1.0];

/// Advances `x` by `h` along ẋ = `field`(x) with the inputs held; `first_step` is a
/// suggestion (the last accepted internal step, kept by the caller between calls; 0 lets the
/// integrator choose). Returns the step to suggest next time. Allocates its work buffers;
/// use an [`Integrator`] to reuse them.
pub fn integrate<V: AsRef<[f64]>>(
    mut field: impl FnMut(&[f64]) -> V,
    x: &mut [f64],
    h: f64,
    first_step: f64,
    tol: &Tolerance,
) -> Result<f64, IntegrationError> {
    let mut integrator = Integrator::default();
    let stats = integrator.advance(
        |_, x, dx| dx.copy_from_slice(field(x).as_ref()),
        x,
        h,
        first_step,
        tol,
    )?;
    Ok(stats.next_step)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fifth_order_weights_are_the_last_stage_row() {
        // Integrator::advance takes the fifth-order solution from the last stage.
        assert_eq!(A[6][..6], B5[..6]);
        assert_eq!(B5[6], 0.0);
    }

    #[test]
    fn a_linear_decay_is_integrated_to_the_tolerance() {
        let mut x = [1.0, -2.0];
        let stats = Integrator::default()
            .advance(
                |_, x, dx| {
                    dx[0] = -x[0];
                    dx[1] = -3.0 * x[1] + x[0];
                },
                &mut x,
                2.0,
                0.0,
                &Tolerance::default(),
            )
            .unwrap();
        let e1 = (-2.0f64).exp();
        // x2 = −2 e^{−3t} + (e^{−t} − e^{−3t})/2.
        let want = [e1, -2.0 * (-6.0f64).exp() + 0.5 * (e1 - (-6.0f64).exp())];
        for (got, want) in x.iter().zip(want) {
            assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        }
        assert!(stats.accepted > 10 && stats.rejected < stats.accepted);
    }
}
