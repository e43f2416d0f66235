//! The co-simulation master: fixed communication step, connections by variable name, signal
//! sources, Gauss-Seidel or Jacobi exchange, held or ramped coupling; results stream to a
//! [`Sink`] row by row.
//!
//! Times are t_n = t0 + n·h, never accumulated sums. Per communication point t_n:
//!
//! * **Gauss-Seidel**: signal inputs are set to their values at t_n; connections are then
//!   transferred in an order that respects direct feedthrough (an output is read only after
//!   every connected input it depends on, per ModelStructure, has been set at t_n; a cycle of
//!   feedthrough dependencies is an algebraic loop and an error); every FMU steps from t_n to
//!   t_{n+1}.
//! * **Jacobi** (libcosim's fixed-step algorithm): every connected output is read first, with
//!   the inputs of the previous exchange still in place; then signals and connections are set.
//!
//! **Coupling.** With `hold` an input keeps its value over the step. With `ramp` each
//! continuous Real input of an FMU that can interpolate inputs also gets a slope
//! (fmi2SetRealInputDerivatives, order 1): the source output's derivative
//! (fmi2GetRealOutputDerivatives) when the source provides one, else the difference of its
//! last two values over h; a signal's own derivative. That makes the coupling second order.
//! Discrete inputs are always held.
//!
//! **Calls.** An input is set only when what it holds would change: a signal or connection
//! whose value is the one last set, with no slope now or in the last step, is not set again
//! (an unchanged input is no news to an FMU; its state and results are the same). The
//! signals and recorded Reals of one FMU go in one fmi2SetReal / fmi2SetRealInputDerivatives
//! / fmi2GetReal call each.
//!
//! **Initialization.** Inside initialization mode the connections are transferred once in
//! feedthrough order, so every connected input starts at its source's output at t0 (as
//! libcosim does).
//!
//! **Only what a case needs runs.** An FMU is instantiated and stepped only if one of its
//! variables is recorded (other than an input driven by a signal or a connection, whose value
//! the master knows) or one of its outputs feeds an FMU that runs. With nothing recorded,
//! every FMU runs.
//!
//! **Ends.** A step that returns fmi2Discard with fmi2Terminated = true ends the run cleanly at
//! the FMU's last successful time (a last row is recorded there), as FMPy does. Any other
//! failure ends it with an error; the rows recorded so far are in the sink.

use crate::import::{CallError, Fmu, Instance};
use crate::signal::{Signal, MAX_BREAKPOINTS};
use quell_modeldescription::{Causality, ScalarType, ScalarVariable, Variability};
use std::collections::BTreeSet;

/// How values are exchanged at each communication point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Order {
    /// Sequential, feedthrough-ordered exchange (outputs reflect inputs set at the same time).
    #[default]
    GaussSeidel,
    /// All outputs read before any input is set (libcosim's fixed-step algorithm).
    Jacobi,
}

impl std::fmt::Display for Order {
    /// The order as written in a scenario.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Order::GaussSeidel => "gauss-seidel",
            Order::Jacobi => "jacobi",
        })
    }
}

impl std::fmt::Display for Coupling {
    /// The coupling as written in a scenario.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Coupling::Hold => "hold",
            Coupling::Ramp => "ramp",
        })
    }
}

/// How a connected input behaves over a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Coupling {
    /// Held at its value (first-order coupling; what FMPy and libcosim do).
    #[default]
    Hold,
    /// A ramp from its value at its slope (second-order coupling; input derivatives).
    Ramp,
}

/// When the recorded values are read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Recording {
    /// At t_n after the exchange of t_n: outputs reflect the inputs of the same instant.
    #[default]
    AfterExchange,
    /// At t_{n+1} right after the step, before the exchange of t_{n+1} (the row at t0 is read
    /// after the first exchange). This is how FMPy's `simulate_fmu` and libcosim's observers
    /// sample.
    AfterStep,
}

/// A parameter value for a variable of any type.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// Real.
    Real(f64),
    /// Integer (also accepted for Real variables).
    Integer(i64),
    /// Boolean.
    Boolean(bool),
    /// String.
    String(String),
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::Real(x) => write!(f, "{x}"),
            Value::Integer(x) => write!(f, "{x}"),
            Value::Boolean(x) => write!(f, "{x}"),
            Value::String(x) => write!(f, "\"{x}\""),
        }
    }
}

/// A recorded value.
#[derive(Debug, Clone, PartialEq)]
pub enum Sample {
    /// Real.
    Real(f64),
    /// Integer (and enumeration).
    Integer(i32),
    /// Boolean.
    Boolean(bool),
    /// String.
    String(String),
}

impl Sample {
    /// The value as a number (Booleans 0 or 1, Strings NaN).
    pub fn number(&self) -> f64 {
        match self {
            Sample::Real(x) => *x,
            Sample::Integer(x) => f64::from(*x),
            Sample::Boolean(b) => f64::from(u8::from(*b)),
            Sample::String(_) => f64::NAN,
        }
    }
}

/// Why a co-simulation could not run.
#[derive(Debug, thiserror::Error)]
pub enum MasterError {
    /// A name does not refer to an FMU or a variable.
    #[error("{0}")]
    Name(String),
    /// A value does not fit its variable.
    #[error("{0}")]
    Value(String),
    /// Connections form a loop of direct feedthrough.
    #[error(
        "algebraic loop: the outputs of connections {} depend directly on each other's inputs",
        .0.join(", ")
    )]
    AlgebraicLoop(Vec<String>),
    /// An FMU call failed.
    #[error("FMU \"{fmu}\" at t = {time}: {error}")]
    Call {
        /// The FMU's name in the scenario.
        fmu: String,
        /// Simulation time.
        time: f64,
        /// The failed call.
        error: CallError,
    },
    /// The experiment settings are invalid.
    #[error("{0}")]
    Settings(String),
    /// The results could not be written.
    #[error("{0}")]
    Sink(String),
}

/// A variable of one FMU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Port {
    /// Index of the FMU.
    pub fmu: usize,
    /// Value reference.
    pub vr: u32,
    /// Type.
    pub ty: TypeKey,
}

/// The type of a port, orderable (for sets).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum TypeKey {
    /// fmi2Real.
    Real,
    /// fmi2Integer or an enumeration.
    Integer,
    /// fmi2Boolean.
    Boolean,
    /// fmi2String.
    String,
}

impl TypeKey {
    fn of(ty: ScalarType) -> Self {
        match ty {
            ScalarType::Real => TypeKey::Real,
            ScalarType::Integer | ScalarType::Enumeration => TypeKey::Integer,
            ScalarType::Boolean => TypeKey::Boolean,
            ScalarType::String => TypeKey::String,
        }
    }

    fn name(self) -> &'static str {
        match self {
            TypeKey::Real => "Real",
            TypeKey::Integer => "Integer",
            TypeKey::Boolean => "Boolean",
            TypeKey::String => "String",
        }
    }
}

/// A simulation result held in memory: column names (first "time") and numeric rows.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trace {
    /// Column names.
    pub columns: Vec<String>,
    /// One row per communication point.
    pub rows: Vec<Vec<f64>>,
}

impl Trace {
    /// The column called `name`.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let i = self.columns.iter().position(|c| c == name)?;
        Some(self.rows.iter().map(|r| r[i]).collect())
    }

    /// The time column.
    pub fn time(&self) -> Vec<f64> {
        self.rows.iter().map(|r| r[0]).collect()
    }

    /// The trace with a column `name` = `a` − `b` appended (unchanged if either is missing).
    pub fn with_difference(&self, name: &str, a: &str, b: &str) -> Trace {
        let (Some(i), Some(j)) = (
            self.columns.iter().position(|c| c == a),
            self.columns.iter().position(|c| c == b),
        ) else {
            return self.clone();
        };
        let mut columns = self.columns.clone();
        columns.push(name.to_string());
        let rows = self
            .rows
            .iter()
            .map(|r| {
                let mut row = r.clone();
                row.push(r[i] - r[j]);
                row
            })
            .collect();
        Trace { columns, rows }
    }
}

/// Where the recorded rows go, one at a time.
pub trait Sink {
    /// The column names (first "time"), before any row.
    fn columns(&mut self, names: &[String]) -> Result<(), String>;
    /// One row: the time and the recorded values in column order.
    fn row(&mut self, time: f64, values: &[Sample]) -> Result<(), String>;
    /// The recorded values (indices into a row's values) the sink also wants just before
    /// each exchange (the left limits at t_n, with the inputs of the step that ended there),
    /// for integrals that are exact across the jumps an exchange makes; none by default.
    /// Only these are read there, so an FMU none of them comes from computes nothing.
    fn left_columns(&self) -> Vec<usize> {
        Vec::new()
    }
    /// The values at `time` before its exchange (only if [`Sink::left_columns`] names some):
    /// those columns hold their left limits, the others NaN.
    fn left(&mut self, _time: f64, _values: &[Sample]) -> Result<(), String> {
        Ok(())
    }
}

impl Sink for Trace {
    fn columns(&mut self, names: &[String]) -> Result<(), String> {
        self.columns = names.to_vec();
        Ok(())
    }

    fn row(&mut self, time: f64, values: &[Sample]) -> Result<(), String> {
        let mut row = Vec::with_capacity(values.len() + 1);
        row.push(time);
        row.extend(values.iter().map(Sample::number));
        self.rows.push(row);
        Ok(())
    }
}

/// The default largest number of steps of one run (1e8: a few GB of CSV at most); more must
/// be asked for explicitly.
pub const DEFAULT_MAX_STEPS: u64 = 100_000_000;

/// Experiment settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Experiment {
    /// Start time t0.
    pub start: f64,
    /// Stop time.
    pub stop: f64,
    /// Communication step h.
    pub step: f64,
    /// Exchange order.
    pub order: Order,
    /// When values are recorded.
    pub recording: Recording,
    /// Held or ramped connections.
    pub coupling: Coupling,
    /// Relative tolerance for fmi2SetupExperiment (None: each FMU's DefaultExperiment
    /// tolerance, if it has one).
    pub tolerance: Option<f64>,
    /// Most steps allowed.
    pub max_steps: u64,
}

impl Experiment {
    /// Settings with the defaults for everything but the times.
    pub fn new(start: f64, stop: f64, step: f64) -> Self {
        Self {
            start,
            stop,
            step,
            order: Order::GaussSeidel,
            recording: Recording::AfterExchange,
            coupling: Coupling::Hold,
            tolerance: None,
            max_steps: DEFAULT_MAX_STEPS,
        }
    }

    /// Number of steps: (stop − start)/h, which must be a whole number up to 1e-9 and at most
    /// `max_steps`.
    pub fn steps(&self) -> Result<u64, MasterError> {
        let ok = self.start.is_finite()
            && self.stop.is_finite()
            && self.step.is_finite()
            && self.step > 0.0;
        if !ok || self.stop <= self.start {
            return Err(MasterError::Settings(format!(
                "start = {}, stop = {}, step = {}: expected finite start < stop and step > 0",
                self.start, self.stop, self.step
            )));
        }
        let n = (self.stop - self.start) / self.step;
        if n.is_nan() || n > self.max_steps as f64 {
            return Err(MasterError::Settings(format!(
                "(stop − start)/step = {n:e} steps; the limit is {} (raise it with --max-steps if you mean it)",
                self.max_steps
            )));
        }
        if (n - n.round()).abs() > 1e-9 * n.max(1.0) {
            return Err(MasterError::Settings(format!(
                "(stop − start)/step = {n} is not a whole number of steps"
            )));
        }
        if let Some(tol) = self.tolerance {
            if !(tol.is_finite() && tol > 0.0 && tol < 1.0) {
                return Err(MasterError::Settings(format!(
                    "tolerance = {tol}; expected a relative tolerance in (0, 1)"
                )));
            }
        }
        Ok(n.round() as u64)
    }
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Ending {
    /// It reached the stop time.
    Completed,
    /// An FMU ended it (fmi2Discard with fmi2Terminated = true).
    Terminated {
        /// The FMU's name.
        fmu: String,
        /// Its last successful time.
        at: f64,
    },
}

/// What a run produced besides its rows.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// How it ended.
    pub ending: Ending,
    /// Rows recorded.
    pub rows: u64,
    /// Warnings the FMUs logged (fmi2Warning), with FMU and time, at most 100.
    pub warnings: Vec<String>,
}

#[derive(Debug, Clone)]
struct Connection {
    source: Port,
    target: Port,
    label: String,
}

/// Where a recorded column's value comes from.
#[derive(Debug, Clone)]
enum Source {
    /// Read from an FMU.
    Port(Port),
    /// The value of signal `i` (an input driven by it); the index of its drive among the
    /// run's signals, if its FMU takes part (its value at an exchange is kept there).
    Signal(usize, TypeKey, Option<usize>),
    /// A Real input that nothing drives or a parameter, of an FMU that does not take part:
    /// its value for the whole run (see [`Master::fixed_value`]).
    Constant(f64),
}

/// A co-simulation set up from named FMUs.
pub struct Master<'a> {
    names: Vec<String>,
    fmus: Vec<&'a Fmu>,
    parameters: Vec<(Port, Value, String)>,
    connections: Vec<Connection>,
    signals: Vec<(Port, Signal, String)>,
    record: Vec<(String, Port)>,
}

fn call<T>(
    names: &[String],
    fmu: usize,
    time: f64,
    r: Result<T, CallError>,
) -> Result<T, MasterError> {
    r.map_err(|error| MasterError::Call {
        fmu: names[fmu].clone(),
        time,
        error,
    })
}

impl<'a> Master<'a> {
    /// A master over `fmus` (name, FMU).
    pub fn new(fmus: Vec<(String, &'a Fmu)>) -> Self {
        let (names, fmus) = fmus.into_iter().unzip();
        Self {
            names,
            fmus,
            parameters: Vec::new(),
            connections: Vec::new(),
            signals: Vec::new(),
            record: Vec::new(),
        }
    }

    /// Resolves "fmu.variable" to a port and the variable.
    pub fn resolve(&self, qualified: &str) -> Result<(Port, &'a ScalarVariable), MasterError> {
        let (fmu_name, var) = qualified.split_once('.').ok_or_else(|| {
            MasterError::Name(format!("\"{qualified}\": expected <fmu>.<variable>"))
        })?;
        let fmu = self
            .names
            .iter()
            .position(|n| n == fmu_name)
            .ok_or_else(|| {
                MasterError::Name(format!(
                    "\"{qualified}\": no FMU called \"{fmu_name}\" (FMUs: {})",
                    self.names.join(", ")
                ))
            })?;
        let v = self.fmus[fmu].variable(var).ok_or_else(|| {
            MasterError::Name(format!(
                "\"{qualified}\": FMU \"{fmu_name}\" has no variable \"{var}\""
            ))
        })?;
        let ty = v.scalar_type().ok_or_else(|| {
            MasterError::Name(format!("\"{qualified}\": the variable has no single type"))
        })?;
        Ok((
            Port {
                fmu,
                vr: v.value_reference,
                ty: TypeKey::of(ty),
            },
            v,
        ))
    }

    /// Sets a parameter (or input start value) before initialization.
    pub fn parameter(&mut self, qualified: &str, value: Value) -> Result<(), MasterError> {
        let (port, _) = self.resolve(qualified)?;
        let fits = matches!(
            (port.ty, &value),
            (TypeKey::Real, Value::Real(_) | Value::Integer(_))
                | (TypeKey::Integer, Value::Integer(_))
                | (TypeKey::Boolean, Value::Boolean(_))
                | (TypeKey::String, Value::String(_))
        );
        if !fits {
            return Err(MasterError::Value(format!(
                "\"{qualified}\" is a {} variable; {value} does not fit",
                port.ty.name()
            )));
        }
        match value {
            Value::Real(x) if !x.is_finite() => {
                return Err(MasterError::Value(format!(
                    "\"{qualified}\" = {x} is not finite"
                )))
            }
            Value::Integer(x) if port.ty == TypeKey::Integer && i32::try_from(x).is_err() => {
                return Err(MasterError::Value(format!(
                    "\"{qualified}\" = {x} does not fit an fmi2Integer (32 bits)"
                )))
            }
            _ => {}
        }
        self.parameters.push((port, value, qualified.to_string()));
        Ok(())
    }

    /// Connects output `from` to input `to` (both of the same type).
    pub fn connect(&mut self, from: &str, to: &str) -> Result<(), MasterError> {
        let (source, sv) = self.resolve(from)?;
        let (target, tv) = self.resolve(to)?;
        if source.ty != target.ty {
            return Err(MasterError::Value(format!(
                "connection {from} -> {to}: {from} is {} but {to} is {}",
                source.ty.name(),
                target.ty.name()
            )));
        }
        if sv.causality() != Causality::Output {
            return Err(MasterError::Value(format!(
                "connection {from} -> {to}: {from} is not an output"
            )));
        }
        if tv.causality() != Causality::Input {
            return Err(MasterError::Value(format!(
                "connection {from} -> {to}: {to} is not an input"
            )));
        }
        self.check_free(target, to)?;
        self.connections.push(Connection {
            source,
            target,
            label: format!("{from} -> {to}"),
        });
        Ok(())
    }

    fn check_free(&self, target: Port, name: &str) -> Result<(), MasterError> {
        if self.connections.iter().any(|c| c.target == target)
            || self.signals.iter().any(|(p, _, _)| *p == target)
        {
            return Err(MasterError::Value(format!("{name} is driven twice")));
        }
        Ok(())
    }

    /// Drives input `to` (Real, Integer or Boolean) with a signal source (Integer inputs take
    /// the rounded value, Boolean inputs whether it is non-zero).
    pub fn drive(&mut self, to: &str, signal: Signal) -> Result<(), MasterError> {
        let (target, v) = self.resolve(to)?;
        signal
            .check()
            .map_err(|e| MasterError::Value(format!("signal for {to}: {e}")))?;
        if v.causality() != Causality::Input {
            return Err(MasterError::Value(format!("{to} is not an input")));
        }
        if target.ty == TypeKey::String {
            return Err(MasterError::Value(format!(
                "{to} is a String input; signals are numbers (set it as a parameter)"
            )));
        }
        self.check_free(target, to)?;
        self.signals.push((target, signal, to.to_string()));
        Ok(())
    }

    /// Records variable `name` (any type and causality) in the trace.
    pub fn record(&mut self, name: &str) -> Result<(), MasterError> {
        let (port, _) = self.resolve(name)?;
        self.record.push((name.to_string(), port));
        Ok(())
    }

    /// Records every output of FMU `fmu` (in the order of its description).
    pub fn record_outputs(&mut self, fmu: &str) -> Result<(), MasterError> {
        let i = self
            .names
            .iter()
            .position(|n| n == fmu)
            .ok_or_else(|| MasterError::Name(format!("no FMU called \"{fmu}\"")))?;
        let outputs: Vec<String> = self.fmus[i]
            .description
            .model_variables
            .variables
            .iter()
            .filter(|v| v.causality() == Causality::Output)
            .map(|v| format!("{fmu}.{}", v.name))
            .collect();
        for name in outputs {
            self.record(&name)?;
        }
        Ok(())
    }

    fn variable(&self, port: Port) -> Option<&ScalarVariable> {
        self.fmus[port.fmu]
            .description
            .model_variables
            .variables
            .iter()
            .find(|v| {
                v.value_reference == port.vr && v.scalar_type().map(TypeKey::of) == Some(port.ty)
            })
    }

    /// Inputs an output depends on directly, per ModelStructure (absent means all inputs).
    fn feedthrough(&self, port: Port) -> BTreeSet<Port> {
        let fmu = self.fmus[port.fmu];
        let vars = &fmu.description.model_variables.variables;
        let as_port = |v: &ScalarVariable| {
            v.scalar_type().map(|ty| Port {
                fmu: port.fmu,
                vr: v.value_reference,
                ty: TypeKey::of(ty),
            })
        };
        let inputs = || {
            vars.iter()
                .filter(|v| v.causality() == Causality::Input)
                .filter_map(as_port)
                .collect::<BTreeSet<_>>()
        };
        let Some(index) = vars.iter().position(|v| as_port(v) == Some(port)) else {
            return inputs();
        };
        let listed = fmu
            .description
            .model_structure
            .outputs
            .as_ref()
            .and_then(|o| o.unknowns.iter().find(|u| u.index as usize == index + 1));
        match listed.and_then(|u| u.dependencies.as_ref()) {
            Some(deps) => deps
                .0
                .iter()
                .filter_map(|d| vars.get((*d as usize).wrapping_sub(1)))
                .filter(|v| v.causality() == Causality::Input)
                .filter_map(as_port)
                .collect(),
            None => inputs(),
        }
    }

    /// The value a Real variable holds for the whole run without its FMU taking part: an
    /// input that no signal drives and no connection feeds, or a parameter (not a
    /// calculated one). That is the last parameter value the run gives it, or else its start
    /// value (which FMI 2.0 requires of both). None for anything else.
    fn fixed_value(&self, port: Port) -> Option<f64> {
        if port.ty != TypeKey::Real
            || self.signals.iter().any(|(p, _, _)| *p == port)
            || self.connections.iter().any(|c| c.target == port)
        {
            return None;
        }
        let variable = self.variable(port)?;
        if !matches!(
            variable.causality(),
            Causality::Input | Causality::Parameter
        ) {
            return None;
        }
        let parameter = self.parameters.iter().rev().find(|(p, _, _)| *p == port);
        match parameter {
            Some((_, Value::Real(x), _)) => Some(*x),
            Some((_, Value::Integer(x), _)) => Some(*x as f64),
            Some(_) => None,
            None => variable.real.as_ref().and_then(|r| r.start),
        }
    }

    /// The FMUs that must run: those with a recorded variable the master cannot know by
    /// itself (from a signal, a connection's source or [`Master::fixed_value`]), and those
    /// whose outputs feed one that runs.
    fn needed(&self) -> Vec<bool> {
        if self.record.is_empty() {
            // Nothing to record: run everything that is set up (a run for its side effects,
            // or to check that it runs).
            return vec![true; self.fmus.len()];
        }
        let mut needed = vec![false; self.fmus.len()];
        for (_, port) in &self.record {
            let known = self.signals.iter().any(|(p, _, _)| p == port)
                || self.connections.iter().any(|c| c.target == *port)
                || self.fixed_value(*port).is_some();
            if !known {
                needed[port.fmu] = true;
            }
        }
        // A recorded connected input needs its source.
        for (_, port) in &self.record {
            if let Some(c) = self.connections.iter().find(|c| c.target == *port) {
                needed[c.source.fmu] = true;
            }
        }
        loop {
            let mut changed = false;
            for c in &self.connections {
                if needed[c.target.fmu] && !needed[c.source.fmu] {
                    needed[c.source.fmu] = true;
                    changed = true;
                }
            }
            if !changed {
                return needed;
            }
        }
    }

    /// The order in which connections are transferred under Gauss-Seidel.
    fn transfer_order(&self, active: &[usize]) -> Result<Vec<usize>, MasterError> {
        let targets: BTreeSet<Port> = active.iter().map(|&c| self.connections[c].target).collect();
        let mut ready: BTreeSet<Port> = BTreeSet::new();
        let mut pending: Vec<usize> = active.to_vec();
        let mut order = Vec::new();
        while !pending.is_empty() {
            let before = pending.len();
            pending.retain(|&c| {
                let Connection { source, target, .. } = &self.connections[c];
                let blocked = self
                    .feedthrough(*source)
                    .iter()
                    .any(|dep| targets.contains(dep) && !ready.contains(dep));
                if blocked {
                    return true;
                }
                ready.insert(*target);
                order.push(c);
                false
            });
            if pending.len() == before {
                return Err(MasterError::AlgebraicLoop(
                    pending
                        .iter()
                        .map(|c| self.connections[*c].label.clone())
                        .collect(),
                ));
            }
        }
        Ok(order)
    }

    /// Runs the co-simulation and returns its rows in memory (for short runs and tests).
    pub fn trace(&self, experiment: &Experiment) -> Result<Trace, MasterError> {
        let mut trace = Trace::default();
        self.run(experiment, &mut trace)?;
        Ok(trace)
    }

    /// Instantiates, initializes and runs the co-simulation, streaming rows to `sink`.
    pub fn run(
        &self,
        experiment: &Experiment,
        sink: &mut dyn Sink,
    ) -> Result<Outcome, MasterError> {
        Run::new(self, experiment)?.execute(sink)
    }
}

/// A transfer: source and target, whether the target ramps, and the previous value.
struct Transfer {
    connection: usize,
    ramp: bool,
    /// Whether the source provides output derivatives.
    derivative: bool,
    previous: Option<f64>,
}

/// The recorded Real outputs of one FMU, read with one fmi2GetReal.
struct RecordGroup {
    fmu: usize,
    vrs: Vec<u32>,
    /// Per value, its column (index into the recorded sources).
    columns: Vec<usize>,
    values: Vec<f64>,
}

/// The Real signal inputs of one FMU, set with one call per kind.
struct SignalGroup {
    fmu: usize,
    /// Indices into the run's signals.
    members: Vec<usize>,
    /// The call buffers: value references and values (of the inputs that change), and of the
    /// slopes to set.
    vrs: Vec<u32>,
    values: Vec<f64>,
    slope_vrs: Vec<u32>,
    slopes: Vec<f64>,
    orders: Vec<i32>,
}

/// What an input was last set to: value, slope (0 when held) and whether it was ever given a
/// derivative (an FMU may tell a master that interpolates from one that never does).
#[derive(Debug, Clone, Copy)]
struct LastSet {
    value: f64,
    slope: f64,
    derivative_sent: bool,
}

impl LastSet {
    /// What an input holds after `last` and a set of `value` with `slope` (None: an input
    /// without derivatives), of which the derivative was sent if `sent`.
    fn after(last: Option<LastSet>, value: f64, slope: Option<f64>, sent: bool) -> Self {
        Self {
            value,
            slope: slope.unwrap_or(0.0),
            derivative_sent: sent || last.is_some_and(|l| l.derivative_sent),
        }
    }
}

/// Whether an input last set to `last` must be set to `value` (it holds another value, or it
/// ramped over the last step and so moved), and whether its `slope` (None: an input without
/// derivatives) must be sent (it differs from zero now or did in the last step, or the input
/// never had one).
fn must_set(last: Option<LastSet>, value: f64, slope: Option<f64>) -> (bool, bool) {
    match last {
        None => (true, slope.is_some()),
        Some(l) => (
            l.slope != 0.0 || l.value.to_bits() != value.to_bits(),
            slope.is_some_and(|s| s != 0.0 || l.slope != 0.0 || !l.derivative_sent),
        ),
    }
}

/// A signal driving an input, in a run.
struct Drive {
    /// Its index in the master's signals.
    index: usize,
    /// Whether its input ramps.
    ramps: bool,
    /// (t, value at t) of the last secant's far end (t NaN: none).
    ahead: (f64, f64),
    /// What its input was last set to.
    set: Option<LastSet>,
    /// Its value and slope at the current exchange.
    now: (f64, Option<f64>),
    /// Whether the signal changes only at `breaks` ([`Signal::changes_only_at_breakpoints`]).
    held: bool,
    /// The times where the signal changes, sorted (for a held one).
    breaks: Vec<f64>,
    /// The span [from, to) between two breaks that holds the last exchange, when that one
    /// found the input already set: the exchanges in it have nothing to evaluate or set.
    quiet: (f64, f64),
}

impl Drive {
    /// Whether the exchange at `t` has nothing to do (see [`Drive::quiet`]).
    fn is_quiet(&self, t: f64) -> bool {
        self.quiet.0 <= t && t < self.quiet.1
    }

    /// Records that the exchange at `t` found the input already set: quiet until the next
    /// break, for a signal that changes only at its breaks.
    fn settled(&mut self, t: f64) {
        if self.held {
            self.quiet = quell_control::continuous::span_between(&self.breaks, t);
        }
    }
}

/// One run's state.
struct Run<'m, 'a> {
    m: &'m Master<'a>,
    e: Experiment,
    steps: u64,
    needed: Vec<bool>,
    transfers: Vec<Transfer>,
    /// Per connection transfer, what its target was last set to.
    transfer_set: Vec<Option<LastSet>>,
    /// The signals driving inputs of FMUs that take part.
    signals: Vec<Drive>,
    /// The time of the current exchange's [`Drive::now`] (NaN: none yet).
    signal_now_at: f64,
    /// The Real signals grouped by FMU; the others are set one by one.
    signal_groups: Vec<SignalGroup>,
    sources: Vec<Source>,
    /// The recorded Reals read from FMUs, grouped by FMU.
    record_groups: Vec<RecordGroup>,
    /// As `record_groups`, of the columns the sink wants left limits of.
    left_groups: Vec<RecordGroup>,
    /// Per recorded source, whether the sink wants its left limit.
    left_wanted: Vec<bool>,
    /// The recorded sources not read by a record group: signals and non-Real ports.
    singles: Vec<usize>,
    instances: Vec<Option<Instance>>,
    row: Vec<Sample>,
    rows: u64,
    warnings: Vec<String>,
}

impl<'m, 'a> Run<'m, 'a> {
    fn new(m: &'m Master<'a>, e: &Experiment) -> Result<Self, MasterError> {
        let steps = e.steps()?;
        let needed = m.needed();
        let active: Vec<usize> = (0..m.connections.len())
            .filter(|&c| needed[m.connections[c].target.fmu])
            .collect();
        let order = match e.order {
            Order::GaussSeidel => m.transfer_order(&active)?,
            Order::Jacobi => active,
        };
        let ramps = |port: Port| -> bool {
            e.coupling == Coupling::Ramp
                && port.ty == TypeKey::Real
                && m.fmus[port.fmu]
                    .description
                    .co_simulation
                    .as_ref()
                    .is_some_and(|cs| cs.can_interpolate_inputs)
                && m.variable(port)
                    .is_some_and(|v| v.variability() == Variability::Continuous)
        };
        let transfers: Vec<Transfer> = order
            .into_iter()
            .map(|c| {
                let Connection { source, target, .. } = m.connections[c];
                Transfer {
                    connection: c,
                    ramp: ramps(target),
                    derivative: m.fmus[source.fmu]
                        .description
                        .co_simulation
                        .as_ref()
                        .is_some_and(|cs| cs.max_output_derivative_order >= 1),
                    previous: None,
                }
            })
            .collect();
        let signals: Vec<Drive> = (0..m.signals.len())
            .filter(|&i| needed[m.signals[i].0.fmu])
            .map(|i| {
                let signal = &m.signals[i].1;
                let mut breaks = Vec::new();
                let mut held = signal.changes_only_at_breakpoints();
                if held {
                    signal.breakpoints(e.start, e.stop, &mut breaks);
                    // A list cut short at its limit may miss a change.
                    held = breaks.len() < MAX_BREAKPOINTS;
                    breaks.sort_by(f64::total_cmp);
                }
                Drive {
                    index: i,
                    ramps: ramps(m.signals[i].0),
                    ahead: (f64::NAN, 0.0),
                    set: None,
                    now: (0.0, None),
                    held,
                    breaks,
                    quiet: (f64::NAN, f64::NAN),
                }
            })
            .collect();
        let sources: Vec<Source> = m
            .record
            .iter()
            .map(|(_, port)| {
                if let Some(i) = m.signals.iter().position(|(p, _, _)| p == port) {
                    Source::Signal(i, port.ty, signals.iter().position(|d| d.index == i))
                } else if let Some(v) = m.fixed_value(*port).filter(|_| !needed[port.fmu]) {
                    Source::Constant(v)
                } else if let Some(c) = m.connections.iter().find(|c| c.target == *port) {
                    if needed[port.fmu] {
                        Source::Port(*port)
                    } else {
                        Source::Port(c.source)
                    }
                } else {
                    Source::Port(*port)
                }
            })
            .collect();
        let mut signal_groups: Vec<SignalGroup> = Vec::new();
        for (k, d) in signals.iter().enumerate() {
            let port = m.signals[d.index].0;
            if port.ty != TypeKey::Real {
                continue;
            }
            let group = match signal_groups.iter().position(|g| g.fmu == port.fmu) {
                Some(g) => &mut signal_groups[g],
                None => {
                    signal_groups.push(SignalGroup {
                        fmu: port.fmu,
                        members: Vec::new(),
                        vrs: Vec::new(),
                        values: Vec::new(),
                        slope_vrs: Vec::new(),
                        slopes: Vec::new(),
                        orders: Vec::new(),
                    });
                    signal_groups.last_mut().expect("just pushed")
                }
            };
            group.members.push(k);
        }
        for g in &mut signal_groups {
            let n = g.members.len();
            g.vrs.reserve(n);
            g.values.reserve(n);
            g.slope_vrs.reserve(n);
            g.slopes.reserve(n);
            g.orders = vec![1; n];
        }
        let mut record_groups: Vec<RecordGroup> = Vec::new();
        for (column, source) in sources.iter().enumerate() {
            let Source::Port(port) = source else { continue };
            if port.ty != TypeKey::Real {
                continue;
            }
            match record_groups.iter_mut().find(|g| g.fmu == port.fmu) {
                Some(g) => {
                    g.vrs.push(port.vr);
                    g.columns.push(column);
                    g.values.push(0.0);
                }
                None => record_groups.push(RecordGroup {
                    fmu: port.fmu,
                    vrs: vec![port.vr],
                    columns: vec![column],
                    values: vec![0.0],
                }),
            }
        }
        Ok(Self {
            m,
            e: *e,
            steps,
            needed,
            transfer_set: vec![None; transfers.len()],
            transfers,
            signal_now_at: f64::NAN,
            signal_groups,
            signals,
            singles: (0..sources.len())
                .filter(|&k| !matches!(sources[k], Source::Port(p) if p.ty == TypeKey::Real))
                .collect(),
            record_groups,
            left_groups: Vec::new(),
            left_wanted: vec![false; sources.len()],
            sources,
            instances: Vec::new(),
            row: Vec::with_capacity(m.record.len()),
            rows: 0,
            warnings: Vec::new(),
        })
    }

    fn inst(&self, fmu: usize) -> &Instance {
        self.instances[fmu]
            .as_ref()
            .expect("only needed FMUs are used")
    }

    fn check<T>(&self, fmu: usize, time: f64, r: Result<T, CallError>) -> Result<T, MasterError> {
        call(&self.m.names, fmu, time, r)
    }

    fn execute(mut self, sink: &mut dyn Sink) -> Result<Outcome, MasterError> {
        let m = self.m;
        let mut columns = vec!["time".to_string()];
        columns.extend(m.record.iter().map(|(n, _)| n.clone()));
        sink.columns(&columns).map_err(MasterError::Sink)?;
        let t0 = self.e.start;
        for i in 0..m.fmus.len() {
            if !self.needed[i] {
                self.instances.push(None);
                continue;
            }
            let inst = call(&m.names, i, t0, m.fmus[i].instantiate(&m.names[i]))?;
            let tolerance = self.e.tolerance.or_else(|| {
                m.fmus[i]
                    .description
                    .default_experiment
                    .as_ref()
                    .and_then(|d| d.tolerance)
            });
            call(
                &m.names,
                i,
                t0,
                inst.setup_experiment(tolerance, t0, Some(self.e.stop)),
            )?;
            self.instances.push(Some(inst));
        }
        for (port, value, label) in &m.parameters {
            if !self.needed[port.fmu] {
                continue;
            }
            let inst = self.inst(port.fmu);
            let r = match (port.ty, value) {
                (TypeKey::Real, Value::Real(x)) => inst.set_real(&[port.vr], &[*x]),
                (TypeKey::Real, Value::Integer(x)) => inst.set_real(&[port.vr], &[*x as f64]),
                (TypeKey::Integer, Value::Integer(x)) => {
                    let x = i32::try_from(*x).map_err(|_| {
                        MasterError::Value(format!("\"{label}\" = {x} does not fit an fmi2Integer"))
                    })?;
                    inst.set_integer(&[port.vr], &[x])
                }
                (TypeKey::Boolean, Value::Boolean(b)) => inst.set_boolean(&[port.vr], &[*b]),
                (TypeKey::String, Value::String(s)) => inst.set_string(&[port.vr], &[s.as_str()]),
                _ => unreachable!("checked in parameter()"),
            };
            self.check(port.fmu, t0, r).map_err(|e| match e {
                MasterError::Call { fmu, time, error } => MasterError::Value(format!(
                    "parameter \"{label}\" = {value} refused by FMU \"{fmu}\" at t = {time}: {error}"
                )),
                other => other,
            })?;
        }
        for i in 0..m.fmus.len() {
            if self.needed[i] {
                let r = self.inst(i).enter_initialization_mode();
                self.check(i, t0, r)?;
            }
        }
        self.set_signals(t0, false)?;
        // Connected inputs start at their sources' outputs at t0 (feedthrough order).
        let initial: Vec<usize> = self.transfers.iter().map(|t| t.connection).collect();
        let order = if self.e.order == Order::Jacobi {
            let needed_active: Vec<usize> = initial.clone();
            m.transfer_order(&needed_active).unwrap_or(initial)
        } else {
            initial
        };
        for c in order {
            let Connection { source, target, .. } = m.connections[c];
            self.transfer_value(source, target, t0)?;
        }
        for i in 0..m.fmus.len() {
            if self.needed[i] {
                let r = self.inst(i).exit_initialization_mode();
                self.check(i, t0, r)?;
            }
        }
        let h = self.e.step;
        let after_step = self.e.recording == Recording::AfterStep;
        let mut jacobi = vec![(0.0, 0.0); self.transfers.len()];
        if !after_step {
            for column in sink.left_columns() {
                if let Some(wanted) = self.left_wanted.get_mut(column) {
                    *wanted = true;
                }
            }
            self.left_groups = self
                .record_groups
                .iter()
                .filter_map(|g| {
                    let keep: Vec<usize> = (0..g.vrs.len())
                        .filter(|&j| self.left_wanted[g.columns[j]])
                        .collect();
                    (!keep.is_empty()).then(|| RecordGroup {
                        fmu: g.fmu,
                        vrs: keep.iter().map(|&j| g.vrs[j]).collect(),
                        columns: keep.iter().map(|&j| g.columns[j]).collect(),
                        values: vec![0.0; keep.len()],
                    })
                })
                .collect();
        }
        let left_limits = self.left_wanted.contains(&true);
        for n in 0..=self.steps {
            let t = t0 + n as f64 * h;
            if left_limits && n > 0 {
                self.sample_into(t, true)?;
                sink.left(t, &self.row).map_err(MasterError::Sink)?;
            }
            match self.e.order {
                Order::GaussSeidel => {
                    self.set_signals(t, true)?;
                    for k in 0..self.transfers.len() {
                        let (v, d) = self.read(k, t)?;
                        self.write(k, t, v, d)?;
                    }
                }
                Order::Jacobi => {
                    for (k, slot) in jacobi.iter_mut().enumerate() {
                        *slot = self.read_jacobi(k, t)?;
                    }
                    self.set_signals(t, true)?;
                    for (k, (v, d)) in jacobi.iter().enumerate() {
                        self.write(k, t, *v, *d)?;
                    }
                }
            }
            if !after_step || n == 0 {
                self.sample(t, sink)?;
            }
            if n == self.steps {
                break;
            }
            for i in 0..m.fmus.len() {
                if !self.needed[i] {
                    continue;
                }
                match self.inst(i).do_step(t, h) {
                    Ok(status) => {
                        if status == crate::import::Status::Warning {
                            self.collect_warnings(i, t);
                        }
                    }
                    Err(error) if error.status == crate::import::Status::Discard => {
                        let inst = self.inst(i);
                        let terminated = inst.get_boolean_status(3).unwrap_or(false);
                        if !terminated {
                            return Err(MasterError::Call {
                                fmu: m.names[i].clone(),
                                time: t,
                                error,
                            });
                        }
                        let at = inst.get_real_status(2).unwrap_or(t);
                        self.sample(at, sink)?;
                        self.terminate(at);
                        return Ok(self.outcome(Ending::Terminated {
                            fmu: m.names[i].clone(),
                            at,
                        }));
                    }
                    Err(error) => {
                        return Err(MasterError::Call {
                            fmu: m.names[i].clone(),
                            time: t,
                            error,
                        })
                    }
                }
            }
            if after_step {
                self.sample(t0 + (n + 1) as f64 * h, sink)?;
            }
        }
        let t_end = t0 + self.steps as f64 * h;
        for i in 0..m.fmus.len() {
            if self.needed[i] {
                let r = self.inst(i).terminate();
                self.check(i, t_end, r)?;
            }
        }
        Ok(self.outcome(Ending::Completed))
    }

    fn outcome(self, ending: Ending) -> Outcome {
        Outcome {
            ending,
            rows: self.rows,
            warnings: self.warnings,
        }
    }

    fn terminate(&self, at: f64) {
        for i in 0..self.m.fmus.len() {
            if self.needed[i] {
                let _ = self.inst(i).terminate();
            }
        }
        let _ = at;
    }

    fn collect_warnings(&mut self, fmu: usize, t: f64) {
        for message in self.inst(fmu).take_log() {
            if self.warnings.len() < 100 {
                self.warnings.push(format!(
                    "FMU \"{}\" at t = {t}: {}",
                    self.m.names[fmu], message.message
                ));
            }
        }
    }

    /// Sets every signal input at `t` (with slopes over the step for ramped inputs if
    /// `ramp`): per FMU one call for the Real values that change and one for the slopes.
    fn set_signals(&mut self, t: f64, ramp: bool) -> Result<(), MasterError> {
        let h = self.e.step;
        let m = self.m;
        for k in 0..self.signals.len() {
            let d = &mut self.signals[k];
            if d.is_quiet(t) {
                continue;
            }
            let (port, signal, _) = &m.signals[d.index];
            // The value the last step's secant evaluated, when it was taken at this t.
            let value = match d.ahead {
                (at, v) if at.to_bits() == t.to_bits() => v,
                _ => signal.value(t),
            };
            let slope = (ramp && d.ramps).then(|| {
                let (slope, ahead) = signal.step_slope_from(t, h, value);
                d.ahead = ahead.map_or((f64::NAN, 0.0), |v| (t + h, v));
                slope
            });
            d.now = (value, slope);
            if port.ty != TypeKey::Real {
                if !must_set(d.set, value, None).0 {
                    d.settled(t);
                    continue;
                }
                let inst = self.inst(port.fmu);
                let r = match port.ty {
                    TypeKey::Integer => inst.set_integer(&[port.vr], &[value.round() as i32]),
                    TypeKey::Boolean => inst.set_boolean(&[port.vr], &[value != 0.0]),
                    TypeKey::Real | TypeKey::String => unreachable!("refused in drive()"),
                };
                self.check(port.fmu, t, r)?;
                self.signals[k].set = Some(LastSet::after(None, value, None, false));
            }
        }
        self.signal_now_at = t;
        let mut groups = std::mem::take(&mut self.signal_groups);
        let result = groups
            .iter_mut()
            .try_for_each(|g| self.set_signal_group(g, t));
        self.signal_groups = groups;
        result
    }

    /// Sets the Real signal inputs of one FMU that change (see [`must_set`]).
    fn set_signal_group(&mut self, g: &mut SignalGroup, t: f64) -> Result<(), MasterError> {
        g.vrs.clear();
        g.values.clear();
        g.slope_vrs.clear();
        g.slopes.clear();
        for &k in &g.members {
            let d = &mut self.signals[k];
            if d.is_quiet(t) {
                continue;
            }
            let vr = self.m.signals[d.index].0.vr;
            let (value, slope) = d.now;
            let last = d.set;
            let (set_value, set_slope) = must_set(last, value, slope);
            // Settled only once its slope was taken, if it ramps (the first exchange has
            // none).
            if !set_value && !set_slope && (slope.is_some() || !d.ramps) {
                d.settled(t);
            }
            if set_value {
                g.vrs.push(vr);
                g.values.push(value);
            }
            if let Some(slope) = slope.filter(|_| set_slope) {
                g.slope_vrs.push(vr);
                g.slopes.push(slope);
            }
            d.set = Some(LastSet::after(last, value, slope, set_slope));
        }
        let inst = self.inst(g.fmu);
        if !g.vrs.is_empty() {
            self.check(g.fmu, t, inst.set_real(&g.vrs, &g.values))?;
        }
        if !g.slope_vrs.is_empty() {
            let orders = &g.orders[..g.slope_vrs.len()];
            let r = inst.set_real_input_derivatives(&g.slope_vrs, orders, &g.slopes);
            self.check(g.fmu, t, r)?;
        }
        Ok(())
    }

    /// Copies the value of `source` to `target` at `t` (any type, no slope).
    fn transfer_value(&self, source: Port, target: Port, t: f64) -> Result<(), MasterError> {
        let (s, d) = (self.inst(source.fmu), self.inst(target.fmu));
        match source.ty {
            TypeKey::Real => {
                let mut v = [0.0];
                self.check(source.fmu, t, s.get_real_into(&[source.vr], &mut v))?;
                self.check(target.fmu, t, d.set_real(&[target.vr], &v))?;
            }
            TypeKey::Integer => {
                let v = self.check(source.fmu, t, s.get_integer(&[source.vr]))?;
                self.check(target.fmu, t, d.set_integer(&[target.vr], &v))?;
            }
            TypeKey::Boolean => {
                let v = self.check(source.fmu, t, s.get_boolean(&[source.vr]))?;
                self.check(target.fmu, t, d.set_boolean(&[target.vr], &v))?;
            }
            TypeKey::String => {
                let v = self.check(source.fmu, t, s.get_string(&[source.vr]))?;
                let refs: Vec<&str> = v.iter().map(String::as_str).collect();
                self.check(target.fmu, t, d.set_string(&[target.vr], &refs))?;
            }
        }
        Ok(())
    }

    /// Reads transfer `k`'s source (Real: value and slope; other types: copied directly,
    /// returning NaN).
    fn read(&mut self, k: usize, t: f64) -> Result<(f64, f64), MasterError> {
        let Connection { source, target, .. } = self.m.connections[self.transfers[k].connection];
        if source.ty != TypeKey::Real {
            self.transfer_value(source, target, t)?;
            return Ok((f64::NAN, 0.0));
        }
        let s = self.inst(source.fmu);
        let mut v = [0.0];
        self.check(source.fmu, t, s.get_real_into(&[source.vr], &mut v))?;
        let tr = &self.transfers[k];
        let slope = if !tr.ramp {
            0.0
        } else if tr.derivative {
            let mut d = [0.0];
            self.check(
                source.fmu,
                t,
                s.get_real_output_derivatives(&[source.vr], &[1], &mut d),
            )?;
            d[0]
        } else {
            tr.previous.map_or(0.0, |p| (v[0] - p) / self.e.step)
        };
        self.transfers[k].previous = Some(v[0]);
        Ok((v[0], slope))
    }

    /// As [`Run::read`], but non-Real values are read now and written later: they are kept in
    /// the previous-value slot as numbers (Integer, Boolean) or copied at once (String).
    fn read_jacobi(&mut self, k: usize, t: f64) -> Result<(f64, f64), MasterError> {
        let Connection { source, .. } = self.m.connections[self.transfers[k].connection];
        match source.ty {
            TypeKey::Real => self.read(k, t),
            TypeKey::Integer => {
                let v = self.check(
                    source.fmu,
                    t,
                    self.inst(source.fmu).get_integer(&[source.vr]),
                )?;
                Ok((f64::from(v[0]), 0.0))
            }
            TypeKey::Boolean => {
                let v = self.check(
                    source.fmu,
                    t,
                    self.inst(source.fmu).get_boolean(&[source.vr]),
                )?;
                Ok((f64::from(u8::from(v[0])), 0.0))
            }
            TypeKey::String => Ok((f64::NAN, 0.0)),
        }
    }

    fn write(&mut self, k: usize, t: f64, value: f64, slope: f64) -> Result<(), MasterError> {
        let Connection { source, target, .. } = self.m.connections[self.transfers[k].connection];
        let d = self.inst(target.fmu);
        match target.ty {
            TypeKey::Real => {
                let slope = self.transfers[k].ramp.then_some(slope);
                let last = self.transfer_set[k];
                let (set_value, set_slope) = must_set(last, value, slope);
                if set_value {
                    self.check(target.fmu, t, d.set_real(&[target.vr], &[value]))?;
                }
                if let Some(slope) = slope.filter(|_| set_slope) {
                    let r = d.set_real_input_derivatives(&[target.vr], &[1], &[slope]);
                    self.check(target.fmu, t, r)?;
                }
                self.transfer_set[k] = Some(LastSet::after(last, value, slope, set_slope));
            }
            TypeKey::Integer if !value.is_nan() => {
                self.check(target.fmu, t, d.set_integer(&[target.vr], &[value as i32]))?;
            }
            TypeKey::Boolean if !value.is_nan() => {
                self.check(target.fmu, t, d.set_boolean(&[target.vr], &[value != 0.0]))?;
            }
            TypeKey::String if self.e.order == Order::Jacobi => {
                self.transfer_value(source, target, t)?;
            }
            _ => {}
        }
        Ok(())
    }

    fn sample(&mut self, t: f64, sink: &mut dyn Sink) -> Result<(), MasterError> {
        self.sample_into(t, false)?;
        sink.row(t, &self.row).map_err(MasterError::Sink)?;
        self.rows += 1;
        Ok(())
    }

    /// Reads the recorded values at `t` into `self.row`; signals at their left limit if
    /// `left` (the FMUs' values are what they are before the exchange).
    fn sample_into(&mut self, t: f64, left: bool) -> Result<(), MasterError> {
        // The row is overwritten in place (it has one sample per source after the first); a
        // Real goes into a Real slot without dropping and rebuilding the sample.
        let mut row = std::mem::take(&mut self.row);
        if row.len() != self.sources.len() {
            row.resize(self.sources.len(), Sample::Real(0.0));
        }
        let real = |slot: &mut Sample, v: f64| match slot {
            Sample::Real(x) => *x = v,
            other => *other = Sample::Real(v),
        };
        if left {
            for (slot, wanted) in row.iter_mut().zip(&self.left_wanted) {
                if !wanted {
                    real(slot, f64::NAN);
                }
            }
        }
        let groups = if left {
            &mut self.left_groups
        } else {
            &mut self.record_groups
        };
        for g in groups {
            let inst = self.instances[g.fmu]
                .as_ref()
                .expect("only needed FMUs are used");
            call(
                &self.m.names,
                g.fmu,
                t,
                inst.get_real_into(&g.vrs, &mut g.values),
            )?;
            for (column, value) in g.columns.iter().zip(&g.values) {
                real(&mut row[*column], *value);
            }
        }
        for &k in &self.singles {
            if left && !self.left_wanted[k] {
                continue;
            }
            let slot = &mut row[k];
            match &self.sources[k] {
                Source::Signal(i, ty, drive) => {
                    let v = match drive {
                        // The value the exchange at t just set (the same evaluation).
                        Some(d) if !left && self.signal_now_at.to_bits() == t.to_bits() => {
                            self.signals[*d].now.0
                        }
                        _ => {
                            let at = if left { t.next_down() } else { t };
                            self.m.signals[*i].1.value(at)
                        }
                    };
                    match ty {
                        TypeKey::Integer => *slot = Sample::Integer(v.round() as i32),
                        TypeKey::Boolean => *slot = Sample::Boolean(v != 0.0),
                        _ => real(slot, v),
                    }
                }
                Source::Constant(v) => real(slot, *v),
                Source::Port(port) => {
                    let inst = self.inst(port.fmu);
                    *slot = match port.ty {
                        // (Real ports are read by their record group, not here.)
                        TypeKey::Real => {
                            Sample::Real(self.check(port.fmu, t, inst.get_real(&[port.vr]))?[0])
                        }
                        TypeKey::Integer => Sample::Integer(
                            self.check(port.fmu, t, inst.get_integer(&[port.vr]))?[0],
                        ),
                        TypeKey::Boolean => Sample::Boolean(
                            self.check(port.fmu, t, inst.get_boolean(&[port.vr]))?[0],
                        ),
                        TypeKey::String => Sample::String(
                            self.check(port.fmu, t, inst.get_string(&[port.vr]))?
                                .pop()
                                .unwrap_or_default(),
                        ),
                    };
                }
            }
        }
        self.row = row;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::{must_set, LastSet};

    #[test]
    fn an_unchanged_held_input_is_not_set_again() {
        let first = must_set(None, 1.5, None);
        assert_eq!(first, (true, false));
        let last = LastSet::after(None, 1.5, None, false);
        assert_eq!(must_set(Some(last), 1.5, None), (false, false));
        assert_eq!(
            must_set(Some(last), 1.5000000000000002, None),
            (true, false)
        );
        // Bit for bit: -0.0 is another value than 0.0.
        let zero = LastSet::after(None, 0.0, None, false);
        assert_eq!(must_set(Some(zero), -0.0, None), (true, false));
    }

    #[test]
    fn a_ramped_input_gets_its_first_derivative_even_if_zero_and_is_set_after_a_ramp() {
        // The first derivative is sent even when zero (the FMU learns the master ramps).
        assert_eq!(must_set(None, 2.0, Some(0.0)), (true, true));
        let held = LastSet::after(None, 2.0, None, false);
        assert_eq!(must_set(Some(held), 2.0, Some(0.0)), (false, true));
        let sent_zero = LastSet::after(Some(held), 2.0, Some(0.0), true);
        assert_eq!(must_set(Some(sent_zero), 2.0, Some(0.0)), (false, false));
        // A ramp moves the input over the step: value and (zero) slope are sent again.
        let ramped = LastSet::after(Some(sent_zero), 2.0, Some(0.5), true);
        assert_eq!(must_set(Some(ramped), 2.0, Some(0.0)), (true, true));
        let back = LastSet::after(Some(ramped), 2.0, Some(0.0), true);
        assert!(back.derivative_sent);
        assert_eq!(must_set(Some(back), 2.0, Some(0.0)), (false, false));
        assert_eq!(must_set(Some(back), 2.0, Some(-1.0)), (false, true));
    }
}
