//! Nonlinear IMC (Hirschorn inverse + filter of the relative degree, §9.3 [Economou1986,
//! Henson1991]) and the MAADC of Fig. 9.2.1: that IMC plus the DOB with an embedded state
//! observer of §8.2 (eq. 8.2.5, Fig. 8.2.2), for a SISO control-affine model of relative
//! degree r.
//!
//! * IMC: e = r_sp − y + h(z_c); the filter F = 1/(λ s + 1)^r gives e_f and its r-th derivative;
//!   the controller's model z_c is driven by u_c = (e_f^{(r)} − L_f^r h(z_c))/L_g L_f^{r−1} h(z_c),
//!   so that h(z_c) follows e_f (the model output is the IMC's internal model output ŷ).
//! * DOB (§8.2): the observer state z_o follows ż_o = f(z_o) + g(z_o) v̂ with
//!   v̂ = (Q s^r y − L_f^r h(z_o))/L_g L_f^{r−1} h(z_o), Q = 1/(τ s + 1)^r (block #2), so h(z_o)
//!   follows Q·y; D̂ = v̂ − Q u (block #6). For a linear model this is exactly Q·d.
//! * MAADC: u = u_c − D̂ (IMC on the measured error, the DOB compensating the input).
//!
//! Everything is one ODE in (z_c, IMC filter, z_o, y filter, u filter) with the setpoint and
//! the measurement held over a communication step, integrated adaptively
//! ([`super::integrate`]). The filters start at rest on the signals at the start (the IMC
//! filter on h(z_c), so the model output and the filtered error agree), and both model copies
//! at the given state: the matched initial conditions of the thesis's runs.

use super::integrate::{integrate, IntegrationError, Tolerance};
use super::lie::{lie_f, lie_g_lie_f};
use super::ControlAffine;
use crate::error::DesignError;
use serde::{Deserialize, Serialize};

/// Tuning of the nonlinear IMC / MAADC.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NonlinearMaadcDesign {
    /// Relative degree r of the model.
    pub relative_degree: usize,
    /// IMC filter time constant λ (0.7 in §9.4).
    pub lambda: f64,
    /// DOB filter time constant τ (0.02 in §9.4).
    pub tau: f64,
    /// Whether the DOB acts (false: nonlinear IMC alone).
    pub dob: bool,
}

/// Signals of the controller at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NonlinearOutputs {
    /// Plant input u.
    pub u: f64,
    /// IMC output u_c.
    pub u_c: f64,
    /// Disturbance estimate D̂ (0 without the DOB).
    pub d_hat: f64,
    /// Internal model output ŷ = h(z_c).
    pub y_model: f64,
}

/// A running nonlinear IMC or MAADC for model `M`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct NonlinearMaadc<M> {
    model: M,
    design: NonlinearMaadcDesign,
    /// [z_c (n), IMC filter (r), z_o (n), y filter (r), u filter (r)].
    state: Vec<f64>,
    started: bool,
    suggestion: f64,
    rtol: f64,
    atol: f64,
}

fn binomial(n: usize, k: usize) -> f64 {
    (0..k).fold(1.0, |b, q| b * (n - q) as f64 / (q + 1) as f64)
}

/// s^r/(T s + 1)^r applied through a chain w_1 … w_r of lags with input w_0.
fn derivative_of_chain(input: f64, chain: &[f64], t: f64) -> f64 {
    let r = chain.len();
    (0..=r)
        .map(|k| {
            let w = if k == 0 { input } else { chain[k - 1] };
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            sign * binomial(r, k) * w
        })
        .sum::<f64>()
        / t.powi(r as i32)
}

fn chain_derivative(input: f64, chain: &[f64], t: f64) -> Vec<f64> {
    (0..chain.len())
        .map(|k| {
            let previous = if k == 0 { input } else { chain[k - 1] };
            (previous - chain[k]) / t
        })
        .collect()
}

impl<M: ControlAffine + Clone> NonlinearMaadc<M> {
    /// The controller with both model copies at `x0`.
    pub fn new(
        model: M,
        design: NonlinearMaadcDesign,
        x0: &[f64],
        tol: Tolerance,
    ) -> Result<Self, DesignError> {
        crate::imc::check_positive("lambda", design.lambda)?;
        crate::imc::check_positive("tau", design.tau)?;
        let n = model.states().len();
        if model.inputs().len() != 1 || model.outputs().len() != 1 || x0.len() != n {
            return Err(DesignError::Degenerate {
                element: "model".into(),
                why: "the nonlinear IMC/MAADC here is for SISO models, with an initial state per model state",
            });
        }
        if design.relative_degree == 0 || design.relative_degree > super::lie::MAX_ORDER - 1 {
            return Err(DesignError::Parameter {
                name: "relative_degree",
                value: design.relative_degree as f64,
                expected: "the model's relative degree, between 1 and 3",
            });
        }
        let r = design.relative_degree;
        let mut state = vec![0.0; 2 * n + 3 * r];
        state[..n].copy_from_slice(x0);
        state[n + r..2 * n + r].copy_from_slice(x0);
        Ok(Self {
            model,
            design,
            state,
            started: false,
            suggestion: 0.0,
            rtol: tol.rtol,
            atol: tol.atol,
        })
    }

    fn parts(&self) -> (usize, usize) {
        (self.model.states().len(), self.design.relative_degree)
    }

    /// The input that makes the model output's r-th derivative `target` at state z.
    fn inverse(&self, z: &[f64], target: f64) -> f64 {
        let r = self.design.relative_degree;
        (target - lie_f(&self.model, z, 0, r)) / lie_g_lie_f(&self.model, z, 0, 0, r - 1)
    }

    fn signals(&self, s: &[f64], setpoint: f64, y: f64) -> NonlinearOutputs {
        let (n, r) = self.parts();
        let zc = &s[..n];
        let y_model = self.model.h(zc)[0];
        let e = setpoint - y + y_model;
        let ef = derivative_of_chain(e, &s[n..n + r], self.design.lambda);
        let u_c = self.inverse(zc, ef);
        let d_hat = if self.design.dob {
            let zo = &s[n + r..2 * n + r];
            let yd = derivative_of_chain(y, &s[2 * n + r..2 * n + 2 * r], self.design.tau);
            self.inverse(zo, yd) - s[2 * n + 3 * r - 1]
        } else {
            0.0
        };
        NonlinearOutputs {
            u: u_c - d_hat,
            u_c,
            d_hat,
            y_model,
        }
    }

    fn field(&self, s: &[f64], setpoint: f64, y: f64) -> Vec<f64> {
        let (n, r) = self.parts();
        let out = self.signals(s, setpoint, y);
        let mut ds = Vec::with_capacity(s.len());
        let derivative = |x: &[f64], v: f64| self.model.derivative(x, &[v]);
        ds.extend(derivative(&s[..n], out.u_c));
        let e = setpoint - y + out.y_model;
        ds.extend(chain_derivative(e, &s[n..n + r], self.design.lambda));
        let zo = &s[n + r..2 * n + r];
        let v_hat = if self.design.dob {
            let yd = derivative_of_chain(y, &s[2 * n + r..2 * n + 2 * r], self.design.tau);
            self.inverse(zo, yd)
        } else {
            0.0
        };
        ds.extend(derivative(zo, v_hat));
        ds.extend(chain_derivative(
            y,
            &s[2 * n + r..2 * n + 2 * r],
            self.design.tau,
        ));
        ds.extend(chain_derivative(
            out.u,
            &s[2 * n + 2 * r..],
            self.design.tau,
        ));
        ds
    }

    fn start(&mut self, setpoint: f64, y: f64) {
        if self.started {
            return;
        }
        let (n, r) = self.parts();
        let y_model = self.model.h(&self.state[..n])[0];
        for k in 0..r {
            self.state[n + k] = y_model;
            self.state[2 * n + r + k] = y;
        }
        let u = self.signals(&self.state, setpoint, y).u;
        for k in 0..r {
            self.state[2 * n + 2 * r + k] = u;
        }
        // The u filter feeds D̂, which feeds u: settle it by fixed-point iteration (a
        // contraction: D̂ depends on the filtered u only through −Q u).
        for _ in 0..50 {
            let u = self.signals(&self.state, setpoint, y).u;
            for k in 0..r {
                self.state[2 * n + 2 * r + k] = u;
            }
        }
        self.started = true;
    }

    /// The controller's signals at the current state for setpoint `setpoint` and measurement
    /// `y` (the filters are put at rest on them first if this is the first instant).
    pub fn outputs(&self, setpoint: f64, y: f64) -> NonlinearOutputs {
        if self.started {
            self.signals(&self.state, setpoint, y)
        } else {
            let mut c = self.clone();
            c.start(setpoint, y);
            c.signals(&c.state, setpoint, y)
        }
    }

    /// Advances by `h` with `setpoint` and `y` held.
    pub fn step(&mut self, h: f64, setpoint: f64, y: f64) -> Result<(), IntegrationError> {
        self.start(setpoint, y);
        let tol = Tolerance {
            rtol: self.rtol,
            atol: self.atol,
            ..Tolerance::default()
        };
        let mut s = self.state.clone();
        let me = self.clone();
        self.suggestion = integrate(
            |x| me.field(x, setpoint, y),
            &mut s,
            h,
            self.suggestion,
            &tol,
        )?;
        self.state = s;
        Ok(())
    }
}
