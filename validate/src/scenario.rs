//! Scenario files (TOML): FMUs, parameters, connections, signals, step, stop time, recorded
//! variables, metrics, cases (variants of the base setup) and the thesis's claims.
//!
//! Unknown keys are errors, so a typo never silently changes an experiment.

use crate::csv::CsvWriter;
use crate::import::Fmu;
use crate::master::{
    Coupling, Ending, Experiment, Master, MasterError, Order, Recording, Sample, Sink, Trace, Value,
};
use crate::metrics::{Accumulator, Metrics, METRIC_NAMES};
use crate::signal::Signal;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A metric definition: e = reference − signal over [from, to].
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricSpec {
    /// Name used in claims and tables.
    pub name: String,
    /// Recorded variable judged.
    pub signal: String,
    /// Recorded reference variable.
    pub reference: String,
    /// Window start (default: start time).
    #[serde(default)]
    pub from: Option<f64>,
    /// Window end (default: stop time).
    #[serde(default)]
    pub to: Option<f64>,
    /// Absolute settling band for the settling time (default: 2 % of the largest |reference|
    /// in the window).
    #[serde(default)]
    pub band: Option<f64>,
}

/// A plot of one recorded variable for some cases (a thesis figure).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlotSpec {
    /// File name (without extension) and identifier.
    pub name: String,
    /// Title, e.g. the thesis figure it corresponds to.
    pub title: String,
    /// Recorded variable drawn.
    pub signal: String,
    /// Recorded variable drawn as the reference (from the first case).
    #[serde(default)]
    pub reference: Option<String>,
    /// Cases drawn (default: all).
    #[serde(default)]
    pub cases: Vec<String>,
    /// Draw the error signal − reference of each case instead (the thesis's "observation
    /// error" panels); needs `reference`.
    #[serde(default)]
    pub error: bool,
}

/// A frequency sweep: each listed case rerun with a sine of each frequency on one input,
/// reporting one metric per frequency (the thesis's RMSE-versus-frequency figures).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sweep {
    /// Identifier (file names).
    pub name: String,
    /// Title, e.g. the thesis figure.
    pub title: String,
    /// Cases rerun.
    pub cases: Vec<String>,
    /// The Real input driven by the sine (added to what the case drives it with, if anything).
    pub signal: String,
    /// Sine amplitude.
    pub amplitude: f64,
    /// Angular frequencies in rad/s.
    pub omegas: Vec<f64>,
    /// "metric.kind" reported, e.g. "y1.rmse".
    pub metric: String,
    /// The finest communication step the sweep may choose (default: no bound); each
    /// frequency's step must resolve its sine ([`Scenario::sweep_step`]).
    #[serde(default)]
    pub step: Option<f64>,
}

/// One case: the base setup with some parameters and signals changed.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Case {
    /// Short name (file names, claims).
    pub name: String,
    /// Label for plots and tables.
    pub label: String,
    /// Parameter overrides.
    #[serde(default)]
    pub parameters: BTreeMap<String, toml::Value>,
    /// Signal overrides or additions.
    #[serde(default)]
    pub signals: BTreeMap<String, Signal>,
    /// Connections added for this case (e.g. which controller drives the plant).
    #[serde(default)]
    pub connections: Vec<[String; 2]>,
    /// Exchange order override.
    #[serde(default)]
    pub order: Option<Order>,
    /// Communication step for this case (default: the scenario's), for a case whose
    /// signals are faster than the others' (its README says why).
    #[serde(default)]
    pub step: Option<f64>,
    /// Values the thesis prints for this case, by "metric.kind" (e.g. "tracking.iae").
    #[serde(default)]
    pub thesis: BTreeMap<String, f64>,
}

/// A claim of the thesis checked on the results: metric(smaller) < factor·metric(larger)
/// (factor 1 unless given; e.g. 1.1 for "the perturbed run is at most 10 % worse").
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Claim {
    /// The claim in words, with its source.
    pub text: String,
    /// "metric.kind", e.g. "tracking.iae".
    pub metric: String,
    /// Case expected to have the smaller value (`case` is the same key, for bounds); `"*"`
    /// checks the assertion on every case, one result each.
    #[serde(alias = "case")]
    pub smaller: String,
    /// Case expected to have the larger value (or give `below`).
    #[serde(default)]
    pub larger: Option<String>,
    /// The metric of the larger side, if not `metric` (to compare two observers recorded in
    /// the same case; with no `larger` case the `smaller` case is used).
    #[serde(default)]
    pub larger_metric: Option<String>,
    /// A bound the smaller case's value must stay under, instead of another case (for
    /// statements like "the estimation error is negligible"; the scenario says why the bound).
    #[serde(default)]
    pub below: Option<f64>,
    /// A bound the case's value must stay above (a lower bound, e.g. a minimum settling
    /// time or a margin), instead of another case.
    #[serde(default)]
    pub above: Option<f64>,
    /// Multiplies the larger case's value (default 1).
    #[serde(default = "one")]
    pub factor: f64,
    /// Whether the claim holds in Quell's numbers (default true). A thesis claim that
    /// Quell's numbers contradict stays in the scenario with `holds = false` and the reason in
    /// `note`, so the report shows it and the tests pin the finding.
    #[serde(default = "yes")]
    pub holds: bool,
    /// Why the claim does not hold, where it does not.
    #[serde(default)]
    pub note: Option<String>,
}

fn yes() -> bool {
    true
}

fn ramp() -> Coupling {
    Coupling::Ramp
}

fn one() -> f64 {
    1.0
}

/// A scenario file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Identifier (folder name of the results).
    pub name: String,
    /// The file (or label) it was parsed from, for messages.
    #[serde(skip)]
    pub source: String,
    /// Title for the report.
    pub title: String,
    /// Thesis section and figures reproduced.
    pub thesis: String,
    /// Notes for the report: readings of the thesis, choices made.
    #[serde(default)]
    pub notes: Vec<String>,
    /// Start time.
    #[serde(default)]
    pub start: f64,
    /// Stop time.
    pub stop: f64,
    /// Communication step.
    pub step: f64,
    /// Exchange order.
    #[serde(default)]
    pub order: Order,
    /// When values are recorded.
    #[serde(default)]
    pub recording: Recording,
    /// Held or ramped coupling of the connections (default ramp: second order).
    #[serde(default = "ramp")]
    pub coupling: Coupling,
    /// Relative tolerance passed to every FMU (default: each FMU's own DefaultExperiment
    /// tolerance, if any).
    #[serde(default)]
    pub tolerance: Option<f64>,
    /// Most steps a case may take (default [`crate::master::DEFAULT_MAX_STEPS`]).
    #[serde(default)]
    pub max_steps: Option<u64>,
    /// FMUs by name: path relative to the FMU folder.
    pub fmus: BTreeMap<String, PathBuf>,
    /// Base parameters by "fmu.variable".
    #[serde(default)]
    pub parameters: BTreeMap<String, toml::Value>,
    /// Connections [from, to].
    #[serde(default)]
    pub connections: Vec<[String; 2]>,
    /// Base signals by "fmu.input".
    #[serde(default)]
    pub signals: BTreeMap<String, Signal>,
    /// Recorded variables.
    pub record: Vec<String>,
    /// Interval of the rows written to CSV (metrics always use every communication point);
    /// default: every point.
    #[serde(default)]
    pub output_interval: Option<f64>,
    /// Metrics.
    #[serde(default)]
    pub metrics: Vec<MetricSpec>,
    /// Plots (default: one per metric with every case).
    #[serde(default)]
    pub plots: Vec<PlotSpec>,
    /// Cases (at least one).
    pub cases: Vec<Case>,
    /// Claims (the thesis's) or assertions (a user's acceptance criteria; the same thing,
    /// under either key) checked on the results.
    #[serde(default, alias = "assertions")]
    pub claims: Vec<Claim>,
    /// Frequency sweeps.
    #[serde(default)]
    pub sweeps: Vec<Sweep>,
    /// Gershgorin-band analyses of designed controllers.
    #[serde(default)]
    pub gershgorin: Vec<crate::gershgorin::GershgorinSpec>,
}

/// The parameters, signals and connections a case runs with.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseSetup {
    /// Parameters by "fmu.variable".
    pub parameters: BTreeMap<String, toml::Value>,
    /// Signals by "fmu.input".
    pub signals: BTreeMap<String, Signal>,
    /// Connections [from, to].
    pub connections: Vec<[String; 2]>,
}

/// The swept metric at one frequency, at the step chosen for that frequency, with its step
/// error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepPoint {
    /// Angular frequency in rad/s.
    pub omega: f64,
    /// The communication step `value` is at.
    pub step: f64,
    /// The metric at `step`.
    pub value: f64,
    /// Its estimated step error: from the run at 2·`step`
    /// ([`crate::accuracy::step_error_from_coarser`]), or from the run at `step`/2 as the
    /// accuracy tables give it ([`crate::accuracy::step_error`]) when the loop cannot run at
    /// 2·`step` or that step does not resolve the sine; NaN when the accuracy runs are off.
    pub step_error: f64,
}

impl SweepPoint {
    /// Whether the step error is within the accuracy target, 0.1 % of the value (true when
    /// it was not measured or the value is not a number: nothing to refine on).
    pub fn within_target(&self) -> bool {
        let bound = crate::accuracy::TARGET * self.value.abs();
        !matches!(
            self.step_error.partial_cmp(&bound),
            Some(std::cmp::Ordering::Greater)
        )
    }
}

/// Most halvings of a sweep point's step while its step error exceeds the target.
pub const MAX_SWEEP_REFINEMENTS: usize = 6;

/// One case's sweep: (case name, label, one point per frequency).
pub type SweepSeries = (String, String, Vec<SweepPoint>);

/// The result of a sweep: one series per case.
#[derive(Debug, Clone)]
pub struct SweepResult {
    /// The sweep.
    pub sweep: Sweep,
    /// One series per case.
    pub series: Vec<SweepSeries>,
}

/// Why a scenario could not be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{0}: {1}")]
    Io(String, std::io::Error),
    /// The TOML is invalid.
    #[error("{0}: {1}")]
    Parse(String, String),
    /// The scenario is inconsistent.
    #[error("scenario {0}: {1}")]
    Invalid(String, String),
    /// An FMU could not be imported.
    #[error("scenario {0}: FMU {1}: {2}")]
    Import(String, String, Box<crate::import::ImportError>),
    /// The co-simulation failed.
    #[error("scenario {0}, case {1}: {2}")]
    Run(String, String, Box<MasterError>),
}

/// Results of one case.
#[derive(Debug, Clone)]
pub struct CaseResult {
    /// The case's name.
    pub name: String,
    /// Its label.
    pub label: String,
    /// The trace: every row for runs of up to [`MAX_KEPT_ROWS`] rows (or
    /// [`RunOptions::kept_rows`]), else evenly thinned (first and last rows kept). Metrics
    /// always use every row.
    pub trace: Trace,
    /// Metrics by metric name.
    pub metrics: BTreeMap<String, Metrics>,
    /// Thesis values by "metric.kind".
    pub thesis: BTreeMap<String, f64>,
    /// How the run ended.
    pub ending: Ending,
    /// Warnings the FMUs logged.
    pub warnings: Vec<String>,
}

/// Most rows of a case's trace kept in memory.
pub const MAX_KEPT_ROWS: usize = 1_000_000;

/// Options of one case run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions<'p> {
    /// Another communication step.
    pub step: Option<f64>,
    /// Another exchange order.
    pub order: Option<Order>,
    /// Another recording instant.
    pub recording: Option<Recording>,
    /// Another coupling.
    pub coupling: Option<Coupling>,
    /// Another tolerance.
    pub tolerance: Option<f64>,
    /// Another step limit.
    pub max_steps: Option<u64>,
    /// Stream the rows (thinned to the scenario's output interval if `thin`) to this CSV.
    pub csv: Option<&'p Path>,
    /// Whether the CSV is thinned to the output interval.
    pub thin: bool,
    /// Keep no trace in memory (only the metrics are wanted, as in a parameter sweep).
    pub metrics_only: bool,
    /// Most rows of the kept trace, if not [`MAX_KEPT_ROWS`] (a plot needs no more than it
    /// draws).
    pub kept_rows: Option<usize>,
    /// Told the number of rows so far, every 4096 rows (a progress bar).
    pub progress: Option<RowProgress<'p>>,
}

/// A callback told the number of rows a run has written so far.
#[derive(Clone, Copy)]
pub struct RowProgress<'p>(pub &'p (dyn Fn(u64) + Sync));

impl std::fmt::Debug for RowProgress<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("RowProgress")
    }
}

impl RunOptions<'_> {
    /// The defaults with another communication step.
    pub fn at(step: f64) -> Self {
        Self {
            step: Some(step),
            ..Self::default()
        }
    }
}

/// The sink of a case: metrics from every row, a kept trace, an optional CSV.
struct CaseSink<'p> {
    metrics: Vec<(String, usize, usize, Accumulator)>,
    kept: Trace,
    keep_stride: u64,
    last: Option<Vec<f64>>,
    csv: Option<CsvWriter>,
    csv_stride: u64,
    rows: u64,
    keep: bool,
    progress: Option<RowProgress<'p>>,
}

impl Sink for CaseSink<'_> {
    fn columns(&mut self, names: &[String]) -> Result<(), String> {
        self.kept.columns = names.to_vec();
        match &mut self.csv {
            Some(w) => w.columns(names),
            None => Ok(()),
        }
    }

    fn left_columns(&self) -> Vec<usize> {
        self.metrics
            .iter()
            .flat_map(|(_, signal, reference, _)| [*signal - 1, *reference - 1])
            .collect()
    }

    fn left(&mut self, time: f64, values: &[Sample]) -> Result<(), String> {
        for (_, signal, reference, acc) in &mut self.metrics {
            acc.add_left(
                time,
                values[*signal - 1].number(),
                values[*reference - 1].number(),
            );
        }
        Ok(())
    }

    fn row(&mut self, time: f64, values: &[Sample]) -> Result<(), String> {
        if let Some(p) = self.progress {
            if self.rows.is_multiple_of(4096) {
                (p.0)(self.rows);
            }
        }
        for (_, signal, reference, acc) in &mut self.metrics {
            acc.add(
                time,
                values[*signal - 1].number(),
                values[*reference - 1].number(),
            );
        }
        if let Some(w) = &mut self.csv {
            if self.rows.is_multiple_of(self.csv_stride) {
                w.row(time, values)?;
            }
        }
        if !self.keep {
            self.rows += 1;
            return Ok(());
        }
        // The last row's buffer is reused unless it went into the kept trace.
        let mut row = self
            .last
            .take()
            .unwrap_or_else(|| Vec::with_capacity(values.len() + 1));
        row.clear();
        row.push(time);
        row.extend(values.iter().map(Sample::number));
        if self.rows.is_multiple_of(self.keep_stride) {
            self.kept.rows.push(row);
        } else {
            self.last = Some(row);
        }
        self.rows += 1;
        Ok(())
    }
}

/// A claim with its verdict.
#[derive(Debug, Clone)]
pub struct ClaimResult {
    /// The claim.
    pub claim: Claim,
    /// Values of the two cases.
    pub values: (f64, f64),
    /// Whether it holds.
    pub holds: bool,
}

pub(crate) fn value_of(v: &toml::Value) -> Result<Value, String> {
    match v {
        toml::Value::Float(x) => Ok(Value::Real(*x)),
        toml::Value::Integer(i) => Ok(Value::Integer(*i)),
        toml::Value::Boolean(b) => Ok(Value::Boolean(*b)),
        toml::Value::String(s) => Ok(Value::String(s.clone())),
        other => Err(format!("{other} is not a number, boolean or string")),
    }
}

fn split_metric(s: &str) -> Option<(&str, &str)> {
    s.rsplit_once('.')
}

impl Scenario {
    /// Parses a scenario from TOML text and checks it.
    pub fn parse(text: &str, label: &str) -> Result<Self, ScenarioError> {
        let mut s: Scenario =
            toml::from_str(text).map_err(|e| ScenarioError::Parse(label.into(), e.to_string()))?;
        s.source = label.to_string();
        s.check()?;
        Ok(s)
    }

    /// Loads and checks a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let label = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|e| ScenarioError::Io(label.clone(), e))?;
        Self::parse(&text, &label)
    }

    /// How messages name the scenario: its name and, when loaded from one, its file.
    pub fn label(&self) -> String {
        if self.source.is_empty() || self.source == self.name {
            self.name.clone()
        } else {
            format!("{} ({})", self.name, self.source)
        }
    }

    fn invalid(&self, why: String) -> ScenarioError {
        ScenarioError::Invalid(self.label(), why)
    }

    fn check(&self) -> Result<(), ScenarioError> {
        let safe = |what: &str, name: &str| -> Result<(), ScenarioError> {
            match quell_spec::header::unsafe_file_name(name) {
                Some(why) => Err(self.invalid(format!(
                    "{what} \"{name}\" {why} (it names the results' files and folders)"
                ))),
                None => Ok(()),
            }
        };
        safe("name", &self.name)?;
        self.experiment(None, &RunOptions::default())
            .steps()
            .map_err(|e| self.invalid(e.to_string()))?;
        if let Some(dt) = self.output_interval {
            if !(dt.is_finite() && dt > 0.0) {
                return Err(self.invalid(format!(
                    "output_interval = {dt}; expected a finite interval > 0"
                )));
            }
        }
        for c in &self.cases {
            safe("case", &c.name)?;
            if c.step.is_some() {
                self.experiment(Some(c), &RunOptions::default())
                    .steps()
                    .map_err(|e| self.invalid(format!("case {}: {e}", c.name)))?;
            }
        }
        for p in &self.plots {
            safe("plot", &p.name)?;
        }
        for w in &self.sweeps {
            safe("sweep", &w.name)?;
        }
        for g in &self.gershgorin {
            safe("gershgorin", &g.name)?;
        }
        for m in &self.metrics {
            let from = m.from.unwrap_or(self.start);
            let to = m.to.unwrap_or(self.stop);
            if !(from.is_finite() && to.is_finite() && from < to) {
                return Err(self.invalid(format!(
                    "metric {}: window [{from}, {to}]; expected finite from < to",
                    m.name
                )));
            }
            if let Some(b) = m.band {
                if !(b.is_finite() && b > 0.0) {
                    return Err(self.invalid(format!(
                        "metric {}: band = {b}; expected a finite band > 0",
                        m.name
                    )));
                }
            }
        }
        if self.cases.is_empty() {
            return Err(self.invalid("no [[cases]]".into()));
        }
        for g in &self.gershgorin {
            if !self.fmus.contains_key(&g.controller) {
                return Err(self.invalid(format!(
                    "gershgorin {}: no FMU \"{}\"",
                    g.name, g.controller
                )));
            }
            if !g.holds && g.note.is_none() {
                return Err(self.invalid(format!(
                    "gershgorin {}: holds = false needs a note saying why",
                    g.name
                )));
            }
        }
        let mut names = std::collections::BTreeSet::new();
        for c in &self.cases {
            if !names.insert(c.name.as_str()) {
                return Err(self.invalid(format!("case name \"{}\" is used twice", c.name)));
            }
        }
        for m in &self.metrics {
            for v in [&m.signal, &m.reference] {
                if !self.record.contains(v) {
                    return Err(
                        self.invalid(format!("metric {}: \"{v}\" is not in record", m.name))
                    );
                }
            }
        }
        for plot in &self.plots {
            for v in std::iter::once(&plot.signal).chain(plot.reference.iter()) {
                if !self.record.contains(v) {
                    return Err(
                        self.invalid(format!("plot {}: \"{v}\" is not in record", plot.name))
                    );
                }
            }
            if let Some(c) = plot.cases.iter().find(|c| !names.contains(c.as_str())) {
                return Err(self.invalid(format!("plot {}: no case \"{c}\"", plot.name)));
            }
        }
        for sweep in &self.sweeps {
            let Some((metric, kind)) = split_metric(&sweep.metric) else {
                return Err(self.invalid(format!(
                    "sweep {}: metric must be <metric>.<kind>",
                    sweep.name
                )));
            };
            if !self.metrics.iter().any(|m| m.name == metric) || !METRIC_NAMES.contains(&kind) {
                return Err(self.invalid(format!(
                    "sweep {}: unknown metric {}",
                    sweep.name, sweep.metric
                )));
            }
            if let Some(c) = sweep.cases.iter().find(|c| !names.contains(c.as_str())) {
                return Err(self.invalid(format!("sweep {}: no case \"{c}\"", sweep.name)));
            }
            if let Some(w) = sweep.omegas.iter().find(|w| {
                !(w.is_finite()
                    && **w > 0.0
                    && **w * self.sweep_step(sweep, **w) < 0.5 * std::f64::consts::PI)
            }) {
                return Err(self.invalid(format!(
                    "sweep {}: ω = {w} rad/s is not resolved by the step {} s (need ω·h < π/2: at least four samples per period)",
                    sweep.name,
                    self.sweep_step(sweep, *w)
                )));
            }
            if let Some(s) = sweep.step {
                if !(s.is_finite() && s > 0.0) {
                    return Err(self.invalid(format!(
                        "sweep {}: step = {s}; expected a finite step > 0",
                        sweep.name
                    )));
                }
            }
        }
        for claim in &self.claims {
            for name in std::iter::once(&claim.metric).chain(claim.larger_metric.as_ref()) {
                let Some((metric, kind)) = split_metric(name) else {
                    return Err(self.invalid(format!(
                        "claim \"{}\": metric must be <metric>.<kind>",
                        claim.text
                    )));
                };
                if !self.metrics.iter().any(|m| m.name == metric) || !METRIC_NAMES.contains(&kind) {
                    return Err(self.invalid(format!(
                        "claim \"{}\": unknown metric {} (kinds: {})",
                        claim.text,
                        name,
                        METRIC_NAMES.join(", ")
                    )));
                }
            }
            if !claim.holds && claim.note.is_none() {
                return Err(self.invalid(format!(
                    "claim \"{}\": holds = false needs a note saying why",
                    claim.text
                )));
            }
            if !(claim.factor.is_finite() && claim.factor > 0.0) {
                return Err(self.invalid(format!(
                    "claim \"{}\": factor = {} must be a finite positive number",
                    claim.text, claim.factor
                )));
            }
            let bounds = usize::from(claim.below.is_some()) + usize::from(claim.above.is_some());
            if bounds > 0 && (claim.larger.is_some() || claim.larger_metric.is_some()) {
                return Err(self.invalid(format!(
                    "claim \"{}\": below and above exclude larger and larger_metric",
                    claim.text
                )));
            }
            if bounds > 1 {
                return Err(self.invalid(format!(
                    "claim \"{}\": give below or above, not both (two assertions for a range)",
                    claim.text
                )));
            }
            if let Some(b) = claim.below.or(claim.above).filter(|b| !b.is_finite()) {
                return Err(self.invalid(format!(
                    "claim \"{}\": bound {b}; expected a finite number",
                    claim.text
                )));
            }
            if claim.larger.is_none() && bounds == 0 && claim.larger_metric.is_none() {
                return Err(self.invalid(format!(
                    "claim \"{}\": give larger (a case), larger_metric (another metric), below or above (a bound)",
                    claim.text
                )));
            }
            if claim.smaller == "*" && claim.larger.is_some() {
                return Err(self.invalid(format!(
                    "claim \"{}\": case = \"*\" (every case) takes a bound or larger_metric, not larger",
                    claim.text
                )));
            }
            for case in std::iter::once(&claim.smaller)
                .filter(|c| c.as_str() != "*")
                .chain(claim.larger.as_ref())
            {
                if !names.contains(case.as_str()) {
                    return Err(
                        self.invalid(format!("claim \"{}\": no case \"{case}\"", claim.text))
                    );
                }
            }
        }
        Ok(())
    }

    /// Imports every FMU of the scenario from `fmu_dir`; an FMU whose description breaks
    /// FMI 2.0 rules is refused with its problems listed.
    pub fn import(&self, fmu_dir: &Path) -> Result<BTreeMap<String, Fmu>, ScenarioError> {
        self.fmus
            .iter()
            .map(|(name, file)| {
                let fmu = Fmu::open(&fmu_dir.join(file))
                    .map_err(|e| ScenarioError::Import(self.label(), name.clone(), Box::new(e)))?;
                self.check_description(name, &fmu)?;
                Ok((name.clone(), fmu))
            })
            .collect()
    }

    /// Refuses an FMU whose description has problems, listing them.
    pub fn check_description(&self, name: &str, fmu: &Fmu) -> Result<(), ScenarioError> {
        if fmu.problems.is_empty() {
            return Ok(());
        }
        let list: Vec<String> = fmu.problems.iter().map(|p| p.to_string()).collect();
        Err(self.invalid(format!(
            "FMU \"{name}\" ({}): the model description breaks FMI 2.0 rules: {}",
            fmu.source.display(),
            list.join("; ")
        )))
    }

    /// Builds the master of `case` (None: the base setup) over imported FMUs.
    pub fn master<'a>(
        &self,
        case: Option<&Case>,
        fmus: &'a BTreeMap<String, Fmu>,
    ) -> Result<Master<'a>, MasterError> {
        self.master_recording(case, fmus, &self.record)
    }

    /// As [`Scenario::master`], recording `record` instead of the scenario's columns.
    fn master_recording<'a>(
        &self,
        case: Option<&Case>,
        fmus: &'a BTreeMap<String, Fmu>,
        record: &[String],
    ) -> Result<Master<'a>, MasterError> {
        let mut master = Master::new(fmus.iter().map(|(n, f)| (n.clone(), f)).collect());
        let mut parameters = self.parameters.clone();
        let mut signals = self.signals.clone();
        if let Some(case) = case {
            parameters.extend(case.parameters.clone());
            signals.extend(case.signals.clone());
        }
        for (name, value) in &parameters {
            let v = value_of(value).map_err(|e| MasterError::Value(format!("{name}: {e}")))?;
            master.parameter(name, v)?;
        }
        let extra = case.map(|c| c.connections.as_slice()).unwrap_or_default();
        for [from, to] in self.connections.iter().chain(extra) {
            master.connect(from, to)?;
        }
        for (to, signal) in signals {
            master.drive(&to, signal)?;
        }
        for r in record {
            master.record(r)?;
        }
        Ok(master)
    }

    /// What `case` runs with: the scenario's parameters, signals and connections with the
    /// case's added or overriding.
    pub fn setup(&self, case: &Case) -> CaseSetup {
        let mut parameters = self.parameters.clone();
        parameters.extend(case.parameters.clone());
        let mut signals = self.signals.clone();
        signals.extend(case.signals.clone());
        let connections = self
            .connections
            .iter()
            .chain(&case.connections)
            .cloned()
            .collect();
        CaseSetup {
            parameters,
            signals,
            connections,
        }
    }

    /// The case called `name`, or an error listing the cases.
    pub fn case_named(&self, name: &str) -> Result<&Case, ScenarioError> {
        self.case(name).ok_or_else(|| {
            let names: Vec<&str> = self.cases.iter().map(|c| c.name.as_str()).collect();
            self.invalid(format!("no case \"{name}\" (cases: {})", names.join(", ")))
        })
    }

    /// The communication step of `case` (its own, or the scenario's).
    pub fn case_step(&self, case: Option<&Case>) -> f64 {
        case.and_then(|c| c.step).unwrap_or(self.step)
    }

    /// The experiment of `case` with the options' overrides.
    pub fn experiment(&self, case: Option<&Case>, options: &RunOptions) -> Experiment {
        Experiment {
            start: self.start,
            stop: self.stop,
            step: options.step.unwrap_or_else(|| self.case_step(case)),
            order: options
                .order
                .or(case.and_then(|c| c.order))
                .unwrap_or(self.order),
            recording: options.recording.unwrap_or(self.recording),
            coupling: options.coupling.unwrap_or(self.coupling),
            tolerance: options.tolerance.or(self.tolerance),
            max_steps: options
                .max_steps
                .or(self.max_steps)
                .unwrap_or(crate::master::DEFAULT_MAX_STEPS),
        }
    }

    /// The case called `name`.
    pub fn case(&self, name: &str) -> Option<&Case> {
        self.cases.iter().find(|c| c.name == name)
    }

    /// The plots to draw: the declared ones, or one per metric with every case.
    pub fn plot_specs(&self) -> Vec<PlotSpec> {
        if !self.plots.is_empty() {
            return self.plots.clone();
        }
        self.metrics
            .iter()
            .map(|m| PlotSpec {
                name: m.name.clone(),
                title: format!("{}: {}", self.title, m.signal),
                signal: m.signal.clone(),
                reference: Some(m.reference.clone()),
                cases: Vec::new(),
                error: false,
            })
            .collect()
    }

    /// Runs one case.
    pub fn run_case(
        &self,
        case: &Case,
        fmus: &BTreeMap<String, Fmu>,
        options: &RunOptions,
    ) -> Result<CaseResult, ScenarioError> {
        let err = |e| ScenarioError::Run(self.label(), case.name.clone(), Box::new(e));
        // A run that keeps nothing but its metrics records only the columns they use.
        let measured = |name: &String| {
            self.metrics.iter().any(|m| {
                [&m.signal, &m.reference].contains(&name)
                    && self.record.contains(&m.signal)
                    && self.record.contains(&m.reference)
            })
        };
        let record: Vec<String> = if options.metrics_only && options.csv.is_none() {
            self.record
                .iter()
                .filter(|r| measured(r))
                .cloned()
                .collect()
        } else {
            self.record.clone()
        };
        let master = self
            .master_recording(Some(case), fmus, &record)
            .map_err(err)?;
        let experiment = self.experiment(Some(case), options);
        let steps = experiment.steps().map_err(err)?;
        let column = |name: &str| record.iter().position(|r| r == name).map(|i| i + 1);
        let metrics = self
            .metrics
            .iter()
            .filter_map(|m| {
                Some((
                    m.name.clone(),
                    column(&m.signal)?,
                    column(&m.reference)?,
                    Accumulator::new(
                        m.from.unwrap_or(self.start),
                        m.to.unwrap_or(self.stop),
                        m.band,
                    ),
                ))
            })
            .collect();
        let csv = options
            .csv
            .map(CsvWriter::create)
            .transpose()
            .map_err(|e| err(MasterError::Sink(e)))?;
        let csv_stride = if options.thin {
            self.output_interval
                .map(|dt| ((dt / experiment.step).round() as u64).max(1))
                .unwrap_or(1)
        } else {
            1
        };
        let mut sink = CaseSink {
            metrics,
            kept: Trace::default(),
            keep_stride: (steps + 1)
                .div_ceil(options.kept_rows.unwrap_or(MAX_KEPT_ROWS).max(1) as u64)
                .max(1),
            last: None,
            csv,
            csv_stride,
            rows: 0,
            keep: !options.metrics_only,
            progress: options.progress,
        };
        let outcome = master.run(&experiment, &mut sink);
        if let Some(w) = sink.csv.take() {
            let finished = w.finish(outcome.is_ok());
            if let (Ok(_), Err(e)) = (&outcome, finished) {
                return Err(err(MasterError::Sink(e)));
            }
        }
        let outcome = outcome.map_err(err)?;
        let mut trace = sink.kept;
        if let Some(last) = sink.last {
            trace.rows.push(last);
        }
        Ok(CaseResult {
            name: case.name.clone(),
            label: case.label.clone(),
            metrics: sink
                .metrics
                .iter()
                .filter_map(|(name, _, _, acc)| acc.finish().map(|m| (name.clone(), m)))
                .collect(),
            thesis: case.thesis.clone(),
            trace,
            ending: outcome.ending,
            warnings: outcome.warnings,
        })
    }

    /// Runs every case.
    pub fn run(&self, fmus: &BTreeMap<String, Fmu>) -> Result<Vec<CaseResult>, ScenarioError> {
        self.cases
            .iter()
            .map(|c| self.run_case(c, fmus, &RunOptions::default()))
            .collect()
    }

    /// The first step a sweep tries at frequency `omega`: twice the scenario's step (when
    /// the horizon is a whole number of those), halved until the sine is resolved, ω·h < π/2
    /// (more than four samples a period), but not below the sweep's `step` if it gives one.
    /// [`Scenario::sweep_point`] then halves it while the measured step error exceeds the
    /// accuracy target.
    pub fn sweep_step(&self, sweep: &Sweep, omega: f64) -> f64 {
        let floor = sweep.step.unwrap_or(0.0);
        let doubled = 2.0 * self.step;
        let whole = Experiment::new(self.start, self.stop, doubled)
            .steps()
            .is_ok();
        let mut h = if whole { doubled } else { self.step };
        while omega * h >= 0.5 * std::f64::consts::PI && h / 2.0 >= floor && h / 2.0 > 0.0 {
            h /= 2.0;
        }
        h
    }

    /// The swept metric of case `name` at `omega`, at a step chosen for that frequency: from
    /// [`Scenario::sweep_step`], halved while its step error exceeds the accuracy target
    /// (0.1 %), at most [`MAX_SWEEP_REFINEMENTS`] times and not below the sweep's `step`. The
    /// step error of the value at h comes from a run at 2h when 2h is a whole number of steps
    /// that still resolves the sine (ω·2h < π) and the loop runs at it, otherwise from a run
    /// at h/2; each halving then compares with the run before it, so a refinement costs one
    /// run at the new step. A start above the scenario's step that the loop cannot run at
    /// (an FMU error) is halved too, and that step is not tried again as the check; at or
    /// below the scenario's step an error is the case's.
    /// Without `refine` (accuracy runs off) the first step's value alone.
    pub fn sweep_point(
        &self,
        sweep: &Sweep,
        name: &str,
        omega: f64,
        fmus: &BTreeMap<String, Fmu>,
        refine: bool,
    ) -> Result<SweepPoint, ScenarioError> {
        let case = self.sweep_case(sweep, name, omega);
        let run = |h: f64| self.sweep_value_at(sweep, &case, fmus, h);
        // An FMU error at `h` (above the scenario's step, or at a check run) is not the case's.
        let cannot_run = |e: &ScenarioError| matches!(e, ScenarioError::Run(_, _, e) if matches!(**e, MasterError::Call { .. }));
        let mut h = self.sweep_step(sweep, omega);
        // The last step the loop could not run at (then twice the step it runs at).
        let mut refused = None;
        let mut value = loop {
            match run(h) {
                Ok(v) => break v,
                Err(e) if h > self.step && cannot_run(&e) => {
                    refused = Some(h);
                    h /= 2.0
                }
                Err(e) => return Err(e),
            }
        };
        let mut point = SweepPoint {
            omega,
            step: h,
            value,
            step_error: f64::NAN,
        };
        if !refine {
            return Ok(point);
        }
        let floor = sweep.step.unwrap_or(0.0);
        let p = crate::accuracy::order(self.coupling);
        let doubled = 2.0 * h;
        let mut coarser = if refused != Some(doubled)
            && omega * doubled < std::f64::consts::PI
            && Experiment::new(self.start, self.stop, doubled)
                .steps()
                .is_ok()
        {
            match run(doubled) {
                Ok(v) => Some(v),
                Err(e) if cannot_run(&e) => None,
                Err(e) => return Err(e),
            }
        } else {
            None
        };
        for refinement in 0..=MAX_SWEEP_REFINEMENTS {
            let (step_error, finer) = match coarser {
                Some(c) => (crate::accuracy::step_error_from_coarser(c, value, p), None),
                None => {
                    let half = run(h / 2.0)?;
                    (crate::accuracy::step_error(value, half, p), Some(half))
                }
            };
            point = SweepPoint {
                omega,
                step: h,
                value,
                step_error,
            };
            if point.within_target() || h / 2.0 < floor || refinement == MAX_SWEEP_REFINEMENTS {
                break;
            }
            let next = match finer {
                Some(v) => v,
                None => run(h / 2.0)?,
            };
            (coarser, h, value) = (Some(value), h / 2.0, next);
        }
        Ok(point)
    }

    /// The case `name` of `sweep` with its sine at `omega` added on the sweep's input.
    pub fn sweep_case(&self, sweep: &Sweep, name: &str, omega: f64) -> Case {
        let mut case = self.case(name).expect("checked").clone();
        let sine = Signal::Sine {
            amplitude: sweep.amplitude,
            omega,
            phase: 0.0,
            offset: 0.0,
            start: self.start,
            stop: None,
        };
        let existing = case
            .signals
            .get(&sweep.signal)
            .or_else(|| self.signals.get(&sweep.signal))
            .cloned();
        let signal = match existing {
            Some(s) => Signal::Sum {
                terms: vec![s, sine],
            },
            None => sine,
        };
        case.signals.insert(sweep.signal.clone(), signal);
        case
    }

    /// The swept metric of `case` (a [`Scenario::sweep_case`]) run once at step `h`, metrics
    /// only: one of the runs [`Scenario::sweep_point`] chooses among.
    pub fn sweep_value_at(
        &self,
        sweep: &Sweep,
        case: &Case,
        fmus: &BTreeMap<String, Fmu>,
        h: f64,
    ) -> Result<f64, ScenarioError> {
        let options = RunOptions {
            step: Some(h),
            metrics_only: true,
            ..RunOptions::default()
        };
        self.run_case(case, fmus, &options)
            .map(|r| self.sweep_value(sweep, &r))
    }

    /// The swept metric of a sweep case's result (NaN if missing).
    pub fn sweep_value(&self, sweep: &Sweep, result: &CaseResult) -> f64 {
        let (metric, kind) = split_metric(&sweep.metric).expect("checked");
        result
            .metrics
            .get(metric)
            .and_then(|m| m.get(kind))
            .unwrap_or(f64::NAN)
    }

    /// Runs a sweep (serially).
    pub fn run_sweep(
        &self,
        sweep: &Sweep,
        fmus: &BTreeMap<String, Fmu>,
    ) -> Result<SweepResult, ScenarioError> {
        let mut series = Vec::new();
        for name in &sweep.cases {
            let mut values = Vec::new();
            for omega in &sweep.omegas {
                values.push(self.sweep_point(sweep, name, *omega, fmus, true)?);
            }
            let label = self.case(name).expect("checked").label.clone();
            series.push((name.clone(), label, values));
        }
        Ok(SweepResult {
            sweep: sweep.clone(),
            series,
        })
    }

    /// Checks every claim on the results (a claim on every case, `"*"`, gives one result per
    /// case, its text naming the case).
    pub fn judge(&self, results: &[CaseResult]) -> Vec<ClaimResult> {
        let expanded = self.claims.iter().flat_map(|claim| {
            if claim.smaller == "*" {
                self.cases
                    .iter()
                    .map(|c| Claim {
                        smaller: c.name.clone(),
                        text: format!("{} [{}]", claim.text, c.name),
                        ..claim.clone()
                    })
                    .collect()
            } else {
                vec![claim.clone()]
            }
        });
        expanded
            .filter_map(|claim| {
                let get = |case: &str, metric: &str| {
                    let (metric, kind) = split_metric(metric)?;
                    results
                        .iter()
                        .find(|r| r.name == case)
                        .and_then(|r| r.metrics.get(metric))
                        .and_then(|m| m.get(kind))
                };
                let a = get(&claim.smaller, &claim.metric)?;
                if let Some(bound) = claim.above {
                    return Some(ClaimResult {
                        holds: a > bound,
                        values: (a, bound),
                        claim,
                    });
                }
                let b = match (&claim.larger, &claim.larger_metric, claim.below) {
                    (_, _, Some(bound)) => bound,
                    (case, metric, None) => get(
                        case.as_deref().unwrap_or(&claim.smaller),
                        metric.as_deref().unwrap_or(&claim.metric),
                    )?,
                };
                Some(ClaimResult {
                    values: (a, b),
                    holds: a < claim.factor * b,
                    claim,
                })
            })
            .collect()
    }
}
