//! The co-simulation master: fixed communication step, connections by variable name, signal
//! sources, Gauss-Seidel or Jacobi exchange.
//!
//! Times are t_n = t0 + n·h, never accumulated sums. Per communication point t_n:
//!
//! * **Gauss-Seidel**: signal inputs are set to their values at t_n; connections are then
//!   transferred in an order that respects direct feedthrough (an output is read only after
//!   every connected input it depends on, per ModelStructure, has been set at t_n; a cycle of
//!   feedthrough dependencies is an algebraic loop and an error); the recorded variables are
//!   read; every FMU steps from t_n to t_{n+1}.
//! * **Jacobi** (libcosim's fixed-step algorithm): every connected output is read first, with
//!   the inputs of the previous exchange still in place; then signals and connections are set
//!   at t_n; recording and stepping follow as above.

use crate::import::{CallError, Fmu, Instance};
use crate::signal::Signal;
use quell_modeldescription::{Causality, ScalarType};
use std::collections::{BTreeMap, BTreeSet};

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
        "algebraic loop: the outputs of connections {0:?} depend directly on each other's inputs"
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
}

/// A variable of one FMU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Port {
    /// Index of the FMU.
    pub fmu: usize,
    /// Value reference.
    pub vr: u32,
}

/// A simulation result: column names (first "time") and rows.
#[derive(Debug, Clone, PartialEq)]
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

/// When the recorded values are read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Recording {
    /// At t_n after the exchange of t_n: outputs reflect the inputs of the same instant.
    #[default]
    AfterExchange,
    /// At t_{n+1} right after the step, before the exchange of t_{n+1} (the row at t0 is read
    /// after the first exchange). This is how FMPy's `simulate_fmu` and libcosim's observers
    /// sample; use it to compare traces with them.
    AfterStep,
}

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
}

impl Experiment {
    /// Number of steps: (stop − start)/h, which must be a whole number up to 1e-9.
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
        if (n - n.round()).abs() > 1e-9 * n.max(1.0) {
            return Err(MasterError::Settings(format!(
                "(stop − start)/step = {n} is not a whole number of steps"
            )));
        }
        Ok(n.round() as u64)
    }
}

/// A co-simulation set up from named FMUs.
pub struct Master<'a> {
    names: Vec<String>,
    fmus: Vec<&'a Fmu>,
    parameters: Vec<(Port, ScalarType, Value, String)>,
    connections: Vec<(Port, Port, String)>,
    signals: Vec<(Port, Signal)>,
    record: Vec<(String, Port)>,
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

    /// Resolves "fmu.variable" to a port and the variable's type and causality.
    pub fn resolve(&self, qualified: &str) -> Result<(Port, ScalarType, Causality), MasterError> {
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
            },
            ty,
            v.causality(),
        ))
    }

    /// Sets a parameter (or input start value) before initialization.
    pub fn parameter(&mut self, qualified: &str, value: Value) -> Result<(), MasterError> {
        let (port, ty, _) = self.resolve(qualified)?;
        let fits = matches!(
            (ty, &value),
            (ScalarType::Real, Value::Real(_) | Value::Integer(_))
                | (
                    ScalarType::Integer | ScalarType::Enumeration,
                    Value::Integer(_)
                )
                | (ScalarType::Boolean, Value::Boolean(_))
                | (ScalarType::String, Value::String(_))
        );
        if !fits {
            return Err(MasterError::Value(format!(
                "\"{qualified}\" is a {ty:?} variable; {value:?} does not fit"
            )));
        }
        if let Value::Real(x) = value {
            if !x.is_finite() {
                return Err(MasterError::Value(format!(
                    "\"{qualified}\" = {x} is not finite"
                )));
            }
        }
        self.parameters
            .push((port, ty, value, qualified.to_string()));
        Ok(())
    }

    /// Connects output `from` to input `to` (Real variables).
    pub fn connect(&mut self, from: &str, to: &str) -> Result<(), MasterError> {
        let (source, sty, scause) = self.resolve(from)?;
        let (target, tty, tcause) = self.resolve(to)?;
        if sty != ScalarType::Real || tty != ScalarType::Real {
            return Err(MasterError::Value(format!(
                "connection {from} -> {to}: only Real variables can be connected"
            )));
        }
        if scause != Causality::Output {
            return Err(MasterError::Value(format!(
                "connection {from} -> {to}: {from} is not an output"
            )));
        }
        if tcause != Causality::Input {
            return Err(MasterError::Value(format!(
                "connection {from} -> {to}: {to} is not an input"
            )));
        }
        if self.connections.iter().any(|(_, t, _)| *t == target)
            || self.signals.iter().any(|(p, _)| *p == target)
        {
            return Err(MasterError::Value(format!("{to} is driven twice")));
        }
        self.connections
            .push((source, target, format!("{from} -> {to}")));
        Ok(())
    }

    /// Drives Real input `to` with a signal source.
    pub fn drive(&mut self, to: &str, signal: Signal) -> Result<(), MasterError> {
        let (target, ty, cause) = self.resolve(to)?;
        signal
            .check()
            .map_err(|e| MasterError::Value(format!("signal for {to}: {e}")))?;
        if ty != ScalarType::Real || cause != Causality::Input {
            return Err(MasterError::Value(format!("{to} is not a Real input")));
        }
        if self.connections.iter().any(|(_, t, _)| *t == target)
            || self.signals.iter().any(|(p, _)| *p == target)
        {
            return Err(MasterError::Value(format!("{to} is driven twice")));
        }
        self.signals.push((target, signal));
        Ok(())
    }

    /// Records Real variable `name` (any causality) in the trace.
    pub fn record(&mut self, name: &str) -> Result<(), MasterError> {
        let (port, ty, _) = self.resolve(name)?;
        if ty != ScalarType::Real {
            return Err(MasterError::Value(format!(
                "{name}: only Real variables can be recorded"
            )));
        }
        self.record.push((name.to_string(), port));
        Ok(())
    }

    /// Inputs an output depends on directly, per ModelStructure (absent means all inputs).
    fn feedthrough(&self, port: Port) -> BTreeSet<Port> {
        let fmu = self.fmus[port.fmu];
        let vars = &fmu.description.model_variables.variables;
        let inputs = || {
            vars.iter()
                .filter(|v| v.causality() == Causality::Input)
                .map(|v| Port {
                    fmu: port.fmu,
                    vr: v.value_reference,
                })
                .collect::<BTreeSet<_>>()
        };
        let Some(index) = vars
            .iter()
            .position(|v| v.value_reference == port.vr && v.real.is_some())
        else {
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
                .filter_map(|d| vars.get(*d as usize - 1))
                .filter(|v| v.causality() == Causality::Input)
                .map(|v| Port {
                    fmu: port.fmu,
                    vr: v.value_reference,
                })
                .collect(),
            None => inputs(),
        }
    }

    /// The order in which connections are transferred under Gauss-Seidel.
    fn transfer_order(&self) -> Result<Vec<usize>, MasterError> {
        let targets: BTreeSet<Port> = self.connections.iter().map(|(_, t, _)| *t).collect();
        let mut ready: BTreeSet<Port> = BTreeSet::new();
        let mut pending: Vec<usize> = (0..self.connections.len()).collect();
        let mut order = Vec::new();
        while !pending.is_empty() {
            let before = pending.len();
            pending.retain(|&c| {
                let (source, target, _) = self.connections[c];
                let blocked = self
                    .feedthrough(source)
                    .iter()
                    .any(|dep| targets.contains(dep) && !ready.contains(dep));
                if blocked {
                    return true;
                }
                ready.insert(target);
                order.push(c);
                false
            });
            if pending.len() == before {
                return Err(MasterError::AlgebraicLoop(
                    pending
                        .iter()
                        .map(|c| self.connections[*c].2.clone())
                        .collect(),
                ));
            }
        }
        Ok(order)
    }

    fn call<T>(&self, fmu: usize, time: f64, r: Result<T, CallError>) -> Result<T, MasterError> {
        r.map_err(|error| MasterError::Call {
            fmu: self.names[fmu].clone(),
            time,
            error,
        })
    }

    /// Instantiates, initializes and runs the co-simulation; returns the recorded trace.
    pub fn run(&self, experiment: &Experiment) -> Result<Trace, MasterError> {
        let steps = experiment.steps()?;
        let order = match experiment.order {
            Order::GaussSeidel => self.transfer_order()?,
            Order::Jacobi => (0..self.connections.len()).collect(),
        };
        let t0 = experiment.start;
        let mut instances = Vec::new();
        for (i, fmu) in self.fmus.iter().enumerate() {
            let inst = self.call(i, t0, fmu.instantiate(&self.names[i]))?;
            self.call(
                i,
                t0,
                inst.setup_experiment(None, t0, Some(experiment.stop)),
            )?;
            instances.push(inst);
        }
        for (port, ty, value, _) in &self.parameters {
            let inst: &Instance = &instances[port.fmu];
            let r = match (ty, value) {
                (ScalarType::Real, Value::Real(x)) => inst.set_real(&[port.vr], &[*x]),
                (ScalarType::Real, Value::Integer(x)) => inst.set_real(&[port.vr], &[*x as f64]),
                (_, Value::Integer(x)) => match i32::try_from(*x) {
                    Ok(x) => inst.set_integer(&[port.vr], &[x]),
                    Err(_) => {
                        return Err(MasterError::Value(format!(
                            "{x} does not fit an fmi2Integer"
                        )))
                    }
                },
                (_, Value::Boolean(b)) => inst.set_boolean(&[port.vr], &[*b]),
                (_, Value::String(s)) => inst.set_string(&[port.vr], &[s.as_str()]),
                (_, Value::Real(_)) => unreachable!("checked in parameter()"),
            };
            self.call(port.fmu, t0, r)?;
        }
        for (i, inst) in instances.iter().enumerate() {
            self.call(i, t0, inst.enter_initialization_mode())?;
        }
        self.set_signals(&instances, t0)?;
        for (i, inst) in instances.iter().enumerate() {
            self.call(i, t0, inst.exit_initialization_mode())?;
        }
        let mut columns = vec!["time".to_string()];
        columns.extend(self.record.iter().map(|(n, _)| n.clone()));
        let mut rows = Vec::with_capacity(steps as usize + 1);
        let mut values = vec![0.0; self.connections.len()];
        for n in 0..=steps {
            let t = t0 + n as f64 * experiment.step;
            match experiment.order {
                Order::GaussSeidel => {
                    self.set_signals(&instances, t)?;
                    for &c in &order {
                        let (source, target, _) = self.connections[c];
                        let v =
                            self.call(source.fmu, t, instances[source.fmu].get_real(&[source.vr]))?;
                        self.call(
                            target.fmu,
                            t,
                            instances[target.fmu].set_real(&[target.vr], &v),
                        )?;
                    }
                }
                Order::Jacobi => {
                    for &c in &order {
                        let (source, _, _) = self.connections[c];
                        values[c] =
                            self.call(source.fmu, t, instances[source.fmu].get_real(&[source.vr]))?
                                [0];
                    }
                    self.set_signals(&instances, t)?;
                    for &c in &order {
                        let (_, target, _) = self.connections[c];
                        self.call(
                            target.fmu,
                            t,
                            instances[target.fmu].set_real(&[target.vr], &[values[c]]),
                        )?;
                    }
                }
            }
            let after_step = experiment.recording == Recording::AfterStep;
            if !after_step || n == 0 {
                rows.push(self.sample(&instances, t)?);
            }
            if n < steps {
                for (i, inst) in instances.iter().enumerate() {
                    self.call(i, t, inst.do_step(t, experiment.step))?;
                }
                if after_step {
                    rows.push(self.sample(&instances, t0 + (n + 1) as f64 * experiment.step)?);
                }
            }
        }
        let t_end = t0 + steps as f64 * experiment.step;
        for (i, inst) in instances.iter().enumerate() {
            self.call(i, t_end, inst.terminate())?;
        }
        Ok(Trace { columns, rows })
    }

    fn sample(&self, instances: &[Instance], t: f64) -> Result<Vec<f64>, MasterError> {
        let mut row = Vec::with_capacity(self.record.len() + 1);
        row.push(t);
        for (_, port) in &self.record {
            row.push(self.call(port.fmu, t, instances[port.fmu].get_real(&[port.vr]))?[0]);
        }
        Ok(row)
    }

    fn set_signals(&self, instances: &[Instance], t: f64) -> Result<(), MasterError> {
        let mut by_fmu: BTreeMap<usize, (Vec<u32>, Vec<f64>)> = BTreeMap::new();
        for (port, signal) in &self.signals {
            let entry = by_fmu.entry(port.fmu).or_default();
            entry.0.push(port.vr);
            entry.1.push(signal.value(t));
        }
        for (fmu, (vrs, vals)) in by_fmu {
            self.call(fmu, t, instances[fmu].set_real(&vrs, &vals))?;
        }
        Ok(())
    }
}
