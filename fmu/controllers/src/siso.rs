//! Controller FMUs from a SISO spec ([`quell_spec::siso`]): the spec names the plant model,
//! the kind (imc, aadc, maadc), the tuning and the I/O names; one generic binary reads it
//! from `resources/spec.toml` and Quell computes the design (factorization, inverse, filter
//! orders) itself. Each kind stays switchable through the `dob_enabled` and
//! `feedback_from_model` parameters; `lambda`, `q_tau` and `dob_enabled` are tunable while
//! running.

use quell_control::siso::{SisoMaadc, SisoMaadcDesign};
use quell_fmu::{Model, ModelInfo, Setup, Step, Values, Variable};
use quell_spec::siso::SisoController;
use quell_spec::Spec;

/// The spec of a SISO controller FMU.
pub type SisoControllerSpec = Spec<SisoController>;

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
#[derive(Debug, Clone)]
pub struct SisoSpecController {
    controller: SisoMaadc,
}

fn design_from(spec: &SisoControllerSpec, values: &Values) -> Result<SisoMaadcDesign, String> {
    let mut d = spec.body.design().map_err(|e| e.to_string())?;
    d.lambda = values.real(vr::LAMBDA);
    d.q_tau = values.real(vr::Q_TAU);
    d.q_order = values.integer(vr::Q_ORDER).max(0) as u32;
    d.dob = values.boolean(vr::DOB_ENABLED);
    d.feedback_from_model = values.boolean(vr::FEEDBACK_FROM_MODEL);
    Ok(d)
}

/// One step of a SISO controller reading setpoint and measurement from `inputs` (value
/// references), with their slopes when the master sends input derivatives.
pub(crate) fn step_siso(
    controller: &mut SisoMaadc,
    t: f64,
    h: f64,
    values: &Values,
    inputs: (u32, u32),
) -> Result<Step, String> {
    let (r, y) = (values.real(inputs.0), values.real(inputs.1));
    let (dr, dy) = (values.slope(inputs.0), values.slope(inputs.1));
    let ramp = values.interpolating();
    let applied = controller.unlimited(t, r, y, dr, dy, ramp);
    controller.advance(t, h, r, y, dr, dy, applied);
    if controller.is_finite() {
        Ok(Step::Complete)
    } else {
        Err(format!(
            "the controller state became non-finite (r = {r}, y = {y})"
        ))
    }
}

impl SisoSpecController {
    /// The controller in continuous time with its ports labelled by value reference.
    pub fn continuous(&self) -> Result<quell_control::continuous::Labeled, String> {
        Ok(quell_control::continuous::Labeled {
            block: self.controller.continuous().map_err(|e| e.to_string())?,
            inputs: vec![vr::SETPOINT, vr::MEASUREMENT],
            outputs: vec![vr::U_C, vr::ESTIMATE, vr::OUTPUT],
        })
    }
}

impl Model for SisoSpecController {
    type Config = SisoControllerSpec;

    fn info(spec: &SisoControllerSpec) -> ModelInfo {
        let body = &spec.body;
        let g = body.model.transfer_function("model").ok();
        let (num, den) = g.map(|g| (g.num, g.den)).unwrap_or_default();
        ModelInfo {
            name: spec.header.name.clone(),
            identifier: spec.header.identifier(),
            description: if spec.header.description.is_empty() {
                format!("{} controller for {num:?}/{den:?} e^(-{} s)", body.kind, body.model.delay)
            } else {
                spec.header.description.clone()
            },
            thesis_section: spec.header.thesis.clone(),
            documentation: format!(
                "<p>Spec-driven {} controller (Quell designs the IMC inverse, the all-pass factor and the \
                 filter orders from the model). Model num = {:?}, den = {:?}, dead time {} s. IMC on the \
                 invertible part with 1/(&lambda; s + 1)<sup>n</sup>; disturbance observer \
                 D&#770; = Q (G<sup>-</sup>)<sup>-1</sup> y &minus; Q G<sup>+</sup> u, Q = 1/(&tau; s + 1)<sup>n</sup>.</p>",
                body.kind, num, den, body.model.delay
            ),
            default_experiment: (0.0, 100.0, 0.001),
        }
    }

    fn variables(spec: &SisoControllerSpec) -> Vec<Variable> {
        let Ok(d) = spec.body.design() else {
            return Vec::new();
        };
        let io = &spec.body.io;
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

    fn new(spec: &SisoControllerSpec, values: &Values, _: &Setup) -> Result<Self, String> {
        let controller = SisoMaadc::new(design_from(spec, values)?).map_err(|e| e.to_string())?;
        Ok(Self { controller })
    }

    fn calculate_outputs(&mut self, t: f64, values: &mut Values) {
        let out =
            self.controller
                .outputs(t, values.real(vr::SETPOINT), values.real(vr::MEASUREMENT));
        values.set_real(vr::OUTPUT, out.u);
        values.set_real(vr::ESTIMATE, out.d_hat);
        values.set_real(vr::U_C, out.u_c);
    }

    fn calculate_output_rates(&mut self, t: f64, values: &mut Values) {
        let rates = self.controller.rates(
            t,
            values.real(vr::SETPOINT),
            values.real(vr::MEASUREMENT),
            values.slope(vr::SETPOINT),
            values.slope(vr::MEASUREMENT),
        );
        values.set_rate(vr::OUTPUT, rates.u);
        values.set_rate(vr::ESTIMATE, rates.d_hat);
        values.set_rate(vr::U_C, rates.u_c);
    }

    fn do_step(&mut self, t: f64, h: f64, values: &Values) -> Result<Step, String> {
        step_siso(
            &mut self.controller,
            t,
            h,
            values,
            (vr::SETPOINT, vr::MEASUREMENT),
        )
    }

    fn tune(&mut self, _: &SisoControllerSpec, values: &Values) -> Result<(), String> {
        let mut d = self.controller.design().clone();
        d.lambda = values.real(vr::LAMBDA);
        d.q_tau = values.real(vr::Q_TAU);
        d.dob = values.boolean(vr::DOB_ENABLED);
        self.controller.retune(d).map_err(|e| e.to_string())
    }

    quell_fmu::persist_via!(controller);
}
