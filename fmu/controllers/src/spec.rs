//! Controller FMUs from a declarative spec: a TOML file names the plant model, the controller
//! kind, the tuning and the I/O names; one generic binary reads it from `resources/spec.toml`
//! and Quell computes the design (factorization, inverse, filter orders) itself.
//!
//! ```toml
//! kind = "maadc"                   # imc | aadc | maadc
//! name = "TestProblemB_MAADC"      # FMU name
//! description = "…"
//! thesis = "§4.4"
//! [model]                          # plant model K·num(s)/den(s)·e^{-delay·s}
//! num = [2.0, 1.0]
//! den = [1.0, 2.0, 1.0]              # or a state-space model: a = [[…], …], b, c, d
//! delay = 1.0
//! [tuning]
//! lambda = 0.025                   # IMC filter time constant
//! q_tau = 0.02                     # DOB filter time constant
//! q_order = 6                      # DOB filter order (default 1 for aadc, 6 for maadc)
//! [io]                             # optional names and unit of the signals
//! setpoint = "r"
//! measurement = "y"
//! output = "u"
//! estimate = "d_hat"
//! unit = "1"
//! ```
//!
//! Kinds: `imc` (DOB off), `aadc` (DOB on, IMC on the measured error: Fig. 4.2.2), `maadc`
//! (DOB on, IMC around the nominal model: Fig. 4.2.3). Each stays switchable through the
//! `dob_enabled` and `feedback_from_model` parameters; `lambda`, `q_tau` and `dob_enabled` are
//! tunable while running.

use quell_control::siso::{SisoMaadc, SisoMaadcDesign};
use quell_fmu::{Model, ModelInfo, SpecFile, Values, Variable};
use serde::{Deserialize, Serialize};

/// The controller kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    /// IMC alone.
    Imc,
    /// IMC on the measured error plus the (modified) DOB.
    Aadc,
    /// IMC around the nominal model plus the noise-reducing (modified) DOB.
    Maadc,
}

/// The plant model of a spec: `num`/`den` or `a`/`b`/`c`/`d`, with `delay`.
pub use quell_control::tfm::SisoModelSpec as ModelSpec;

/// Tuning values (they become FMU parameters).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tuning {
    /// IMC filter time constant λ.
    pub lambda: f64,
    /// IMC filter order (default: the lowest that makes c proper).
    #[serde(default)]
    pub imc_order: Option<u32>,
    /// DOB filter time constant.
    #[serde(default = "default_q_tau")]
    pub q_tau: f64,
    /// DOB filter order (default 1 for aadc and imc, 6 for maadc).
    #[serde(default)]
    pub q_order: Option<u32>,
    /// Invert zeros of the model at s = 0, giving an integrating inverse (the §3.4
    /// mass-spring; only marginally stable internally, so it has to be asked for).
    #[serde(default)]
    pub invert_origin_zeros: bool,
}

fn default_q_tau() -> f64 {
    0.02
}

/// Names and unit of the controller's signals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Io {
    /// Setpoint input.
    pub setpoint: String,
    /// Measurement input.
    pub measurement: String,
    /// Plant input (output of the controller).
    pub output: String,
    /// Disturbance estimate output.
    pub estimate: String,
    /// Unit of the signals.
    pub unit: Option<String>,
}

impl Default for Io {
    fn default() -> Self {
        Self {
            setpoint: "r".into(),
            measurement: "y".into(),
            output: "u".into(),
            estimate: "d_hat".into(),
            unit: None,
        }
    }
}

/// A controller spec (see the module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    /// Controller kind.
    pub kind: Kind,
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
    /// The plant model.
    pub model: ModelSpec,
    /// Tuning.
    pub tuning: Tuning,
    /// Signal names.
    #[serde(default)]
    pub io: Io,
}

const PARAMETER_NAMES: [&str; 6] = [
    "lambda",
    "q_tau",
    "q_order",
    "dob_enabled",
    "feedback_from_model",
    "u_c",
];

impl ControllerSpec {
    /// The `modelIdentifier`.
    pub fn identifier(&self) -> String {
        self.identifier
            .clone()
            .unwrap_or_else(|| quell_fmu::describe::identifier_for(&self.name))
    }

    /// The design the spec asks for, with the defaults of its kind.
    pub fn design(&self) -> Result<SisoMaadcDesign, String> {
        Ok(SisoMaadcDesign {
            model: self.model.transfer_function("model")?,
            lambda: self.tuning.lambda,
            imc_order: self.tuning.imc_order,
            dob: self.kind != Kind::Imc,
            q_tau: self.tuning.q_tau,
            q_order: self
                .tuning
                .q_order
                .unwrap_or(if self.kind == Kind::Maadc { 6 } else { 1 }),
            feedback_from_model: self.kind == Kind::Maadc,
            invert_origin_zeros: self.tuning.invert_origin_zeros,
        })
    }

    /// Checks everything an export needs: names, identifier, and that the design exists.
    pub fn check(&self) -> Result<(), String> {
        if self.name.trim().is_empty() {
            return Err("name is empty".into());
        }
        let id = self.identifier();
        let valid_id = id
            .chars()
            .next()
            .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
            && id.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        if !valid_id {
            return Err(format!("identifier \"{id}\" is not a C identifier"));
        }
        let io = [
            &self.io.setpoint,
            &self.io.measurement,
            &self.io.output,
            &self.io.estimate,
        ];
        for (i, n) in io.iter().enumerate() {
            if n.trim().is_empty() {
                return Err("[io] names must not be empty".into());
            }
            if io[..i].contains(n) || PARAMETER_NAMES.contains(&n.as_str()) {
                return Err(format!(
                    "[io] name \"{n}\" is used twice (parameters: {})",
                    PARAMETER_NAMES.join(", ")
                ));
            }
        }
        let design = self.design()?;
        design
            .network()
            .map_err(|e| format!("the design fails: {e}"))?;
        Ok(())
    }
}

impl SpecFile for ControllerSpec {
    fn check(&self) -> Result<(), String> {
        ControllerSpec::check(self)
    }
}

/// Value references of the spec-driven controller.
pub mod vr {
    /// Setpoint (Real).
    pub const SETPOINT: u32 = 0;
    /// Measurement (Real).
    pub const MEASUREMENT: u32 = 1;
    /// Plant input (Real).
    pub const OUTPUT: u32 = 2;
    /// Disturbance estimate (Real).
    pub const ESTIMATE: u32 = 3;
    /// IMC output (Real).
    pub const U_C: u32 = 4;
    /// λ (Real).
    pub const LAMBDA: u32 = 10;
    /// DOB time constant (Real).
    pub const Q_TAU: u32 = 11;
    /// DOB order (Integer).
    pub const Q_ORDER: u32 = 0;
    /// DOB switch (Boolean).
    pub const DOB_ENABLED: u32 = 0;
    /// Loop structure (Boolean).
    pub const FEEDBACK_FROM_MODEL: u32 = 1;
}

/// The spec-driven SISO controller.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SisoSpecController {
    controller: SisoMaadc,
}

fn design_from(spec: &ControllerSpec, values: &Values) -> Result<SisoMaadcDesign, String> {
    let mut d = spec.design()?;
    d.lambda = values.real(vr::LAMBDA);
    d.q_tau = values.real(vr::Q_TAU);
    d.q_order = values.integer(vr::Q_ORDER).max(0) as u32;
    d.dob = values.boolean(vr::DOB_ENABLED);
    d.feedback_from_model = values.boolean(vr::FEEDBACK_FROM_MODEL);
    Ok(d)
}

impl Model for SisoSpecController {
    type Config = ControllerSpec;

    fn info(spec: &ControllerSpec) -> ModelInfo {
        let g = spec.model.transfer_function("model").ok();
        let (num, den) = g.map(|g| (g.num, g.den)).unwrap_or_default();
        ModelInfo {
            name: spec.name.clone(),
            identifier: spec.identifier(),
            description: if spec.description.is_empty() {
                format!("{:?} controller for {num:?}/{den:?} e^(-{} s)", spec.kind, spec.model.delay)
            } else {
                spec.description.clone()
            },
            thesis_section: spec.thesis.clone(),
            documentation: format!(
                "<p>Spec-driven {:?} controller (Quell designs the IMC inverse, the all-pass factor and the \
                 filter orders from the model). Model num = {:?}, den = {:?}, dead time {} s. IMC on the \
                 invertible part with 1/(&lambda; s + 1)<sup>n</sup>; disturbance observer \
                 D&#770; = Q (G<sup>-</sup>)<sup>-1</sup> y &minus; Q G<sup>+</sup> u, Q = 1/(&tau; s + 1)<sup>n</sup>.</p>",
                spec.kind, num, den, spec.model.delay
            ),
            default_experiment: (0.0, 100.0, 0.001),
        }
    }

    fn variables(spec: &ControllerSpec) -> Vec<Variable> {
        let d = spec.design().expect("checked when the spec was parsed");
        let io = &spec.io;
        let unit = |v: Variable| match &io.unit {
            Some(u) => v.unit(u.clone()),
            None => v,
        };
        let (r, y) = (io.setpoint.as_str(), io.measurement.as_str());
        vec![
            unit(Variable::real_input(r, vr::SETPOINT, 0.0, "Setpoint")),
            unit(Variable::real_input(y, vr::MEASUREMENT, 0.0, "Measured plant output")),
            unit(Variable::real_output(&io.output, vr::OUTPUT, "Plant input u = u_c - d_hat").depends_on(&[r, y])),
            unit(Variable::real_output(&io.estimate, vr::ESTIMATE, "Disturbance estimate at the plant input").depends_on(&[y])),
            unit(Variable::real_output("u_c", vr::U_C, "IMC controller output").depends_on(&[r, y])),
            Variable::real_parameter("lambda", vr::LAMBDA, d.lambda, "IMC filter time constant").unit("s").min(1e-9).tunable(),
            Variable::real_parameter("q_tau", vr::Q_TAU, d.q_tau, "DOB filter time constant").unit("s").min(1e-9).tunable(),
            Variable::integer_parameter("q_order", vr::Q_ORDER, d.q_order as i32, "DOB filter order").range(1.0, 12.0),
            Variable::boolean_parameter("dob_enabled", vr::DOB_ENABLED, d.dob, "Subtract the DOB estimate (false = plain IMC)").tunable(),
            Variable::boolean_parameter(
                "feedback_from_model",
                vr::FEEDBACK_FROM_MODEL,
                d.feedback_from_model,
                "Close the IMC loop around the nominal model (Fig. 4.2.3) instead of the measurement",
            ),
        ]
    }

    fn new(spec: &ControllerSpec, values: &Values) -> Result<Self, String> {
        let controller = SisoMaadc::new(design_from(spec, values)?).map_err(|e| e.to_string())?;
        Ok(Self { controller })
    }

    fn calculate_outputs(&self, t: f64, values: &mut Values) {
        let out =
            self.controller
                .outputs(t, values.real(vr::SETPOINT), values.real(vr::MEASUREMENT));
        values.set_real(vr::OUTPUT, out.u);
        values.set_real(vr::ESTIMATE, out.d_hat);
        values.set_real(vr::U_C, out.u_c);
    }

    fn do_step(&mut self, t: f64, h: f64, values: &Values) -> Result<(), String> {
        self.controller.step(
            t,
            h,
            values.real(vr::SETPOINT),
            values.real(vr::MEASUREMENT),
        );
        Ok(())
    }

    fn tune(&mut self, values: &Values) -> Result<(), String> {
        let mut d = self.controller.design().clone();
        d.lambda = values.real(vr::LAMBDA);
        d.q_tau = values.real(vr::Q_TAU);
        d.dob = values.boolean(vr::DOB_ENABLED);
        self.controller.retune(d).map_err(|e| e.to_string())
    }
}
