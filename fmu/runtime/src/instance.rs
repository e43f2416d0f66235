//! One FMU instance: the FMI 2.0 Co-Simulation state machine, argument checks and logging,
//! in safe Rust. The C boundary ([`crate::ffi`]) only converts pointers and calls these
//! methods; every method returns the status to hand back and logs why when it is not OK.
//!
//! Error policy: a call rejected for its arguments or for the state it came in (unknown
//! value reference, NaN input, a forbidden set, a step that does not start at the current
//! time) returns `fmi2Error` and changes nothing, so the caller loses nothing and may correct
//! the call. A failure of the model itself (a numerical failure in a step) moves the instance
//! to the Error state, from which only getters, `fmi2SetFMUstate`, `fmi2Reset` and
//! `fmi2FreeInstance` lead on. A panic moves it to Fatal (see [`crate::ffi`]).

use crate::describe::LOG_CATEGORIES;
use crate::model::{Kind, Model, Variable};
use crate::status::Status;
use crate::values::{access_of, set_forbidden, Access, Layout, Phase, Values};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// The FMI 2.0 Co-Simulation states that a synchronous FMU can be in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum State {
    /// After fmi2Instantiate or fmi2Reset.
    Instantiated,
    /// After fmi2EnterInitializationMode.
    InitializationMode,
    /// After fmi2ExitInitializationMode: stepping (slaveInitialized, stepComplete).
    StepComplete,
    /// After fmi2Terminate.
    Terminated,
    /// A model computation failed.
    Error,
    /// A panic happened; nothing but fmi2FreeInstance is possible.
    Fatal,
}

use State::*;
const LIVE: &[State] = &[
    Instantiated,
    InitializationMode,
    StepComplete,
    Terminated,
    Error,
];
const READABLE: &[State] = &[InitializationMode, StepComplete, Terminated, Error];
const WRITABLE: &[State] = &[Instantiated, InitializationMode, StepComplete];

/// A logger for the instance: (status, category, message).
pub type Logger = Box<dyn Fn(Status, &str, &str) + Send>;

/// Everything `fmi2GetFMUstate` saves and `fmi2SetFMUstate` restores.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(bound = "")]
pub struct Snapshot<M: Model> {
    state: State,
    values: Values,
    model: Option<M>,
    time: f64,
    start_time: f64,
    stop_time: Option<f64>,
    outputs_valid: bool,
}

const STATE_MAGIC: &[u8; 8] = b"QUELLST1";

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

fn state_name(s: State) -> &'static str {
    match s {
        Instantiated => "Instantiated",
        InitializationMode => "InitializationMode",
        StepComplete => "StepComplete",
        Terminated => "Terminated",
        Error => "Error",
        Fatal => "Fatal",
    }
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
                start_time: 0.0,
                stop_time: None,
                outputs_valid: false,
            },
            saved: HashMap::new(),
            string_buffer: Vec::new(),
        })
    }

    /// The instance name given to fmi2Instantiate.
    pub fn name(&self) -> &str {
        &self.name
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

    fn trace(&self, message: impl FnOnce() -> String) {
        if self.debug_logging && self.categories[LOG_CATEGORIES.len() - 1] {
            self.log(Status::Ok, &message());
        }
    }

    fn expect_state(&self, func: &str, allowed: &[State]) -> Result<(), Status> {
        if allowed.contains(&self.sim.state) {
            return Ok(());
        }
        let names: Vec<&str> = allowed.iter().map(|s| state_name(*s)).collect();
        Err(self.fail(
            Status::Error,
            format!(
                "{func}: not allowed in state {}; allowed in {}",
                state_name(self.sim.state),
                if names.is_empty() {
                    "no state of a synchronous FMU".to_string()
                } else {
                    names.join(", ")
                }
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
    pub fn setup_experiment(&mut self, start: f64, stop: Option<f64>) -> Status {
        if let Err(s) = self.expect_state("fmi2SetupExperiment", &[Instantiated]) {
            return s;
        }
        if !start.is_finite() {
            return self.fail(
                Status::Error,
                format!("fmi2SetupExperiment: startTime = {start}; expected a finite time"),
            );
        }
        if let Some(stop) = stop {
            if !(stop.is_finite() && stop >= start) {
                return self.fail(
                    Status::Error,
                    format!("fmi2SetupExperiment: stopTime = {stop}; expected a finite time ≥ startTime = {start}"),
                );
            }
        }
        self.trace(|| format!("fmi2SetupExperiment(startTime={start}, stopTime={stop:?})"));
        self.sim.start_time = start;
        self.sim.time = start;
        self.sim.stop_time = stop;
        Status::Ok
    }

    /// fmi2EnterInitializationMode.
    pub fn enter_initialization_mode(&mut self) -> Status {
        if let Err(s) = self.expect_state("fmi2EnterInitializationMode", &[Instantiated]) {
            return s;
        }
        self.trace(|| "fmi2EnterInitializationMode".into());
        self.sim.state = InitializationMode;
        self.sim.outputs_valid = false;
        Status::Ok
    }

    /// fmi2ExitInitializationMode: builds the model from the parameters. A parameter the
    /// model rejects returns fmi2Error and stays in initialization mode, so it can be fixed.
    pub fn exit_initialization_mode(&mut self) -> Status {
        if let Err(s) = self.expect_state("fmi2ExitInitializationMode", &[InitializationMode]) {
            return s;
        }
        match M::new(&self.config, &self.sim.values) {
            Ok(model) => {
                self.sim.model = Some(model);
                self.sim.state = StepComplete;
                self.sim.outputs_valid = false;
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
        if let Err(s) = self.expect_state("fmi2Terminate", &[StepComplete]) {
            return s;
        }
        self.trace(|| "fmi2Terminate".into());
        self.refresh_outputs();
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
            start_time: 0.0,
            stop_time: None,
            outputs_valid: false,
        };
        Status::Ok
    }

    fn refresh_outputs(&mut self) {
        if self.sim.outputs_valid {
            return;
        }
        let t = self.sim.time;
        match &self.sim.model {
            Some(model) => model.calculate_outputs(t, &mut self.sim.values),
            None => {
                if let Ok(model) = M::new(&self.config, &self.sim.values) {
                    model.calculate_outputs(t, &mut self.sim.values);
                }
            }
        }
        self.sim.outputs_valid = true;
    }

    fn lookup(&self, func: &str, access: Access, vrs: &[u32]) -> Result<Vec<usize>, Status> {
        vrs.iter()
            .map(|vr| {
                self.layout.find(access, *vr).map(|(index, _)| index).ok_or_else(|| {
                    self.fail(
                        Status::Error,
                        format!(
                            "{func}: unknown value reference {vr}; this FMU has no {} variable with it",
                            access.name()
                        ),
                    )
                })
            })
            .collect()
    }

    fn begin_get(&mut self, func: &str, access: Access, vrs: &[u32]) -> Result<Vec<usize>, Status> {
        self.expect_state(func, READABLE)?;
        let indices = self.lookup(func, access, vrs)?;
        self.refresh_outputs();
        Ok(indices)
    }

    /// fmi2GetReal.
    pub fn get_real(&mut self, vrs: &[u32], out: &mut [f64]) -> Status {
        match self.begin_get("fmi2GetReal", Access::Real, vrs) {
            Ok(_) => {
                for (o, vr) in out.iter_mut().zip(vrs) {
                    *o = self.sim.values.real(*vr);
                }
                Status::Ok
            }
            Err(s) => s,
        }
    }

    /// fmi2GetInteger.
    pub fn get_integer(&mut self, vrs: &[u32], out: &mut [i32]) -> Status {
        match self.begin_get("fmi2GetInteger", Access::Integer, vrs) {
            Ok(_) => {
                for (o, vr) in out.iter_mut().zip(vrs) {
                    *o = self.sim.values.integer(*vr);
                }
                Status::Ok
            }
            Err(s) => s,
        }
    }

    /// fmi2GetBoolean.
    pub fn get_boolean(&mut self, vrs: &[u32], out: &mut [bool]) -> Status {
        match self.begin_get("fmi2GetBoolean", Access::Boolean, vrs) {
            Ok(_) => {
                for (o, vr) in out.iter_mut().zip(vrs) {
                    *o = self.sim.values.boolean(*vr);
                }
                Status::Ok
            }
            Err(s) => s,
        }
    }

    /// fmi2GetString: the values are left in `string_buffer`.
    pub fn get_string(&mut self, vrs: &[u32]) -> Status {
        match self.begin_get("fmi2GetString", Access::String, vrs) {
            Ok(_) => {
                self.string_buffer = vrs
                    .iter()
                    .map(|vr| {
                        let s = self.sim.values.string(*vr).replace('\0', "");
                        std::ffi::CString::new(s).unwrap_or_default()
                    })
                    .collect();
                Status::Ok
            }
            Err(s) => s,
        }
    }

    fn phase(&self) -> Phase {
        match self.sim.state {
            Instantiated => Phase::Instantiated,
            InitializationMode => Phase::Initialization,
            _ => Phase::Stepping,
        }
    }

    /// Checks a set call completely before anything is changed.
    fn check_set(
        &self,
        func: &str,
        access: Access,
        vrs: &[u32],
        check_value: impl Fn(&Variable, usize) -> Option<String>,
    ) -> Result<Vec<usize>, Status> {
        self.expect_state(func, WRITABLE)?;
        let indices = self.lookup(func, access, vrs)?;
        let phase = self.phase();
        for (k, index) in indices.iter().enumerate() {
            let v = &self.layout.variables[*index];
            if let Some(why) = set_forbidden(v, phase) {
                return Err(self.fail(
                    Status::Error,
                    format!(
                        "{func}: cannot set \"{}\" (vr {}) in state {}: {why}",
                        v.name,
                        v.vr,
                        state_name(self.sim.state)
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
        }
        Ok(indices)
    }

    /// Whether a set of these variables retunes a running model (a parameter while stepping);
    /// only then is the previous value store kept for a rollback.
    fn tunes(&self, indices: &[usize]) -> bool {
        self.sim.state == StepComplete
            && indices.iter().any(|i| {
                self.layout.variables[*i].causality == quell_modeldescription::Causality::Parameter
            })
    }

    fn after_set(&mut self, func: &str, previous: Option<Values>) -> Status {
        self.sim.outputs_valid = false;
        if let Some(previous) = previous {
            if let Some(model) = &mut self.sim.model {
                if let Err(e) = model.tune(&self.sim.values) {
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

    /// The common path of the four setters: check everything, then apply every value, then
    /// let a running model accept retuned parameters (or roll back).
    fn set<T: std::fmt::Debug>(
        &mut self,
        func: &str,
        access: Access,
        vrs: &[u32],
        values: &[T],
        check_value: impl Fn(&Variable, &T) -> Option<String>,
        apply: impl Fn(&mut Values, u32, &T),
    ) -> Status {
        let checked = self.check_set(func, access, vrs, |v, k| check_value(v, &values[k]));
        match checked {
            Ok(indices) => {
                let previous = self.tunes(&indices).then(|| self.sim.values.clone());
                for (vr, x) in vrs.iter().zip(values) {
                    apply(&mut self.sim.values, *vr, x);
                }
                self.trace(|| format!("{func}(vr={vrs:?}, value={values:?})"));
                self.after_set(func, previous)
            }
            Err(s) => s,
        }
    }

    /// fmi2SetReal: rejects NaN, ±Inf and values outside [min, max].
    pub fn set_real(&mut self, vrs: &[u32], values: &[f64]) -> Status {
        let check = |v: &Variable, x: &f64| {
            if !x.is_finite() {
                return Some(format!("value {x} is not a finite number"));
            }
            let Kind::Real { min, max, .. } = v.kind else {
                return None;
            };
            (min.is_some_and(|lo| *x < lo) || max.is_some_and(|hi| *x > hi)).then(|| {
                format!(
                    "value {x} is outside [{}, {}]",
                    min.map_or("-inf".into(), |m| m.to_string()),
                    max.map_or("inf".into(), |m| m.to_string())
                )
            })
        };
        self.set(
            "fmi2SetReal",
            Access::Real,
            vrs,
            values,
            check,
            |s, vr, x| s.set_real(vr, *x),
        )
    }

    /// fmi2SetInteger: rejects values outside [min, max].
    pub fn set_integer(&mut self, vrs: &[u32], values: &[i32]) -> Status {
        let check = |v: &Variable, x: &i32| {
            let Kind::Integer { min, max, .. } = v.kind else {
                return None;
            };
            (min.is_some_and(|lo| *x < lo) || max.is_some_and(|hi| *x > hi))
                .then(|| format!("value {x} is outside [{min:?}, {max:?}]"))
        };
        self.set(
            "fmi2SetInteger",
            Access::Integer,
            vrs,
            values,
            check,
            |s, vr, x| s.set_integer(vr, *x),
        )
    }

    /// fmi2SetBoolean.
    pub fn set_boolean(&mut self, vrs: &[u32], values: &[bool]) -> Status {
        self.set(
            "fmi2SetBoolean",
            Access::Boolean,
            vrs,
            values,
            |_, _| None,
            |s, vr, x| s.set_boolean(vr, *x),
        )
    }

    /// fmi2SetString.
    pub fn set_string(&mut self, vrs: &[u32], values: &[String]) -> Status {
        self.set(
            "fmi2SetString",
            Access::String,
            vrs,
            values,
            |_, _| None,
            |s, vr, x| s.set_string(vr, x.clone()),
        )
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
        if let Some(stop) = self.sim.stop_time {
            if t + h > stop + tolerance {
                return self.fail(
                    Status::Error,
                    format!("{FUNC}: step to {} goes beyond stopTime = {stop}", t + h),
                );
            }
        }
        self.trace(|| format!("{FUNC}(currentCommunicationPoint={t}, communicationStepSize={h})"));
        self.refresh_outputs();
        let Some(model) = &mut self.sim.model else {
            return self.fail(Status::Error, format!("{FUNC}: no model (internal)"));
        };
        if let Err(e) = model.do_step(t, h, &self.sim.values) {
            self.sim.state = Error;
            return self.fail(
                Status::Error,
                format!("{FUNC}: step from t = {t} failed: {e}"),
            );
        }
        self.sim.time = t + h;
        self.sim.outputs_valid = false;
        self.refresh_outputs();
        if let Some(bad) = self.layout.variables.iter().find(|v| {
            v.causality == quell_modeldescription::Causality::Output
                && access_of(&v.kind) == Access::Real
                && !self.sim.values.real(v.vr).is_finite()
        }) {
            self.sim.state = Error;
            return self.fail(
                Status::Error,
                format!(
                    "{FUNC}: output \"{}\" is {} at t = {}: numerical failure",
                    bad.name,
                    self.sim.values.real(bad.vr),
                    self.sim.time
                ),
            );
        }
        Status::Ok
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
        self.expect_state(func, &[StepComplete, Terminated, Error])?;
        match (func, kind) {
            ("fmi2GetRealStatus", 2) => Ok(StatusAnswer::Real(self.sim.time)),
            ("fmi2GetBooleanStatus", 3) => Ok(StatusAnswer::Boolean(self.sim.state == Terminated)),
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
        let snapshot = self.saved_state(func, handle)?;
        let mut bytes = STATE_MAGIC.to_vec();
        bincode::serialize_into(&mut bytes, &self.guid)
            .and_then(|()| bincode::serialize_into(&mut bytes, snapshot))
            .map_err(|e| self.fail(Status::Error, format!("{func}: cannot serialize: {e}")))?;
        Ok(bytes)
    }

    /// fmi2DeSerializeFMUstate: checks the header and the GUID, then stores a new state.
    pub fn deserialize_fmu_state(&mut self, bytes: &[u8]) -> Result<usize, Status> {
        const FUNC: &str = "fmi2DeSerializeFMUstate";
        self.expect_state(FUNC, LIVE)?;
        let Some(body) = bytes.strip_prefix(STATE_MAGIC) else {
            return Err(self.fail(
                Status::Error,
                format!(
                    "{FUNC}: {} bytes are not a serialized state of a Quell FMU",
                    bytes.len()
                ),
            ));
        };
        let mut reader = body;
        let corrupt = |e: bincode::Error| {
            self.fail(
                Status::Error,
                format!("{FUNC}: corrupt serialized state: {e}"),
            )
        };
        // The limit bounds every length prefix by the bytes actually given, so corrupt data
        // cannot make the FMU allocate without bound.
        let options = || {
            use bincode::Options;
            bincode::DefaultOptions::new()
                .with_fixint_encoding()
                .allow_trailing_bytes()
                .with_limit(bytes.len() as u64)
        };
        let guid: String =
            bincode::Options::deserialize_from(options(), &mut reader).map_err(corrupt)?;
        if guid != self.guid {
            return Err(self.fail(
                Status::Error,
                format!(
                    "{FUNC}: the state belongs to FMU {guid}, not to this one ({})",
                    self.guid
                ),
            ));
        }
        let snapshot: Snapshot<M> =
            bincode::Options::deserialize_from(options(), &mut reader).map_err(corrupt)?;
        if !reader.is_empty() {
            return Err(self.fail(
                Status::Error,
                format!("{FUNC}: {} bytes after the end of the state", reader.len()),
            ));
        }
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

fn load_config<M: Model>(resource_location: &str) -> Result<M::Config, String> {
    use crate::model::Config;
    let Some(file) = <M::Config as Config>::FILE else {
        return <M::Config as Config>::fixed()
            .ok_or_else(|| "fmi2Instantiate: the model has neither a configuration file nor a fixed configuration".into());
    };
    let folder = resource_folder(resource_location).map_err(|e| format!("fmi2Instantiate: {e}"))?;
    let path = folder.join(file);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        format!("fmi2Instantiate: cannot read the configuration {}: {e} (fmuResourceLocation = \"{resource_location}\")", path.display())
    })?;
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
