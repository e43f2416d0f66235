//! A scenario case as an SSP 1.0 archive: the FMUs the case uses, a signal-source FMU of
//! Quell's own for the case's signals, the connections, the case's parameter values, and
//! the default experiment with the case's step.

use super::ssd::{Component, Connection, Connector, ConnectorType, Parameter, ParameterValue, Ssd};
use crate::import::Fmu;
use crate::scenario::{Case, Scenario};
use quell_modeldescription::{Causality, ScalarType};
use quell_spec::source::{SignalSourceSpec, SourceOutput};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Why a case could not be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The scenario or its FMUs.
    #[error(transparent)]
    Scenario(#[from] crate::scenario::ScenarioError),
    /// The case does not fit an SSP.
    #[error("scenario {0}, case {1}: {2}")]
    Case(String, String, String),
    /// The signal source could not be packaged.
    #[error(transparent)]
    Package(#[from] quell_package::Error),
    /// The archive could not be written.
    #[error("{0}")]
    Write(String),
}

/// What an export wrote.
#[derive(Debug, Clone)]
pub struct Exported {
    /// The archive.
    pub archive: PathBuf,
    /// The description inside it.
    pub ssd: Ssd,
    /// The signal source's component name (None when the case drives no input).
    pub source: Option<String>,
}

fn split(q: &str) -> (&str, &str) {
    q.split_once('.').unwrap_or((q, ""))
}

/// The output name of the signal source for input `fmu.var`.
fn output_name(qualified: &str) -> String {
    let name: String = qualified
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if name.starts_with(|c: char| c.is_ascii_digit()) {
        format!("_{name}")
    } else {
        name
    }
}

fn connector_type(v: &quell_modeldescription::ScalarVariable) -> ConnectorType {
    match v.scalar_type() {
        Some(ScalarType::Real) => ConnectorType::Real,
        Some(ScalarType::Integer | ScalarType::Enumeration) => ConnectorType::Integer,
        Some(ScalarType::Boolean) => ConnectorType::Boolean,
        Some(ScalarType::String) => ConnectorType::String,
        None => ConnectorType::Unspecified,
    }
}

fn kind(c: Option<Causality>) -> &'static str {
    match c {
        Some(Causality::Input) => "input",
        Some(Causality::Output) => "output",
        Some(Causality::Parameter) => "parameter",
        Some(Causality::CalculatedParameter) => "calculatedParameter",
        _ => "output",
    }
}

/// Exports `case` of `scenario` (FMUs from `fmu_dir`, the signal-source binary from
/// `binary_dir`) into the archive `target`.
pub fn export(
    scenario: &Scenario,
    case: &Case,
    fmu_dir: &Path,
    binary_dir: &Path,
    target: &Path,
) -> Result<Exported, ExportError> {
    let fail = |m: String| ExportError::Case(scenario.name.clone(), case.name.clone(), m);
    let fmus = scenario.import(fmu_dir)?;
    let crate::scenario::CaseSetup {
        parameters,
        signals,
        connections,
    } = scenario.setup(case);
    // The FMUs the case uses: connected or driven by a signal.
    let mut used: Vec<String> = Vec::new();
    for q in connections.iter().flatten().chain(signals.keys()) {
        let (f, _) = split(q);
        if !fmus.contains_key(f) {
            return Err(fail(format!("\"{q}\" names no FMU of the scenario")));
        }
        if !used.iter().any(|u| u == f) {
            used.push(f.to_string());
        }
    }
    used.sort();
    if let Some(bad) = used.iter().find(|u| u.contains('.')) {
        return Err(fail(format!("FMU name \"{bad}\" holds a '.'")));
    }
    let variable = |q: &str| -> Result<&quell_modeldescription::ScalarVariable, ExportError> {
        let (f, v) = split(q);
        fmus[f]
            .variable(v)
            .ok_or_else(|| fail(format!("FMU \"{f}\" has no variable \"{v}\"")))
    };
    let mut connectors: BTreeMap<String, Vec<Connector>> = BTreeMap::new();
    let add =
        |q: &str, connectors: &mut BTreeMap<String, Vec<Connector>>| -> Result<(), ExportError> {
            let (f, v) = split(q);
            let var = variable(q)?;
            let list = connectors.entry(f.to_string()).or_default();
            if !list.iter().any(|c| c.name == v) {
                list.push(Connector {
                    name: v.to_string(),
                    kind: kind(var.causality).to_string(),
                    ty: connector_type(var),
                });
            }
            Ok(())
        };
    for q in connections.iter().flatten().chain(signals.keys()) {
        add(q, &mut connectors)?;
    }
    for q in &scenario.record {
        if used.iter().any(|u| u == split(q).0) && variable(q)?.causality == Some(Causality::Output)
        {
            add(q, &mut connectors)?;
        }
    }
    let mut component_parameters: BTreeMap<String, Vec<Parameter>> = BTreeMap::new();
    for (q, value) in &parameters {
        let (f, v) = split(q);
        if !used.iter().any(|u| u == f) {
            continue;
        }
        let var = variable(q)?;
        let value = match (var.scalar_type(), value) {
            (Some(ScalarType::Real), toml::Value::Float(x)) => ParameterValue::Real(*x),
            (Some(ScalarType::Real), toml::Value::Integer(i)) => ParameterValue::Real(*i as f64),
            (Some(ScalarType::Integer | ScalarType::Enumeration), toml::Value::Integer(i)) => {
                ParameterValue::Integer(*i)
            }
            (Some(ScalarType::Boolean), toml::Value::Boolean(b)) => ParameterValue::Boolean(*b),
            (Some(ScalarType::String), toml::Value::String(s)) => ParameterValue::String(s.clone()),
            (_, other) => {
                return Err(fail(format!(
                    "parameter \"{q}\" = {other} does not fit its variable's type"
                )))
            }
        };
        component_parameters
            .entry(f.to_string())
            .or_default()
            .push(Parameter {
                name: v.to_string(),
                value,
            });
    }
    let experiment = scenario.experiment(Some(case), &Default::default());
    let mut source_name = None;
    let mut source_file = None;
    let work =
        tempfile::tempdir().map_err(|e| ExportError::Write(format!("a temporary folder: {e}")))?;
    let mut ssd_connections: Vec<Connection> = connections
        .iter()
        .map(|[a, b]| {
            let ((fa, va), (fb, vb)) = (split(a), split(b));
            Connection {
                start_element: fa.to_string(),
                start_connector: va.to_string(),
                end_element: fb.to_string(),
                end_connector: vb.to_string(),
            }
        })
        .collect();
    if !signals.is_empty() {
        let mut name = "signals".to_string();
        while fmus.contains_key(&name) {
            name.push('_');
        }
        let file_name: String = format!("Signals_{}_{}", scenario.name, case.name)
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '_' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        let spec = SignalSourceSpec {
            name: file_name.clone(),
            description: format!(
                "The signals of case {} of scenario {} ({})",
                case.name, scenario.name, scenario.title
            ),
            start: experiment.start,
            stop: experiment.stop,
            step: experiment.step,
            outputs: signals
                .iter()
                .map(|(q, s)| SourceOutput {
                    name: output_name(q),
                    drives: Some(q.clone()),
                    signal: s.clone(),
                })
                .collect(),
        };
        let path = quell_package::package_signal_source(
            &spec,
            Path::new(&format!("{file_name}.toml")),
            binary_dir,
            work.path(),
            std::env::var("QUELL_GENERATION_DATE").ok(),
        )?;
        for o in &spec.outputs {
            let q = o.drives.as_deref().expect("set above");
            let (f, v) = split(q);
            ssd_connections.push(Connection {
                start_element: name.clone(),
                start_connector: o.name.clone(),
                end_element: f.to_string(),
                end_connector: v.to_string(),
            });
        }
        connectors.insert(
            name.clone(),
            spec.outputs
                .iter()
                .map(|o| Connector {
                    name: o.name.clone(),
                    kind: "output".into(),
                    ty: ConnectorType::Real,
                })
                .collect(),
        );
        source_file = Some((name.clone(), format!("resources/{file_name}.fmu"), path));
        source_name = Some(name);
    }
    let mut entries: Vec<(String, Vec<u8>)> = Vec::new();
    let mut components = Vec::new();
    let read = |p: &Path| {
        std::fs::read(p).map_err(|e| ExportError::Write(format!("{}: {e}", p.display())))
    };
    for name in &used {
        let fmu: &Fmu = &fmus[name];
        let file = scenario.fmus[name]
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .ok_or_else(|| fail(format!("FMU \"{name}\" has no file name")))?;
        let source = format!("resources/{file}");
        if !entries.iter().any(|(n, _)| *n == source) {
            entries.push((source.clone(), read(&fmu.source)?));
        }
        components.push(Component {
            name: name.clone(),
            source,
            connectors: connectors.remove(name).unwrap_or_default(),
            parameters: component_parameters.remove(name).unwrap_or_default(),
            parameter_set: Some(case.name.clone()),
        });
    }
    if let Some((name, source, path)) = source_file {
        entries.push((source.clone(), read(&path)?));
        components.push(Component {
            name: name.clone(),
            source,
            connectors: connectors.remove(&name).unwrap_or_default(),
            parameters: Vec::new(),
            parameter_set: None,
        });
    }
    let ssd = Ssd {
        name: format!("{}_{}", scenario.name, case.name),
        system: scenario.name.clone(),
        components,
        connections: ssd_connections,
        start: Some(experiment.start),
        stop: Some(experiment.stop),
        step: Some(experiment.step),
        order: Some(experiment.order.to_string()),
        coupling: Some(experiment.coupling.to_string()),
    };
    entries.insert(0, ("SystemStructure.ssd".into(), ssd.to_xml().into_bytes()));
    let temp = crate::run::temporary_beside(target);
    quell_fmu::package::write_archive(&temp, &entries)
        .map_err(|e| ExportError::Write(e.to_string()))?;
    std::fs::rename(&temp, target).map_err(|e| {
        let _ = std::fs::remove_file(&temp);
        ExportError::Write(format!("{}: {e}", target.display()))
    })?;
    Ok(Exported {
        archive: target.to_path_buf(),
        ssd,
        source: source_name,
    })
}
