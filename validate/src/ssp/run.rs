//! Running an SSP archive (or a folder holding `SystemStructure.ssd`) with Quell's master:
//! its components, connections and first parameter set each, every output recorded.

use super::ssd::{self, ParameterValue, Ssd};
use crate::csv::CsvWriter;
use crate::import::Fmu;
use crate::master::{Coupling, Experiment, Master, Order, Recording, Value};
use std::path::{Component as PathPart, Path, PathBuf};

/// Why an SSP could not be run.
#[derive(Debug, thiserror::Error)]
pub enum SspRunError {
    /// Unpacking or reading the archive.
    #[error("{0}")]
    Archive(String),
    /// The description.
    #[error(transparent)]
    Ssd(#[from] ssd::SsdError),
    /// An FMU of the archive.
    #[error("{0}: component {1}: {2}")]
    Import(String, String, String),
    /// Setting the system up or running it.
    #[error("{0}: {1}")]
    Run(String, String),
}

/// An opened SSP: the description and its FMUs, in the description's order.
pub struct System {
    /// The archive or folder it came from.
    pub source: PathBuf,
    /// The description.
    pub ssd: Ssd,
    /// The components' FMUs.
    pub fmus: Vec<(String, Fmu)>,
    _unpacked: Option<tempfile::TempDir>,
}

/// Settings that override the description's.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// Stop time.
    pub stop: Option<f64>,
    /// Communication step.
    pub step: Option<f64>,
    /// Exchange order.
    pub order: Option<Order>,
    /// Coupling.
    pub coupling: Option<Coupling>,
    /// Recording instant.
    pub recording: Option<Recording>,
}

/// A path inside the archive: relative, no `..`, no scheme.
fn inside(root: &Path, reference: &str, what: &str) -> Result<PathBuf, String> {
    let rel = reference.strip_prefix("./").unwrap_or(reference);
    if rel.contains("://") || rel.starts_with("file:") {
        return Err(format!(
            "{what} \"{reference}\": only paths relative to the description are supported"
        ));
    }
    let path = Path::new(rel);
    if path.components().any(|c| !matches!(c, PathPart::Normal(_))) {
        return Err(format!(
            "{what} \"{reference}\" leaves the archive (absolute or with '..')"
        ));
    }
    Ok(root.join(path))
}

impl System {
    /// Opens `path`: an `.ssp` archive (unpacked safely) or a folder with SystemStructure.ssd.
    pub fn open(path: &Path) -> Result<Self, SspRunError> {
        let label = path.display().to_string();
        let (root, unpacked) = if path.is_dir() {
            (path.to_path_buf(), None)
        } else {
            let dir = tempfile::Builder::new()
                .prefix(&format!("quell-ssp-{}-", std::process::id()))
                .tempdir()
                .map_err(|e| SspRunError::Archive(format!("{label}: a temporary folder: {e}")))?;
            crate::import::unpack::unpack(path, dir.path())
                .map_err(|e| SspRunError::Archive(e.to_string()))?;
            (dir.path().to_path_buf(), Some(dir))
        };
        let ssd_path = root.join("SystemStructure.ssd");
        let size = std::fs::metadata(&ssd_path)
            .map_err(|e| SspRunError::Archive(format!("{label}: SystemStructure.ssd: {e}")))?
            .len();
        if size > ssd::MAX_FILE_BYTES as u64 {
            return Err(SspRunError::Archive(format!(
                "{label}: SystemStructure.ssd: {size} bytes; at most {} are read",
                ssd::MAX_FILE_BYTES
            )));
        }
        let xml = std::fs::read_to_string(&ssd_path)
            .map_err(|e| SspRunError::Archive(format!("{label}: SystemStructure.ssd: {e}")))?;
        let mut ssv = |source: &str| -> Result<String, String> {
            let p = inside(&root, source, "parameter file")?;
            let size = std::fs::metadata(&p).map_err(|e| e.to_string())?.len();
            if size > ssd::MAX_FILE_BYTES as u64 {
                return Err(format!(
                    "{size} bytes; at most {} are read",
                    ssd::MAX_FILE_BYTES
                ));
            }
            std::fs::read_to_string(&p).map_err(|e| e.to_string())
        };
        let ssd = ssd::read(&xml, &format!("{label}: SystemStructure.ssd"), &mut ssv)?;
        let mut fmus = Vec::new();
        for c in &ssd.components {
            let import = |m: String| SspRunError::Import(label.clone(), c.name.clone(), m);
            if c.name.is_empty() || c.name.contains('.') {
                return Err(import(
                    "a component name must be non-empty and hold no '.'".into(),
                ));
            }
            if fmus.iter().any(|(n, _): &(String, Fmu)| *n == c.name) {
                return Err(import("the name is given twice".into()));
            }
            let file = inside(&root, &c.source, "source").map_err(import)?;
            let fmu = Fmu::open(&file).map_err(|e| import(e.to_string()))?;
            if !fmu.problems.is_empty() {
                let list: Vec<String> = fmu.problems.iter().map(|p| p.to_string()).collect();
                return Err(import(format!(
                    "the model description breaks FMI 2.0 rules: {}",
                    list.join("; ")
                )));
            }
            fmus.push((c.name.clone(), fmu));
        }
        Ok(Self {
            source: path.to_path_buf(),
            ssd,
            fmus,
            _unpacked: unpacked,
        })
    }

    /// The experiment: the description's, with `overrides` applied; an error says what is
    /// missing.
    pub fn experiment(&self, overrides: &Overrides) -> Result<Experiment, SspRunError> {
        let fail = |m: &str| SspRunError::Run(self.source.display().to_string(), m.to_string());
        let start = self.ssd.start.unwrap_or(0.0);
        let stop = overrides
            .stop
            .or(self.ssd.stop)
            .ok_or_else(|| fail("the description gives no stopTime; pass --stop"))?;
        let step = overrides.step.or(self.ssd.step).ok_or_else(|| {
            fail("the description gives no step (OSP FixedStepAlgorithm baseStepSize); pass --step")
        })?;
        let order = match (overrides.order, self.ssd.order.as_deref()) {
            (Some(o), _) => o,
            (None, Some("jacobi")) => Order::Jacobi,
            (None, Some("gauss-seidel") | None) => Order::GaussSeidel,
            (None, Some(other)) => {
                return Err(fail(&format!(
                    "annotated order \"{other}\" is not gauss-seidel or jacobi"
                )))
            }
        };
        let coupling = match (overrides.coupling, self.ssd.coupling.as_deref()) {
            (Some(c), _) => c,
            (None, Some("hold")) => Coupling::Hold,
            (None, Some("ramp") | None) => Coupling::Ramp,
            (None, Some(other)) => {
                return Err(fail(&format!(
                    "annotated coupling \"{other}\" is not hold or ramp"
                )))
            }
        };
        let mut e = Experiment::new(start, stop, step);
        e.order = order;
        e.coupling = coupling;
        e.recording = overrides.recording.unwrap_or(Recording::AfterExchange);
        Ok(e)
    }

    /// The master: components, parameters, connections, every output recorded.
    pub fn master(&self) -> Result<Master<'_>, SspRunError> {
        let fail = |m: String| SspRunError::Run(self.source.display().to_string(), m);
        let mut master = Master::new(self.fmus.iter().map(|(n, f)| (n.clone(), f)).collect());
        for c in &self.ssd.components {
            for p in &c.parameters {
                let value = match &p.value {
                    ParameterValue::Real(x) => Value::Real(*x),
                    ParameterValue::Integer(i) => Value::Integer(*i),
                    ParameterValue::Boolean(b) => Value::Boolean(*b),
                    ParameterValue::String(s) => Value::String(s.clone()),
                };
                master
                    .parameter(&format!("{}.{}", c.name, p.name), value)
                    .map_err(|e| {
                        fail(format!("component {}, parameter {}: {e}", c.name, p.name))
                    })?;
            }
        }
        for k in &self.ssd.connections {
            let from = format!("{}.{}", k.start_element, k.start_connector);
            let to = format!("{}.{}", k.end_element, k.end_connector);
            master
                .connect(&from, &to)
                .map_err(|e| fail(format!("connection {from} -> {to}: {e}")))?;
        }
        for (name, _) in &self.fmus {
            master
                .record_outputs(name)
                .map_err(|e| fail(e.to_string()))?;
        }
        Ok(master)
    }

    /// Runs the system into `sink`.
    pub fn run_into(
        &self,
        overrides: &Overrides,
        sink: &mut dyn crate::master::Sink,
    ) -> Result<crate::master::Outcome, SspRunError> {
        let experiment = self.experiment(overrides)?;
        let master = self.master()?;
        master
            .run(&experiment, sink)
            .map_err(|e| SspRunError::Run(self.source.display().to_string(), e.to_string()))
    }

    /// Runs the system and writes its trace to `csv` (a partial trace is kept as
    /// `<csv>.partial.csv` if the run fails).
    pub fn run(
        &self,
        overrides: &Overrides,
        csv: &Path,
    ) -> Result<crate::master::Outcome, SspRunError> {
        let fail = |m: String| SspRunError::Run(self.source.display().to_string(), m);
        let mut sink = CsvWriter::create(csv).map_err(fail)?;
        let outcome = self.run_into(overrides, &mut sink);
        let finished = sink.finish(outcome.is_ok());
        let outcome = outcome?;
        finished.map_err(fail)?;
        Ok(outcome)
    }
}
