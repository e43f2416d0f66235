//! The thesis's nonlinear plants (Test Problem C, CSTR, fermenter, quadruple tank) as FMUs
//! from a spec naming the built-in model (chapters 7-10):
//!
//! ```toml
//! model = "cstr"                 # test-problem-c, cstr, fermenter, quadruple-tank, or "expression"
//! name = "Cstr"
//! initial = [0.6132, 0.4717]     # optional: the model's thesis initial state
//! [parameters]                   # optional: nominal values of the model's parameters
//! beta = 0.3
//! ```
//!
//! With `model = "expression"` an `[expression]` table gives the model as text: `states`,
//! `inputs`, `outputs`, `parameters = [["name", value], …]`, `f` (one per state), `g` (per
//! input, one per state), `h` (one per output) and `initial`
//! ([`quell_control::nonlinear::expression`]); the derivatives are the same automatic ones.
//!
//! Signals: per input j the plant input `<input>` and a process disturbance `d_<input>` added
//! to it (v = u + d, Fig. 7.3.1); per output a disturbance `d_<output>` and a noise
//! `n_<output>`; outputs `<output>` = h(x) + d, `<output>_measured` = that + n, and every
//! state `<state>` (for the observers that use measured states, §7.3 and §10.2). The model's
//! parameters, the initial state `x0_<state>` and the integrator tolerances `rtol`, `atol` are
//! parameters. Integration is adaptive (Dormand-Prince 5(4), [`quell_control::nonlinear::
//! integrate`]) inside each communication step, so the accuracy is the tolerance's, not the
//! step's.

use quell_control::nonlinear::builtin::Builtin;
use quell_control::nonlinear::expression::ExpressionSpec;
use quell_control::nonlinear::integrate::{integrate, Tolerance};
use quell_control::nonlinear::ControlAffine;
use quell_fmu::{Model, ModelInfo, SpecFile, Values, Variable};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A nonlinear plant spec (see the module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NonlinearPlantSpec {
    /// The built-in model.
    pub model: String,
    /// FMU name.
    pub name: String,
    /// `modelIdentifier` (default: "quell_" and the lower-case name).
    #[serde(default)]
    pub identifier: Option<String>,
    /// One-line description.
    #[serde(default)]
    pub description: String,
    /// Thesis section.
    #[serde(default)]
    pub thesis: String,
    /// Initial state (default: the model's).
    #[serde(default)]
    pub initial: Option<Vec<f64>>,
    /// Nominal parameter values that differ from the thesis's.
    #[serde(default)]
    pub parameters: BTreeMap<String, f64>,
    /// With `model = "expression"`: the model as expressions (states, inputs, outputs,
    /// parameters, f, g, h, initial).
    #[serde(default)]
    pub expression: Option<ExpressionSpec>,
}

impl NonlinearPlantSpec {
    /// The `modelIdentifier`.
    pub fn identifier(&self) -> String {
        self.identifier
            .clone()
            .unwrap_or_else(|| quell_fmu::describe::identifier_for(&self.name))
    }

    /// The model with the spec's nominal parameters.
    pub fn builtin(&self) -> Result<Builtin, String> {
        Builtin::from_spec_with(&self.model, self.expression.as_ref(), &self.parameters)
    }

    /// The initial state.
    pub fn initial_state(&self) -> Result<Vec<f64>, String> {
        let model = self.builtin()?;
        let x0 = self
            .initial
            .clone()
            .unwrap_or_else(|| model.initial_state());
        if x0.len() != model.states().len() || x0.iter().any(|v| !v.is_finite()) {
            return Err(format!(
                "initial must be {} finite values (states {:?})",
                model.states().len(),
                model.states()
            ));
        }
        Ok(x0)
    }
}

impl SpecFile for NonlinearPlantSpec {
    fn check(&self) -> Result<(), String> {
        if self.name.trim().is_empty() {
            return Err("name is empty".into());
        }
        self.initial_state()?;
        if let Some(name) = quell_fmu::first_duplicate(variables(self).into_iter().map(|v| v.name))
        {
            return Err(format!("the name \"{name}\" is used twice"));
        }
        Ok(())
    }
}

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
}

fn variables(spec: &NonlinearPlantSpec) -> Vec<Variable> {
    let Ok(model) = spec.builtin() else {
        return Vec::new();
    };
    let x0 = spec
        .initial_state()
        .unwrap_or_else(|_| model.initial_state());
    let mut v = Vec::new();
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

/// The spec-driven nonlinear plant.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct NonlinearPlant {
    model: Builtin,
    x: Vec<f64>,
    suggestion: f64,
    rtol: f64,
    atol: f64,
}

impl NonlinearPlant {
    fn inputs(&self, values: &Values) -> Vec<f64> {
        (0..self.model.inputs().len() as u32)
            .map(|j| values.real(vr::INPUT + j) + values.real(vr::INPUT_DISTURBANCE + j))
            .collect()
    }
}

impl Model for NonlinearPlant {
    type Config = NonlinearPlantSpec;

    fn info(spec: &NonlinearPlantSpec) -> ModelInfo {
        ModelInfo {
            name: spec.name.clone(),
            identifier: spec.identifier(),
            description: if spec.description.is_empty() {
                format!("Nonlinear plant: {}", spec.model)
            } else {
                spec.description.clone()
            },
            thesis_section: spec.thesis.clone(),
            documentation: format!(
                "<p>Control-affine plant <code>{}</code>: dx/dt = f(x) + &Sigma; g_j(x) (u_j + d_j), y = h(x) + d_y, \
                 y_measured = y + n. Integrated inside each communication step by the adaptive Dormand-Prince 5(4) \
                 method to the tolerances <code>rtol</code>, <code>atol</code>; the states are outputs.</p>",
                spec.model
            ),
            default_experiment: (0.0, 10.0, 0.001),
        }
    }

    fn variables(spec: &NonlinearPlantSpec) -> Vec<Variable> {
        variables(spec)
    }

    fn new(spec: &NonlinearPlantSpec, values: &Values) -> Result<Self, String> {
        let nominal = spec.builtin()?;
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
        let (rtol, atol) = (values.real(vr::RTOL), values.real(vr::ATOL));
        if !(rtol > 0.0 && atol > 0.0) {
            return Err(format!("rtol = {rtol} and atol = {atol} must be positive"));
        }
        Ok(Self {
            model,
            x,
            suggestion: 0.0,
            rtol,
            atol,
        })
    }

    fn calculate_outputs(&self, _t: f64, values: &mut Values) {
        for (i, y) in self.model.h(&self.x).iter().enumerate() {
            let i = i as u32;
            let out = y + values.real(vr::OUTPUT_DISTURBANCE + i);
            values.set_real(vr::OUTPUT + i, out);
            values.set_real(vr::MEASURED + i, out + values.real(vr::NOISE + i));
        }
        for (k, x) in self.x.iter().enumerate() {
            values.set_real(vr::STATE + k as u32, *x);
        }
    }

    fn do_step(&mut self, _t: f64, h: f64, values: &Values) -> Result<(), String> {
        let v = self.inputs(values);
        let tol = Tolerance {
            rtol: self.rtol,
            atol: self.atol,
            ..Tolerance::default()
        };
        let model = &self.model;
        let mut x = self.x.clone();
        self.suggestion = integrate(
            |x| model.derivative(x, &v),
            &mut x,
            h,
            self.suggestion,
            &tol,
        )
        .map_err(|e| e.to_string())?;
        self.x = x;
        Ok(())
    }
}
