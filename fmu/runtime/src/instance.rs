//! One FMU instance: the FMI 2.0 Co-Simulation state machine, argument checks and logging,
//! in safe Rust. The C boundary ([`crate::ffi`]) only converts pointers and calls these
//! methods; every method returns the status to hand back and logs why when it is not OK.
//!
//! Error policy: a call rejected for its arguments or for the state it came in (unknown
//! value reference, NaN input, a forbidden set, a step that does not start at the current
//! time) returns `fmi2Error` and changes nothing, so the caller loses nothing and may correct
//! the call. A failure of the model itself (a numerical failure in a step) moves the instance
//! to the Error state, from which only getters, `fmi2SetFMUstate`, `fmi2Reset` and
//! `fmi2FreeInstance` lead on. A step the model cannot complete with the step size given
//! (its effort budget ran out) returns `fmi2Discard` with the model unchanged, and a model
//! that ends the simulation itself returns `fmi2Discard` with `fmi2Terminated` = true; both
//! leave the instance in the step-failed state. A panic moves it to Fatal (see
//! [`crate::ffi`]).
//!
//! Speed: the get, set and step paths allocate nothing and format no text unless a call is
//! rejected or debug logging is on; outputs are computed once per change of the inputs they
//! depend on.

use crate::describe::LOG_CATEGORIES;
use crate::model::{Kind, Model, Setup, Step, Variable};
use crate::state::{Bytes, Writer};
use crate::status::Status;
use crate::values::{Access, Derivative, Layout, Phase, Values};
use quell_modeldescription::{Causality, Variability};
use std::collections::HashMap;

/// The FMI 2.0 Co-Simulation states that a synchronous FMU can be in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    /// After fmi2Instantiate or fmi2Reset.
    Instantiated,
    /// After fmi2EnterInitializationMode.
    InitializationMode,
    /// After fmi2ExitInitializationMode: stepping (slaveInitialized, stepComplete).
    StepComplete,
    /// fmi2DoStep returned fmi2Discard.
    StepFailed,
    /// After fmi2Terminate.
    Terminated,
    /// A model computation failed.
    Error,
    /// A panic happened; nothing but fmi2FreeInstance is possible.
    Fatal,
}

use State::*;

impl State {
    fn code(self) -> u8 {
        match self {
            Instantiated => 0,
            InitializationMode => 1,
            StepComplete => 2,
            StepFailed => 3,
            Terminated => 4,
            Error => 5,
            Fatal => 6,
        }
    }

    fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            0 => Instantiated,
            1 => InitializationMode,
            2 => StepComplete,
            3 => StepFailed,
            4 => Terminated,
            5 => Error,
            _ => return None,
        })
    }

    /// The state's name in messages.
    pub fn name(self) -> &'static str {
        match self {
            Instantiated => "Instantiated",
            InitializationMode => "InitializationMode",
            StepComplete => "StepComplete",
            StepFailed => "StepFailed",
            Terminated => "Terminated",
            Error => "Error",
            Fatal => "Fatal",
        }
    }
}

const LIVE: &[State] = &[
    Instantiated,
    InitializationMode,
    StepComplete,
    StepFailed,
    Terminated,
    Error,
];
const READABLE: &[State] = &[
    InitializationMode,
    StepComplete,
    StepFailed,
    Terminated,
    Error,
];
const WRITABLE: &[State] = &[Instantiated, InitializationMode, StepComplete];
const STATUS: &[State] = &[StepComplete, StepFailed, Terminated, Error];

/// A logger for the instance: (status, category, message).
pub type Logger = Box<dyn Fn(Status, &str, &str) + Send>;

/// Everything `fmi2GetFMUstate` saves and `fmi2SetFMUstate` restores.
#[derive(Debug, Clone)]
pub struct Snapshot<M: Model> {
    state: State,
    values: Values,
    model: Option<M>,
    time: f64,
    setup: Setup,
    outputs_valid: bool,
    rates_valid: bool,
    terminated: bool,
}

/// One FMU instance.
pub struct Instance<M: Model> {
    name: String,
    config: M::Config,
    guid: String,
    resource_location: String,
    logger: Logger,
    debug_logging: bool,
    categories: [bool; LOG_CATEGORIES.len()],
    layout: Layout,
    sim: Snapshot<M>,
    saved: HashMap<usize, Box<Snapshot<M>>>,
    /// Strings returned by the last fmi2GetString; the C boundary hands out pointers to them.
    pub(crate) string_buffer: Vec<std::ffi::CString>,
}

fn category_of(status: Status) -> &'static str {
    match status {
        Status::Warning => "logStatusWarning",
        Status::Discard => "logStatusDiscard",
        Status::Error => "logStatusError",
        Status::Fatal => "logStatusFatal",
        _ => "logCalls",
    }
}

fn range_text(min: Option<f64>, max: Option<f64>) -> String {
    format!(
        "[{}, {}]",
        min.map_or("-inf".into(), |m| m.to_string()),
        max.map_or("inf".into(), |m| m.to_string())
    )
}

impl<M: Model> Instance<M> {
    /// Creates an instance after loading the model's configuration from the resources and
    /// checking the GUID; `Err` carries the message to log.
    pub fn new(
        name: &str,
        guid: &str,
        resource_location: &str,
        logger: Logger,
        logging_on: bool,
    ) -> Result<Self, String> {
        let config = load_config::<M>(resource_location)?;
        crate::model::check_variable_names::<M>(&config)
            .map_err(|e| format!("fmi2Instantiate: {e}"))?;
        let expected = crate::describe::guid::<M>(&config);
        if guid != expected {
            return Err(format!(
                "fmi2Instantiate: fmuGUID \"{guid}\" does not match this binary's GUID \"{expected}\" \
                 (modelDescription.xml and binary come from different builds)"
            ));
        }
        let layout =
            Layout::new(M::variables(&config)).map_err(|e| format!("fmi2Instantiate: {e}"))?;
        let values = layout.start_values();
        Ok(Self {
            name: name.to_string(),
            config,
            guid: expected,
            resource_location: resource_location.to_string(),
            logger,
            debug_logging: logging_on,
            categories: [true; LOG_CATEGORIES.len()],
            layout,
            sim: Snapshot {
                state: Instantiated,
                values,
                model: None,
                time: 0.0,
                setup: Setup::default(),
                outputs_valid: false,
                rates_valid: false,
                terminated: false,
            },
            saved: HashMap::new(),
            string_buffer: Vec::new(),
        })
    }

    /// The instance name given to fmi2Instantiate.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The model, once built (after fmi2ExitInitializationMode): for in-process use of the
    /// same design, e.g. a continuous-time reference.
    pub fn model(&self) -> Option<&M> {
        self.sim.model.as_ref()
    }

    /// The resource location URI given to fmi2Instantiate.
    pub fn resource_location(&self) -> &str {
        &self.resource_location
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.sim.state
    }

    /// Logs `message` with `status`. Warnings, discards, errors and fatal errors are always
    /// passed to the logger (an FMU that fails silently helps nobody) unless their category
    /// was switched off explicitly; `logCalls` messages only with debug logging on.
    pub fn log(&self, status: Status, message: &str) {
        let category = category_of(status);
        let index = LOG_CATEGORIES
            .iter()
            .position(|(c, _)| *c == category)
            .unwrap_or(0);
        let enabled = if status == Status::Ok {
            self.debug_logging && self.categories[index]
        } else {
            self.categories[index]
        };
        if enabled {
            (self.logger)(status, category, message);
        }
    }

    fn fail(&self, status: Status, message: String) -> Status {
        self.log(status, &message);
        status
    }

    fn tracing(&self) -> bool {
        self.debug_logging && self.categories[LOG_CATEGORIES.len() - 1]
    }

    fn trace(&self, message: impl FnOnce() -> String) {
        if self.tracing() {
            self.log(Status::Ok, &message());
        }
    }

    #[inline]
    fn expect_state(&self, func: &str, allowed: &[State]) -> Result<(), Status> {
        if allowed.contains(&self.sim.state) {
            return Ok(());
        }
        self.wrong_state(func, allowed)
    }

    #[cold]
    #[inline(never)]
    fn wrong_state(&self, func: &str, allowed: &[State]) -> Result<(), Status> {
        let names: Vec<&str> = allowed.iter().map(|s| s.name()).collect();
        Err(self.fail(
            Status::Error,
            format!(
                "{func}: not allowed in state {}; allowed in {}",
                self.sim.state.name(),
                names.join(", ")
            ),
        ))
    }

    /// Marks the instance Fatal after a panic and logs `message`.
    pub fn set_fatal(&mut self, message: &str) {
        self.sim.state = Fatal;
        (self.logger)(Status::Fatal, "logStatusFatal", message);
    }

    /// fmi2SetDebugLogging.
    pub fn set_debug_logging(&mut self, on: bool, categories: &[String]) -> Status {
        if let Err(s) = self.expect_state("fmi2SetDebugLogging", LIVE) {
            return s;
        }
        let mut indices = Vec::new();
        for c in categories {
            match LOG_CATEGORIES.iter().position(|(name, _)| name == c) {
                Some(i) => indices.push(i),
                None => {
                    let known: Vec<&str> = LOG_CATEGORIES.iter().map(|c| c.0).collect();
                    return self.fail(
                        Status::Error,
                        format!(
                            "fmi2SetDebugLogging: unknown category \"{c}\"; known categories: {}",
                            known.join(", ")
                        ),
                    );
                }
            }
        }
        if indices.is_empty() {
            self.debug_logging = on;
            self.categories = [true; LOG_CATEGORIES.len()];
        } else {
            if on {
                self.debug_logging = true;
            }
            for i in indices {
                self.categories[i] = on;
            }
        }
        Status::Ok
    }

    /// fmi2SetupExperiment.
    pub fn setup_experiment(
        &mut self,
        tolerance: Option<f64>,
        start: f64,
        stop: Option<f64>,
    ) -> Status {
        const FUNC: &str = "fmi2SetupExperiment";
        if let Err(s) = self.expect_state(FUNC, &[Instantiated]) {
            return s;
        }
        if !start.is_finite() {
            return self.fail(
                Status::Error,
                format!("{FUNC}: startTime = {start}; expected a finite time"),
            );
        }
        if let Some(stop) = stop {
            if !(stop.is_finite() && stop >= start) {
                return self.fail(
                    Status::Error,
                    format!(
                        "{FUNC}: stopTime = {stop}; expected a finite time ≥ startTime = {start}"
                    ),
                );
            }
        }
        if let Some(tol) = tolerance {
            if !(tol.is_finite() && tol > 0.0 && tol < 1.0) {
                return self.fail(
                    Status::Error,
                    format!("{FUNC}: tolerance = {tol}; expected a relative tolerance in (0, 1)"),
                );
            }
        }
        self.trace(|| {
            format!("{FUNC}(tolerance={tolerance:?}, startTime={start}, stopTime={stop:?})")
        });
        self.sim.setup = Setup {
            start,
            stop,
            tolerance,
        };
        self.sim.time = start;
        Status::Ok
    }

    /// fmi2EnterInitializationMode.
    pub fn enter_initialization_mode(&mut self) -> Status {
        if let Err(s) = self.expect_state("fmi2EnterInitializationMode", &[Instantiated]) {
            return s;
        }
        self.trace(|| "fmi2EnterInitializationMode".into());
        self.sim.state = InitializationMode;
        self.invalidate();
        Status::Ok
    }

    /// fmi2ExitInitializationMode: builds the model from the parameters. A parameter the
    /// model rejects returns fmi2Error and stays in initialization mode, so it can be fixed.
    pub fn exit_initialization_mode(&mut self) -> Status {
        if let Err(s) = self.expect_state("fmi2ExitInitializationMode", &[InitializationMode]) {
            return s;
        }
        match M::new(&self.config, &self.sim.values, &self.sim.setup) {
            Ok(model) => {
                self.sim.model = Some(model);
                self.sim.state = StepComplete;
                self.invalidate();
                self.trace(|| "fmi2ExitInitializationMode".into());
                Status::Ok
            }
            Err(e) => self.fail(
                Status::Error,
                format!(
                    "fmi2ExitInitializationMode: {e}; the instance stays in initialization mode"
                ),
            ),
        }
    }

    /// fmi2Terminate.
    pub fn terminate(&mut self) -> Status {
        if let Err(s) = self.expect_state("fmi2Terminate", &[StepComplete, StepFailed]) {
            return s;
        }
        self.trace(|| "fmi2Terminate".into());
        if let Err(s) = self.refresh_outputs("fmi2Terminate") {
            return s;
        }
        self.sim.state = Terminated;
        Status::Ok
    }

    /// fmi2Reset: back to the state after fmi2Instantiate, start values restored.
    pub fn reset(&mut self) -> Status {
        if let Err(s) = self.expect_state("fmi2Reset", LIVE) {
            return s;
        }
        self.trace(|| "fmi2Reset".into());
        self.sim = Snapshot {
            state: Instantiated,
            values: self.layout.start_values(),
            model: None,
            time: 0.0,
            setup: Setup::default(),
            outputs_valid: false,
            rates_valid: false,
            terminated: false,
        };
        Status::Ok
    }

    fn invalidate(&mut self) {
        self.sim.outputs_valid = false;
        self.sim.rates_valid = false;
    }

    /// Computes the outputs if the inputs changed since they were last computed. Before the
    /// model exists (initialization mode), a provisional model built from the current values
    /// computes them. A non-finite Real output is a numerical failure: Error state.
    fn refresh_outputs(&mut self, func: &str) -> Result<(), Status> {
        if self.sim.outputs_valid {
            return Ok(());
        }
        let t = self.sim.time;
        match &mut self.sim.model {
            Some(model) => model.calculate_outputs(t, &mut self.sim.values),
            None => {
                if let Ok(mut model) = M::new(&self.config, &self.sim.values, &self.sim.setup) {
                    model.calculate_outputs(t, &mut self.sim.values);
                }
            }
        }
        self.sim.outputs_valid = true;
        if self.sim.model.is_none() {
            return Ok(());
        }
        for &slot in self.layout.real_outputs() {
            let x = self.sim.values.reals[slot];
            if x.is_finite() {
                continue;
            }
            let v = &self.layout.variables[self.layout.index().declaration(Access::Real, slot)];
            {
                self.sim.state = Error;
                return Err(self.fail(
                    Status::Error,
                    format!(
                        "{func}: output \"{}\" is {x} at t = {}: numerical failure (the inputs or the state left the model's domain)",
                        v.name, self.sim.time
                    ),
                ));
            }
        }
        Ok(())
    }

    fn refresh_rates(&mut self, func: &str) -> Result<(), Status> {
        self.refresh_outputs(func)?;
        if self.sim.rates_valid {
            return Ok(());
        }
        let t = self.sim.time;
        if let Some(model) = &mut self.sim.model {
            model.calculate_output_rates(t, &mut self.sim.values);
        }
        self.sim.rates_valid = true;
        Ok(())
    }

    /// Checks that every vr names a variable of `access`; returns the first unknown one's
    /// error.
    #[inline]
    fn check_vrs(&self, func: &str, access: Access, vrs: &[u32]) -> Result<(), Status> {
        let index = self.layout.index();
        if vrs.iter().all(|vr| index.slot(access, *vr).is_some()) {
            return Ok(());
        }
        self.unknown_vr(func, access, vrs)
    }

    #[cold]
    #[inline(never)]
    fn unknown_vr(&self, func: &str, access: Access, vrs: &[u32]) -> Result<(), Status> {
        match vrs
            .iter()
            .find(|vr| self.layout.find(access, **vr).is_none())
        {
            None => Ok(()),
            Some(vr) => Err(self.fail(
                Status::Error,
                format!(
                    "{func}: unknown value reference {vr}; this FMU has no {} variable with it",
                    access.name()
                ),
            )),
        }
    }

    fn begin_get(&mut self, func: &str, access: Access, vrs: &[u32]) -> Result<(), Status> {
        self.expect_state(func, READABLE)?;
        self.check_vrs(func, access, vrs)?;
        if self.sim.state != Error {
            self.refresh_outputs(func)?;
        }
        Ok(())
    }

    #[inline]
    fn slot(&self, access: Access, vr: u32) -> usize {
        self.layout.index().slot(access, vr).expect("checked")
    }

    /// fmi2GetReal.
    pub fn get_real(&mut self, vrs: &[u32], out: &mut [f64]) -> Status {
        if let Err(s) = self.begin_get("fmi2GetReal", Access::Real, vrs) {
            return s;
        }
        for (o, vr) in out.iter_mut().zip(vrs) {
            *o = self.sim.values.reals[self.slot(Access::Real, *vr)];
        }
        Status::Ok
    }

    /// fmi2GetInteger.
    pub fn get_integer(&mut self, vrs: &[u32], out: &mut [i32]) -> Status {
        if let Err(s) = self.begin_get("fmi2GetInteger", Access::Integer, vrs) {
            return s;
        }
        for (o, vr) in out.iter_mut().zip(vrs) {
            *o = self.sim.values.integers[self.slot(Access::Integer, *vr)];
        }
        Status::Ok
    }

    /// fmi2GetBoolean; `out` receives fmi2True (1) or fmi2False (0).
    pub fn get_boolean(&mut self, vrs: &[u32], out: &mut [i32]) -> Status {
        if let Err(s) = self.begin_get("fmi2GetBoolean", Access::Boolean, vrs) {
            return s;
        }
        for (o, vr) in out.iter_mut().zip(vrs) {
            *o = self.sim.values.booleans[self.slot(Access::Boolean, *vr)] as i32;
        }
        Status::Ok
    }

    /// fmi2GetString: the values are left in `string_buffer`.
    pub fn get_string(&mut self, vrs: &[u32]) -> Status {
        if let Err(s) = self.begin_get("fmi2GetString", Access::String, vrs) {
            return s;
        }
        self.string_buffer = vrs
            .iter()
            .map(|vr| {
                let s = self.sim.values.strings[self.slot(Access::String, *vr)].replace('\0', "");
                std::ffi::CString::new(s).unwrap_or_default()
            })
            .collect();
        Status::Ok
    }

    fn phase(&self) -> Phase {
        match self.sim.state {
            Instantiated => Phase::Instantiated,
            InitializationMode => Phase::Initialization,
            _ => Phase::Stepping,
        }
    }

    /// Checks a set call completely before anything is changed: state, every value
    /// reference, the phase rule of every variable and every value (`check_value(variable,
    /// k)` for the k-th value).
    fn check_set(
        &self,
        func: &str,
        access: Access,
        vrs: &[u32],
        check_value: impl Fn(&Variable, usize) -> Option<String>,
    ) -> Result<bool, Status> {
        self.expect_state(func, WRITABLE)?;
        self.check_vrs(func, access, vrs)?;
        let phase = self.phase();
        let mut tunes = false;
        for (k, vr) in vrs.iter().enumerate() {
            let (index, _) = self.layout.find(access, *vr).expect("checked");
            let v = &self.layout.variables[index];
            if let Some(why) = self.layout.forbidden(index, phase) {
                return Err(self.fail(
                    Status::Error,
                    format!(
                        "{func}: cannot set \"{}\" (vr {}) in state {}: {why}",
                        v.name,
                        v.vr,
                        self.sim.state.name()
                    ),
                ));
            }
            if let Some(why) = check_value(v, k) {
                return Err(self.fail(
                    Status::Error,
                    format!(
                        "{func}: \"{}\" (vr {}): {why}; nothing was set",
                        v.name, v.vr
                    ),
                ));
            }
            tunes |= self.sim.state == StepComplete && v.causality == Causality::Parameter;
        }
        Ok(tunes)
    }

    /// After the values are in: invalidates what depends on them, and lets a running model
    /// accept retuned parameters (or restores `previous`).
    fn after_set(&mut self, func: &str, invalidates: bool, previous: Option<Values>) -> Status {
        if invalidates {
            self.invalidate();
        }
        self.sim.rates_valid = false;
        if let Some(previous) = previous {
            if let Some(model) = &mut self.sim.model {
                if let Err(e) = model.tune(&self.config, &self.sim.values) {
                    self.sim.values = previous;
                    return self.fail(
                        Status::Error,
                        format!("{func}: the model rejects the new parameter values: {e}; nothing was set"),
                    );
                }
            }
        }
        Status::Ok
    }

    /// fmi2SetReal: rejects NaN, ±Inf and values outside [min, max]; `value(k)` is the k-th
    /// value.
    pub fn set_real(&mut self, vrs: &[u32], value: impl Fn(usize) -> f64) -> Status {
        const FUNC: &str = "fmi2SetReal";
        // Inputs set while stepping to finite values in range pass every check below.
        let index = self.layout.index();
        let plain_inputs = self.sim.state == StepComplete
            && !self.tracing()
            && vrs.iter().enumerate().all(|(k, vr)| {
                index
                    .slot(Access::Real, *vr)
                    .is_some_and(|slot| self.layout.stepping_input_accepts(slot, value(k)))
            });
        if plain_inputs {
            // Nothing to check, log or tune: the values go in and the outputs they feed
            // through to are due again.
            if self.store_reals(vrs, &value) {
                self.invalidate();
            }
            self.sim.rates_valid = false;
            return Status::Ok;
        }
        let check = |v: &Variable, k: usize| {
            let x = value(k);
            if !x.is_finite() {
                return Some(format!("value {x} is not a finite number"));
            }
            let Kind::Real { min, max, .. } = v.kind else {
                return None;
            };
            (min.is_some_and(|lo| x < lo) || max.is_some_and(|hi| x > hi))
                .then(|| format!("value {x} is outside {}", range_text(min, max)))
        };
        let tunes = match self.check_set(FUNC, Access::Real, vrs, check) {
            Ok(t) => t,
            Err(s) => return s,
        };
        let previous = tunes.then(|| self.sim.values.clone());
        let invalidates = self.store_reals(vrs, &value);
        if self.tracing() {
            let shown: Vec<f64> = (0..vrs.len()).map(&value).collect();
            self.trace(|| format!("{FUNC}(vr={vrs:?}, value={shown:?})"));
        }
        self.after_set(FUNC, invalidates || tunes, previous)
    }

    /// Stores the Reals of checked `vrs`; returns whether one that changed feeds through to
    /// an output.
    #[inline]
    fn store_reals(&mut self, vrs: &[u32], value: &impl Fn(usize) -> f64) -> bool {
        let mut invalidates = false;
        for (k, vr) in vrs.iter().enumerate() {
            let slot = self.slot(Access::Real, *vr);
            let x = value(k);
            if self.sim.values.reals[slot].to_bits() != x.to_bits() {
                invalidates |= self.layout.real_feeds_through(slot);
                self.sim.values.reals[slot] = x;
            }
        }
        invalidates
    }

    /// fmi2SetInteger: rejects values outside [min, max].
    pub fn set_integer(&mut self, vrs: &[u32], value: impl Fn(usize) -> i32) -> Status {
        const FUNC: &str = "fmi2SetInteger";
        let check = |v: &Variable, k: usize| {
            let x = value(k);
            let Kind::Integer { min, max, .. } = v.kind else {
                return None;
            };
            (min.is_some_and(|lo| x < lo) || max.is_some_and(|hi| x > hi)).then(|| {
                format!(
                    "value {x} is outside {}",
                    range_text(min.map(f64::from), max.map(f64::from))
                )
            })
        };
        let tunes = match self.check_set(FUNC, Access::Integer, vrs, check) {
            Ok(t) => t,
            Err(s) => return s,
        };
        let previous = tunes.then(|| self.sim.values.clone());
        for (k, vr) in vrs.iter().enumerate() {
            let slot = self.slot(Access::Integer, *vr);
            self.sim.values.integers[slot] = value(k);
        }
        self.trace(|| format!("{FUNC}(vr={vrs:?})"));
        self.after_set(FUNC, true, previous)
    }

    /// fmi2SetBoolean.
    pub fn set_boolean(&mut self, vrs: &[u32], value: impl Fn(usize) -> bool) -> Status {
        const FUNC: &str = "fmi2SetBoolean";
        let tunes = match self.check_set(FUNC, Access::Boolean, vrs, |_, _| None) {
            Ok(t) => t,
            Err(s) => return s,
        };
        let previous = tunes.then(|| self.sim.values.clone());
        for (k, vr) in vrs.iter().enumerate() {
            let slot = self.slot(Access::Boolean, *vr);
            self.sim.values.booleans[slot] = value(k);
        }
        self.trace(|| format!("{FUNC}(vr={vrs:?})"));
        self.after_set(FUNC, true, previous)
    }

    /// fmi2SetString.
    pub fn set_string(&mut self, vrs: &[u32], values: &[String]) -> Status {
        const FUNC: &str = "fmi2SetString";
        let tunes = match self.check_set(FUNC, Access::String, vrs, |_, _| None) {
            Ok(t) => t,
            Err(s) => return s,
        };
        let previous = tunes.then(|| self.sim.values.clone());
        for (vr, x) in vrs.iter().zip(values) {
            let slot = self.slot(Access::String, *vr);
            self.sim.values.strings[slot].clone_from(x);
        }
        self.trace(|| format!("{FUNC}(vr={vrs:?}, value={values:?})"));
        self.after_set(FUNC, true, previous)
    }

    /// fmi2SetRealInputDerivatives: first derivatives (order 1) of continuous Real inputs,
    /// valid for the next step only: over it the input ramps from its value at its slope, and
    /// at its end the input holds the ramp's end value (a step without slopes holds the
    /// inputs, and a slope set again replaces the old one).
    pub fn set_real_input_derivatives(
        &mut self,
        vrs: &[u32],
        orders: &[i32],
        values: &[f64],
    ) -> Status {
        const FUNC: &str = "fmi2SetRealInputDerivatives";
        // Finite first derivatives of continuous inputs pass every check below.
        let index = self.layout.index();
        let plain = WRITABLE.contains(&self.sim.state)
            && vrs.iter().zip(orders).zip(values).all(|((vr, order), x)| {
                *order == 1
                    && x.is_finite()
                    && index
                        .slot(Access::Real, *vr)
                        .is_some_and(|slot| self.layout.derivative(slot) == Derivative::Input)
            });
        if !plain {
            if let Err(s) = self.check_input_derivatives(vrs, orders, values) {
                return s;
            }
        }
        for (vr, x) in vrs.iter().zip(values) {
            let slot = self.slot(Access::Real, *vr);
            self.sim.values.slopes[slot] = *x;
            self.sim.values.sloped |= *x != 0.0;
        }
        self.sim.values.interpolating = true;
        self.sim.rates_valid = false;
        self.trace(|| format!("{FUNC}(vr={vrs:?}, value={values:?})"));
        Status::Ok
    }

    /// The checks of fmi2SetRealInputDerivatives, each refusal logged with its reason.
    #[cold]
    #[inline(never)]
    fn check_input_derivatives(
        &self,
        vrs: &[u32],
        orders: &[i32],
        values: &[f64],
    ) -> Result<(), Status> {
        const FUNC: &str = "fmi2SetRealInputDerivatives";
        self.expect_state(FUNC, WRITABLE)?;
        self.check_vrs(FUNC, Access::Real, vrs)?;
        for (k, vr) in vrs.iter().enumerate() {
            let (index, _) = self.layout.find(Access::Real, *vr).expect("checked");
            let v = &self.layout.variables[index];
            let why = if v.causality != Causality::Input {
                Some("it is not an input".to_string())
            } else if v.variability != Variability::Continuous {
                Some("it is a discrete input, held between communication points".to_string())
            } else if orders[k] != 1 {
                Some(format!(
                    "order {}; this FMU interpolates inputs linearly (order 1 only)",
                    orders[k]
                ))
            } else if !values[k].is_finite() {
                Some(format!("derivative {} is not a finite number", values[k]))
            } else {
                None
            };
            if let Some(why) = why {
                return Err(self.fail(
                    Status::Error,
                    format!("{FUNC}: \"{}\" (vr {vr}): {why}; nothing was set", v.name),
                ));
            }
        }
        Ok(())
    }

    /// fmi2GetRealOutputDerivatives: first derivatives (order 1) of Real outputs at the
    /// current time, with the inputs' slopes as set.
    pub fn get_real_output_derivatives(
        &mut self,
        vrs: &[u32],
        orders: &[i32],
        out: &mut [f64],
    ) -> Status {
        const FUNC: &str = "fmi2GetRealOutputDerivatives";
        // First derivatives of outputs, while stepping, pass every check below.
        let index = self.layout.index();
        let plain = self.sim.state == StepComplete
            && vrs.iter().zip(orders).all(|(vr, order)| {
                *order == 1
                    && index
                        .slot(Access::Real, *vr)
                        .is_some_and(|slot| self.layout.derivative(slot) == Derivative::Output)
            });
        if !plain {
            if let Err(s) = self.check_output_derivatives(vrs, orders) {
                return s;
            }
        }
        if let Err(s) = self.refresh_rates(FUNC) {
            return s;
        }
        for (o, vr) in out.iter_mut().zip(vrs) {
            *o = self.sim.values.rates[self.slot(Access::Real, *vr)];
        }
        Status::Ok
    }

    /// The checks of fmi2GetRealOutputDerivatives, each refusal logged with its reason.
    #[cold]
    #[inline(never)]
    fn check_output_derivatives(&self, vrs: &[u32], orders: &[i32]) -> Result<(), Status> {
        const FUNC: &str = "fmi2GetRealOutputDerivatives";
        self.expect_state(FUNC, &[StepComplete, StepFailed, Terminated])?;
        self.check_vrs(FUNC, Access::Real, vrs)?;
        for (k, vr) in vrs.iter().enumerate() {
            let (index, _) = self.layout.find(Access::Real, *vr).expect("checked");
            let v = &self.layout.variables[index];
            let why = if v.causality != Causality::Output {
                Some("it is not an output".to_string())
            } else if orders[k] != 1 {
                Some(format!(
                    "order {}; maxOutputDerivativeOrder is 1",
                    orders[k]
                ))
            } else {
                None
            };
            if let Some(why) = why {
                return Err(self.fail(
                    Status::Error,
                    format!("{FUNC}: \"{}\" (vr {vr}): {why}", v.name),
                ));
            }
        }
        Ok(())
    }

    /// fmi2DoStep.
    pub fn do_step(&mut self, t: f64, h: f64) -> Status {
        const FUNC: &str = "fmi2DoStep";
        if let Err(s) = self.expect_state(FUNC, &[StepComplete]) {
            return s;
        }
        if !(h.is_finite() && h > 0.0) {
            return self.fail(
                Status::Error,
                format!("{FUNC}: communicationStepSize = {h}; expected a finite step > 0"),
            );
        }
        let tolerance = 1e-9 * self.sim.time.abs().max(1.0);
        if !t.is_finite() || (t - self.sim.time).abs() > tolerance {
            return self.fail(
                Status::Error,
                format!(
                    "{FUNC}: currentCommunicationPoint = {t}; expected the current time {} \
                     (steps must follow each other; use fmi2SetFMUstate to go back)",
                    self.sim.time
                ),
            );
        }
        if let Some(stop) = self.sim.setup.stop {
            if t + h > stop + tolerance {
                return self.fail(
                    Status::Error,
                    format!("{FUNC}: step to {} goes beyond stopTime = {stop}", t + h),
                );
            }
        }
        self.trace(|| format!("{FUNC}(currentCommunicationPoint={t}, communicationStepSize={h})"));
        if let Err(s) = self.refresh_outputs(FUNC) {
            return s;
        }
        // The model steps from the instant its outputs were computed at: the instance's time,
        // which a master computing its points as t0 + n·h may miss by a few ulp (within the
        // tolerance checked above). The step ends on the master's grid, t + h.
        let from = self.sim.time;
        let Some(model) = &mut self.sim.model else {
            return self.fail(Status::Error, format!("{FUNC}: no model (internal)"));
        };
        match model.do_step(from, h, &self.sim.values) {
            Ok(Step::Complete) => {
                self.sim.time = t + h;
                self.sim.values.end_ramps(h);
                self.invalidate();
                Status::Ok
            }
            Ok(Step::Warning(why)) => {
                self.sim.time = t + h;
                self.sim.values.end_ramps(h);
                self.invalidate();
                self.fail(Status::Warning, format!("{FUNC}: {why}"))
            }
            Ok(Step::Discard(reason)) => {
                self.sim.state = StepFailed;
                self.fail(
                    Status::Discard,
                    format!("{FUNC}: the step from t = {t} with h = {h} was not taken: {reason}; the FMU is unchanged at t = {t} (retry with a smaller step after fmi2SetFMUstate, or stop)"),
                )
            }
            Ok(Step::Terminate { at, reason }) => {
                self.sim.time = at;
                self.sim.state = StepFailed;
                self.sim.terminated = true;
                self.sim.values.end_ramps(at - from);
                self.invalidate();
                self.fail(
                    Status::Discard,
                    format!("{FUNC}: the FMU ends the simulation at t = {at}: {reason} (fmi2Terminated = true)"),
                )
            }
            Err(e) => {
                self.sim.state = Error;
                self.fail(
                    Status::Error,
                    format!("{FUNC}: step from t = {t} failed: {e}"),
                )
            }
        }
    }

    /// fmi2CancelStep: this FMU never runs a step asynchronously.
    pub fn cancel_step(&mut self) -> Status {
        self.fail(
            Status::Error,
            "fmi2CancelStep: no step is in progress; this FMU steps synchronously (canRunAsynchronuously=false)".into(),
        )
    }

    /// Calls the capability flags declare unsupported: fmi2Error with a message.
    pub fn unsupported(&self, func: &str, flag: &str) -> Status {
        self.fail(
            Status::Error,
            format!("{func}: not supported by this FMU ({flag}=false in modelDescription.xml)"),
        )
    }

    /// fmi2GetStatus / Real / Integer / Boolean / String status; `kind` is fmi2StatusKind.
    pub fn status_query(&self, func: &str, kind: i32) -> Result<StatusAnswer, Status> {
        self.expect_state(func, STATUS)?;
        match (func, kind) {
            ("fmi2GetRealStatus", 2) => Ok(StatusAnswer::Real(self.sim.time)),
            ("fmi2GetBooleanStatus", 3) => Ok(StatusAnswer::Boolean(
                self.sim.terminated || self.sim.state == Terminated,
            )),
            ("fmi2GetStatus", 0) => Err(self.fail(
                Status::Discard,
                format!("{func}: fmi2DoStepStatus is only defined after fmi2DoStep returned fmi2Pending, which this FMU never does"),
            )),
            _ => Err(self.fail(
                Status::Discard,
                format!("{func}: status kind {kind} is not provided by this FMU"),
            )),
        }
    }

    /// fmi2GetFMUstate: saves into `existing` (a handle from this instance) or a new handle.
    pub fn get_fmu_state(&mut self, existing: Option<usize>) -> Result<usize, Status> {
        self.expect_state("fmi2GetFMUstate", LIVE)?;
        let snapshot = Box::new(self.sim.clone());
        if let Some(handle) = existing {
            if let Some(slot) = self.saved.get_mut(&handle) {
                *slot = snapshot;
                return Ok(handle);
            }
            return Err(self.fail(
                Status::Error,
                format!("fmi2GetFMUstate: *FMUstate = {handle:#x} is not a state of this instance; pass NULL for a new one"),
            ));
        }
        let handle = &*snapshot as *const Snapshot<M> as usize;
        self.saved.insert(handle, snapshot);
        Ok(handle)
    }

    fn saved_state(&self, func: &str, handle: usize) -> Result<&Snapshot<M>, Status> {
        self.saved.get(&handle).map(|b| &**b).ok_or_else(|| {
            self.fail(
                Status::Error,
                format!(
                    "{func}: FMUstate {handle:#x} was not created by this instance or was freed"
                ),
            )
        })
    }

    /// fmi2SetFMUstate.
    pub fn set_fmu_state(&mut self, handle: usize) -> Status {
        if let Err(s) = self.expect_state("fmi2SetFMUstate", LIVE) {
            return s;
        }
        match self.saved_state("fmi2SetFMUstate", handle) {
            Ok(snapshot) => {
                self.sim = snapshot.clone();
                Status::Ok
            }
            Err(s) => s,
        }
    }

    /// fmi2FreeFMUstate.
    pub fn free_fmu_state(&mut self, handle: usize) -> Status {
        if self.saved.remove(&handle).is_none() {
            return self.fail(
                Status::Error,
                format!("fmi2FreeFMUstate: FMUstate {handle:#x} was not created by this instance or was freed"),
            );
        }
        Status::Ok
    }

    /// fmi2SerializeFMUstate's bytes (also used for fmi2SerializedFMUstateSize).
    pub fn serialize_fmu_state(&self, func: &str, handle: usize) -> Result<Vec<u8>, Status> {
        self.expect_state(func, LIVE)?;
        let s = self.saved_state(func, handle)?;
        let mut w = Writer::default();
        w.bytes(self.guid.as_bytes());
        w.u8(s.state.code());
        w.f64(s.time);
        w.f64(s.setup.start);
        w.option_f64(s.setup.stop);
        w.option_f64(s.setup.tolerance);
        w.u8(s.terminated as u8);
        w.u8(s.values.interpolating as u8);
        w.f64s(&s.values.reals);
        w.f64s(&s.values.slopes);
        w.u64(s.values.integers.len() as u64);
        for x in &s.values.integers {
            w.i32(*x);
        }
        w.u64(s.values.booleans.len() as u64);
        for b in &s.values.booleans {
            w.u8(*b as u8);
        }
        w.u64(s.values.strings.len() as u64);
        for x in &s.values.strings {
            w.bytes(x.as_bytes());
        }
        match &s.model {
            Some(model) => {
                w.u8(1);
                let mut state = Vec::new();
                model.save_state(&mut state);
                w.f64s(&state);
            }
            None => w.u8(0),
        }
        let bytes = w.seal();
        // Never hand out bytes that fmi2DeSerializeFMUstate would refuse.
        if let Err(e) = self.parse_state(&bytes) {
            return Err(self.fail(
                Status::Error,
                format!(
                    "{func}: this state cannot be serialized: {e} (it was saved after a numerical failure; save one from before it)"
                ),
            ));
        }
        Ok(bytes)
    }

    /// Parses and checks a serialized state completely; `Err` names what is wrong.
    fn parse_state(&self, bytes: &[u8]) -> Result<Snapshot<M>, String> {
        let payload = crate::state::open(bytes)?;
        let mut r = Bytes::new(payload);
        let guid = r.bytes("GUID")?;
        if guid != self.guid.as_bytes() {
            return Err(format!(
                "the state belongs to FMU {}, not to this one ({})",
                String::from_utf8_lossy(guid),
                self.guid
            ));
        }
        let code = r.u8("state")?;
        let state = State::from_code(code)
            .ok_or_else(|| format!("state code {code} is not a state a saved FMU can be in"))?;
        let time = r.f64("time")?;
        let start = r.f64("start time")?;
        let stop = r.option_f64("stop time")?;
        let tolerance = r.option_f64("tolerance")?;
        let terminated = match r.u8("terminated flag")? {
            0 => false,
            1 => true,
            other => return Err(format!("terminated flag {other}; expected 0 or 1")),
        };
        let interpolating = match r.u8("interpolating flag")? {
            0 => false,
            1 => true,
            other => return Err(format!("interpolating flag {other}; expected 0 or 1")),
        };
        if !(time.is_finite() && start.is_finite() && stop.is_none_or(f64::is_finite)) {
            return Err(format!(
                "time {time}, start {start} or stop {stop:?} is not finite"
            ));
        }
        let mut values = self.layout.start_values();
        let index = self.layout.index();
        let expect = |what: &str, got: usize, want: usize| {
            if got == want {
                Ok(())
            } else {
                Err(format!("{got} {what} values; this FMU has {want}"))
            }
        };
        let reals = r.f64s("Real values")?;
        expect("Real", reals.len(), index.count(Access::Real))?;
        let slopes = r.f64s("input slopes")?;
        expect("slope", slopes.len(), index.count(Access::Real))?;
        for (slot, x) in reals.iter().enumerate() {
            let v = &self.layout.variables[index.declaration(Access::Real, slot)];
            let is_output = v.causality == Causality::Output;
            if !is_output && !x.is_finite() {
                return Err(format!("\"{}\" = {x} is not finite", v.name));
            }
            if let Kind::Real { min, max, .. } = v.kind {
                if !is_output && (min.is_some_and(|lo| *x < lo) || max.is_some_and(|hi| *x > hi)) {
                    return Err(format!(
                        "\"{}\" = {x} is outside {}",
                        v.name,
                        range_text(min, max)
                    ));
                }
            }
        }
        if slopes.iter().any(|s| !s.is_finite()) {
            return Err("an input slope is not finite".into());
        }
        values.sloped = slopes.iter().any(|s| *s != 0.0);
        values.interpolating = interpolating;
        values.reals = reals;
        values.slopes = slopes;
        let n = r.count(4, "Integer values")?;
        expect("Integer", n, index.count(Access::Integer))?;
        for k in 0..n {
            values.integers[k] = r.i32("Integer value")?;
        }
        let n = r.count(1, "Boolean values")?;
        expect("Boolean", n, index.count(Access::Boolean))?;
        for k in 0..n {
            values.booleans[k] = match r.u8("Boolean value")? {
                0 => false,
                1 => true,
                other => return Err(format!("Boolean value {other}; expected 0 or 1")),
            };
        }
        let n = r.count(8, "String values")?;
        expect("String", n, index.count(Access::String))?;
        for k in 0..n {
            let text = r.bytes("String value")?;
            values.strings[k] = String::from_utf8(text.to_vec())
                .map_err(|_| "a String value is not valid UTF-8".to_string())?;
        }
        let setup = Setup {
            start,
            stop,
            tolerance,
        };
        let model = match r.u8("model flag")? {
            0 => None,
            1 => {
                let state = r.f64s("model state")?;
                let mut model = M::new(&self.config, &values, &setup)
                    .map_err(|e| format!("the state's parameters do not build the model: {e}"))?;
                model.load_state(&state)?;
                Some(model)
            }
            other => return Err(format!("model flag {other}; expected 0 or 1")),
        };
        r.finish()?;
        let stepping = matches!(state, StepComplete | StepFailed | Terminated | Error);
        if stepping != model.is_some() {
            return Err(format!(
                "state {} {} a model",
                state.name(),
                if stepping { "needs" } else { "cannot have" }
            ));
        }
        Ok(Snapshot {
            state,
            values,
            model,
            time,
            setup,
            outputs_valid: false,
            rates_valid: false,
            terminated,
        })
    }

    /// fmi2DeSerializeFMUstate: checks the frame, the checksum, the GUID and every count and
    /// value, rebuilds the model from the state's parameters and loads its dynamic state;
    /// then stores the state under a new handle. A state that fails any check is refused
    /// with fmi2Error and the instance is unchanged.
    pub fn deserialize_fmu_state(&mut self, bytes: &[u8]) -> Result<usize, Status> {
        const FUNC: &str = "fmi2DeSerializeFMUstate";
        self.expect_state(FUNC, LIVE)?;
        let snapshot = self
            .parse_state(bytes)
            .map_err(|e| self.fail(Status::Error, format!("{FUNC}: refused: {e}")))?;
        let boxed = Box::new(snapshot);
        let handle = &*boxed as *const Snapshot<M> as usize;
        self.saved.insert(handle, boxed);
        Ok(handle)
    }
}

/// The folder a `file:` resource-location URI names (file:///p, file:/p, file://localhost/p;
/// percent-encoded characters decoded).
pub fn resource_folder(uri: &str) -> Result<std::path::PathBuf, String> {
    let rest = uri
        .strip_prefix("file://localhost")
        .or_else(|| uri.strip_prefix("file://"))
        .or_else(|| uri.strip_prefix("file:"))
        .ok_or_else(|| format!("fmuResourceLocation \"{uri}\" is not a file: URI"))?;
    let decoded = percent_encoding::percent_decode_str(rest)
        .decode_utf8()
        .map_err(|_| {
            format!("fmuResourceLocation \"{uri}\" is not valid UTF-8 after percent-decoding")
        })?;
    Ok(std::path::PathBuf::from(decoded.as_ref()))
}

/// Largest configuration file read at instantiation (a spec is a few kilobytes).
const MAX_CONFIG_BYTES: u64 = 4 * 1024 * 1024;

fn load_config<M: Model>(resource_location: &str) -> Result<M::Config, String> {
    use crate::model::Config;
    let Some(file) = <M::Config as Config>::FILE else {
        return <M::Config as Config>::fixed()
            .ok_or_else(|| "fmi2Instantiate: the model has neither a configuration file nor a fixed configuration".into());
    };
    let folder = resource_folder(resource_location).map_err(|e| format!("fmi2Instantiate: {e}"))?;
    let path = folder.join(file);
    let cannot = |e: String| {
        format!("fmi2Instantiate: cannot read the configuration {}: {e} (fmuResourceLocation = \"{resource_location}\")", path.display())
    };
    let size = std::fs::metadata(&path)
        .map_err(|e| cannot(e.to_string()))?
        .len();
    if size > MAX_CONFIG_BYTES {
        return Err(cannot(format!(
            "{size} bytes; the limit is {MAX_CONFIG_BYTES}"
        )));
    }
    let text = std::fs::read_to_string(&path).map_err(|e| cannot(e.to_string()))?;
    <M::Config as Config>::parse(&text)
        .map_err(|e| format!("fmi2Instantiate: {}: {e}", path.display()))
}

/// The value a status query returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StatusAnswer {
    /// fmi2GetRealStatus(fmi2LastSuccessfulTime).
    Real(f64),
    /// fmi2GetBooleanStatus(fmi2Terminated).
    Boolean(bool),
}
