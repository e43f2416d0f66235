//! Continuous-time references for scenario cases, computed without the co-simulation.
//!
//! Each FMU of a case is rebuilt in this process from its own resources and the case's
//! parameters, by the same Rust model its binary runs; the model gives its design as a
//! continuous-time block ([`quell_control::continuous`]); the blocks are joined as the
//! scenario connects the FMUs and integrated as one system at a tight tolerance, dead times
//! exact (method of steps). The case's metrics are computed from that solution the same way
//! as from a co-simulation. What differs from the co-simulated metric is then the whole error
//! of the co-simulation at its step: holding or ramping inputs over a step, internal
//! substeps, sampling of the metrics.
//!
//! Linear FMU kinds give linear blocks with dead times; the nonlinear plants, controllers and
//! observers give ODE blocks ([`quell_control::ode_loop`]), joined and integrated the same
//! way. A loop does not mix the two kinds ([`ReferenceError::Unsupported`] names the FMU).

use crate::import::Fmu;
use crate::master::Value;
use crate::metrics::{Accumulator, Metrics};
use crate::scenario::{Case, Scenario};
use crate::signal::Signal;
use quell_control::continuous::{self, Feed, Labeled, Loop, Probe, Quadrature, Settings};
use quell_control::nonlinear::integrate::Tolerance;
use quell_fmu::instance::Instance;
use quell_fmu::{Model, Status};
use std::collections::BTreeMap;

/// Why a case has no reference.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReferenceError {
    /// An FMU of the case has no continuous-time form here.
    #[error("FMU {0}: {1}")]
    Unsupported(String, String),
    /// The case cannot be expressed as a loop of blocks.
    #[error("{0}")]
    Invalid(String),
    /// The integration failed.
    #[error("{0}")]
    Run(String),
}

/// The integrator tolerance of the references.
pub const TOLERANCE: Tolerance = Tolerance {
    rtol: 1e-10,
    atol: 1e-12,
    max_steps: 10_000_000,
};

fn family_of(fmu: &Fmu) -> Result<Option<(quell_spec::Family, String)>, String> {
    let path = fmu.resource_dir().join("spec.toml");
    if !path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let family = quell_spec::family(&text, quell_spec::Role::Controller)
        .or_else(|_| quell_spec::family(&text, quell_spec::Role::Plant))
        .map_err(|e| e.to_string())?;
    Ok(Some((family, text)))
}

/// The continuous-time form of one FMU: a linear block (with dead times) or an ODE block.
enum Form {
    Lti(Box<Labeled>),
    Ode(quell_control::ode_loop::Labeled),
}

impl Form {
    fn inputs(&self) -> &[u32] {
        match self {
            Form::Lti(l) => &l.inputs,
            Form::Ode(l) => &l.inputs,
        }
    }
    fn outputs(&self) -> &[u32] {
        match self {
            Form::Lti(l) => &l.outputs,
            Form::Ode(l) => &l.outputs,
        }
    }
}

/// Builds `M` in process from `fmu`'s resources with `parameters`, initializes it at `start`
/// and returns its continuous form and the current values of the block's input labels.
fn labeled_as<M: Model>(
    fmu: &Fmu,
    parameters: &[(String, Value)],
    start: f64,
    continuous: impl Fn(&M) -> Result<Form, String>,
) -> Result<(Form, Vec<f64>), String> {
    let logged = std::sync::Arc::new(std::sync::Mutex::new(Vec::<String>::new()));
    let sink = logged.clone();
    let logger = Box::new(move |_: Status, _: &str, message: &str| {
        if let Ok(mut l) = sink.lock() {
            if l.len() < 20 {
                l.push(message.to_string());
            }
        }
    });
    let mut inst = Instance::<M>::new(
        "reference",
        &fmu.description.guid,
        &fmu.resource_uri(),
        logger,
        false,
    )?;
    let fail = |what: &str, logged: &std::sync::Mutex<Vec<String>>| {
        let log = logged.lock().map(|l| l.join("; ")).unwrap_or_default();
        format!("{what} failed: {log}")
    };
    if inst.setup_experiment(None, start, None) != Status::Ok {
        return Err(fail("fmi2SetupExperiment", &logged));
    }
    for (name, value) in parameters {
        let v = fmu
            .variable(name)
            .ok_or_else(|| format!("no variable {name}"))?;
        let vr = [v.value_reference];
        let status = match value {
            Value::Real(x) if v.real.is_some() => inst.set_real(&vr, |_| *x),
            Value::Integer(x) if v.real.is_some() => inst.set_real(&vr, |_| *x as f64),
            Value::Integer(x) => match i32::try_from(*x) {
                Ok(x) => inst.set_integer(&vr, |_| x),
                Err(_) => return Err(format!("{name} = {x} does not fit an fmi2Integer")),
            },
            Value::Boolean(b) => inst.set_boolean(&vr, |_| *b),
            Value::String(s) => inst.set_string(&vr, std::slice::from_ref(s)),
            Value::Real(x) => return Err(format!("{name} = {x}: not a Real variable")),
        };
        if status != Status::Ok {
            return Err(fail(&format!("setting {name}"), &logged));
        }
    }
    if inst.enter_initialization_mode() != Status::Ok
        || !matches!(
            inst.exit_initialization_mode(),
            Status::Ok | Status::Warning
        )
    {
        return Err(fail("initialization", &logged));
    }
    let model = inst.model().ok_or("no model after initialization")?;
    let labeled = continuous(model)?;
    let mut values = vec![0.0; labeled.inputs().len()];
    if inst.get_real(labeled.inputs(), &mut values) != Status::Ok {
        return Err(fail("reading the inputs", &logged));
    }
    Ok((labeled, values))
}

/// The continuous form of `fmu` with `parameters`, and its inputs' current values.
fn labeled(
    fmu: &Fmu,
    parameters: &[(String, Value)],
    start: f64,
) -> Result<(Form, Vec<f64>), String> {
    use quell_spec::Family;
    let name = fmu.description.model_name.as_str();
    match family_of(fmu)? {
        None if name == "FopdtImcMdob" => {
            labeled_as::<quell_controllers::FopdtImcMdob>(fmu, parameters, start, |m| {
                quell_controllers::FopdtImcMdob::continuous(m).map(|l| Form::Lti(Box::new(l)))
            })
        }
        None if name == "FopdtPlant" => {
            labeled_as::<quell_plants::FopdtPlantFmu>(fmu, parameters, start, |m| {
                quell_plants::FopdtPlantFmu::continuous(m).map(|l| Form::Lti(Box::new(l)))
            })
        }
        None => Err("not a Quell FMU (no spec and not a built-in model)".into()),
        Some((family, _)) => match family {
            Family::SisoController => {
                labeled_as::<quell_controllers::SisoSpecController>(fmu, parameters, start, |m| {
                    quell_controllers::SisoSpecController::continuous(m)
                        .map(|l| Form::Lti(Box::new(l)))
                })
            }
            Family::MimoController => {
                labeled_as::<quell_controllers::MimoSpecController>(fmu, parameters, start, |m| {
                    quell_controllers::MimoSpecController::continuous(m)
                        .map(|l| Form::Lti(Box::new(l)))
                })
            }
            Family::SisoPlant => {
                labeled_as::<quell_plants::SisoSpecPlant>(fmu, parameters, start, |m| {
                    quell_plants::SisoSpecPlant::continuous(m).map(|l| Form::Lti(Box::new(l)))
                })
            }
            Family::MimoPlant => {
                labeled_as::<quell_plants::MimoSpecPlant>(fmu, parameters, start, |m| {
                    quell_plants::MimoSpecPlant::continuous(m).map(|l| Form::Lti(Box::new(l)))
                })
            }
            Family::NonlinearController => {
                labeled_as::<quell_controllers::NonlinearSpecController>(
                    fmu,
                    parameters,
                    start,
                    |m| m.ode_block().map(Form::Ode),
                )
            }
            Family::NonlinearPlant => {
                labeled_as::<quell_plants::NonlinearPlant>(fmu, parameters, start, |m| {
                    Ok(Form::Ode(m.ode_block()))
                })
            }
        },
    }
}

fn split(qualified: &str) -> Result<(&str, &str), ReferenceError> {
    qualified
        .split_once('.')
        .ok_or_else(|| ReferenceError::Invalid(format!("\"{qualified}\" is not fmu.variable")))
}

/// The reference metrics of `case` (by metric name), and the number of samples they use.
pub fn reference_metrics(
    scenario: &Scenario,
    case: &Case,
    fmus: &BTreeMap<String, Fmu>,
) -> Result<BTreeMap<String, Metrics>, ReferenceError> {
    let crate::scenario::CaseSetup {
        parameters,
        signals,
        connections,
    } = scenario.setup(case);
    // The FMUs the metrics need: those whose outputs (or connected inputs) they read and,
    // through the connections, every FMU feeding one of those. A metric that reads a driven
    // input reads its signal. An FMU nothing needed reads from (a controller the case leaves
    // unconnected, fed the measurement as an observer) is not integrated: its states would
    // only add to the integrator's work and error control.
    let mut needed: Vec<&str> = Vec::new();
    for m in &scenario.metrics {
        for q in [&m.signal, &m.reference] {
            let (f, _) = split(q)?;
            if !signals.contains_key(q.as_str()) && !needed.contains(&f) {
                needed.push(f);
            }
        }
    }
    let mut links = Vec::new();
    for [a, b] in &connections {
        links.push((split(a)?.0, split(b)?.0));
    }
    while let Some((source, _)) = links
        .iter()
        .find(|(source, target)| needed.contains(target) && !needed.contains(source))
    {
        needed.push(source);
    }
    // In the order the case names them: connections first, then metrics.
    let mut used: Vec<String> = Vec::new();
    let named = connections.iter().flatten().chain(
        scenario
            .metrics
            .iter()
            .flat_map(|m| [&m.signal, &m.reference]),
    );
    for q in named {
        let (f, _) = split(q)?;
        if needed.contains(&f) && !used.iter().any(|u| u == f) {
            used.push(f.to_string());
        }
    }
    let mut blocks = Vec::new();
    let mut index = BTreeMap::new();
    for name in &used {
        let fmu = fmus
            .get(name)
            .ok_or_else(|| ReferenceError::Invalid(format!("no FMU {name}")))?;
        let mut own = Vec::new();
        for (q, v) in &parameters {
            let (f, var) = split(q)?;
            if f == name {
                let value = crate::scenario::value_of(v)
                    .map_err(|e| ReferenceError::Invalid(format!("{q}: {e}")))?;
                own.push((var.to_string(), value));
            }
        }
        let (l, values) = labeled(fmu, &own, scenario.start)
            .map_err(|e| ReferenceError::Unsupported(name.clone(), e))?;
        index.insert(name.clone(), blocks.len());
        blocks.push((name.clone(), fmu, l, values));
    }
    let port = |q: &str, output: bool| -> Result<(usize, usize), ReferenceError> {
        let (f, var) = split(q)?;
        let b = *index
            .get(f)
            .ok_or_else(|| ReferenceError::Invalid(format!("no FMU {f}")))?;
        let (_, fmu, l, _) = &blocks[b];
        let v = fmu
            .variable(var)
            .filter(|v| v.real.is_some())
            .ok_or_else(|| ReferenceError::Invalid(format!("{q} is not a Real variable")))?;
        let labels = if output { l.outputs() } else { l.inputs() };
        labels
            .iter()
            .position(|vr| *vr == v.value_reference)
            .map(|k| (b, k))
            .ok_or_else(|| {
                ReferenceError::Unsupported(
                    f.to_string(),
                    format!("{var} is not a port of its continuous-time block"),
                )
            })
    };
    let signal_list: Vec<(String, Signal)> = signals.into_iter().collect();
    let mut feeds: Vec<Vec<Feed>> = blocks
        .iter()
        .map(|(_, _, _, values)| values.iter().map(|v| Feed::Constant(*v)).collect())
        .collect();
    for (k, (q, _)) in signal_list.iter().enumerate() {
        if let Ok((b, i)) = port(q, false) {
            feeds[b][i] = Feed::Signal(k);
        } else if index.contains_key(split(q)?.0) {
            return Err(ReferenceError::Unsupported(
                split(q)?.0.to_string(),
                format!("{q} is driven but is not a Real input of its block"),
            ));
        }
    }
    for [from, to] in &connections {
        if !index.contains_key(split(to)?.0) {
            continue;
        }
        let (s, o) = port(from, true)?;
        let (b, i) = port(to, false)?;
        feeds[b][i] = Feed::Block {
            block: s,
            output: o,
        };
    }
    let probe = |q: &str| -> Result<Probe, ReferenceError> {
        if let Some(k) = signal_list.iter().position(|(name, _)| name == q) {
            return Ok(Probe::Signal(k));
        }
        port(q, true)
            .map(|(block, output)| Probe::Output { block, output })
            .or_else(|_| port(q, false).map(|(block, input)| Probe::Input { block, input }))
    };
    let mut probes = Vec::new();
    for m in &scenario.metrics {
        probes.push(probe(&m.signal)?);
        probes.push(probe(&m.reference)?);
    }
    let ode = blocks.iter().any(|(_, _, l, _)| matches!(l, Form::Ode(_)));
    if ode {
        if let Some((name, ..)) = blocks.iter().find(|(_, _, l, _)| matches!(l, Form::Lti(_))) {
            return Err(ReferenceError::Unsupported(
                name.clone(),
                "a loop of linear and nonlinear blocks has no joined form here".into(),
            ));
        }
    }
    let mut lti = Vec::new();
    let mut odes = Vec::new();
    for (_, _, l, _) in blocks {
        match l {
            Form::Lti(l) => lti.push(l.block),
            Form::Ode(l) => odes.push(l.block),
        }
    }
    let mut breakpoints = Vec::new();
    for (_, s) in &signal_list {
        s.breakpoints(scenario.start, scenario.stop, &mut breakpoints);
    }
    let evaluate = |k: usize, t: f64| signal_list[k].1.value(t);
    // A list cut short at its limit may miss a held signal's change.
    let held: Vec<bool> = if breakpoints.len() < quell_spec::signal::MAX_BREAKPOINTS {
        signal_list
            .iter()
            .map(|(_, s)| s.changes_only_at_breakpoints())
            .collect()
    } else {
        Vec::new()
    };
    let settings = Settings {
        start: scenario.start,
        stop: scenario.stop,
        tolerance: TOLERANCE,
        // Twenty samples per period of the fastest sinusoid keep the degree-9 history
        // interpolation within about 2e-9 of its amplitude (the integrator then takes one
        // step per sample; at sixteen it often needs two).
        spacing: signal_list
            .iter()
            .filter_map(|(_, s)| s.shortest_period())
            .reduce(f64::min)
            .map(|p| p / 20.0),
    };
    let windows: Vec<(f64, f64)> = scenario
        .metrics
        .iter()
        .map(|m| {
            (
                m.from.unwrap_or(scenario.start).max(scenario.start),
                m.to.unwrap_or(scenario.stop).min(scenario.stop),
            )
        })
        .collect();
    let quadratures: Vec<Quadrature> = windows
        .iter()
        .enumerate()
        .filter(|(_, (from, to))| from < to)
        .map(|(k, (from, to))| Quadrature {
            signal: 2 * k,
            reference: 2 * k + 1,
            from: *from,
            to: *to,
        })
        .collect();
    let run = if ode {
        let lp = quell_control::ode_loop::OdeLoop {
            blocks: odes,
            feeds,
        };
        quell_control::ode_loop::simulate(
            &lp,
            &evaluate,
            &breakpoints,
            &probes,
            &quadratures,
            &settings,
        )
    } else {
        let lp = Loop { blocks: lti, feeds };
        continuous::simulate_with(
            &lp,
            &evaluate,
            &breakpoints,
            &held,
            &probes,
            &quadratures,
            &settings,
        )
    }
    .map_err(|e| ReferenceError::Run(e.to_string()))?;
    let samples = run.samples;
    let mut out = BTreeMap::new();
    for (m_index, m) in scenario.metrics.iter().enumerate() {
        let mut acc = Accumulator::new(
            m.from.unwrap_or(scenario.start),
            m.to.unwrap_or(scenario.stop),
            m.band,
        );
        for s in &samples {
            let (signal, reference) = (s.values[2 * m_index], s.values[2 * m_index + 1]);
            if s.left {
                acc.add_left(s.t, signal, reference);
            } else {
                acc.add(s.t, signal, reference);
            }
        }
        if let Some(mut metrics) = acc.finish() {
            // The integrals to the tolerance, not by the trapezoid over the samples.
            if let Some(k) = quadratures.iter().position(|q| q.signal == 2 * m_index) {
                // Both integrands are ≥ 0; an integral of a vanishing error can come out a
                // rounding below zero (the integrator's weights are not all positive).
                let [iae, ise] = run.integrals[k].map(|v| v.max(0.0));
                let (from, to) = windows[m_index];
                metrics.iae = iae;
                metrics.ise = ise;
                metrics.rmse = (ise / (to - from)).sqrt();
            }
            out.insert(m.name.clone(), metrics);
        }
    }
    Ok(out)
}
