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
//! the measurement held (or ramped, with input derivatives) over a communication step,
//! integrated adaptively ([`super::integrate`]).
//!
//! **Start.** At the first instant the filters are put at rest on the signals present: the
//! IMC filter on h(z_c) (so model output and filtered error agree), the y filter on y, and the
//! u filter on the observer's v̂ at rest, so that D̂(0) = 0 exactly and u(0) = u_c(0); for a
//! plant at rest this is its steady input. The observer's state z_o is first moved to the
//! equilibrium of the model whose output is the measured y(0) (Newton on f(z) + g(z)v = 0,
//! h(z) = y from the given state), so a measured output that differs from the model's start
//! leaves no lasting offset in the estimate.
//!
//! **Limits.** With an input range, the plant input is u_a = clamp(u_c − D̂) inside the ODE;
//! the internal model is driven by u_a + D̂ and the u filter by u_a, so saturation is not
//! seen as a disturbance and the inverse is evaluated with the limited input. With
//! `anti_windup = false` (the naive clamp) they see u_c and u_c − D̂ and only the output is
//! clamped. While the input is limited (with anti-windup) the IMC filter is conditioned: it
//! follows the model's realized output, so that filter and model stay consistent (the
//! inverse matches the r-th derivative only, and would otherwise keep any offset the
//! saturation made); relative degree 1, the CSTR's, is supported.
//!
//! **Manual, sampled, bumpless** ([`Drive`]). In manual the applied input comes from outside:
//! the internal model sees it plus the estimate and the u filter sees it, as with
//! anti-windup, while the IMC filter runs on. [`NonlinearMaadc::rebase`] then moves the IMC
//! filter once so that the controller's plant input is a given value (the bumpless switch to
//! automatic, or across a DOB switch): shifting every state of the chain by δ changes the
//! filtered error's r-th derivative by −δ/λ^r, so one shift meets the inverse's target
//! exactly, for any r. A sampled controller integrates the same ODE over each period with the
//! setpoint and measurement held at their sampled values and the plant input, u_c and D̂ held
//! at the values computed at the sample instant (the exact zero-order-hold discretization of
//! the continuous controller: as the period goes to 0 it is the continuous one).
//!
//! **DOB switch.** With the DOB off its observer and filters are frozen (they do not run);
//! switched on, it starts at rest on the measurement of that instant (D̂ = 0, so the plant
//! input does not jump) and estimates from there.

use super::integrate::{IntegrationError, Integrator, Tolerance};
use super::lie::{along_output_state, lie_along, lie_f, lie_g_lie_f};
use super::ControlAffine;
use super::Values;
use crate::error::DesignError;
use crate::persist::{push_flag, Persist, PersistError, Reader};

/// Tuning of the nonlinear IMC / MAADC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NonlinearMaadcDesign {
    /// Relative degree r of the model.
    pub relative_degree: usize,
    /// IMC filter time constant λ (0.7 in §9.4).
    pub lambda: f64,
    /// DOB filter time constant τ (0.02 in §9.4).
    pub tau: f64,
    /// Whether the DOB acts (false: nonlinear IMC alone).
    pub dob: bool,
    /// The plant input range (u_min, u_max), if limited.
    pub limits: Option<(f64, f64)>,
    /// With limits: the internal model and the DOB see the applied input (true), or the
    /// unlimited u_c and u_c − D̂ while only the output is clamped (false, the naive clamp).
    pub anti_windup: bool,
}

/// Signals of the controller (or their time derivatives) at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NonlinearOutputs {
    /// Plant input u (limited).
    pub u: f64,
    /// IMC output u_c.
    pub u_c: f64,
    /// Disturbance estimate D̂ (0 without the DOB).
    pub d_hat: f64,
    /// Internal model output ŷ = h(z_c).
    pub y_model: f64,
}

/// What drives the internal model and the DOB's input filter over a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// The controller's own plant input (automatic, continuous).
    Own,
    /// Manual: the applied plant input starts at `u` and rises at `du` (clamped to the
    /// limits); the internal model and the DOB track it.
    Applied {
        /// Applied input at the start of the step.
        u: f64,
        /// Its slope.
        du: f64,
    },
    /// Sampled: the values computed at the sample instant, held over the period.
    Held {
        /// The applied (limited, or manual) plant input.
        u: f64,
        /// The IMC output there.
        u_c: f64,
        /// The estimate there.
        d_hat: f64,
        /// In manual: the internal model and the DOB track the applied input whatever the
        /// anti-windup switch says.
        tracking: bool,
    },
}

/// A model's vector fields f and g at one state.
#[derive(Debug, Clone, Default)]
struct Fields {
    f: Values<f64>,
    g: Values<f64>,
}

impl Fields {
    /// ż = f + g·u into `out` (as [`ControlAffine::derivative`] computes it).
    fn derivative(&self, u: f64, out: &mut [f64]) {
        let n = out.len();
        let (f, g) = (&self.f[..n], &self.g[..n]);
        for ((d, fk), gk) in out.iter_mut().zip(f).zip(g) {
            *d = *fk;
            *d += gk * u;
        }
    }
}

/// The evaluation behind the last outputs, kept for the next step: a master reads the
/// outputs at a communication point and then steps from the same state with the same inputs,
/// so the step's first stage needs exactly this evaluation.
#[derive(Debug, Clone, Default)]
struct Kept {
    state: Vec<f64>,
    setpoint: f64,
    y: f64,
    observer_live: bool,
    /// None until the first outputs: nothing kept yet.
    design: Option<NonlinearMaadcDesign>,
    out: NonlinearOutputs,
    v_hat: f64,
    fields: [Fields; 2],
}

impl Kept {
    /// Whether this is the evaluation at `s`, `setpoint`, `y` for `design` and the observer
    /// running or not (every argument compared bit for bit).
    fn matches(
        &self,
        s: &[f64],
        setpoint: f64,
        y: f64,
        observer_live: bool,
        design: &NonlinearMaadcDesign,
    ) -> bool {
        self.observer_live == observer_live
            && self.setpoint.to_bits() == setpoint.to_bits()
            && self.y.to_bits() == y.to_bits()
            && self.design.as_ref() == Some(design)
            && self.state.len() == s.len()
            && self
                .state
                .iter()
                .zip(s)
                .all(|(a, b)| a.to_bits() == b.to_bits())
    }
}

/// A running nonlinear IMC or MAADC for model `M`.
#[derive(Debug, Clone)]
pub struct NonlinearMaadc<M> {
    model: M,
    /// The model's state dimension n.
    n: usize,
    /// (k, c) when the model's output is c·x_k ([`ControlAffine::output_state`]).
    output_state: Option<(usize, f64)>,
    design: NonlinearMaadcDesign,
    /// [z_c (n), IMC filter (r), z_o (n), y filter (r), u filter (r)].
    state: Vec<f64>,
    started: bool,
    /// Whether the observer runs (false with the DOB off: frozen until switched on).
    observer_live: bool,
    suggestion: f64,
    rtol: f64,
    atol: f64,
    integrator: Integrator,
    last: Stats,
    /// The evaluation of the last [`NonlinearMaadc::outputs`].
    kept: std::cell::RefCell<Kept>,
}

/// Effort of the last step (for benchmarks and budget reports).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stats {
    /// Internal steps accepted and rejected.
    pub internal_steps: usize,
}

/// s^r/(T s + 1)^r applied through a chain w_1 … w_r of lags with input w_0.
pub(crate) fn derivative_of_chain(input: f64, chain: &[f64], t: f64) -> f64 {
    // Σ_k (−1)^k C(r, k) w_k / T^r, the binomial coefficients built up term by term.
    if let [w] = chain {
        // r = 1, the loop's operations without the unit factors: the same value.
        return (input - w) / t;
    }
    let r = chain.len();
    let (mut sum, mut coefficient, mut scale) = (input, 1.0, 1.0);
    for (k, w) in chain.iter().enumerate() {
        coefficient = -coefficient * (r - k) as f64 / (k + 1) as f64;
        sum += coefficient * w;
        scale *= t;
    }
    sum / scale
}

fn chain_derivative(input: f64, chain: &[f64], t: f64, out: &mut [f64]) {
    for k in 0..chain.len() {
        let previous = if k == 0 { input } else { chain[k - 1] };
        out[k] = (previous - chain[k]) / t;
    }
}

/// Newton's method on `residual(x) = 0` (as many equations as unknowns) from `x0`, with a
/// finite-difference Jacobian; None if it does not converge.
fn newton(residual: impl Fn(&[f64]) -> Vec<f64>, x0: Vec<f64>) -> Option<Vec<f64>> {
    let dim = x0.len();
    let norm = |r: &[f64]| r.iter().map(|x| x * x).sum::<f64>().sqrt();
    let mut x = x0;
    for _ in 0..50 {
        let r0 = residual(&x);
        let size = norm(&r0);
        if !size.is_finite() {
            return None;
        }
        if size < 1e-13 {
            return Some(x);
        }
        let mut jac = nalgebra::DMatrix::<f64>::zeros(dim, dim);
        for c in 0..dim {
            let mut xp = x.clone();
            let step = 1e-7 * (1.0 + x[c].abs());
            xp[c] += step;
            let r1 = residual(&xp);
            for row in 0..dim {
                jac[(row, c)] = (r1[row] - r0[row]) / step;
            }
        }
        let rhs = nalgebra::DVector::from_iterator(dim, r0.iter().map(|x| -x));
        let delta = jac.lu().solve(&rhs)?;
        for k in 0..dim {
            x[k] += delta[k];
        }
    }
    (norm(&residual(&x)) < 1e-9).then_some(x)
}

/// The equilibrium of a SISO model whose output is `y`, by Newton's method on
/// (f(z) + g(z) v = 0, h(z) = y) from `z0`; None if it does not converge.
pub fn equilibrium_with_output<M: ControlAffine>(
    model: &M,
    z0: &[f64],
    y: f64,
) -> Option<Vec<f64>> {
    let n = z0.len();
    // Start v at the input that best holds z0 in least squares.
    let g = model.g(z0, 0);
    let f = model.f(z0);
    let gg: f64 = g.iter().map(|x| x * x).sum();
    let v = if gg > 0.0 {
        -g.iter().zip(&f).map(|(a, b)| a * b).sum::<f64>() / gg
    } else {
        0.0
    };
    let mut start = z0.to_vec();
    start.push(v);
    let residual = |x: &[f64]| -> Vec<f64> {
        let mut r = model.derivative(&x[..n], &[x[n]]).to_vec();
        r.push(model.h(&x[..n])[0] - y);
        r
    };
    newton(residual, start).map(|mut x| {
        x.truncate(n);
        x
    })
}

/// The equilibrium of a SISO model under the constant input `u` (f(z) + g(z) u = 0), by
/// Newton's method from `z0`; None if it does not converge.
pub fn equilibrium_with_input<M: ControlAffine>(model: &M, z0: &[f64], u: f64) -> Option<Vec<f64>> {
    newton(|z| model.derivative(z, &[u]).to_vec(), z0.to_vec())
}

/// Why the design's input range is unusable, if it is.
fn check_limits(design: &NonlinearMaadcDesign) -> Result<(), DesignError> {
    if design.limits.is_some() && design.relative_degree != 1 {
        return Err(DesignError::Parameter {
            name: "relative_degree",
            value: design.relative_degree as f64,
            expected: "1 with actuator limits (the anti-windup conditioning of the IMC filter is implemented for relative degree 1)",
        });
    }
    if let Some((lo, hi)) = design.limits {
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(DesignError::Parameter {
                name: "u_min",
                value: lo,
                expected: "finite limits with u_min < u_max",
            });
        }
    }
    Ok(())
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
        check_limits(&design)?;
        let r = design.relative_degree;
        let mut state = vec![0.0; 2 * n + 3 * r];
        state[..n].copy_from_slice(x0);
        state[n + r..2 * n + r].copy_from_slice(x0);
        let output_state = model.output_state(0);
        Ok(Self {
            model,
            n,
            output_state,
            design,
            state,
            started: false,
            observer_live: design.dob,
            suggestion: 0.0,
            rtol: tol.rtol,
            atol: tol.atol,
            integrator: Integrator::default(),
            kept: Default::default(),
            last: Stats::default(),
        })
    }

    fn parts(&self) -> (usize, usize) {
        (self.n, self.design.relative_degree)
    }

    /// The design in force.
    pub fn design(&self) -> &NonlinearMaadcDesign {
        &self.design
    }

    /// The fastest time scale of the design, min(λ, τ)/r: the internal effort per second of
    /// a smooth run scales with its inverse.
    pub fn time_scale(&self) -> f64 {
        self.design.lambda.min(self.design.tau) / self.design.relative_degree as f64
    }

    /// The input that makes the model output's r-th derivative `target` at state z.
    fn inverse(&self, z: &[f64], target: f64) -> f64 {
        let r = self.design.relative_degree;
        (target - lie_f(&self.model, z, 0, r)) / lie_g_lie_f(&self.model, z, 0, 0, r - 1)
    }

    /// [`Self::inverse`] at z with f(z), g(z) already evaluated (`fields`): for relative
    /// degree 1 the Lie derivatives are taken along them (the same values, one evaluation of
    /// the model's vector fields instead of two).
    #[inline]
    fn inverse_at(&self, z: &[f64], fields: &Fields, target: f64) -> f64 {
        let (f, g) = (fields.f.as_slice(), fields.g.as_slice());
        let along = |v: &[f64]| self.output_state.and_then(|o| along_output_state(o, v));
        if let (1, Some(lf), Some(lg)) = (self.design.relative_degree, along(f), along(g)) {
            // L_f h and L_g h of a state output, as `lie_along` takes them.
            (target - lf) / lg
        } else if self.design.relative_degree == 1 {
            (target - lie_along(&self.model, z, &fields.f, 0))
                / lie_along(&self.model, z, &fields.g, 0)
        } else {
            self.inverse(z, target)
        }
    }

    fn fields_into(&self, z: &[f64], out: &mut Fields) {
        let n = z.len();
        if out.f.len() != n || out.g.len() != n {
            // Sized once; then written in place.
            out.f = smallvec::smallvec![0.0; n];
            out.g = smallvec::smallvec![0.0; n];
        }
        self.model.fields_into(z, 0, &mut out.f, &mut out.g);
    }

    fn clamp(&self, u: f64) -> f64 {
        match self.design.limits {
            Some((lo, _)) if u < lo => lo,
            Some((_, hi)) if u > hi => hi,
            _ => u,
        }
    }

    fn signals(&self, s: &[f64], setpoint: f64, y: f64) -> NonlinearOutputs {
        self.evaluate(s, setpoint, y, &mut Default::default()).0
    }

    /// The signals at `s` and the observer's v̂ (0 while the observer does not run); the
    /// vector fields at the two model states into `fields` (at z_o only while the observer
    /// runs; written in place, as returning them would copy them on every evaluation).
    fn evaluate(
        &self,
        s: &[f64],
        setpoint: f64,
        y: f64,
        fields: &mut [Fields; 2],
    ) -> (NonlinearOutputs, f64) {
        let (n, r) = self.parts();
        let zc = &s[..n];
        let y_model = self.model.output(zc, 0);
        let e = setpoint - y + y_model;
        let ef = derivative_of_chain(e, &s[n..n + r], self.design.lambda);
        let [at_c, at_o] = fields;
        self.fields_into(zc, at_c);
        let u_c = self.inverse_at(zc, at_c, ef);
        let (d_hat, v_hat) = if self.observer_live {
            let zo = &s[n + r..2 * n + r];
            let yd = derivative_of_chain(y, &s[2 * n + r..2 * n + 2 * r], self.design.tau);
            self.fields_into(zo, at_o);
            let v_hat = self.inverse_at(zo, at_o, yd);
            let d_hat = if self.design.dob {
                v_hat - s[2 * n + 3 * r - 1]
            } else {
                0.0
            };
            (d_hat, v_hat)
        } else {
            (0.0, 0.0)
        };
        let out = NonlinearOutputs {
            u: self.clamp(u_c - d_hat),
            u_c,
            d_hat,
            y_model,
        };
        (out, v_hat)
    }

    /// The ODE's right-hand side at `s` for `setpoint` and `y`, `tau` into the step of `drive`.
    fn field(&self, s: &[f64], setpoint: f64, y: f64, tau: f64, drive: Drive, ds: &mut [f64]) {
        let mut fields = Default::default();
        self.field_with(s, setpoint, y, tau, drive, ds, &mut fields);
    }

    /// [`Self::field`] with the vector fields written into `fields`: the signals and v̂ when
    /// they were evaluated here, None when the kept evaluation served (only at τ = 0 is it
    /// looked at, so `fields` may be the kept ones at any other τ).
    #[allow(clippy::too_many_arguments)]
    fn field_with(
        &self,
        s: &[f64],
        setpoint: f64,
        y: f64,
        tau: f64,
        drive: Drive,
        ds: &mut [f64],
        fields: &mut [Fields; 2],
    ) -> Option<(NonlinearOutputs, f64)> {
        let (n, r) = self.parts();
        let kept = (tau == 0.0)
            .then(|| self.kept.borrow())
            .filter(|k| k.matches(s, setpoint, y, self.observer_live, &self.design));
        let (out, v_hat) = match &kept {
            Some(k) => (k.out, k.v_hat),
            None => self.evaluate(s, setpoint, y, fields),
        };
        let fresh = kept.is_none().then_some((out, v_hat));
        let [at_c, at_o] = match &kept {
            Some(k) => &k.fields,
            None => &*fields,
        };
        let (applied, u_c, d_hat, tracking) = match drive {
            Drive::Own => (out.u, out.u_c, out.d_hat, false),
            Drive::Applied { u, du } => (self.clamp(u + du * tau), out.u_c, out.d_hat, true),
            Drive::Held {
                u,
                u_c,
                d_hat,
                tracking,
            } => (u, u_c, d_hat, tracking),
        };
        // The internal model sees the applied input plus the estimate (u_c when unlimited or
        // for the naive clamp).
        let raw = u_c - d_hat;
        let follows = self.design.anti_windup || tracking;
        let limited = applied != raw;
        let model_input = if !limited || !follows {
            u_c
        } else {
            applied + d_hat
        };
        let filtered_input = if follows { applied } else { raw };
        at_c.derivative(model_input, &mut ds[..n]);
        let e = setpoint - y + out.y_model;
        chain_derivative(e, &s[n..n + r], self.design.lambda, &mut ds[n..n + r]);
        if follows && limited && !tracking && r == 1 {
            // Conditioning: while the input is limited the IMC filter follows the model's
            // realized output, so that filter and model stay consistent and the inverse
            // resumes without an offset (the inverse matches derivatives only).
            let zc = &s[..n];
            ds[n] =
                lie_f(&self.model, zc, 0, 1) + lie_g_lie_f(&self.model, zc, 0, 0, 0) * model_input;
        }
        if !self.observer_live {
            ds[n + r..].fill(0.0);
            return fresh;
        }
        at_o.derivative(v_hat, &mut ds[n + r..2 * n + r]);
        chain_derivative(
            y,
            &s[2 * n + r..2 * n + 2 * r],
            self.design.tau,
            &mut ds[2 * n + r..2 * n + 2 * r],
        );
        chain_derivative(
            filtered_input,
            &s[2 * n + 2 * r..],
            self.design.tau,
            &mut ds[2 * n + 2 * r..],
        );
        fresh
    }

    /// Records in `kept` (whose vector fields are those of this evaluation) that it is the
    /// evaluation at `s`, `setpoint`, `y`: for the outputs and the next step's first stage.
    fn keep(
        &self,
        kept: &mut Kept,
        s: &[f64],
        setpoint: f64,
        y: f64,
        evaluated: (NonlinearOutputs, f64),
    ) {
        kept.state.clear();
        kept.state.extend_from_slice(s);
        (kept.setpoint, kept.y) = (setpoint, y);
        (kept.out, kept.v_hat) = evaluated;
        kept.observer_live = self.observer_live;
        kept.design = Some(self.design);
    }

    /// Starts the observer at rest on `y`: z_o at the model's equilibrium with output y
    /// (from its current state), the y filter at y and the u filter at the observer's v̂,
    /// so that D̂ = 0.
    fn start_observer(&mut self, y: f64) {
        let (n, r) = self.parts();
        if let Some(z) = equilibrium_with_output(&self.model, &self.state[n + r..2 * n + r], y) {
            self.state[n + r..2 * n + r].copy_from_slice(&z);
        }
        for k in 0..r {
            self.state[2 * n + r + k] = y;
        }
        let zo = self.state[n + r..2 * n + r].to_vec();
        let v_hat = self.inverse(&zo, 0.0);
        for k in 0..r {
            self.state[2 * n + 2 * r + k] = v_hat;
        }
        self.observer_live = true;
    }

    fn start(&mut self, setpoint: f64, y: f64) {
        if self.started {
            return;
        }
        let (n, r) = self.parts();
        let y_model = self.model.h(&self.state[..n])[0];
        for k in 0..r {
            self.state[n + k] = y_model;
        }
        if self.design.dob {
            self.start_observer(y);
        } else {
            for k in 0..r {
                self.state[2 * n + r + k] = y;
                self.state[2 * n + 2 * r + k] = self.signals(&self.state, setpoint, y).u;
            }
        }
        self.started = true;
    }

    /// Starts every state at the steady state of plant input `u` and measurement `y` with
    /// the setpoint at `y`, so that a loop started there stays there. With the DOB both model
    /// copies start at the model's equilibrium with output y and the DOB at the estimate
    /// D̂ = v − u, v the model's steady input there (the mismatch seen as an input
    /// disturbance); without it the internal model starts at its equilibrium under u. False,
    /// changing nothing, when that equilibrium is not found.
    pub fn settle(&mut self, u: f64, y: f64) -> bool {
        let (n, r) = self.parts();
        let Some(z) = (if self.design.dob {
            equilibrium_with_output(&self.model, &self.state[..n], y)
        } else {
            equilibrium_with_input(&self.model, &self.state[..n], u)
        }) else {
            return false;
        };
        let mut state = self.state.clone();
        state[..n].copy_from_slice(&z);
        let y_model = self.model.h(&z)[0];
        state[n + r..2 * n + r].copy_from_slice(&z);
        for k in 0..r {
            state[n + k] = y_model;
            state[2 * n + r + k] = y;
            state[2 * n + 2 * r + k] = u;
        }
        if !state.iter().all(|v| v.is_finite()) {
            return false;
        }
        self.state = state;
        self.started = true;
        self.observer_live = self.design.dob;
        true
    }

    /// Changes the input range (None: unlimited) and the anti-windup switch while running;
    /// refused, changing nothing, where [`NonlinearMaadc::new`] would refuse them.
    pub fn set_limits(
        &mut self,
        limits: Option<(f64, f64)>,
        anti_windup: bool,
    ) -> Result<(), DesignError> {
        let design = NonlinearMaadcDesign {
            limits,
            anti_windup,
            ..self.design
        };
        check_limits(&design)?;
        self.design = design;
        Ok(())
    }

    /// Switches the DOB on or off while running. Off, its observer freezes; on, it starts
    /// at rest on the next measurement (the next [`NonlinearMaadc::rebase`] or step).
    pub fn set_dob(&mut self, on: bool) {
        self.design.dob = on;
        if !on {
            self.observer_live = false;
        }
    }

    /// Moves the IMC filter once so that the plant input at `setpoint` and `y` is `target`
    /// (within the limits), starting a DOB that was switched on at rest first: the bumpless
    /// transfer to automatic or across a DOB switch. False, changing nothing, when the
    /// inverse is undefined there.
    pub fn rebase(&mut self, setpoint: f64, y: f64, target: f64) -> bool {
        self.start(setpoint, y);
        if self.design.dob && !self.observer_live {
            self.start_observer(y);
        }
        let (n, r) = self.parts();
        let out = self.signals(&self.state, setpoint, y);
        let zc = &self.state[..n];
        let wanted = lie_f(&self.model, zc, 0, r)
            + lie_g_lie_f(&self.model, zc, 0, 0, r - 1) * (target + out.d_hat);
        let e = setpoint - y + out.y_model;
        let now = derivative_of_chain(e, &self.state[n..n + r], self.design.lambda);
        let shift = (now - wanted) * self.design.lambda.powi(r as i32);
        if !shift.is_finite() {
            return false;
        }
        for k in 0..r {
            self.state[n + k] += shift;
        }
        true
    }

    /// The controller's signals at the current state for setpoint `setpoint` and measurement
    /// `y` (the filters are put at rest on them first if this is the first instant).
    pub fn outputs(&self, setpoint: f64, y: f64) -> NonlinearOutputs {
        if self.started {
            {
                let kept = self.kept.borrow();
                if kept.matches(&self.state, setpoint, y, self.observer_live, &self.design) {
                    // The last step's final stage, with the inputs held since.
                    return kept.out;
                }
            }
            let mut kept = self.kept.borrow_mut();
            let kept = &mut *kept;
            let evaluated = self.evaluate(&self.state, setpoint, y, &mut kept.fields);
            self.keep(kept, &self.state, setpoint, y, evaluated);
            evaluated.0
        } else {
            let mut c = self.clone();
            c.start(setpoint, y);
            c.signals(&c.state, setpoint, y)
        }
    }

    /// The time derivatives of the signals for the setpoint and the measurement rising at
    /// `dr`, `dy`: the directional derivative along (ṡ, dr, dy) by a central difference
    /// (relative accuracy about 1e-8; enough for second-order coupling).
    pub fn rates(&self, setpoint: f64, y: f64, dr: f64, dy: f64) -> NonlinearOutputs {
        if !self.started {
            // Before the first step: from the states the first step starts from.
            let mut c = self.clone();
            c.start(setpoint, y);
            return c.started_rates(setpoint, y, dr, dy);
        }
        self.started_rates(setpoint, y, dr, dy)
    }

    /// [`NonlinearMaadc::rates`] once started (nothing allocated for states of up to 16).
    fn started_rates(&self, setpoint: f64, y: f64, dr: f64, dy: f64) -> NonlinearOutputs {
        let mut ds: smallvec::SmallVec<[f64; 16]> = smallvec::smallvec![0.0; self.state.len()];
        self.field(&self.state, setpoint, y, 0.0, Drive::Own, &mut ds);
        let scale = self
            .state
            .iter()
            .zip(&ds)
            .map(|(s, d)| (1.0 + s.abs()) / d.abs().max(1e-300))
            .fold(f64::INFINITY, f64::min)
            .min((1.0 + setpoint.abs()) / dr.abs().max(1e-300))
            .min((1.0 + y.abs()) / dy.abs().max(1e-300));
        let eps = 1e-6 * scale.min(1.0);
        let at = |sign: f64| {
            let s: smallvec::SmallVec<[f64; 16]> = self
                .state
                .iter()
                .zip(&ds)
                .map(|(s, d)| s + sign * eps * d)
                .collect();
            self.signals(&s, setpoint + sign * eps * dr, y + sign * eps * dy)
        };
        let (p, m) = (at(1.0), at(-1.0));
        let d = |a: f64, b: f64| (a - b) / (2.0 * eps);
        NonlinearOutputs {
            u: d(p.u, m.u),
            u_c: d(p.u_c, m.u_c),
            d_hat: d(p.d_hat, m.d_hat),
            y_model: d(p.y_model, m.y_model),
        }
    }

    /// Advances by `h` with `setpoint` and `y` starting at their values and rising at `dr`,
    /// `dy`, within `budget` internal steps.
    pub fn advance(
        &mut self,
        h: f64,
        setpoint: f64,
        y: f64,
        dr: f64,
        dy: f64,
        budget: usize,
    ) -> Result<(), IntegrationError> {
        self.advance_with(h, setpoint, y, dr, dy, Drive::Own, budget)
    }

    /// [`NonlinearMaadc::advance`] with the internal model and the DOB's input filter driven
    /// by `drive`.
    #[allow(clippy::too_many_arguments)]
    pub fn advance_with(
        &mut self,
        h: f64,
        setpoint: f64,
        y: f64,
        dr: f64,
        dy: f64,
        drive: Drive,
        budget: usize,
    ) -> Result<(), IntegrationError> {
        self.start(setpoint, y);
        if self.design.dob && !self.observer_live {
            self.start_observer(y);
        }
        let tol = Tolerance {
            rtol: self.rtol,
            atol: self.atol,
            max_steps: budget,
        };
        let mut state = std::mem::take(&mut self.state);
        let mut integrator = std::mem::take(&mut self.integrator);
        let mut scratch: [Fields; 2] = Default::default();
        let result = integrator.advance(
            |tau, s, ds| {
                let (r, m) = (setpoint + dr * tau, y + dy * tau);
                if tau == h && h != 0.0 {
                    // The final stage is at the state the step ends in: the outputs read
                    // there with the inputs still held are this evaluation.
                    let mut kept = self.kept.borrow_mut();
                    let kept = &mut *kept;
                    if let Some(evaluated) =
                        self.field_with(s, r, m, tau, drive, ds, &mut kept.fields)
                    {
                        self.keep(kept, s, r, m, evaluated);
                    }
                } else {
                    self.field_with(s, r, m, tau, drive, ds, &mut scratch);
                }
            },
            &mut state,
            h,
            self.suggestion,
            &tol,
        );
        self.state = state;
        self.integrator = integrator;
        let stats = result?;
        self.suggestion = stats.next_step;
        self.last = Stats {
            internal_steps: stats.accepted + stats.rejected,
        };
        Ok(())
    }

    /// Advances by `h` with `setpoint` and `y` held.
    pub fn step(&mut self, h: f64, setpoint: f64, y: f64) -> Result<(), IntegrationError> {
        self.advance(h, setpoint, y, 0.0, 0.0, Tolerance::default().max_steps)
    }

    /// The effort of the last step.
    pub fn stats(&self) -> Stats {
        self.last
    }

    /// The controller's internal model state z_c.
    pub fn model_state(&self) -> &[f64] {
        &self.state[..self.n]
    }
}

impl<M: ControlAffine + Clone> Persist for NonlinearMaadc<M> {
    fn save(&self, out: &mut Vec<f64>) {
        out.extend_from_slice(&self.state);
        push_flag(out, self.started);
        push_flag(out, self.observer_live);
        out.push(self.suggestion);
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        let state = input.finite(self.state.len(), "controller state")?.to_vec();
        let started = input.flag("started")?;
        let observer_live = input.flag("observer running")?;
        let suggestion = input.number("integrator step")?;
        if suggestion < 0.0 {
            return Err(PersistError(format!(
                "integrator step = {suggestion}; expected ≥ 0"
            )));
        }
        self.state = state;
        self.started = started;
        self.observer_live = observer_live;
        self.suggestion = suggestion;
        Ok(())
    }
}

/// The controller as a block of a continuous-time loop ([`crate::ode_loop`]): inputs
/// [setpoint, y], outputs [u, D̂, u_c, ŷ], the state as it runs, started as the FMU starts
/// (filters at rest on the first instant's signals).
impl<M: ControlAffine + Clone> crate::ode_loop::Block for NonlinearMaadc<M> {
    fn states(&self) -> usize {
        self.state.len()
    }
    fn inputs(&self) -> usize {
        2
    }
    fn outputs(&self) -> usize {
        4
    }
    fn initial(&self) -> Vec<f64> {
        self.state.clone()
    }
    fn start(&self, x: &mut [f64], u: &[f64]) {
        let mut c = self.clone();
        c.state.copy_from_slice(x);
        NonlinearMaadc::start(&mut c, u[0], u[1]);
        x.copy_from_slice(&c.state);
    }
    fn outputs_at(&self, x: &[f64], u: &[f64], y: &mut [f64]) {
        let o = self.signals(x, u[0], u[1]);
        y.copy_from_slice(&[o.u, o.d_hat, o.u_c, o.y_model]);
    }
    fn derivative(&self, x: &[f64], u: &[f64], dx: &mut [f64]) {
        self.field(x, u[0], u[1], 0.0, Drive::Own, dx);
    }
    fn feedthrough(&self, output: usize, _input: usize) -> bool {
        output != 3
    }
}
