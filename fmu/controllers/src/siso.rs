//! Controller FMUs from a SISO spec ([`quell_spec::siso`]): the spec names the plant model,
//! the kind (imc, aadc, maadc), the tuning and the I/O names; one generic binary reads it
//! from `resources/spec.toml` and Quell computes the design (factorization, inverse, filter
//! orders) itself. Each kind stays switchable through the `dob_enabled` and
//! `feedback_from_model` parameters; `lambda`, `q_tau` and `dob_enabled` are tunable while
//! running.

use crate::modes::Modes;
use quell_control::limits::{Limiter, Limits};
use quell_control::persist::{Persist, Reader};
use quell_control::sampled::SampleClock;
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
    /// Lowest plant input (Real).
    pub const U_MIN: u32 = 12;
    /// Highest plant input (Real).
    pub const U_MAX: u32 = 13;
    /// Largest rate of the plant input (Real).
    pub const RATE_MAX: u32 = 14;
    /// Anti-windup switch (Boolean).
    pub const ANTI_WINDUP: u32 = 2;
    /// Plant input at the steady start (Real).
    pub const U_START: u32 = 15;
    /// Measurement at the steady start (Real).
    pub const Y_START: u32 = 16;
    /// Steady-start switch (Boolean).
    pub const STEADY_START: u32 = 3;
    /// Automatic or manual (Boolean input).
    pub const AUTO: u32 = 4;
    /// Plant input in manual (Real input).
    pub const U_MANUAL: u32 = 17;
    /// Sample period, 0 for continuous (Real).
    pub const SAMPLE_PERIOD: u32 = 18;
    /// Tustin instead of the exact zero-order hold (Boolean).
    pub const TUSTIN: u32 = 5;
}

const SAMPLING: (u32, u32) = (vr::SAMPLE_PERIOD, vr::TUSTIN);

/// The sampling parameters of a SISO controller FMU (Real `sample_period`, Boolean `tustin`).
pub(crate) fn sampling_variables(period: f64, tustin: bool, refs: (u32, u32)) -> Vec<Variable> {
    vec![
        Variable::real_parameter(
            "sample_period",
            refs.0,
            period,
            "Sample period of the discrete-time controller (0: continuous): inputs sampled every period from the start time, plant input held in between",
        )
        .unit("s")
        .min(0.0),
        Variable::boolean_parameter(
            "tustin",
            refs.1,
            tustin,
            "Discretize by the bilinear (Tustin) transform instead of the exact zero-order hold (dead time a whole number of periods)",
        ),
    ]
}

/// Makes `controller` a sampled one when the sampling parameters ask for it.
pub(crate) fn configure_sampling(
    controller: &mut SisoMaadc,
    actuator: &mut Actuator,
    values: &Values,
    refs: (u32, u32),
    setup: &Setup,
) -> Result<(), String> {
    let Some(clock) = SampleClock::for_period(values.real(refs.0), setup.start, 3)? else {
        actuator.clock = None;
        return Ok(());
    };
    let method = if values.boolean(refs.1) {
        quell_control::sampled::Discretization::Tustin
    } else {
        quell_control::sampled::Discretization::Zoh
    };
    controller
        .set_sampling(clock.period(), method)
        .map_err(|e| e.to_string())?;
    actuator.clock = Some(clock);
    Ok(())
}

/// The steady-start parameters of a SISO controller FMU (Real `u_start`, `y_start`, Boolean
/// `steady_start`), start values from the spec's `[start]`.
pub(crate) fn start_variables(
    start: Option<quell_spec::siso::SteadyStart>,
    refs: (u32, u32, u32),
) -> Vec<Variable> {
    let (u, y) = start.map_or((0.0, 0.0), |s| (s.u, s.y));
    vec![
        Variable::real_parameter("u_start", refs.0, u, "Plant input at the operating point the controller starts at (with steady_start)"),
        Variable::real_parameter("y_start", refs.1, y, "Measured output at that operating point; the setpoint is expected there too"),
        Variable::boolean_parameter(
            "steady_start",
            refs.2,
            start.is_some(),
            "Start every internal state (internal model, DOB, filters) at the steady state of u_start and y_start, so that a loop started there stays there",
        ),
    ]
}

/// Puts `controller` at the steady state the start parameters ask for, if they do.
pub(crate) fn apply_start(
    controller: &mut SisoMaadc,
    values: &Values,
    refs: (u32, u32, u32),
) -> Result<(), String> {
    if !values.boolean(refs.2) {
        return Ok(());
    }
    let (u, y) = (values.real(refs.0), values.real(refs.1));
    if !(u.is_finite() && y.is_finite()) {
        return Err(format!(
            "steady_start: u_start = {u} and y_start = {y} must be finite"
        ));
    }
    if controller.settle(y, u) {
        Ok(())
    } else {
        Err("steady_start: the model has no steady state (its steady-state gain is zero)".into())
    }
}

const START: (u32, u32, u32) = (vr::U_START, vr::Y_START, vr::STEADY_START);

/// The spec-driven SISO controller.
#[derive(Debug, Clone)]
pub struct SisoSpecController {
    controller: SisoMaadc,
    actuator: Actuator,
}

fn actuator() -> Actuator {
    Actuator {
        refs: (vr::U_MIN, vr::U_MAX, vr::RATE_MAX, vr::ANTI_WINDUP),
        limiter: Limiter::default(),
        set: Limits::NONE,
        modes: Modes::new(vr::AUTO, vr::U_MANUAL, vr::OUTPUT),
        clock: None,
    }
}

/// Saves a SISO controller, its limiter and its mode memory.
pub(crate) fn save_with_limiter<C: Persist>(
    controller: &C,
    actuator: &Actuator,
    out: &mut Vec<f64>,
) {
    controller.save(out);
    actuator.limiter.save(out);
    actuator.modes.save(out);
    if let Some(clock) = &actuator.clock {
        clock.save(out);
    }
}

/// Loads what [`save_with_limiter`] saved; on error nothing changed.
pub(crate) fn load_with_limiter<C: Persist + Clone>(
    controller: &mut C,
    actuator: &mut Actuator,
    state: &[f64],
) -> Result<(), String> {
    let mut reader = Reader::new(state);
    let (mut c, mut l, mut m) = (controller.clone(), actuator.limiter, actuator.modes);
    let mut clock = actuator.clock.clone();
    c.load(&mut reader)
        .and_then(|()| l.load(&mut reader))
        .and_then(|()| m.load(&mut reader))
        .and_then(|()| clock.as_mut().map_or(Ok(()), |k| k.load(&mut reader)))
        .and_then(|()| reader.finish())
        .map_err(|e| e.to_string())?;
    *controller = c;
    actuator.limiter = l;
    actuator.modes = m;
    actuator.clock = clock;
    Ok(())
}

/// The controller's outputs at `t` with the plant input as applied: in manual the limited
/// u_manual, else the limited controller output (after the mode's bumpless re-initialization);
/// for a sampled controller the outputs held since the last sample, or those of a sample due
/// at `t`.
pub(crate) fn siso_outputs(
    controller: &mut SisoMaadc,
    actuator: &mut Actuator,
    t: f64,
    values: &Values,
    inputs: (u32, u32),
) -> quell_control::siso::Outputs {
    if let Some(clock) = &actuator.clock {
        if !clock.due(t) {
            let held = clock.held();
            return quell_control::siso::Outputs {
                u: held[0],
                u_c: held[1],
                d_hat: held[2],
            };
        }
    }
    let t = actuator.clock.as_ref().map_or(t, |c| c.sample_time(t));
    let (r, y) = (values.real(inputs.0), values.real(inputs.1));
    let limits = actuator.set;
    actuator.modes.sync(controller, t, r, y, values);
    let mut out = if actuator.clock.is_some() {
        controller.sample_outputs(t, r, y)
    } else {
        controller.outputs(t, r, y)
    };
    let wanted = actuator.modes.wanted(values, out.u);
    out.u = actuator.limiter.value(&limits, t, wanted);
    out
}

/// Every sample instant of the step [t, t + h) of a sampled controller: at each, the inputs
/// there (moved along their slopes when the master ramps them), the plant input limited and
/// held, the internal model and the DOB given the applied input, one period propagated.
fn step_sampled(
    controller: &mut SisoMaadc,
    actuator: &mut Actuator,
    t: f64,
    h: f64,
    values: &Values,
    inputs: (u32, u32),
) {
    let (r, y) = (values.real(inputs.0), values.real(inputs.1));
    let (dr, dy) = if values.interpolating() {
        (values.slope(inputs.0), values.slope(inputs.1))
    } else {
        (0.0, 0.0)
    };
    let limits = actuator.set;
    let manual = actuator.modes.manual(values);
    let anti_windup = manual || values.boolean(actuator.refs.3);
    while let Some(at) = actuator.clock.as_ref().and_then(|c| c.next_before(t + h)) {
        let (rk, yk) = (r + dr * (at - t), y + dy * (at - t));
        actuator.modes.sync(controller, at, rk, yk, values);
        let out = controller.sample_outputs(at, rk, yk);
        let wanted = actuator.modes.wanted(values, out.u);
        let period = actuator.clock.as_ref().map_or(h, SampleClock::period);
        let u = actuator.limiter.value(&limits, at, wanted);
        let raw = quell_control::siso::Applied {
            model_input: (out.u_c, 0.0),
            plant_input: (out.u, 0.0),
        };
        controller.sample_advance(at, period, rk, yk, raw.limited_to((u, 0.0), anti_windup));
        actuator.limiter.record(at, u, period);
        if let Some(clock) = actuator.clock.as_mut() {
            clock.taken(&[u, out.u_c, out.d_hat]);
        }
    }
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

/// The actuator-limit parameters of a SISO controller FMU (value references: Real u_min,
/// u_max, rate_max; Boolean anti_windup) and the limiter's memory.
#[derive(Debug, Clone)]
pub(crate) struct Actuator {
    /// Value references (Real, Real, Real, Boolean).
    pub refs: (u32, u32, u32, u32),
    /// The limiter.
    pub limiter: Limiter,
    /// The limits set at initialization or by the last tuning.
    pub set: Limits,
    /// Automatic or manual, and the bumpless transfers.
    pub modes: Modes,
    /// The sample clock of a sampled controller (None: continuous).
    pub clock: Option<SampleClock>,
}

impl Actuator {
    /// The limit parameters, with `limits` and `anti_windup` as start values, and the mode
    /// inputs.
    pub fn variables(&self, limits: &Limits, anti_windup: bool) -> Vec<Variable> {
        let (lo, hi, rate, aw) = self.refs;
        let mut out = vec![
            Variable::real_parameter("u_min", lo, limits.u_min, "Lowest plant input (actuator limit)").tunable(),
            Variable::real_parameter("u_max", hi, limits.u_max, "Highest plant input (actuator limit)").tunable(),
            Variable::real_parameter("rate_max", rate, limits.rate_max, "Largest rate of change of the plant input, per second")
                .min(f64::MIN_POSITIVE)
                .tunable(),
            Variable::boolean_parameter(
                "anti_windup",
                aw,
                anti_windup,
                "The internal model and the DOB see the applied (limited) input; false: the naive clamp after the controller",
            )
            .tunable(),
        ];
        out.extend(self.modes.variables(|v| v));
        out
    }

    /// Takes the limits the parameters set, or says why they are unusable. Every step reads
    /// the limits taken here (at initialization and by each tuning), not the parameters.
    pub fn configure(&mut self, values: &Values) -> Result<(), String> {
        self.set = self.limits(values)?;
        Ok(())
    }

    /// An error when limits are set or the controller is sampled: the continuous-time
    /// reference is the unlimited continuous loop.
    pub fn unlimited(&self) -> Result<(), String> {
        if self.clock.is_some() {
            Err("the controller is sampled (sample_period > 0); the continuous-time reference covers continuous controllers only".into())
        } else if self.set == Limits::NONE {
            Ok(())
        } else {
            Err("the controller's actuator limits are set; the continuous-time reference covers unlimited loops only".into())
        }
    }

    /// A tuning: the limits the parameters set are checked, `retune` applies the design
    /// (returning whether the DOB was switched on or off), and the limits are committed only
    /// when it succeeds, so a refused tuning leaves the running limits in force.
    pub fn tune(
        &mut self,
        values: &Values,
        retune: impl FnOnce() -> Result<bool, String>,
    ) -> Result<(), String> {
        let limits = self.limits(values)?;
        let switched = retune()?;
        self.set = limits;
        if switched {
            self.modes.structure_changed();
        }
        Ok(())
    }

    /// The limits the parameters set, or why they are unusable.
    pub fn limits(&self, values: &Values) -> Result<Limits, String> {
        let (lo, hi, rate, _) = self.refs;
        let limits = Limits {
            u_min: values.real(lo),
            u_max: values.real(hi),
            rate_max: values.real(rate),
        };
        match limits.problem() {
            Some(why) => Err(format!("actuator limits: {why}")),
            None => Ok(limits),
        }
    }

    /// The slope of the applied plant input `applied` for the controller's raw slope `rate`
    /// (the manual input's slope in manual; over a step as long as the last).
    pub fn output_rate(&self, applied: f64, rate: f64, values: &Values) -> f64 {
        if self.clock.is_some() {
            return 0.0;
        }
        let rate = if self.modes.manual(values) {
            self.modes.manual_input(values).1
        } else {
            rate
        };
        self.limiter.slope(&self.set, applied, rate, None)
    }
}

/// One step of a SISO controller reading setpoint and measurement from `inputs` (value
/// references), with their slopes when the master sends input derivatives; the plant input
/// is limited by `actuator`, and with anti-windup (always in manual, where the plant input is
/// u_manual) the internal model and the DOB see the limited input.
pub(crate) fn step_siso(
    controller: &mut SisoMaadc,
    actuator: &mut Actuator,
    t: f64,
    h: f64,
    values: &Values,
    inputs: (u32, u32),
) -> Result<Step, String> {
    let (r, y) = (values.real(inputs.0), values.real(inputs.1));
    let manual = actuator.modes.manual(values);
    let (u_manual, manual_slope) = actuator.modes.manual_input(values);
    if let Some(clock) = &actuator.clock {
        clock.check_step(t + h)?;
        step_sampled(controller, actuator, t, h, values, inputs);
        return finite(controller, r, y, manual.then_some(u_manual));
    }
    let (dr, dy) = (values.slope(inputs.0), values.slope(inputs.1));
    let ramp = values.interpolating();
    let limits = actuator.set;
    actuator.modes.sync(controller, t, r, y, values);
    let raw = controller.unlimited(t, r, y, dr, dy, ramp);
    let (wanted, wanted_slope) = if manual {
        (u_manual, if ramp { manual_slope } else { 0.0 })
    } else {
        raw.plant_input
    };
    let u = actuator.limiter.value(&limits, t, wanted);
    let slope = if ramp {
        actuator.limiter.slope(&limits, u, wanted_slope, Some(h))
    } else {
        wanted_slope
    };
    let anti_windup = manual || values.boolean(actuator.refs.3);
    let applied = raw.limited_to((u, slope), anti_windup);
    controller.advance(t, h, r, y, dr, dy, applied);
    actuator.limiter.record(t, u, h);
    finite(controller, r, y, manual.then_some(u_manual))
}

/// The step's outcome: complete, or an error naming the inputs when a state became
/// non-finite.
fn finite(controller: &SisoMaadc, r: f64, y: f64, u_manual: Option<f64>) -> Result<Step, String> {
    if controller.is_finite() {
        return Ok(Step::Complete);
    }
    let manual = u_manual.map_or_else(String::new, |u| format!(", u_manual = {u}"));
    Err(format!(
        "the controller state became non-finite (r = {r}, y = {y}{manual})"
    ))
}

impl SisoSpecController {
    /// The controller in continuous time with its ports labelled by value reference.
    pub fn continuous(&self) -> Result<quell_control::continuous::Labeled, String> {
        self.actuator.unlimited()?;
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
            unit(Variable::real_output(&io.output, vr::OUTPUT, "Plant input u = u_c - d_hat (u_manual in manual)").depends_on(&[r, y, Modes::INPUTS[0], Modes::INPUTS[1]])),
            unit(Variable::real_output(&io.estimate, vr::ESTIMATE, "Disturbance estimate at the plant input").depends_on(&[y])),
            unit(Variable::real_output("u_c", vr::U_C, "IMC controller output").depends_on(&[r, y, Modes::INPUTS[0], Modes::INPUTS[1]])),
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
        .into_iter()
        .chain(actuator().variables(&spec.body.limits.limits(), spec.body.limits.anti_windup))
        .chain(start_variables(spec.body.start, START))
        .chain(sampling_variables(
            spec.body.sampling.period,
            spec.body.sampling.method == quell_spec::sampling::Method::Tustin,
            SAMPLING,
        ))
        .collect()
    }

    fn new(spec: &SisoControllerSpec, values: &Values, _: &Setup) -> Result<Self, String> {
        let mut controller =
            SisoMaadc::new(design_from(spec, values)?).map_err(|e| e.to_string())?;
        apply_start(&mut controller, values, START)?;
        let mut actuator = actuator();
        actuator.configure(values)?;
        Ok(Self {
            controller,
            actuator,
        })
    }

    fn calculate_outputs(&mut self, t: f64, values: &mut Values) {
        let out = siso_outputs(
            &mut self.controller,
            &mut self.actuator,
            t,
            values,
            (vr::SETPOINT, vr::MEASUREMENT),
        );
        values.set_real(vr::OUTPUT, out.u);
        values.set_real(vr::ESTIMATE, out.d_hat);
        values.set_real(vr::U_C, out.u_c);
    }

    fn calculate_output_rates(&mut self, t: f64, values: &mut Values) {
        if self.actuator.clock.is_some() {
            for v in [vr::OUTPUT, vr::ESTIMATE, vr::U_C] {
                values.set_rate(v, 0.0);
            }
            return;
        }
        let rates = self.controller.rates(
            t,
            values.real(vr::SETPOINT),
            values.real(vr::MEASUREMENT),
            values.slope(vr::SETPOINT),
            values.slope(vr::MEASUREMENT),
        );
        let u = values.real(vr::OUTPUT);
        values.set_rate(vr::OUTPUT, self.actuator.output_rate(u, rates.u, values));
        values.set_rate(vr::ESTIMATE, rates.d_hat);
        values.set_rate(vr::U_C, rates.u_c);
    }

    fn do_step(&mut self, t: f64, h: f64, values: &Values) -> Result<Step, String> {
        step_siso(
            &mut self.controller,
            &mut self.actuator,
            t,
            h,
            values,
            (vr::SETPOINT, vr::MEASUREMENT),
        )
    }

    fn tune(&mut self, _: &SisoControllerSpec, values: &Values) -> Result<(), String> {
        let controller = &mut self.controller;
        self.actuator.tune(values, || {
            let mut d = controller.design().clone();
            d.lambda = values.real(vr::LAMBDA);
            d.q_tau = values.real(vr::Q_TAU);
            d.dob = values.boolean(vr::DOB_ENABLED);
            let switched = d.dob != controller.design().dob;
            controller.retune(d).map_err(|e| e.to_string())?;
            Ok(switched)
        })
    }

    fn save_state(&self, out: &mut Vec<f64>) {
        save_with_limiter(&self.controller, &self.actuator, out);
    }

    fn load_state(&mut self, state: &[f64]) -> Result<(), String> {
        load_with_limiter(&mut self.controller, &mut self.actuator, state)
    }
}
