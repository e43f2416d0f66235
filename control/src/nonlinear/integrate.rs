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
    /// Most internal steps per call.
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

/// Advances `x` by `h` along ẋ = `field`(x); `first_step` is a suggestion (the last accepted
/// internal step, kept by the caller between calls; 0 lets the integrator choose). Returns
/// the step to suggest next time.
pub fn integrate(
    mut field: impl FnMut(&[f64]) -> Vec<f64>,
    x: &mut Vec<f64>,
    h: f64,
    first_step: f64,
    tol: &Tolerance,
) -> Result<f64, IntegrationError> {
    if !(tol.rtol > 0.0 && tol.atol > 0.0 && tol.rtol.is_finite() && tol.atol.is_finite()) {
        return Err(IntegrationError::BadTolerance {
            rtol: tol.rtol,
            atol: tol.atol,
        });
    }
    let n = x.len();
    let finite = |v: &[f64]| v.iter().all(|c| c.is_finite());
    let mut t = 0.0;
    let mut k0 = field(x);
    if !finite(&k0) || !finite(x) {
        return Err(IntegrationError::NonFinite {
            at: 0.0,
            state: x.clone(),
        });
    }
    let mut dt = if first_step > 0.0 {
        first_step.min(h)
    } else {
        (h * 0.01).max(h.min(1e-6))
    };
    let mut steps = 0;
    let mut last_accepted = dt;
    while t < h {
        if steps >= tol.max_steps {
            return Err(IntegrationError::TooManySteps(tol.max_steps));
        }
        steps += 1;
        let last = t + dt >= h * (1.0 - 1e-14);
        if last {
            dt = h - t;
        }
        let mut k: Vec<Vec<f64>> = vec![k0.clone()];
        for row in A.iter().skip(1) {
            let xs: Vec<f64> = (0..n)
                .map(|i| x[i] + dt * k.iter().zip(row).map(|(ks, a)| a * ks[i]).sum::<f64>())
                .collect();
            k.push(field(&xs));
        }
        let x5: Vec<f64> = (0..n)
            .map(|i| x[i] + dt * (0..7).map(|s| B5[s] * k[s][i]).sum::<f64>())
            .collect();
        let err = (0..n)
            .map(|i| {
                let e = dt * (0..7).map(|s| (B5[s] - B4[s]) * k[s][i]).sum::<f64>();
                let scale = tol.atol + tol.rtol * x[i].abs().max(x5[i].abs());
                (e / scale).powi(2)
            })
            .sum::<f64>()
            / n.max(1) as f64;
        let err = err.sqrt();
        if !err.is_finite() || !finite(&x5) {
            dt *= 0.25;
            if dt < h * 1e-14 {
                return Err(IntegrationError::NonFinite {
                    at: t,
                    state: x.clone(),
                });
            }
            continue;
        }
        if err <= 1.0 {
            t = if last { h } else { t + dt };
            *x = x5;
            k0 = k[6].clone();
            last_accepted = dt;
            let grow = if err == 0.0 {
                5.0
            } else {
                (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
            };
            dt *= grow;
        } else {
            dt *= (0.9 * err.powf(-0.2)).clamp(0.1, 1.0);
        }
    }
    Ok(last_accepted)
}
