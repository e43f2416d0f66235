//! The thesis's nonlinear plants (Test Problem C, CSTR, fermenter, quadruple tank, or a model
//! written as expressions) as FMUs from a nonlinear plant spec
//! ([`quell_spec::nonlinear::NonlinearPlant`]).
//!
//! Signals: per input j the plant input `<input>` and a process disturbance `d_<input>` added
//! to it (v = u + d, Fig. 7.3.1); per output a disturbance `d_<output>` and a noise
//! `n_<output>`; outputs `<output>` = h(x) + d, `<output>_measured` = that + n, and every
//! state `<state>` (for the observers that use measured states, §7.3 and §10.2). The model's
//! parameters, the initial state `x0_<state>` and the integrator tolerances `rtol`, `atol` are
//! parameters; a tolerance given to fmi2SetupExperiment replaces `rtol`. Integration is
//! adaptive (Dormand-Prince 5(4)) inside each communication step, with the inputs held or
//! ramping at their slopes, so the accuracy is the tolerance's, not the step's. One step may
//! take at most 1000 + 10·(h/τ)·rtol^(−1/5) internal steps, τ the model's fastest time scale
//! at its initial state; beyond that the step returns fmi2Discard with the model unchanged.

use quell_control::nonlinear::builtin::Builtin;
use quell_control::nonlinear::integrate::{Budget, IntegrationError, Integrator, Tolerance};
use quell_control::nonlinear::lie::{lie_f, lie_g_lie_f};
use quell_control::nonlinear::ControlAffine;
use quell_control::persist::{Persist, PersistError, Reader};
use quell_fmu::{Model, ModelInfo, Setup, Step, Values, Variable};
use quell_spec::nonlinear::NonlinearPlant as NonlinearPlantBody;
use quell_spec::Spec;

/// The spec of a nonlinear plant FMU.
pub type NonlinearPlantSpec = Spec<NonlinearPlantBody>;

pub use quell_control::nonlinear::integrate::MAX_BUDGET;

mod vr {
    pub const INPUT: u32 = 0;
    pub const INPUT_DISTURBANCE: u32 = 100;
    pub const OUTPUT_DISTURBANCE: u32 = 200;
    pub const NOISE: u32 = 300;
    pub const OUTPUT: u32 = 400;
    pub const MEASURED: u32 = 500;
    pub const STATE: u32 = 600;
    pub const PARAMETER: u32 = 1000;
    pub const INITIAL: u32 = 2000;
    pub const RTOL: u32 = 3000;
    pub const ATOL: u32 = 3001;
    /// Integer: internal integrator steps of the last doStep.
    pub const INTERNAL_STEPS: u32 = 0;
}

fn variables(spec: &NonlinearPlantSpec) -> Vec<Variable> {
    let model = spec.body.builtin();
    let x0 = spec.body.initial_state();
    let mut v = vec![Variable::integer_local(
        "internal_steps",
        vr::INTERNAL_STEPS,
        "Internal integrator steps (accepted and rejected) of the last doStep",
    )];
    for (j, u) in model.inputs().iter().enumerate() {
        v.push(Variable::real_input(
            u.clone(),
            vr::INPUT + j as u32,
            0.0,
            format!("Plant input {u}"),
        ));
        v.push(Variable::real_input(
            format!("d_{u}"),
            vr::INPUT_DISTURBANCE + j as u32,
            0.0,
            format!("Process disturbance added to {u} (v = u + d)"),
        ));
    }
    for (i, y) in model.outputs().iter().enumerate() {
        v.push(Variable::real_input(
            format!("d_{y}"),
            vr::OUTPUT_DISTURBANCE + i as u32,
            0.0,
            format!("Output disturbance added to {y}"),
        ));
        v.push(Variable::real_input(
            format!("n_{y}"),
            vr::NOISE + i as u32,
            0.0,
            format!("Measurement noise on {y} (sensor only)"),
        ));
    }
    for (i, y) in model.outputs().iter().enumerate() {
        let d = format!("d_{y}");
        let n = format!("n_{y}");
        v.push(
            Variable::real_output(
                y.clone(),
                vr::OUTPUT + i as u32,
                format!("Output {y} = h(x) + d_{y}"),
            )
            .depends_on(&[d.as_str()]),
        );
        v.push(
            Variable::real_output(
                format!("{y}_measured"),
                vr::MEASURED + i as u32,
                format!("Sensor reading of {y} (+ n_{y})"),
            )
            .depends_on(&[d.as_str(), n.as_str()]),
        );
    }
    for (k, x) in model.states().iter().enumerate() {
        v.push(
            Variable::real_output(x.clone(), vr::STATE + k as u32, format!("State {x}"))
                .depends_on(&[]),
        );
    }
    for (p, (name, value, description)) in model.parameters().into_iter().enumerate() {
        v.push(Variable::real_parameter(
            name,
            vr::PARAMETER + p as u32,
            value,
            description,
        ));
    }
    for (k, x) in model.states().iter().enumerate() {
        v.push(Variable::real_parameter(
            format!("x0_{x}"),
            vr::INITIAL + k as u32,
            x0[k],
            format!("Initial value of {x}"),
        ));
    }
    let tol = Tolerance::default();
    v.push(
        Variable::real_parameter(
            "rtol",
            vr::RTOL,
            tol.rtol,
            "Relative tolerance of the adaptive integrator",
        )
        .min(1e-15),
    );
    v.push(
        Variable::real_parameter(
            "atol",
            vr::ATOL,
            tol.atol,
            "Absolute tolerance of the adaptive integrator",
        )
        .min(1e-300),
    );
    v
}

/// The dynamic state: x and the integrator's step suggestion.
#[derive(Debug, Clone)]
struct State {
    x: Vec<f64>,
    suggestion: f64,
}

impl Persist for State {
    fn save(&self, out: &mut Vec<f64>) {
        out.extend_from_slice(&self.x);
        out.push(self.suggestion);
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        let x = input.finite(self.x.len(), "plant state")?.to_vec();
        let suggestion = input.number("integrator step")?;
        if suggestion < 0.0 {
            return Err(PersistError(format!(
                "integrator step = {suggestion}; expected ≥ 0"
            )));
        }
        self.x = x;
        self.suggestion = suggestion;
        Ok(())
    }
}

/// The spec-driven nonlinear plant.
#[derive(Debug, Clone)]
pub struct NonlinearPlant {
    model: Builtin,
    state: State,
    /// The relative tolerance and the internal-step budget it gives.
    budget: Budget,
    atol: f64,
    /// The model's fastest time scale at its initial state, for the effort budget.
    time_scale: f64,
    integrator: Integrator,
    v: Vec<f64>,
    dv: Vec<f64>,
    /// Internal steps of the last doStep (a diagnostic, not part of the FMU state).
    internal_steps: usize,
    /// The model's number of outputs.
    outputs: usize,
}

/// 1/ρ(J) of the drift's Jacobian at `x` (finite differences), or infinity.
fn fastest_time_scale(model: &Builtin, x: &[f64]) -> f64 {
    let n = x.len();
    let m = model.inputs().len();
    let zero = vec![0.0; m];
    let f0 = model.derivative(x, &zero);
    let mut jac = nalgebra::DMatrix::<f64>::zeros(n, n);
    for c in 0..n {
        let mut xp = x.to_vec();
        let step = 1e-7 * (1.0 + x[c].abs());
        xp[c] += step;
        let f1 = model.derivative(&xp, &zero);
        for r in 0..n {
            jac[(r, c)] = (f1[r] - f0[r]) / step;
        }
    }
    let rho = quell_control::roots::eigenvalues(&jac)
        .unwrap_or_default()
        .iter()
        .map(|l| l.norm())
        .fold(0.0, f64::max);
    if rho.is_finite() && rho > 0.0 {
        1.0 / rho
    } else {
        f64::INFINITY
    }
}

impl NonlinearPlant {
    fn read(&mut self, values: &Values) {
        for j in 0..self.v.len() {
            let j32 = j as u32;
            self.v[j] = values.real(vr::INPUT + j32) + values.real(vr::INPUT_DISTURBANCE + j32);
            self.dv[j] = values.slope(vr::INPUT + j32) + values.slope(vr::INPUT_DISTURBANCE + j32);
        }
    }
}

impl Model for NonlinearPlant {
    type Config = NonlinearPlantSpec;

    fn info(spec: &NonlinearPlantSpec) -> ModelInfo {
        ModelInfo {
            name: spec.header.name.clone(),
            identifier: spec.header.identifier(),
            description: if spec.header.description.is_empty() {
                format!("Nonlinear plant: {}", spec.body.model.name)
            } else {
                spec.header.description.clone()
            },
            thesis_section: spec.header.thesis.clone(),
            documentation: format!(
                "<p>Control-affine plant <code>{}</code>: dx/dt = f(x) + &Sigma; g_j(x) (u_j + d_j), y = h(x) + d_y, \
                 y_measured = y + n. Integrated inside each communication step by the adaptive Dormand-Prince 5(4) \
                 method to the tolerances <code>rtol</code>, <code>atol</code> (a tolerance given to fmi2SetupExperiment \
                 replaces <code>rtol</code>); the states are outputs.</p>",
                spec.body.model.name
            ),
            default_experiment: (0.0, 10.0, 0.001),
        }
    }

    fn variables(spec: &NonlinearPlantSpec) -> Vec<Variable> {
        variables(spec)
    }

    fn new(spec: &NonlinearPlantSpec, values: &Values, setup: &Setup) -> Result<Self, String> {
        let nominal = spec.body.builtin();
        let parameters: Vec<f64> = (0..nominal.parameters().len() as u32)
            .map(|p| values.real(vr::PARAMETER + p))
            .collect();
        let model = nominal.with_parameters(&parameters)?;
        let x: Vec<f64> = (0..model.states().len() as u32)
            .map(|k| values.real(vr::INITIAL + k))
            .collect();
        if let Some((k, v)) = x.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(format!("x0_{} = {v} is not finite", model.states()[k]));
        }
        let rtol = setup.tolerance.unwrap_or(values.real(vr::RTOL));
        let atol = values.real(vr::ATOL);
        if !(rtol > 0.0 && atol > 0.0) {
            return Err(format!("rtol = {rtol} and atol = {atol} must be positive"));
        }
        let m = model.inputs().len();
        Ok(Self {
            outputs: model.outputs().len(),
            time_scale: fastest_time_scale(&model, &x),
            model,
            state: State { x, suggestion: 0.0 },
            budget: Budget::new(rtol),
            atol,
            integrator: Integrator::default(),
            v: vec![0.0; m],
            dv: vec![0.0; m],
            internal_steps: 0,
        })
    }

    fn calculate_outputs(&mut self, _t: f64, values: &mut Values) {
        let x = &self.state.x;
        for (i, y) in self.model.h(x).iter().enumerate() {
            let i = i as u32;
            let out = y + values.real(vr::OUTPUT_DISTURBANCE + i);
            values.set_real(vr::OUTPUT + i, out);
            values.set_real(vr::MEASURED + i, out + values.real(vr::NOISE + i));
        }
        for (k, v) in x.iter().enumerate() {
            values.set_real(vr::STATE + k as u32, *v);
        }
        values.set_integer(
            vr::INTERNAL_STEPS,
            i32::try_from(self.internal_steps).unwrap_or(i32::MAX),
        );
    }

    fn calculate_output_rates(&mut self, _t: f64, values: &mut Values) {
        self.read(values);
        let x = &self.state.x;
        for i in 0..self.outputs {
            let drift = lie_f(&self.model, x, i, 1);
            let forced: f64 = (0..self.v.len())
                .map(|j| lie_g_lie_f(&self.model, x, i, j, 0) * self.v[j])
                .sum();
            let i32 = i as u32;
            let y = drift + forced + values.slope(vr::OUTPUT_DISTURBANCE + i32);
            values.set_rate(vr::OUTPUT + i32, y);
            values.set_rate(vr::MEASURED + i32, y + values.slope(vr::NOISE + i32));
        }
        let dx = self.model.derivative(x, &self.v);
        for (k, d) in dx.iter().enumerate() {
            values.set_rate(vr::STATE + k as u32, *d);
        }
    }

    fn do_step(&mut self, t: f64, h: f64, values: &Values) -> Result<Step, String> {
        self.read(values);
        let scale = if self.time_scale.is_finite() {
            self.time_scale
        } else {
            h
        };
        let Some(max_steps) = self.budget.steps(h, scale) else {
            return Ok(Step::Discard(format!(
                "a step of {h} s is more than {MAX_BUDGET} internal steps at the model's fastest time scale {scale} s and rtol = {}; use a smaller communication step",
                self.budget.rtol()
            )));
        };
        let tol = Tolerance {
            rtol: self.budget.rtol(),
            atol: self.atol,
            max_steps,
        };
        let (model, v, dv) = (&self.model, &self.v, &self.dv);
        let ramp = dv.iter().any(|s| *s != 0.0);
        let mut inputs = quell_control::nonlinear::Values::<f64>::from_slice(v);
        let result = self.integrator.advance(
            |tau, x, out| {
                if ramp {
                    for j in 0..v.len() {
                        inputs[j] = v[j] + dv[j] * tau;
                    }
                }
                model.derivative_into(x, &inputs, out);
            },
            &mut self.state.x,
            h,
            self.state.suggestion,
            &tol,
        );
        match result {
            Ok(stats) => {
                self.state.suggestion = stats.next_step;
                self.internal_steps = stats.accepted + stats.rejected;
                Ok(Step::Complete)
            }
            Err(IntegrationError::TooManySteps(n)) => Ok(Step::Discard(format!(
                "the integration needed more than {n} internal steps between t = {t} and t = {} (stiff or runaway dynamics)",
                t + h
            ))),
            Err(e) => Err(e.to_string()),
        }
    }

    quell_fmu::persist_via!(state);
}

/// The plant as a block of a continuous-time loop: inputs [u, d_u, d_y, n], outputs
/// [y, y_measured, x]; ẋ = f(x) + Σ g_j(x)(u_j + d_j), y = h(x) + d_y.
struct PlantBlock {
    model: Builtin,
    x0: Vec<f64>,
    m: usize,
    p: usize,
}

impl quell_control::ode_loop::Block for PlantBlock {
    fn states(&self) -> usize {
        self.x0.len()
    }
    fn inputs(&self) -> usize {
        2 * self.m + 2 * self.p
    }
    fn outputs(&self) -> usize {
        2 * self.p + self.x0.len()
    }
    fn initial(&self) -> Vec<f64> {
        self.x0.clone()
    }
    fn outputs_at(&self, x: &[f64], u: &[f64], y: &mut [f64]) {
        let (m, p) = (self.m, self.p);
        for (i, h) in self.model.h(x).iter().enumerate() {
            y[i] = h + u[2 * m + i];
            y[p + i] = y[i] + u[2 * m + p + i];
        }
        y[2 * p..].copy_from_slice(x);
    }
    fn derivative(&self, x: &[f64], u: &[f64], dx: &mut [f64]) {
        let v: quell_control::nonlinear::Values<f64> =
            (0..self.m).map(|j| u[j] + u[self.m + j]).collect();
        dx.copy_from_slice(&self.model.derivative(x, &v));
    }
    fn feedthrough(&self, output: usize, input: usize) -> bool {
        let (m, p) = (self.m, self.p);
        match output {
            o if o < p => input == 2 * m + o,
            o if o < 2 * p => input == 2 * m + (o - p) || input == 2 * m + p + (o - p),
            _ => false,
        }
    }
}

impl NonlinearPlant {
    /// The plant as a continuous-time block from its current state, with the value
    /// references of its ports.
    pub fn ode_block(&self) -> quell_control::ode_loop::Labeled {
        let (m, p, n) = (self.v.len(), self.outputs, self.state.x.len());
        let range = |base: u32, k: usize| (0..k as u32).map(move |j| base + j);
        quell_control::ode_loop::Labeled {
            block: Box::new(PlantBlock {
                model: self.model.clone(),
                x0: self.state.x.clone(),
                m,
                p,
            }),
            inputs: range(vr::INPUT, m)
                .chain(range(vr::INPUT_DISTURBANCE, m))
                .chain(range(vr::OUTPUT_DISTURBANCE, p))
                .chain(range(vr::NOISE, p))
                .collect(),
            outputs: range(vr::OUTPUT, p)
                .chain(range(vr::MEASURED, p))
                .chain(range(vr::STATE, n))
                .collect(),
        }
    }
}
