//! Nonlinear observer FMUs from a spec naming a built-in control-affine model (thesis
//! chapters 7 and 10). Quell derives everything from the model: the Lie derivatives, the
//! relative degrees (checked constant over the spec's operating region), the characteristic
//! matrix (checked non-singular there) and the zero dynamics at the operating point (refused
//! when unstable unless `allow_unstable_zero_dynamics`).
//!
//! ```toml
//! kind = "dob-states"            # §7.3 / §10.2: DOB with measured states
//! model = "cstr"                 # test-problem-c, cstr, fermenter, quadruple-tank, or "expression"
//! name = "CstrStateDob"
//! tau = 0.02                     # filter time constant
//! [parameters]                   # optional: the model's nominal parameters
//! [region]                       # the operating region (a box of states)
//! lower = [0.3, 0.0]
//! upper = [0.9, 2.0]
//! ```
//!
//! With `model = "expression"` an `[expression]` table gives the model as text: `states`,
//! `inputs`, `outputs`, `parameters = [["name", value], …]`, `f` (one per state), `g` (per
//! input, one per state), `h` (one per output) and `initial`
//! ([`quell_control::nonlinear::expression`]); the derivatives are the same automatic ones.
//!
//! The FMU's inputs are the plant inputs `<input>` (u), the measured outputs `<output>` and
//! the measured states `<state>`; its outputs the estimates `d_hat_<input>`. The filters
//! start at rest on the inputs present at the first communication point (matched initial
//! conditions).

use quell_control::nonlinear::builtin::Builtin;
use quell_control::nonlinear::chen::{lyapunov_gain, ChenObserver};
use quell_control::nonlinear::dob::{ObserverDob, StateDob};
use quell_control::nonlinear::expression::ExpressionSpec;
use quell_control::nonlinear::integrate::Tolerance;
use quell_control::nonlinear::lie::{
    check_characteristic_matrix, check_minimum_phase, relative_degrees, zero_dynamics_eigenvalues,
    Region,
};
use quell_control::nonlinear::maadc::{NonlinearMaadc, NonlinearMaadcDesign};
use quell_control::nonlinear::ControlAffine;
use quell_fmu::{Model, ModelInfo, SpecFile, Values, Variable};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The nonlinear controller kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NonlinearKind {
    /// The DOB with measured states (§7.3; MIMO §10.2).
    DobStates,
    /// The DOB with an embedded state observer (§8.2): inputs u and y only, the states are
    /// estimated. SISO.
    DobObserver,
    /// The comparison observer of [Chen2004] (harmonic disturbance model, measured states),
    /// as §7.4.2.4 configures it; see [`quell_control::nonlinear::chen`]. SISO.
    ChenDob,
    /// Nonlinear IMC with the observer DOB of §8.2 (MAADC, Fig. 9.2.1); `dob_enabled =
    /// false` runs the nonlinear IMC alone (§9.3). SISO.
    Maadc,
}

/// The operating region of a spec.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegionSpec {
    /// Lower corner.
    pub lower: Vec<f64>,
    /// Upper corner.
    pub upper: Vec<f64>,
}

/// A nonlinear controller spec (see the module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NonlinearControllerSpec {
    /// Kind.
    pub kind: NonlinearKind,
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
    /// DOB filter time constant (every kind but chen-dob).
    #[serde(default)]
    pub tau: f64,
    /// chen-dob: the tuned frequency ω of the harmonic disturbance model (rad/s).
    #[serde(default)]
    pub omega: Option<f64>,
    /// chen-dob: the Lyapunov matrix P of [Chen2004]'s condition.
    #[serde(default)]
    pub lyapunov: Option<[[f64; 2]; 2]>,
    /// IMC filter time constant (maadc only).
    #[serde(default)]
    pub lambda: Option<f64>,
    /// Nominal parameter values that differ from the thesis's.
    #[serde(default)]
    pub parameters: BTreeMap<String, f64>,
    /// With `model = "expression"`: the model as expressions (states, inputs, outputs,
    /// parameters, f, g, h, initial).
    #[serde(default)]
    pub expression: Option<ExpressionSpec>,
    /// The operating point (default: the model's initial state).
    #[serde(default)]
    pub operating_point: Option<Vec<f64>>,
    /// The operating region.
    pub region: RegionSpec,
    /// Build even if the zero dynamics are unstable at the operating point.
    #[serde(default)]
    pub allow_unstable_zero_dynamics: bool,
}

impl NonlinearControllerSpec {
    /// The `modelIdentifier`.
    pub fn identifier(&self) -> String {
        self.identifier
            .clone()
            .unwrap_or_else(|| quell_fmu::describe::identifier_for(&self.name))
    }

    /// The model with the spec's parameters.
    pub fn builtin(&self) -> Result<Builtin, String> {
        Builtin::from_spec_with(&self.model, self.expression.as_ref(), &self.parameters)
    }

    /// The region with its operating point.
    pub fn region(&self) -> Result<Region, String> {
        let model = self.builtin()?;
        Ok(Region {
            lower: self.region.lower.clone(),
            upper: self.region.upper.clone(),
            point: self
                .operating_point
                .clone()
                .unwrap_or_else(|| model.initial_state()),
        })
    }

    /// Relative degrees, checked over the region, with the characteristic matrix and the zero
    /// dynamics checked too.
    pub fn relative_degrees(&self) -> Result<Vec<usize>, String> {
        let model = self.builtin()?;
        let region = self.region()?;
        let r = relative_degrees(&model, &region).map_err(|e| e.to_string())?;
        check_characteristic_matrix(&model, &region, &r).map_err(|e| e.to_string())?;
        if r.iter().sum::<usize>() < model.states().len() {
            let z =
                zero_dynamics_eigenvalues(&model, &region.point, &r).map_err(|e| e.to_string())?;
            if !self.allow_unstable_zero_dynamics {
                check_minimum_phase(&z).map_err(|e| e.to_string())?;
            }
        }
        Ok(r)
    }
}

impl SpecFile for NonlinearControllerSpec {
    fn check(&self) -> Result<(), String> {
        if self.name.trim().is_empty() {
            return Err("name is empty".into());
        }
        if self.kind == NonlinearKind::ChenDob {
            let (Some(omega), Some(p)) = (self.omega, self.lyapunov) else {
                return Err(
                    "chen-dob needs omega (the tuned frequency) and lyapunov (the 2×2 P matrix)"
                        .into(),
                );
            };
            lyapunov_gain(p, omega).map_err(|e| e.to_string())?;
        } else if !(self.tau.is_finite() && self.tau > 0.0) {
            return Err(format!(
                "tau = {} must be a finite positive time constant",
                self.tau
            ));
        }
        match (self.kind, self.lambda) {
            (NonlinearKind::Maadc, Some(l)) if l.is_finite() && l > 0.0 => {}
            (NonlinearKind::Maadc, other) => {
                return Err(format!(
                    "maadc needs lambda, a finite positive IMC filter time constant (got {other:?})"
                ))
            }
            (_, Some(_)) => return Err("lambda applies to kind maadc only".into()),
            (_, None) => {}
        }
        if matches!(
            self.kind,
            NonlinearKind::Maadc | NonlinearKind::DobObserver | NonlinearKind::ChenDob
        ) {
            let model = self.builtin()?;
            if model.inputs().len() != 1 || model.outputs().len() != 1 {
                return Err(format!(
                    "{:?} is for SISO models; {} has {} inputs",
                    self.kind,
                    self.model,
                    model.inputs().len()
                ));
            }
        }
        self.relative_degrees()?;
        if let Some(name) = quell_fmu::first_duplicate(variables(self).into_iter().map(|v| v.name))
        {
            return Err(format!("the name \"{name}\" is used twice"));
        }
        Ok(())
    }
}

mod vr {
    pub const INPUT: u32 = 0;
    pub const OUTPUT: u32 = 100;
    pub const STATE: u32 = 200;
    pub const ESTIMATE: u32 = 300;
    pub const TAU: u32 = 400;
    pub const SETPOINT: u32 = 500;
    pub const U_C: u32 = 600;
    pub const Y_MODEL: u32 = 601;
    pub const LAMBDA: u32 = 602;
    pub const RTOL: u32 = 603;
    pub const DOB_ENABLED: u32 = 0;
    pub const PARAMETER: u32 = 1000;
    pub const INITIAL: u32 = 2000;
}

fn variables(spec: &NonlinearControllerSpec) -> Vec<Variable> {
    let Ok(model) = spec.builtin() else {
        return Vec::new();
    };
    match spec.kind {
        NonlinearKind::Maadc => return maadc_variables(spec, &model),
        NonlinearKind::DobObserver => return observer_variables(spec, &model),
        NonlinearKind::DobStates | NonlinearKind::ChenDob => {}
    }
    let mut v = Vec::new();
    let mut deps = Vec::new();
    for (j, u) in model.inputs().iter().enumerate() {
        v.push(Variable::real_input(
            u.clone(),
            vr::INPUT + j as u32,
            0.0,
            format!("Plant input {u}"),
        ));
        deps.push(u.clone());
    }
    for (i, y) in model.outputs().iter().enumerate() {
        v.push(Variable::real_input(
            y.clone(),
            vr::OUTPUT + i as u32,
            0.0,
            format!("Measured output {y}"),
        ));
        deps.push(y.clone());
    }
    for (k, x) in model.states().iter().enumerate() {
        v.push(Variable::real_input(
            x.clone(),
            vr::STATE + k as u32,
            0.0,
            format!("Measured state {x}"),
        ));
        deps.push(x.clone());
    }
    let refs: Vec<&str> = deps.iter().map(String::as_str).collect();
    for (j, u) in model.inputs().iter().enumerate() {
        v.push(
            Variable::real_output(
                format!("d_hat_{u}"),
                vr::ESTIMATE + j as u32,
                format!("Estimated disturbance at {u}"),
            )
            .depends_on(&refs),
        );
    }
    if spec.kind == NonlinearKind::DobStates {
        v.push(
            Variable::real_parameter("tau", vr::TAU, spec.tau, "Filter time constant of the DOB")
                .unit("s")
                .min(1e-9),
        );
    }
    v.extend(parameter_variables(&model, ""));
    v
}

/// The model's parameters as FMU parameters, descriptions prefixed by `prefix`.
fn parameter_variables(model: &Builtin, prefix: &str) -> Vec<Variable> {
    model
        .parameters()
        .into_iter()
        .enumerate()
        .map(|(p, (name, value, description))| {
            Variable::real_parameter(
                name,
                vr::PARAMETER + p as u32,
                value,
                format!("{prefix}{description}"),
            )
        })
        .collect()
}

/// `<tag>_<state>` parameters for the initial state of the controller's model copies, at the
/// spec's operating point (default: the model's initial state); `{}` in `description` is the
/// state name.
fn initial_state_variables(
    spec: &NonlinearControllerSpec,
    model: &Builtin,
    tag: &str,
    description: &str,
) -> Vec<Variable> {
    let x0 = spec
        .operating_point
        .clone()
        .unwrap_or_else(|| model.initial_state());
    model
        .states()
        .iter()
        .enumerate()
        .map(|(k, x)| {
            Variable::real_parameter(
                format!("{tag}_{x}"),
                vr::INITIAL + k as u32,
                x0[k],
                description.replace("{}", x),
            )
        })
        .collect()
}

fn maadc_variables(spec: &NonlinearControllerSpec, model: &Builtin) -> Vec<Variable> {
    let (u, y) = (model.inputs()[0].clone(), model.outputs()[0].clone());
    let r = format!("r_{y}");
    let deps = [r.as_str(), y.as_str()];
    let mut v = vec![
        Variable::real_input(r.clone(), vr::SETPOINT, 0.0, format!("Setpoint of {y}")),
        Variable::real_input(y.clone(), vr::OUTPUT, 0.0, format!("Measured {y}")),
        Variable::real_output(
            u.clone(),
            vr::INPUT,
            format!("Plant input {u} = u_c - d_hat"),
        )
        .depends_on(&deps),
        Variable::real_output(
            format!("d_hat_{u}"),
            vr::ESTIMATE,
            format!("Estimated disturbance at {u}"),
        )
        .depends_on(&deps),
        Variable::real_output("u_c", vr::U_C, "Nonlinear IMC output").depends_on(&deps),
        Variable::real_output("y_model", vr::Y_MODEL, "Internal model output h(z_c)")
            .depends_on(&[]),
        Variable::real_parameter(
            "lambda",
            vr::LAMBDA,
            spec.lambda.unwrap_or(1.0),
            "IMC filter time constant",
        )
        .unit("s")
        .min(1e-9),
        Variable::real_parameter("tau", vr::TAU, spec.tau, "DOB filter time constant")
            .unit("s")
            .min(1e-9),
        Variable::boolean_parameter(
            "dob_enabled",
            vr::DOB_ENABLED,
            true,
            "Use the DOB (false = nonlinear IMC alone)",
        ),
        Variable::real_parameter(
            "rtol",
            vr::RTOL,
            1e-10,
            "Relative tolerance of the adaptive integrator",
        )
        .min(1e-15),
    ];
    v.extend(parameter_variables(model, "Model: "));
    v.extend(initial_state_variables(
        spec,
        model,
        "x0",
        "Initial state {} of the controller's models",
    ));
    v
}

fn observer_variables(spec: &NonlinearControllerSpec, model: &Builtin) -> Vec<Variable> {
    let (u, y) = (model.inputs()[0].clone(), model.outputs()[0].clone());
    let deps = [u.as_str(), y.as_str()];
    let mut v = vec![
        Variable::real_input(u.clone(), vr::INPUT, 0.0, format!("Plant input {u}")),
        Variable::real_input(y.clone(), vr::OUTPUT, 0.0, format!("Measured {y}")),
        Variable::real_output(
            format!("d_hat_{u}"),
            vr::ESTIMATE,
            format!("Estimated disturbance at {u}"),
        )
        .depends_on(&deps),
        Variable::real_parameter("tau", vr::TAU, spec.tau, "DOB filter time constant")
            .unit("s")
            .min(1e-9),
        Variable::real_parameter(
            "rtol",
            vr::RTOL,
            1e-10,
            "Relative tolerance of the adaptive integrator",
        )
        .min(1e-15),
    ];
    for (k, x) in model.states().iter().enumerate() {
        v.push(
            Variable::real_output(
                format!("z_{x}"),
                vr::STATE + k as u32,
                format!("Observer estimate of {x}"),
            )
            .depends_on(&[]),
        );
    }
    v.extend(parameter_variables(model, "Model: "));
    v.extend(initial_state_variables(
        spec,
        model,
        "z0",
        "Initial observer state {}",
    ));
    v
}

/// What a nonlinear controller FMU runs.
#[derive(Debug, Clone, Serialize, Deserialize)]
enum Runtime {
    /// §7.3 / §10.2, with whether the filters were put at rest on the first step's signals.
    StateDob(Box<StateDob<Builtin>>, bool),
    /// [Chen2004], with whether the measured state has been seen.
    Chen(ChenObserver<Builtin>),
    /// §8.2: the observer DOB.
    Observer(ObserverDob<Builtin>),
    /// §9: nonlinear IMC or MAADC.
    Maadc(NonlinearMaadc<Builtin>),
}

/// The spec-driven nonlinear observer or controller.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct NonlinearSpecController {
    runtime: Runtime,
    inputs: usize,
    outputs: usize,
    states: usize,
}

impl NonlinearSpecController {
    fn signals(&self, values: &Values) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let read = |base: u32, n: usize| (0..n as u32).map(|k| values.real(base + k)).collect();
        (
            read(vr::OUTPUT, self.outputs),
            read(vr::STATE, self.states),
            read(vr::INPUT, self.inputs),
        )
    }
}

impl Model for NonlinearSpecController {
    type Config = NonlinearControllerSpec;

    fn info(spec: &NonlinearControllerSpec) -> ModelInfo {
        let (what, formula) = match spec.kind {
            NonlinearKind::DobStates => (
                "Nonlinear DOB with measured states",
                "D&#770; = C(x)<sup>-1</sup>(Q s<sup>r</sup> y &minus; Q L<sub>f</sub><sup>r</sup>h(x)) &minus; Q u, \
                 Q = 1/(&tau; s + 1)<sup>r</sup>; the filters act on the inputs held over each step and are advanced exactly",
            ),
            NonlinearKind::ChenDob => (
                "The [Chen2004] disturbance observer",
                "harmonic disturbance model at the tuned frequency &omega;, gain from the Lyapunov equation for the given P, \
                 measured states; the observer starts at z = 0",
            ),
            NonlinearKind::DobObserver => (
                "Nonlinear DOB with an embedded state observer",
                "dz/dt = f(z) + g(z) v&#770;, v&#770; = (Q s<sup>r</sup> y &minus; L<sub>f</sub><sup>r</sup>h(z))/L<sub>g</sub>L<sub>f</sub><sup>r-1</sup>h(z), \
                 D&#770; = v&#770; &minus; Q u; one ODE per step integrated adaptively to <code>rtol</code>",
            ),
            NonlinearKind::Maadc => (
                "Nonlinear IMC + observer DOB (MAADC)",
                "u = u<sub>c</sub> &minus; D&#770;: u<sub>c</sub> from the Hirschorn inverse of the internal model with the \
                 filter 1/(&lambda; s + 1)<sup>r</sup> on r &minus; y + h(z<sub>c</sub>), D&#770; from the observer of &sect;8.2; \
                 one ODE per step integrated adaptively to <code>rtol</code>",
            ),
        };
        ModelInfo {
            name: spec.name.clone(),
            identifier: spec.identifier(),
            description: if spec.description.is_empty() {
                format!("{what} for {}", spec.model)
            } else {
                spec.description.clone()
            },
            thesis_section: spec.thesis.clone(),
            documentation: format!(
                "<p>{what} for the built-in model <code>{}</code>, Lie derivatives by automatic differentiation: {formula}.</p>",
                spec.model
            ),
            default_experiment: (0.0, 10.0, 0.001),
        }
    }

    fn variables(spec: &NonlinearControllerSpec) -> Vec<Variable> {
        variables(spec)
    }

    fn new(spec: &NonlinearControllerSpec, values: &Values) -> Result<Self, String> {
        let nominal = spec.builtin()?;
        let parameters: Vec<f64> = (0..nominal.parameters().len() as u32)
            .map(|p| values.real(vr::PARAMETER + p))
            .collect();
        let model = nominal.with_parameters(&parameters)?;
        let r = spec.relative_degrees()?;
        let runtime = match spec.kind {
            NonlinearKind::DobStates => Runtime::StateDob(
                Box::new(
                    StateDob::new(model.clone(), r, values.real(vr::TAU))
                        .map_err(|e| e.to_string())?,
                ),
                false,
            ),
            NonlinearKind::ChenDob => {
                let x0 = spec
                    .operating_point
                    .clone()
                    .unwrap_or_else(|| model.initial_state());
                Runtime::Chen(
                    ChenObserver::new(
                        model.clone(),
                        spec.omega.unwrap_or(1.0),
                        spec.lyapunov.unwrap_or([[1.0, 0.0], [0.0, 1.0]]),
                        &x0,
                    )
                    .map_err(|e| e.to_string())?,
                )
            }
            NonlinearKind::DobObserver => {
                let z0: Vec<f64> = (0..model.states().len() as u32)
                    .map(|k| values.real(vr::INITIAL + k))
                    .collect();
                let tol = Tolerance {
                    rtol: values.real(vr::RTOL),
                    ..Tolerance::default()
                };
                Runtime::Observer(
                    ObserverDob::new(model.clone(), r[0], values.real(vr::TAU), &z0, tol)
                        .map_err(|e| e.to_string())?,
                )
            }
            NonlinearKind::Maadc => {
                let x0: Vec<f64> = (0..model.states().len() as u32)
                    .map(|k| values.real(vr::INITIAL + k))
                    .collect();
                let design = NonlinearMaadcDesign {
                    relative_degree: r[0],
                    lambda: values.real(vr::LAMBDA),
                    tau: values.real(vr::TAU),
                    dob: values.boolean(vr::DOB_ENABLED),
                };
                let tol = Tolerance {
                    rtol: values.real(vr::RTOL),
                    ..Tolerance::default()
                };
                Runtime::Maadc(
                    NonlinearMaadc::new(model.clone(), design, &x0, tol)
                        .map_err(|e| e.to_string())?,
                )
            }
        };
        Ok(Self {
            runtime,
            inputs: model.inputs().len(),
            outputs: model.outputs().len(),
            states: model.states().len(),
        })
    }

    fn calculate_outputs(&self, t: f64, values: &mut Values) {
        match &self.runtime {
            Runtime::StateDob(dob, started) => {
                let (y, x, u) = self.signals(values);
                // Before the first step the filters are taken at rest on the signals present
                // now, whatever the master set during initialization.
                let settled;
                let dob: &StateDob<Builtin> = if *started {
                    dob
                } else {
                    let mut d = (**dob).clone();
                    d.initialize(&y, &x, &u);
                    settled = d;
                    &settled
                };
                let estimate = dob
                    .estimate(t, &y, &x, &u)
                    .unwrap_or_else(|| vec![f64::NAN; self.inputs]);
                for (j, d) in estimate.iter().enumerate() {
                    values.set_real(vr::ESTIMATE + j as u32, *d);
                }
            }
            Runtime::Chen(c) => {
                let (_, x, _) = self.signals(values);
                values.set_real(vr::ESTIMATE, c.estimate(&x));
            }
            Runtime::Observer(o) => {
                values.set_real(
                    vr::ESTIMATE,
                    o.estimate(values.real(vr::OUTPUT), values.real(vr::INPUT)),
                );
                for (k, z) in o.state_estimate().iter().enumerate() {
                    values.set_real(vr::STATE + k as u32, *z);
                }
            }
            Runtime::Maadc(c) => {
                let o = c.outputs(values.real(vr::SETPOINT), values.real(vr::OUTPUT));
                values.set_real(vr::INPUT, o.u);
                values.set_real(vr::ESTIMATE, o.d_hat);
                values.set_real(vr::U_C, o.u_c);
                values.set_real(vr::Y_MODEL, o.y_model);
            }
        }
    }

    fn do_step(&mut self, t: f64, h: f64, values: &Values) -> Result<(), String> {
        let signals = match self.runtime {
            Runtime::StateDob(..) | Runtime::Chen(_) => Some(self.signals(values)),
            Runtime::Maadc(_) | Runtime::Observer(_) => None,
        };
        match &mut self.runtime {
            Runtime::StateDob(dob, started) => {
                let (y, x, u) = signals.expect("read above");
                if dob.estimate(t, &y, &x, &u).is_none() {
                    return Err(format!(
                        "the characteristic matrix is singular at the measured state x = {x:?}"
                    ));
                }
                if !*started {
                    dob.initialize(&y, &x, &u);
                    *started = true;
                }
                dob.step(t, h, &y, &x, &u);
                Ok(())
            }
            Runtime::Chen(c) => {
                let (_, x, u) = signals.expect("read above");
                c.step(h, &x, u[0]);
                Ok(())
            }
            Runtime::Observer(o) => o
                .step(h, values.real(vr::OUTPUT), values.real(vr::INPUT))
                .map_err(|e| e.to_string()),
            Runtime::Maadc(c) => c
                .step(h, values.real(vr::SETPOINT), values.real(vr::OUTPUT))
                .map_err(|e| e.to_string()),
        }
    }
}
