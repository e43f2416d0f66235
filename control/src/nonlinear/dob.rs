//! The nonlinear disturbance observer with measured states (Dasgupta §7.3, eq. 7.3.1,
//! Fig. 7.3.2; its MIMO form §10.2):
//!
//! D̂ = C(x)⁻¹ (Q s^r y − Q L_f^r h(x)) − Q u,  Q = 1/(τ s + 1)^{r_max},
//!
//! with C(x) the characteristic matrix, s^{r_i} Q the approximate differentiator of block #2
//! and the same Q on the L_f^r h path (block #4) and on u (block #5).
//!
//! **Reading of Fig. 7.3.2.** The figure filters y (differentiator) and u but does not say
//! whether L_f^r h(x) is filtered. Quell filters it with the same Q: then, whenever C(x) is
//! constant (the CSTR's β, the quadruple tank's diagonal), D̂ = Q·d exactly — the estimate is
//! the disturbance seen through the filter — and in every case D̂ → d for a constant d
//! (at rest y^{(r)} = 0 and L_f^r h + C (u + d) = 0). Leaving it unfiltered would make D̂
//! jump during any transient of x even without a disturbance. For the MIMO thesis
//! equation 10.2.5, which writes the scalar det C(x)⁻¹ in front, the matrix inverse C(x)⁻¹ is
//! used (the scalar is not the inverse of a matrix; the issue's own reading).
//!
//! The filters are linear with inputs held over each communication step (y, the value of
//! L_f^r h at the held measured state, u), so they are advanced exactly ([`HeldSystem`]);
//! the estimate is evaluated at each communication point from the current measured state.

use super::integrate::Integrator;
use super::lie::lie_f;
use super::ControlAffine;
use super::Values;
use crate::error::DesignError;
use crate::held::HeldSystem;
use crate::network::{NetworkBuilder, Signal};
use crate::persist::{push_flag, Persist, PersistError, Reader};
use crate::tf::FirstOrder;

/// A running state-measuring nonlinear DOB for model `M`.
#[derive(Debug, Clone)]
pub struct StateDob<M> {
    model: M,
    relative_degree: Vec<usize>,
    tau: f64,
    filters: HeldSystem,
}

fn binomial(n: usize, k: usize) -> f64 {
    (0..k).fold(1.0, |b, q| b * (n - q) as f64 / (q + 1) as f64)
}

impl<M: ControlAffine + Clone> StateDob<M> {
    /// The observer for `model` with relative degrees `r` (from
    /// [`super::lie::relative_degrees`]) and filter time constant `tau`, at rest.
    pub fn new(model: M, r: Vec<usize>, tau: f64) -> Result<Self, DesignError> {
        crate::imc::check_positive("tau", tau)?;
        let (p, m) = (model.outputs().len(), model.inputs().len());
        if r.len() != p || p != m || r.contains(&0) {
            return Err(DesignError::Degenerate {
                element: "DOB".into(),
                why: "the observer needs a square model (inputs = outputs) with a relative degree per output",
            });
        }
        let order = *r.iter().max().expect("non-empty");
        let lag = FirstOrder::lag(1.0, tau).realize();
        let mut net = NetworkBuilder::new(2 * p + m);
        let chain = |net: &mut NetworkBuilder, input: Signal| -> Vec<Signal> {
            let mut out = vec![input];
            for _ in 0..order {
                let next = net.block(&lag, out.last().expect("non-empty").clone());
                out.push(next);
            }
            out
        };
        let mut outputs = Vec::new();
        // Q s^{r_i} y_i = τ^{-r_i} Σ_k (−1)^k C(r_i, k) z_{m+k}, z_j = y/(τs + 1)^j, m = r_max − r_i.
        for (i, ri) in r.iter().enumerate() {
            let input = net.input(i);
            let z = chain(&mut net, input);
            let base = order - ri;
            let mut yd = Signal::zero();
            for k in 0..=*ri {
                let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
                yd = yd + (sign * binomial(*ri, k) / tau.powi(*ri as i32)) * z[base + k].clone();
            }
            outputs.push(yd);
        }
        for i in 0..p {
            let input = net.input(p + i);
            let z = chain(&mut net, input);
            outputs.push(z[order].clone());
        }
        for j in 0..m {
            let input = net.input(2 * p + j);
            let z = chain(&mut net, input);
            outputs.push(z[order].clone());
        }
        Ok(Self {
            model,
            relative_degree: r,
            tau,
            filters: HeldSystem::with_lines(net.build(&outputs), 2 * p + m, Vec::new()),
        })
    }

    fn external(&self, y: &[f64], x: &[f64], u: &[f64]) -> Values<f64> {
        let mut w: Values<f64> = y.iter().copied().collect();
        for (i, ri) in self.relative_degree.iter().enumerate() {
            w.push(lie_f(&self.model, x, i, *ri));
        }
        w.extend_from_slice(u);
        w
    }

    /// D̂ = C(x)⁻¹(z_y − z_lf) − z_u from the filter outputs `z` = [z_y; z_lf; z_u] at the
    /// state `x`; None where C(x) is singular. Gaussian elimination with partial pivoting
    /// in place (p is small), so nothing is allocated for p ≤ 4.
    fn estimate_from_filters(&self, x: &[f64], z: &[f64]) -> Option<Values<f64>> {
        let p = self.relative_degree.len();
        let mut a: smallvec::SmallVec<[f64; 16]> = smallvec::SmallVec::new();
        for (i, ri) in self.relative_degree.iter().enumerate() {
            for j in 0..p {
                a.push(super::lie::lie_g_lie_f(&self.model, x, i, j, ri - 1));
            }
        }
        let mut b: Values<f64> = (0..p).map(|i| z[i] - z[p + i]).collect();
        for col in 0..p {
            let pivot =
                (col..p).max_by(|&i, &j| a[i * p + col].abs().total_cmp(&a[j * p + col].abs()))?;
            if a[pivot * p + col] == 0.0 || a[pivot * p + col].is_nan() {
                return None;
            }
            if pivot != col {
                for k in 0..p {
                    a.swap(col * p + k, pivot * p + k);
                }
                b.swap(col, pivot);
            }
            for row in col + 1..p {
                let f = a[row * p + col] / a[col * p + col];
                for k in col..p {
                    a[row * p + k] -= f * a[col * p + k];
                }
                b[row] -= f * b[col];
            }
        }
        for row in (0..p).rev() {
            let mut v = b[row];
            for k in row + 1..p {
                v -= a[row * p + k] * b[k];
            }
            b[row] = v / a[row * p + row];
        }
        Some((0..p).map(|j| b[j] - z[2 * p + j]).collect())
    }

    /// The estimate D̂ at `t` for measured outputs `y`, states `x` and inputs `u`; None where
    /// C(x) is singular.
    pub fn estimate(&mut self, t: f64, y: &[f64], x: &[f64], u: &[f64]) -> Option<Values<f64>> {
        let w = self.external(y, x, u);
        let z = Values::<f64>::from_slice(self.filters.outputs(t, &w));
        self.estimate_from_filters(x, &z)
    }

    /// Puts the filters at rest on the current signals (matched initial conditions: D̂ starts
    /// at the disturbance that holds the model at x with input u, −C⁻¹ L_f^r h − u at rest).
    pub fn initialize(&mut self, y: &[f64], x: &[f64], u: &[f64]) {
        let w = self.external(y, x, u);
        self.filters.settle(&w);
    }

    /// Advances the filters from `t` to `t + h` with `y`, `x` and `u` held.
    pub fn step(&mut self, t: f64, h: f64, y: &[f64], x: &[f64], u: &[f64]) {
        self.advance(t, h, y, x, u, &[], &[], &[]);
    }

    /// Advances the filters from `t` to `t + h` with `y`, `x` and `u` starting at their
    /// values and rising at `dy`, `dx`, `du` (empty: held). L_f^r h(x) ramps at its
    /// derivative along `dx` (central difference).
    #[allow(clippy::too_many_arguments)]
    pub fn advance(
        &mut self,
        t: f64,
        h: f64,
        y: &[f64],
        x: &[f64],
        u: &[f64],
        dy: &[f64],
        dx: &[f64],
        du: &[f64],
    ) {
        let w = self.external(y, x, u);
        if dy.is_empty() && dx.is_empty() && du.is_empty() {
            self.filters.advance(t, h, &w, &[]);
            return;
        }
        let p = y.len();
        let mut slopes: Values<f64> = (0..p).map(|k| dy.get(k).copied().unwrap_or(0.0)).collect();
        if dx.is_empty() {
            slopes.extend((0..p).map(|_| 0.0));
        } else {
            let eps = 1e-6;
            let xp: Values<f64> = x.iter().zip(dx).map(|(a, b)| a + eps * b).collect();
            let xm: Values<f64> = x.iter().zip(dx).map(|(a, b)| a - eps * b).collect();
            let (wp, wm) = (self.external(y, &xp, u), self.external(y, &xm, u));
            slopes.extend((0..p).map(|i| (wp[p + i] - wm[p + i]) / (2.0 * eps)));
        }
        slopes.extend((0..u.len()).map(|k| du.get(k).copied().unwrap_or(0.0)));
        self.filters.advance(t, h, &w, &slopes);
    }

    /// The filter time constant.
    pub fn tau(&self) -> f64 {
        self.tau
    }

    /// The time derivative of the estimate with y, x and u rising at `dy`, `dx`, `du`
    /// (empty: held): a central difference along the filters' own rates and the slopes.
    #[allow(clippy::too_many_arguments)]
    pub fn estimate_rate(
        &mut self,
        t: f64,
        y: &[f64],
        x: &[f64],
        u: &[f64],
        dy: &[f64],
        dx: &[f64],
        du: &[f64],
    ) -> Values<f64> {
        let p = y.len();
        let w = self.external(y, x, u);
        let slope = |v: &[f64], k: usize| v.get(k).copied().unwrap_or(0.0);
        let slopes: Values<f64> = (0..p)
            .map(|k| slope(dy, k))
            .chain((0..p).map(|_| 0.0))
            .chain((0..u.len()).map(|k| slope(du, k)))
            .collect();
        let zd = Values::<f64>::from_slice(self.filters.output_rates(t, &w, &slopes));
        let z = Values::<f64>::from_slice(self.filters.outputs(t, &w));
        let eps = 1e-7;
        let at = |sign: f64| -> Option<Values<f64>> {
            let xs: Values<f64> = (0..x.len())
                .map(|k| x[k] + sign * eps * slope(dx, k))
                .collect();
            let zs: Values<f64> = z.iter().zip(&zd).map(|(a, b)| a + sign * eps * b).collect();
            self.estimate_from_filters(&xs, &zs)
        };
        match (at(1.0), at(-1.0)) {
            (Some(a), Some(b)) => a
                .iter()
                .zip(&b)
                .map(|(a, b)| (a - b) / (2.0 * eps))
                .collect(),
            _ => Values::from_elem(f64::NAN, p),
        }
    }
}

impl<M> Persist for StateDob<M> {
    fn save(&self, out: &mut Vec<f64>) {
        self.filters.save(out);
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        self.filters.load(input)
    }
}

/// The nonlinear DOB with an embedded state observer (Dasgupta §8.2, eq. 8.2.5, Fig. 8.2.2)
/// for a SISO model of relative degree r, when the states are not measured:
/// ż = f(z) + g(z) v̂, v̂ = (Q s^r y − L_f^r h(z))/L_g L_f^{r−1} h(z), D̂ = v̂ − Q u,
/// Q = 1/(τ s + 1)^r. The observer's output h(z) follows Q·y, so for a linear model D̂ = Q·d
/// exactly; an initial mismatch between z(0) and the plant decays with the zero dynamics
/// (the fermenter case of §8.3.2). One ODE in (z, y filter, u filter) per communication step
/// with y and u held, integrated adaptively.
#[derive(Debug, Clone)]
pub struct ObserverDob<M> {
    model: M,
    /// The model's state dimension n.
    n: usize,
    relative_degree: usize,
    tau: f64,
    /// [z (n), y filter (r), u filter (r)].
    state: Vec<f64>,
    started: bool,
    suggestion: f64,
    tolerance: (f64, f64),
    integrator: Integrator,
    /// Internal steps of the last advance (a diagnostic, not saved).
    internal_steps: usize,
}

impl<M: ControlAffine + Clone> ObserverDob<M> {
    /// Internal integrator steps (accepted and rejected) of the last advance.
    pub fn internal_steps(&self) -> usize {
        self.internal_steps
    }

    /// The observer with its model at `z0`.
    pub fn new(
        model: M,
        relative_degree: usize,
        tau: f64,
        z0: &[f64],
        tol: super::integrate::Tolerance,
    ) -> Result<Self, DesignError> {
        crate::imc::check_positive("tau", tau)?;
        let n = model.states().len();
        if model.inputs().len() != 1 || model.outputs().len() != 1 || z0.len() != n {
            return Err(DesignError::Degenerate {
                element: "DOB".into(),
                why: "the observer DOB here is for SISO models, with an initial state per model state",
            });
        }
        if relative_degree == 0 || relative_degree >= super::lie::MAX_ORDER {
            return Err(DesignError::Parameter {
                name: "relative_degree",
                value: relative_degree as f64,
                expected: "the model's relative degree, between 1 and 3",
            });
        }
        let mut state = vec![0.0; n + 2 * relative_degree];
        state[..n].copy_from_slice(z0);
        Ok(Self {
            model,
            n,
            relative_degree,
            tau,
            state,
            started: false,
            suggestion: 0.0,
            tolerance: (tol.rtol, tol.atol),
            integrator: Integrator::default(),
            internal_steps: 0,
        })
    }

    fn v_hat(&self, s: &[f64], y: f64) -> f64 {
        let (n, r) = (self.n, self.relative_degree);
        let z = &s[..n];
        let yd = super::maadc::derivative_of_chain(y, &s[n..n + r], self.tau);
        (yd - lie_f(&self.model, z, 0, r)) / super::lie::lie_g_lie_f(&self.model, z, 0, 0, r - 1)
    }

    fn field(&self, s: &[f64], y: f64, u: f64, ds: &mut [f64]) {
        let (n, r) = (self.n, self.relative_degree);
        ds[..n].copy_from_slice(&self.model.derivative(&s[..n], &[self.v_hat(s, y)]));
        for (k, base) in [(n, y), (n + r, u)] {
            for j in 0..r {
                let previous = if j == 0 { base } else { s[k + j - 1] };
                ds[k + j] = (previous - s[k + j]) / self.tau;
            }
        }
    }

    /// The fastest time scale of the observer, τ/r.
    pub fn time_scale(&self) -> f64 {
        self.tau / self.relative_degree as f64
    }

    fn start(&mut self, y: f64, u: f64) {
        if self.started {
            return;
        }
        let (n, r) = (self.n, self.relative_degree);
        for j in 0..r {
            self.state[n + j] = y;
            self.state[n + r + j] = u;
        }
        self.started = true;
    }

    /// The estimate D̂ for measurement `y` and plant input `u` (the filters are put at rest on
    /// them first if this is the first instant).
    pub fn estimate(&self, y: f64, u: f64) -> f64 {
        let s = self.started_state(y, u);
        let (n, r) = (self.n, self.relative_degree);
        self.v_hat(&s, y) - s[n + 2 * r - 1]
    }

    /// The state, with the filters at rest on `y` and `u` if not started yet.
    fn started_state(&self, y: f64, u: f64) -> super::Values<f64> {
        let mut s = super::Values::from_slice(&self.state);
        if !self.started {
            let (n, r) = (self.n, self.relative_degree);
            for j in 0..r {
                s[n + j] = y;
                s[n + r + j] = u;
            }
        }
        s
    }

    /// The observer's state estimate z.
    pub fn state_estimate(&self) -> &[f64] {
        &self.state[..self.n]
    }

    /// Advances by `h` with `y` and `u` held.
    pub fn step(
        &mut self,
        h: f64,
        y: f64,
        u: f64,
    ) -> Result<(), super::integrate::IntegrationError> {
        self.advance(
            h,
            y,
            u,
            0.0,
            0.0,
            super::integrate::Tolerance::default().max_steps,
        )
    }

    /// Advances by `h` with `y` and `u` starting at their values and rising at `dy`, `du`,
    /// within `budget` internal steps.
    pub fn advance(
        &mut self,
        h: f64,
        y: f64,
        u: f64,
        dy: f64,
        du: f64,
        budget: usize,
    ) -> Result<(), super::integrate::IntegrationError> {
        self.start(y, u);
        let tol = super::integrate::Tolerance {
            rtol: self.tolerance.0,
            atol: self.tolerance.1,
            max_steps: budget,
        };
        let mut s = std::mem::take(&mut self.state);
        let mut integrator = std::mem::take(&mut self.integrator);
        let result = integrator.advance(
            |tau, x, dx| self.field(x, y + dy * tau, u + du * tau, dx),
            &mut s,
            h,
            self.suggestion,
            &tol,
        );
        self.state = s;
        self.integrator = integrator;
        let stats = result?;
        self.suggestion = stats.next_step;
        self.internal_steps = stats.accepted + stats.rejected;
        Ok(())
    }

    /// The time derivative of the estimate with y and u rising at `dy`, `du` (central
    /// difference along the state's own derivative).
    pub fn estimate_rate(&self, y: f64, u: f64, dy: f64, du: f64) -> f64 {
        let state = self.started_state(y, u);
        let mut ds = super::Values::from_elem(0.0, state.len());
        self.field(&state, y, u, &mut ds);
        let eps = 1e-7;
        let (n, r) = (self.n, self.relative_degree);
        let at = |sign: f64| {
            let s: super::Values<f64> = state
                .iter()
                .zip(&ds)
                .map(|(s, d)| s + sign * eps * d)
                .collect();
            self.v_hat(&s, y + sign * eps * dy) - s[n + 2 * r - 1]
        };
        let _ = du;
        (at(1.0) - at(-1.0)) / (2.0 * eps)
    }
}

impl<M> Persist for ObserverDob<M> {
    fn save(&self, out: &mut Vec<f64>) {
        out.extend_from_slice(&self.state);
        push_flag(out, self.started);
        out.push(self.suggestion);
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        let state = input.finite(self.state.len(), "observer state")?.to_vec();
        let started = input.flag("started")?;
        let suggestion = input.number("integrator step")?;
        if suggestion < 0.0 {
            return Err(PersistError(format!(
                "integrator step = {suggestion}; expected ≥ 0"
            )));
        }
        self.state = state;
        self.started = started;
        self.suggestion = suggestion;
        Ok(())
    }
}

/// The observer DOB as a block of a continuous-time loop ([`crate::ode_loop`]): inputs
/// [y, u], outputs [D̂, z], the state as it runs, started as the FMU starts (filters at rest
/// on the first instant's signals).
impl<M: ControlAffine + Clone> crate::ode_loop::Block for ObserverDob<M> {
    fn states(&self) -> usize {
        self.state.len()
    }
    fn inputs(&self) -> usize {
        2
    }
    fn outputs(&self) -> usize {
        1 + self.n
    }
    fn initial(&self) -> Vec<f64> {
        self.state.clone()
    }
    fn start(&self, x: &mut [f64], u: &[f64]) {
        let mut c = self.clone();
        c.state.copy_from_slice(x);
        ObserverDob::start(&mut c, u[0], u[1]);
        x.copy_from_slice(&c.state);
    }
    fn outputs_at(&self, x: &[f64], u: &[f64], y: &mut [f64]) {
        let (n, r) = (self.n, self.relative_degree);
        y[0] = self.v_hat(x, u[0]) - x[n + 2 * r - 1];
        y[1..].copy_from_slice(&x[..n]);
    }
    fn derivative(&self, x: &[f64], u: &[f64], dx: &mut [f64]) {
        self.field(x, u[0], u[1], dx);
    }
    fn feedthrough(&self, output: usize, input: usize) -> bool {
        output == 0 && input == 0
    }
}

/// The DOB on measured states as a block of a continuous-time loop ([`crate::ode_loop`]):
/// the filters in continuous time, ż = A z + B w, with w = [y; L_f^r h(x); u] from the
/// inputs [y (p), x (n), u (m)]; output D̂ (m). Started as the FMU starts: the filters at
/// rest on the first instant's signals.
pub struct StateDobBlock<M> {
    dob: StateDob<M>,
    system: crate::statespace::StateSpace,
    x0: Vec<f64>,
    states: usize,
}

impl<M: ControlAffine + Clone> StateDob<M> {
    /// This DOB as a continuous-time block from its current filter state (`states`: the
    /// model's state dimension n).
    pub fn block(&self, states: usize) -> StateDobBlock<M> {
        let (system, x0, _) = self.filters.continuous(0, Vec::new());
        StateDobBlock {
            dob: self.clone(),
            system,
            x0,
            states,
        }
    }
}

impl<M: ControlAffine + Clone> StateDobBlock<M> {
    fn split<'a>(&self, u: &'a [f64]) -> (&'a [f64], &'a [f64], &'a [f64]) {
        let p = self.dob.relative_degree.len();
        (&u[..p], &u[p..p + self.states], &u[p + self.states..])
    }
}

impl<M: ControlAffine + Clone> crate::ode_loop::Block for StateDobBlock<M> {
    fn states(&self) -> usize {
        self.x0.len()
    }
    fn inputs(&self) -> usize {
        2 * self.dob.relative_degree.len() + self.states
    }
    fn outputs(&self) -> usize {
        self.dob.relative_degree.len()
    }
    fn initial(&self) -> Vec<f64> {
        self.x0.clone()
    }
    fn start(&self, z: &mut [f64], u: &[f64]) {
        let (y, x, uu) = self.split(u);
        let w = nalgebra::DVector::from_column_slice(&self.dob.external(y, x, uu));
        let s = &self.system;
        if let Some(rest) = s.a.clone().lu().solve(&(-(&s.b * w))) {
            z.copy_from_slice(rest.as_slice());
        }
    }
    fn outputs_at(&self, z: &[f64], u: &[f64], out: &mut [f64]) {
        let (y, x, uu) = self.split(u);
        let w = nalgebra::DVector::from_column_slice(&self.dob.external(y, x, uu));
        let s = &self.system;
        let filtered = &s.c * nalgebra::DVector::from_column_slice(z) + &s.d * w;
        match self.dob.estimate_from_filters(x, filtered.as_slice()) {
            Some(d) => out.copy_from_slice(&d),
            None => out.iter_mut().for_each(|o| *o = f64::NAN),
        }
    }
    fn derivative(&self, z: &[f64], u: &[f64], dz: &mut [f64]) {
        let (y, x, uu) = self.split(u);
        let w = nalgebra::DVector::from_column_slice(&self.dob.external(y, x, uu));
        let s = &self.system;
        let d = &s.a * nalgebra::DVector::from_column_slice(z) + &s.b * w;
        dz.copy_from_slice(d.as_slice());
    }
    fn feedthrough(&self, _: usize, _: usize) -> bool {
        true
    }
}
