//! Nonlinear observer and controller FMUs from a nonlinear spec ([`quell_spec::nonlinear`],
//! thesis chapters 7-10). Quell derives everything from the model: the Lie derivatives, the
//! relative degrees (checked constant over the spec's operating region), the characteristic
//! matrix (checked non-singular there) and the zero dynamics at the operating point.
//!
//! The FMU's inputs are the plant inputs `<input>` (u), the measured outputs `<output>` and,
//! for the state-measuring kinds, the measured states `<state>`; its outputs the estimates
//! `d_hat_<input>` (and for `maadc` the plant input). The filters start at rest on the inputs
//! present at the first communication point (matched initial conditions).
//!
//! **Effort per step.** The adaptive integration of one communication step h may take at
//! most 1000 + 10·(h/τ_f)·rtol^(−1/5) internal steps, τ_f the design's fastest time scale
//! (λ/r or τ/r): about ten times what a smooth solution needs. A step that would need more
//! than [`MAX_BUDGET`] is refused at once, and one that runs out of its budget (stiff or
//! runaway dynamics) returns fmi2Discard with the reason and the FMU unchanged. A measured
//! state or an internal model state leaving the spec's operating region (where the relative
//! degree and the inverse were checked) is reported once, with fmi2Warning.
//!
//! **The maadc kind on a real loop.** `auto`/`u_manual` (manual: the plant input is u_manual
//! within the limits and the internal model and the DOB track it), `dob_enabled` tunable while
//! running, both switches bumpless ([`NonlinearMaadc::rebase`] once at the switch);
//! `steady_start` with `u_start`, `y_start` ([`NonlinearMaadc::settle`]); `sample_period`: at
//! t₀ + kT the FMU samples r and y, computes and holds its outputs, and integrates its ODE over
//! the period with everything held (the exact zero-order hold; a communication step takes
//! every instant inside it, as the linear controllers do); `rate_max` applies to a sampled
//! controller (each sample moves at most rate_max·T).

use crate::modes::{Modes, Rebase};
use quell_control::limits::{Limiter, Limits};
use quell_control::nonlinear::builtin::Builtin;
use quell_control::nonlinear::chen::ChenObserver;
use quell_control::nonlinear::dob::{ObserverDob, StateDob};
use quell_control::nonlinear::integrate::{Budget, IntegrationError, Tolerance};
use quell_control::nonlinear::lie::Region;
use quell_control::nonlinear::maadc::{Drive, NonlinearMaadc, NonlinearMaadcDesign};
use quell_control::nonlinear::ControlAffine;
use quell_control::persist::{push_flag, Persist, PersistError, Reader};
use quell_control::sampled::SampleClock;
use quell_fmu::{Model, ModelInfo, Setup, Step, Values, Variable};
use quell_spec::nonlinear::{NonlinearController, NonlinearKind};
use quell_spec::Spec;

/// The spec of a nonlinear controller FMU.
pub type NonlinearControllerSpec = Spec<NonlinearController>;

pub use quell_control::nonlinear::integrate::MAX_BUDGET;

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
    pub const U_MIN: u32 = 604;
    pub const U_MAX: u32 = 605;
    pub const RATE_MAX: u32 = 606;
    pub const U_START: u32 = 607;
    pub const Y_START: u32 = 608;
    pub const U_MANUAL: u32 = 609;
    pub const SAMPLE_PERIOD: u32 = 610;
    pub const DOB_ENABLED: u32 = 0;
    pub const ANTI_WINDUP: u32 = 2;
    pub const STEADY_START: u32 = 3;
    pub const AUTO: u32 = 4;
    pub const PARAMETER: u32 = 1000;
    pub const INITIAL: u32 = 2000;
    /// Integer: internal integrator steps of the last doStep.
    pub const INTERNAL_STEPS: u32 = 1;
}

/// A count as an fmi2Integer (saturating).
fn count(n: usize) -> i32 {
    i32::try_from(n).unwrap_or(i32::MAX)
}

fn variables(spec: &NonlinearControllerSpec) -> Vec<Variable> {
    let model = spec.body.builtin().clone();
    match spec.body.kind {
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
    if spec.body.kind == NonlinearKind::DobStates {
        v.push(
            Variable::real_parameter(
                "tau",
                vr::TAU,
                spec.body.tau,
                "Filter time constant of the DOB",
            )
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
    let x0 = spec.body.operating_point();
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
    let deps = [r.as_str(), y.as_str(), Modes::INPUTS[0], Modes::INPUTS[1]];
    let mut v = vec![
        Variable::integer_local(
            "internal_steps",
            vr::INTERNAL_STEPS,
            "Internal integrator steps (accepted and rejected) of the last doStep",
        ),
        Variable::real_input(r.clone(), vr::SETPOINT, 0.0, format!("Setpoint of {y}")),
        Variable::real_input(y.clone(), vr::OUTPUT, 0.0, format!("Measured {y}")),
        Variable::real_output(
            u.clone(),
            vr::INPUT,
            format!("Plant input {u} = u_c - d_hat (u_manual in manual)"),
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
            spec.body.lambda.unwrap_or(1.0),
            "IMC filter time constant",
        )
        .unit("s")
        .min(1e-9),
        Variable::real_parameter("tau", vr::TAU, spec.body.tau, "DOB filter time constant")
            .unit("s")
            .min(1e-9),
        Variable::boolean_parameter(
            "dob_enabled",
            vr::DOB_ENABLED,
            true,
            "Use the DOB (false = nonlinear IMC alone); switching it while running is bumpless (switched on, the DOB starts at rest)",
        )
        .tunable(),
        Variable::real_parameter(
            "rtol",
            vr::RTOL,
            1e-10,
            "Relative tolerance of the adaptive integrator",
        )
        .min(1e-15),
        Variable::real_parameter(
            "u_min",
            vr::U_MIN,
            spec.body.limits.limits().u_min,
            "Lowest plant input (actuator limit)",
        )
        .tunable(),
        Variable::real_parameter(
            "u_max",
            vr::U_MAX,
            spec.body.limits.limits().u_max,
            "Highest plant input (actuator limit)",
        )
        .tunable(),
        Variable::boolean_parameter(
            "anti_windup",
            vr::ANTI_WINDUP,
            spec.body.limits.anti_windup,
            "The internal model and the DOB see the applied (limited) input; false: the naive clamp after the controller",
        )
        .tunable(),
        Variable::real_parameter(
            "rate_max",
            vr::RATE_MAX,
            spec.body.limits.limits().rate_max,
            "Largest rate of change of the plant input, per second (with sample_period > 0)",
        )
        .min(f64::MIN_POSITIVE)
        .tunable(),
        Variable::real_parameter(
            "sample_period",
            vr::SAMPLE_PERIOD,
            spec.body.sampling.period,
            "Sample period (0: continuous): r and y sampled every period from the start time, the outputs held, the controller's ODE integrated over the period with them held",
        )
        .unit("s")
        .min(0.0),
    ];
    v.extend(modes().variables(|v| v));
    v.extend(crate::siso::start_variables(spec.body.start, START));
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
        Variable::integer_local(
            "internal_steps",
            vr::INTERNAL_STEPS,
            "Internal integrator steps (accepted and rejected) of the last doStep",
        ),
        Variable::real_input(u.clone(), vr::INPUT, 0.0, format!("Plant input {u}")),
        Variable::real_input(y.clone(), vr::OUTPUT, 0.0, format!("Measured {y}")),
        Variable::real_output(
            format!("d_hat_{u}"),
            vr::ESTIMATE,
            format!("Estimated disturbance at {u}"),
        )
        .depends_on(&deps),
        Variable::real_parameter("tau", vr::TAU, spec.body.tau, "DOB filter time constant")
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
#[derive(Debug, Clone)]
enum Runtime {
    /// §7.3 / §10.2, with whether the filters were put at rest on the first step's signals.
    StateDob(Box<StateDob<Builtin>>, bool),
    /// [Chen2004].
    Chen(ChenObserver<Builtin>),
    /// §8.2: the observer DOB.
    Observer(Box<ObserverDob<Builtin>>),
    /// §9: nonlinear IMC or MAADC, with its actuator, modes and sample clock.
    Maadc(Box<MaadcRuntime>),
}

const START: (u32, u32, u32) = (vr::U_START, vr::Y_START, vr::STEADY_START);

fn modes() -> Modes {
    Modes::new(vr::AUTO, vr::U_MANUAL, vr::INPUT)
}

/// The nonlinear IMC / MAADC and what surrounds it in the FMU.
#[derive(Debug, Clone)]
struct MaadcRuntime {
    controller: NonlinearMaadc<Builtin>,
    /// The limits in force (the rate limit only when sampled).
    limits: Limits,
    limiter: Limiter,
    modes: Modes,
    /// Held outputs [u, d_hat, u_c, y_model] of a sampled controller.
    clock: Option<SampleClock>,
}

impl Rebase for NonlinearMaadc<Builtin> {
    fn rebase_to(&mut self, _t: f64, r: f64, y: f64, u: f64) {
        self.rebase(r, y, u);
    }
}

impl Persist for MaadcRuntime {
    fn save(&self, out: &mut Vec<f64>) {
        self.controller.save(out);
        self.limiter.save(out);
        self.modes.save(out);
        if let Some(clock) = &self.clock {
            clock.save(out);
        }
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        self.controller.load(input)?;
        self.limiter.load(input)?;
        self.modes.load(input)?;
        if let Some(clock) = self.clock.as_mut() {
            clock.load(input)?;
        }
        Ok(())
    }
}

impl MaadcRuntime {
    /// The outputs at `t`: held between samples, else computed (after the mode's bumpless
    /// re-initialization), the plant input as applied.
    fn outputs(&mut self, t: f64, values: &Values) -> [f64; 4] {
        if let Some(clock) = self.clock.as_ref().filter(|c| !c.due(t)) {
            let h = clock.held();
            return [h[0], h[1], h[2], h[3]];
        }
        let t = self.clock.as_ref().map_or(t, |c| c.sample_time(t));
        let (r, y) = (values.real(vr::SETPOINT), values.real(vr::OUTPUT));
        self.modes.sync(&mut self.controller, t, r, y, values);
        let o = self.controller.outputs(r, y);
        let u = self
            .limiter
            .value(&self.limits, t, self.modes.wanted(values, o.u));
        [u, o.d_hat, o.u_c, o.y_model]
    }

    /// A continuous step: in manual the internal model and the DOB track u_manual.
    fn step(
        &mut self,
        t: f64,
        h: f64,
        values: &Values,
        budget: usize,
    ) -> Result<(), IntegrationError> {
        let (r, dr) = (values.real(vr::SETPOINT), values.slope(vr::SETPOINT));
        let (y, dy) = (values.real(vr::OUTPUT), values.slope(vr::OUTPUT));
        self.modes.sync(&mut self.controller, t, r, y, values);
        let (drive, applied) = if self.modes.manual(values) {
            let (wanted, slope) = self.modes.manual_input(values);
            let u = self.limiter.value(&self.limits, t, wanted);
            let du = if u == wanted && values.interpolating() {
                slope
            } else {
                0.0
            };
            (Drive::Applied { u, du }, u)
        } else {
            (Drive::Own, values.real(vr::INPUT))
        };
        self.controller
            .advance_with(h, r, y, dr, dy, drive, budget)?;
        self.limiter.record(t, applied, h);
        Ok(())
    }

    /// Every sample instant of the step [t, t + h): r and y there (along their slopes when
    /// the master ramps them), the outputs computed, limited and held, one period integrated.
    fn step_sampled(
        &mut self,
        t: f64,
        h: f64,
        values: &Values,
        budget: usize,
    ) -> Result<(), IntegrationError> {
        let (r, y) = (values.real(vr::SETPOINT), values.real(vr::OUTPUT));
        let (dr, dy) = if values.interpolating() {
            (values.slope(vr::SETPOINT), values.slope(vr::OUTPUT))
        } else {
            (0.0, 0.0)
        };
        let tracking = self.modes.manual(values);
        while let Some(at) = self.clock.as_ref().and_then(|c| c.next_before(t + h)) {
            let period = self.clock.as_ref().map_or(h, SampleClock::period);
            let (rk, yk) = (r + dr * (at - t), y + dy * (at - t));
            self.modes.sync(&mut self.controller, at, rk, yk, values);
            let o = self.controller.outputs(rk, yk);
            let u = self
                .limiter
                .value(&self.limits, at, self.modes.wanted(values, o.u));
            let drive = Drive::Held {
                u,
                u_c: o.u_c,
                d_hat: o.d_hat,
                tracking,
            };
            self.controller
                .advance_with(period, rk, yk, 0.0, 0.0, drive, budget)?;
            self.limiter.record(at, u, period);
            if let Some(clock) = self.clock.as_mut() {
                clock.taken(&[u, o.d_hat, o.u_c, o.y_model]);
            }
        }
        Ok(())
    }
}

impl Persist for Runtime {
    fn save(&self, out: &mut Vec<f64>) {
        match self {
            Runtime::StateDob(d, started) => {
                push_flag(out, *started);
                d.save(out);
            }
            Runtime::Chen(c) => c.save(out),
            Runtime::Observer(o) => o.save(out),
            Runtime::Maadc(m) => m.save(out),
        }
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        match self {
            Runtime::StateDob(d, started) => {
                let s = input.flag("started")?;
                d.load(input)?;
                *started = s;
                Ok(())
            }
            Runtime::Chen(c) => c.load(input),
            Runtime::Observer(o) => o.load(input),
            Runtime::Maadc(m) => m.load(input),
        }
    }
}

/// The part of the persisted state that is not the runtime's: the region warning flag.
#[derive(Debug, Clone)]
struct Persisted {
    runtime: Runtime,
    outside: bool,
}

impl Persist for Persisted {
    fn save(&self, out: &mut Vec<f64>) {
        self.runtime.save(out);
        push_flag(out, self.outside);
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        self.runtime.load(input)?;
        self.outside = input.flag("outside-region flag")?;
        Ok(())
    }
}

/// The spec-driven nonlinear observer or controller.
#[derive(Debug, Clone)]
pub struct NonlinearSpecController {
    state: Persisted,
    inputs: usize,
    outputs: usize,
    states: usize,
    region: Region,
    names: Vec<String>,
    /// The internal-step budget at the integrator's relative tolerance.
    budget: Budget,
}

/// A handful of signal values, without allocating.
type Small = quell_control::nonlinear::Values<f64>;

impl NonlinearSpecController {
    /// Whether the states are inputs (measured), not estimates.
    fn measured_states(&self) -> bool {
        matches!(self.state.runtime, Runtime::StateDob(..) | Runtime::Chen(_))
    }

    fn signals(&self, values: &Values) -> (Small, Small, Small) {
        let read = |base: u32, n: usize| (0..n as u32).map(|k| values.real(base + k)).collect();
        let states = if self.measured_states() {
            self.states
        } else {
            0
        };
        (
            read(vr::OUTPUT, self.outputs),
            read(vr::STATE, states),
            read(vr::INPUT, self.inputs),
        )
    }

    fn is_maadc(&self) -> bool {
        matches!(self.state.runtime, Runtime::Maadc(_))
    }

    /// [`Self::signals`] for the observers; nothing for the MAADC, which reads its inputs
    /// itself.
    fn observer_signals(&self, values: &Values) -> (Small, Small, Small) {
        if self.is_maadc() {
            Default::default()
        } else {
            self.signals(values)
        }
    }

    fn slopes(&self, values: &Values) -> (Small, Small, Small) {
        let read = |base: u32, n: usize| (0..n as u32).map(|k| values.slope(base + k)).collect();
        let states = if self.measured_states() {
            self.states
        } else {
            0
        };
        (
            read(vr::OUTPUT, self.outputs),
            read(vr::STATE, states),
            read(vr::INPUT, self.inputs),
        )
    }

    /// The first state outside the region, as text.
    fn is_outside(&self, x: &[f64]) -> bool {
        (0..x.len()).any(|k| x[k] < self.region.lower[k] || x[k] > self.region.upper[k])
    }

    fn outside(&self, x: &[f64]) -> Option<String> {
        (0..x.len())
            .find(|&k| x[k] < self.region.lower[k] || x[k] > self.region.upper[k])
            .map(|k| {
                format!(
                    "{} = {} is outside the operating region [{}, {}] where the model's relative degree and inverse were checked",
                    self.names[k], x[k], self.region.lower[k], self.region.upper[k]
                )
            })
    }

    fn time_scale(&self) -> f64 {
        match &self.state.runtime {
            Runtime::Maadc(m) => m.controller.time_scale(),
            Runtime::Observer(o) => o.time_scale(),
            _ => f64::INFINITY,
        }
    }
}

/// The maadc kind's limit parameters: the limits in force and the input range of the design
/// (None when unlimited), or why they are unusable (a rate limit needs a sample period and
/// relative degree 1).
fn maadc_limits(
    values: &Values,
    sampled: bool,
    relative_degree: usize,
) -> Result<(Limits, Option<(f64, f64)>), String> {
    let limits = Limits {
        u_min: values.real(vr::U_MIN),
        u_max: values.real(vr::U_MAX),
        rate_max: values.real(vr::RATE_MAX),
    };
    if let Some(why) = limits.problem() {
        return Err(format!("actuator limits: {why}"));
    }
    let rate_limited = limits.rate_max != Limits::NONE.rate_max;
    if rate_limited && !sampled {
        return Err(format!(
            "rate_max = {}: a rate limit needs sample_period > 0 (in continuous time the plant input is computed inside the controller's ODE, which has no rate state)",
            limits.rate_max
        ));
    }
    if rate_limited && relative_degree != 1 {
        return Err(format!(
            "rate_max = {}: with relative degree {relative_degree} (the anti-windup conditioning of the IMC filter is implemented for relative degree 1)",
            limits.rate_max
        ));
    }
    let magnitude = Limits {
        rate_max: Limits::NONE.rate_max,
        ..limits
    };
    Ok((
        limits,
        (magnitude != Limits::NONE).then_some((limits.u_min, limits.u_max)),
    ))
}

fn integration(e: IntegrationError, t: f64, h: f64) -> Result<Step, String> {
    match e {
        IntegrationError::TooManySteps(n) => Ok(Step::Discard(format!(
            "the integration needed more than {n} internal steps between t = {t} and t = {} (stiff or runaway dynamics; a smaller communication step may pass)",
            t + h
        ))),
        other => Err(other.to_string()),
    }
}

impl Model for NonlinearSpecController {
    type Config = NonlinearControllerSpec;

    fn info(spec: &NonlinearControllerSpec) -> ModelInfo {
        let body = &spec.body;
        let (what, formula) = match body.kind {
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
            name: spec.header.name.clone(),
            identifier: spec.header.identifier(),
            description: if spec.header.description.is_empty() {
                format!("{what} for {}", body.model.name)
            } else {
                spec.header.description.clone()
            },
            thesis_section: spec.header.thesis.clone(),
            documentation: format!(
                "<p>{what} for the model <code>{}</code>, Lie derivatives by automatic differentiation: {formula}.</p>",
                body.model.name
            ),
            default_experiment: (0.0, 10.0, 0.001),
        }
    }

    fn variables(spec: &NonlinearControllerSpec) -> Vec<Variable> {
        variables(spec)
    }

    fn new(spec: &NonlinearControllerSpec, values: &Values, setup: &Setup) -> Result<Self, String> {
        let body = &spec.body;
        let nominal = body.builtin();
        let parameters: Vec<f64> = (0..nominal.parameters().len() as u32)
            .map(|p| values.real(vr::PARAMETER + p))
            .collect();
        let model = nominal.with_parameters(&parameters)?;
        let r = body.relative_degrees().map_err(|e| e.to_string())?;
        let rtol = setup.tolerance.unwrap_or_else(|| {
            if matches!(body.kind, NonlinearKind::Maadc | NonlinearKind::DobObserver) {
                values.real(vr::RTOL)
            } else {
                Tolerance::default().rtol
            }
        });
        let tol = Tolerance {
            rtol,
            ..Tolerance::default()
        };
        let initial = |base: u32| -> Vec<f64> {
            (0..model.states().len() as u32)
                .map(|k| values.real(base + k))
                .collect()
        };
        let runtime = match body.kind {
            NonlinearKind::DobStates => Runtime::StateDob(
                Box::new(
                    StateDob::new(model.clone(), r, values.real(vr::TAU))
                        .map_err(|e| e.to_string())?,
                ),
                false,
            ),
            NonlinearKind::ChenDob => Runtime::Chen(
                ChenObserver::new(
                    model.clone(),
                    body.omega.unwrap_or(1.0),
                    body.lyapunov.unwrap_or([[1.0, 0.0], [0.0, 1.0]]),
                    &body.operating_point(),
                )
                .map_err(|e| e.to_string())?,
            ),
            NonlinearKind::DobObserver => Runtime::Observer(Box::new(
                ObserverDob::new(
                    model.clone(),
                    r[0],
                    values.real(vr::TAU),
                    &initial(vr::INITIAL),
                    tol,
                )
                .map_err(|e| e.to_string())?,
            )),
            NonlinearKind::Maadc => {
                let clock =
                    SampleClock::for_period(values.real(vr::SAMPLE_PERIOD), setup.start, 4)?;
                let (limits, range) = maadc_limits(values, clock.is_some(), r[0])?;
                let design = NonlinearMaadcDesign {
                    relative_degree: r[0],
                    lambda: values.real(vr::LAMBDA),
                    tau: values.real(vr::TAU),
                    dob: values.boolean(vr::DOB_ENABLED),
                    limits: range,
                    anti_windup: values.boolean(vr::ANTI_WINDUP),
                };
                let mut controller =
                    NonlinearMaadc::new(model.clone(), design, &initial(vr::INITIAL), tol)
                        .map_err(|e| e.to_string())?;
                if values.boolean(vr::STEADY_START) {
                    let (u, y) = (values.real(vr::U_START), values.real(vr::Y_START));
                    if !(u.is_finite() && y.is_finite() && controller.settle(u, y)) {
                        return Err(format!(
                            "steady_start: no steady state of the model at u_start = {u}, y_start = {y} (Newton's method on the model's equilibrium did not converge)"
                        ));
                    }
                }
                Runtime::Maadc(Box::new(MaadcRuntime {
                    controller,
                    limits,
                    limiter: Limiter::default(),
                    modes: modes(),
                    clock,
                }))
            }
        };
        Ok(Self {
            state: Persisted {
                runtime,
                outside: false,
            },
            inputs: model.inputs().len(),
            outputs: model.outputs().len(),
            states: model.states().len(),
            region: body.region(),
            names: model.states(),
            budget: Budget::new(rtol),
        })
    }

    fn calculate_outputs(&mut self, t: f64, values: &mut Values) {
        let (y, x, u) = self.observer_signals(values);
        match &mut self.state.runtime {
            Runtime::StateDob(dob, started) => {
                // Before the first step the filters are taken at rest on the signals present
                // now, whatever the master set during initialization.
                let estimate = if *started {
                    dob.estimate(t, &y, &x, &u)
                } else {
                    let mut d = (**dob).clone();
                    d.initialize(&y, &x, &u);
                    d.estimate(t, &y, &x, &u)
                }
                .unwrap_or_else(|| Small::from_elem(f64::NAN, self.inputs));
                for (j, d) in estimate.iter().enumerate() {
                    values.set_real(vr::ESTIMATE + j as u32, *d);
                }
            }
            Runtime::Chen(c) => values.set_real(vr::ESTIMATE, c.estimate(&x)),
            Runtime::Observer(o) => {
                values.set_integer(vr::INTERNAL_STEPS, count(o.internal_steps()));
                values.set_real(vr::ESTIMATE, o.estimate(y[0], u[0]));
                for (k, z) in o.state_estimate().iter().enumerate() {
                    values.set_real(vr::STATE + k as u32, *z);
                }
            }
            Runtime::Maadc(m) => {
                values.set_integer(
                    vr::INTERNAL_STEPS,
                    count(m.controller.stats().internal_steps),
                );
                let [u, d_hat, u_c, y_model] = m.outputs(t, values);
                values.set_real(vr::INPUT, u);
                values.set_real(vr::ESTIMATE, d_hat);
                values.set_real(vr::U_C, u_c);
                values.set_real(vr::Y_MODEL, y_model);
            }
        }
    }

    fn calculate_output_rates(&mut self, t: f64, values: &mut Values) {
        let (y, x, u) = self.signals(values);
        let (dy, dx, du) = self.slopes(values);
        match &mut self.state.runtime {
            Runtime::StateDob(dob, started) => {
                // Before the first step, from a copy started as the first step starts; after
                // it the estimator itself answers (its filters only cache what they compute).
                let mut fresh;
                let d = if *started {
                    &mut **dob
                } else {
                    fresh = (**dob).clone();
                    fresh.initialize(&y, &x, &u);
                    &mut fresh
                };
                let rates = d.estimate_rate(t, &y, &x, &u, &dy, &dx, &du);
                for (j, r) in rates.iter().enumerate() {
                    values.set_rate(vr::ESTIMATE + j as u32, *r);
                }
            }
            Runtime::Chen(c) => values.set_rate(vr::ESTIMATE, c.estimate_rate(&x, &dx, u[0])),
            Runtime::Observer(o) => {
                values.set_rate(vr::ESTIMATE, o.estimate_rate(y[0], u[0], dy[0], du[0]))
            }
            Runtime::Maadc(m) if m.clock.is_some() => {
                for v in [vr::INPUT, vr::ESTIMATE, vr::U_C, vr::Y_MODEL] {
                    values.set_rate(v, 0.0);
                }
            }
            Runtime::Maadc(m) => {
                let o = m.controller.rates(
                    values.real(vr::SETPOINT),
                    values.real(vr::OUTPUT),
                    values.slope(vr::SETPOINT),
                    values.slope(vr::OUTPUT),
                );
                let u_rate = if m.modes.manual(values) {
                    let (wanted, slope) = m.modes.manual_input(values);
                    if values.real(vr::INPUT) == wanted {
                        slope
                    } else {
                        0.0
                    }
                } else {
                    o.u
                };
                values.set_rate(vr::INPUT, u_rate);
                values.set_rate(vr::ESTIMATE, o.d_hat);
                values.set_rate(vr::U_C, o.u_c);
                values.set_rate(vr::Y_MODEL, o.y_model);
            }
        }
    }

    fn do_step(&mut self, t: f64, h: f64, values: &Values) -> Result<Step, String> {
        let scale = self.time_scale();
        let sampled = matches!(&self.state.runtime, Runtime::Maadc(m) if m.clock.is_some());
        let allowed = if scale.is_finite() && !sampled {
            match self.budget.steps(h, scale) {
                Some(b) => b,
                None => {
                    return Ok(Step::Discard(format!(
                        "a step of {h} s is more than {MAX_BUDGET} internal steps at the model's fastest time scale {scale} s and rtol = {}; use a smaller communication step",
                        self.budget.rtol()
                    )))
                }
            }
        } else {
            0
        };
        let (y, x, u) = self.observer_signals(values);
        let (dy, dx, du) = if self.is_maadc() {
            Default::default()
        } else {
            self.slopes(values)
        };
        let watched: Small = match &mut self.state.runtime {
            Runtime::StateDob(dob, started) => {
                if dob.estimate(t, &y, &x, &u).is_none() {
                    return Err(format!(
                        "the characteristic matrix is singular at the measured state x = {x:?}"
                    ));
                }
                if !*started {
                    dob.initialize(&y, &x, &u);
                    *started = true;
                }
                dob.advance(t, h, &y, &x, &u, &dy, &dx, &du);
                x.clone()
            }
            Runtime::Chen(c) => {
                // With ramped inputs the observer's matrices are taken at the step's midpoint
                // (the exponential midpoint rule, second order); held inputs are unchanged.
                let mid: Small = x
                    .iter()
                    .enumerate()
                    .map(|(k, v)| v + 0.5 * h * dx.get(k).copied().unwrap_or(0.0))
                    .collect();
                c.step(h, &mid, u[0] + 0.5 * h * du.first().copied().unwrap_or(0.0));
                x.clone()
            }
            Runtime::Observer(o) => {
                if let Err(e) = o.advance(h, y[0], u[0], dy[0], du[0], allowed) {
                    return integration(e, t, h);
                }
                Small::from_slice(o.state_estimate())
            }
            Runtime::Maadc(m) => {
                let result = match &m.clock {
                    Some(clock) => {
                        clock.check_step(t + h)?;
                        let period = clock.period();
                        let Some(allowed) = self.budget.steps(period, scale) else {
                            return Ok(Step::Discard(format!(
                                "a sample period of {period} s is more than {MAX_BUDGET} internal steps at the model's fastest time scale {scale} s and rtol = {}; use a shorter sample period",
                                self.budget.rtol()
                            )));
                        };
                        // A step over several samples is taken on a copy, so that a failure
                        // leaves the FMU unchanged.
                        if clock.count_before(t + h) > 1.0 {
                            let mut copy = m.clone();
                            copy.step_sampled(t, h, values, allowed)
                                .map(|()| **m = *copy)
                        } else {
                            m.step_sampled(t, h, values, allowed)
                        }
                    }
                    None => m.step(t, h, values, allowed),
                };
                if let Err(e) = result {
                    return integration(e, t, h);
                }
                Small::from_slice(m.controller.model_state())
            }
        };
        // The message is formatted only when the state leaves the region, not every step
        // it stays outside.
        let outside = self.state.outside;
        match (outside, self.is_outside(&watched)) {
            (false, true) => {
                self.state.outside = true;
                let why = self.outside(&watched).unwrap_or_default();
                Ok(Step::Warning(format!("at t = {}: {why}", t + h)))
            }
            (_, outside_now) => {
                self.state.outside = outside_now;
                Ok(Step::Complete)
            }
        }
    }

    fn tune(&mut self, _: &NonlinearControllerSpec, values: &Values) -> Result<(), String> {
        if let Runtime::Maadc(m) = &mut self.state.runtime {
            let r = m.controller.design().relative_degree;
            let (limits, range) = maadc_limits(values, m.clock.is_some(), r)?;
            m.controller
                .set_limits(range, values.boolean(vr::ANTI_WINDUP))
                .map_err(|e| format!("actuator limits: {e}"))?;
            m.limits = limits;
            let on = values.boolean(vr::DOB_ENABLED);
            if on != m.controller.design().dob {
                m.controller.set_dob(on);
                m.modes.structure_changed();
            }
        }
        Ok(())
    }

    quell_fmu::persist_via!(state);
}

impl NonlinearSpecController {
    /// The controller or observer as a continuous-time block from its current state, with
    /// the value references of its ports.
    pub fn ode_block(&self) -> Result<quell_control::ode_loop::Labeled, String> {
        use quell_control::ode_loop::Labeled;
        match &self.state.runtime {
            Runtime::Maadc(m) if m.clock.is_some() => Err("the controller is sampled (sample_period > 0); the continuous-time reference covers continuous controllers only".into()),
            Runtime::Maadc(m) => Ok(Labeled {
                block: Box::new(m.controller.clone()),
                inputs: vec![vr::SETPOINT, vr::OUTPUT],
                outputs: vec![vr::INPUT, vr::ESTIMATE, vr::U_C, vr::Y_MODEL],
            }),
            Runtime::Observer(o) => Ok(Labeled {
                block: Box::new((**o).clone()),
                inputs: vec![vr::OUTPUT, vr::INPUT],
                outputs: std::iter::once(vr::ESTIMATE)
                    .chain((0..self.states as u32).map(|k| vr::STATE + k))
                    .collect(),
            }),
            Runtime::Chen(c) => Ok(Labeled {
                // The measured output is an input of the FMU that the observer does not use.
                block: Box::new(quell_control::ode_loop::WithUnused {
                    inner: Box::new(c.clone()),
                    extra: self.outputs,
                }),
                inputs: (0..self.states as u32)
                    .map(|k| vr::STATE + k)
                    .chain(std::iter::once(vr::INPUT))
                    .chain((0..self.outputs as u32).map(|k| vr::OUTPUT + k))
                    .collect(),
                outputs: vec![vr::ESTIMATE],
            }),
            Runtime::StateDob(dob, _) => Ok(Labeled {
                block: Box::new(dob.block(self.states)),
                inputs: (0..self.outputs as u32)
                    .map(|k| vr::OUTPUT + k)
                    .chain((0..self.states as u32).map(|k| vr::STATE + k))
                    .chain((0..self.inputs as u32).map(|k| vr::INPUT + k))
                    .collect(),
                outputs: (0..self.inputs as u32).map(|k| vr::ESTIMATE + k).collect(),
            }),
        }
    }
}
