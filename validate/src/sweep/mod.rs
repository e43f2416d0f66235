//! Parameter sweeps: one case of a scenario rerun with parameters varied one at a time, on a
//! grid or by seeded Monte-Carlo; per-sample metrics, their distribution, the worst sample,
//! the fraction failing each assertion.
//!
//! A sweep is cut into shards by sample index. Each shard writes `shards/shard-K-of-N.csv`
//! in the output folder (shard 0 also `shards/nominal.csv`, the nominal sample at h and h/2 and by the
//! continuous-time reference);
//! merging reads the shards back bit for bit and writes the same files a local run writes, so
//! the results do not depend on how the samples were split or where they ran.

pub mod design;
pub mod spec;
pub mod summary;
pub mod table;

use crate::import::Fmu;
use crate::run::write_atomic;
use crate::scenario::{Case, RunOptions, Scenario, ScenarioError};
use rayon::prelude::*;
use spec::{SpecError, SweepSpec};
use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};
use summary::Summary;
use table::Row;

/// Why a sweep could not run.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// The sweep file.
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// The scenario it names.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The sweep does not fit its scenario.
    #[error("{0}: {1}")]
    Invalid(String, String),
    /// Shard files missing or inconsistent.
    #[error("{0}")]
    Shards(String),
    /// An output could not be written.
    #[error("{0}")]
    Output(String),
}

/// A sweep ready to run: its spec, the scenario and case, the FMUs, the nominal values.
pub struct Study {
    /// The spec.
    pub spec: SweepSpec,
    /// The scenario, its stop time overridden by the spec's.
    pub scenario: Scenario,
    case: Case,
    fmus: BTreeMap<String, Fmu>,
    /// The varied parameters' nominal values (the case's, else the scenario's, else the FMU's
    /// start value), in the spec's order.
    pub nominal: Vec<f64>,
    /// The communication step of every sample.
    pub step: f64,
}

/// A shard: index `k` of `n`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This shard, from 0.
    pub k: usize,
    /// The number of shards.
    pub n: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (k, n) = s
            .split_once('/')
            .ok_or_else(|| format!("--shard {s}: expected K/N, e.g. 0/4"))?;
        let (k, n) = (k.parse::<usize>(), n.parse::<usize>());
        match (k, n) {
            (Ok(k), Ok(n)) if n >= 1 && k < n && n <= 1_000_000 => Ok(Shard { k, n }),
            _ => Err(format!(
                "--shard {s}: expected K/N with 0 ≤ K < N ≤ 1000000"
            )),
        }
    }
}

impl Shard {
    /// The samples of this shard among `count`.
    pub fn range(&self, count: usize) -> Range<usize> {
        let at = |k: usize| ((k as u128 * count as u128) / self.n as u128) as usize;
        at(self.k)..at(self.k + 1)
    }

    /// Its file in the shard folder.
    pub fn file_name(&self) -> String {
        format!("shard-{}-of-{}.csv", self.k, self.n)
    }
}

/// The folder the shards of a sweep are written to, inside its output folder.
pub fn shard_folder(out: &Path) -> PathBuf {
    out.join("shards")
}

const NOMINAL_FILE: &str = "nominal.csv";

impl Study {
    /// Loads the scenario the spec names, imports its FMUs and resolves the nominal values.
    pub fn open(spec: SweepSpec, fmu_dir: &Path) -> Result<Self, SweepError> {
        let mut scenario = Scenario::load(&spec.scenario_path)?;
        let invalid = |m: String| SweepError::Invalid(spec.source.clone(), m);
        let mut case = scenario.case(&spec.case).cloned().ok_or_else(|| {
            let names: Vec<&str> = scenario.cases.iter().map(|c| c.name.as_str()).collect();
            invalid(format!(
                "scenario {} has no case \"{}\" (cases: {})",
                scenario.name,
                spec.case,
                names.join(", ")
            ))
        })?;
        case.parameters
            .extend(spec.fixed.iter().map(|(k, v)| (k.clone(), v.clone())));
        if let Some(stop) = spec.stop {
            if stop <= scenario.start {
                return Err(invalid(format!(
                    "stop = {stop} is not after the scenario's start {}",
                    scenario.start
                )));
            }
            scenario.stop = stop;
        }
        for m in &spec.metrics {
            let (name, _) = m.rsplit_once('.').expect("checked");
            if !scenario.metrics.iter().any(|d| d.name == name) {
                let names: Vec<&str> = scenario.metrics.iter().map(|d| d.name.as_str()).collect();
                return Err(invalid(format!(
                    "metric \"{m}\": scenario {} defines no metric \"{name}\" (metrics: {})",
                    scenario.name,
                    names.join(", ")
                )));
            }
        }
        let fmus = scenario.import(fmu_dir)?;
        let master = scenario
            .master(Some(&case), &fmus)
            .map_err(|e| invalid(format!("case {}: {e}", case.name)))?;
        let mut nominal = Vec::new();
        for p in &spec.parameters {
            let (_, variable) = master
                .resolve(&p.name)
                .map_err(|e| invalid(format!("parameter {e}")))?;
            use quell_modeldescription::{Causality, ScalarType};
            if variable.scalar_type() != Some(ScalarType::Real)
                || !matches!(
                    variable.causality,
                    Some(Causality::Parameter | Causality::Input)
                )
            {
                return Err(invalid(format!(
                    "parameter \"{}\": a sweep varies Real parameters or inputs; this is a {:?} {:?}",
                    p.name,
                    variable.causality,
                    variable.scalar_type()
                )));
            }
            let given = case
                .parameters
                .get(&p.name)
                .or_else(|| scenario.parameters.get(&p.name));
            let value = match given {
                Some(toml::Value::Float(x)) => Some(*x),
                Some(toml::Value::Integer(i)) => Some(*i as f64),
                _ => variable.real.as_ref().and_then(|r| r.start),
            };
            match value {
                Some(x) => nominal.push(x),
                None if !p.is_relative() => nominal.push(f64::NAN),
                None => {
                    return Err(invalid(format!(
                        "parameter \"{}\" has no nominal value (no start value, not set by the scenario) to scale",
                        p.name
                    )))
                }
            }
        }
        drop(master);
        let step = spec.step.unwrap_or_else(|| scenario.case_step(Some(&case)));
        Ok(Study {
            spec,
            scenario,
            case,
            fmus,
            nominal,
            step,
        })
    }

    /// The scenario's imported FMUs.
    pub fn fmus(&self) -> impl Iterator<Item = &Fmu> {
        self.fmus.values()
    }

    /// The number of samples.
    pub fn count(&self) -> usize {
        self.spec.count()
    }

    /// The varied parameters' names.
    pub fn parameter_names(&self) -> Vec<String> {
        self.spec
            .parameters
            .iter()
            .map(|p| p.name.clone())
            .collect()
    }

    /// The case with `values` for the varied parameters.
    fn case_with(&self, values: &[f64]) -> Case {
        let mut case = self.case.clone();
        for (p, v) in self.spec.parameters.iter().zip(values) {
            case.parameters
                .insert(p.name.clone(), toml::Value::Float(*v));
        }
        case
    }

    /// Runs the case with `values` for the varied parameters at step `step`.
    fn run_with(&self, index: usize, values: Vec<f64>, step: f64) -> Row {
        let case = self.case_with(&values);
        let options = RunOptions {
            step: Some(step),
            metrics_only: true,
            ..RunOptions::default()
        };
        let nan = vec![f64::NAN; self.spec.metrics.len()];
        match self.scenario.run_case(&case, &self.fmus, &options) {
            Ok(result) => Row {
                index,
                parameters: values,
                metrics: self.pick(&result.metrics),
                error: None,
            },
            Err(e) => Row {
                index,
                parameters: values,
                metrics: nan,
                error: Some(e.to_string()),
            },
        }
    }

    /// Runs sample `index`.
    pub fn run_sample(&self, index: usize) -> Row {
        let values = design::sample(&self.spec, &self.nominal, index);
        self.run_with(index, values, self.step)
    }

    /// The nominal sample at h, at h/2 and by the continuous-time reference (its error
    /// field says why, where the case has no reference).
    pub fn run_nominal(&self) -> [Row; 3] {
        let nominal = self.nominal.clone();
        let case = self.case_with(&nominal);
        let ((h, h2), reference) = rayon::join(
            || {
                rayon::join(
                    || self.run_with(0, nominal.clone(), self.step),
                    || self.run_with(1, nominal.clone(), self.step / 2.0),
                )
            },
            || crate::reference::reference_metrics(&self.scenario, &case, &self.fmus),
        );
        let reference = match reference {
            Ok(metrics) => Row {
                index: 2,
                parameters: nominal.clone(),
                metrics: self.pick(&metrics),
                error: None,
            },
            Err(e) => Row {
                index: 2,
                parameters: nominal.clone(),
                metrics: vec![f64::NAN; self.spec.metrics.len()],
                error: Some(format!("no continuous-time reference: {e}")),
            },
        };
        [h, h2, reference]
    }

    fn pick(&self, metrics: &BTreeMap<String, crate::metrics::Metrics>) -> Vec<f64> {
        self.spec
            .metrics
            .iter()
            .map(|m| {
                let (name, kind) = m.rsplit_once('.').expect("checked");
                metrics
                    .get(name)
                    .and_then(|x| x.get(kind))
                    .unwrap_or(f64::NAN)
            })
            .collect()
    }

    /// Runs the samples of `range` on the current rayon pool, calling `done` after each.
    pub fn run_range(&self, range: Range<usize>, done: &(dyn Fn() + Sync)) -> Vec<Row> {
        range
            .into_par_iter()
            .map(|i| {
                let row = self.run_sample(i);
                done();
                row
            })
            .collect()
    }

    /// Runs one shard and writes its file (shard 0 also the nominal file) into the shard
    /// folder of `out`; other shards' files are left alone.
    pub fn run_shard(
        &self,
        shard: Shard,
        out: &Path,
        done: &(dyn Fn() + Sync),
    ) -> Result<(), SweepError> {
        let folder = shard_folder(out);
        std::fs::create_dir_all(&folder)
            .map_err(|e| SweepError::Output(format!("{}: {e}", folder.display())))?;
        let (names, metrics) = (self.parameter_names(), self.spec.metrics.clone());
        if shard.k == 0 {
            let nominal = self.run_nominal();
            write_atomic(
                &folder.join(NOMINAL_FILE),
                &table::shard_text(&names, &metrics, &nominal),
            )
            .map_err(SweepError::Output)?;
        }
        let rows = self.run_range(shard.range(self.count()), done);
        write_atomic(
            &folder.join(shard.file_name()),
            &table::shard_text(&names, &metrics, &rows),
        )
        .map_err(SweepError::Output)
    }

    /// Reads every shard in the shard folder of `out`: all N present, one split, every sample
    /// once; returns the rows in index order and the nominal rows if shard 0 wrote them.
    pub fn read_shards(&self, out: &Path) -> Result<(Vec<Row>, Option<[Row; 3]>), SweepError> {
        let folder = shard_folder(out);
        let shards_error = |m: String| SweepError::Shards(format!("{}: {m}", folder.display()));
        let entries = std::fs::read_dir(&folder).map_err(|e| shards_error(e.to_string()))?;
        let mut found: BTreeMap<usize, (usize, PathBuf)> = BTreeMap::new();
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            let Some(rest) = name
                .strip_prefix("shard-")
                .and_then(|r| r.strip_suffix(".csv"))
            else {
                continue;
            };
            let parsed = rest
                .split_once("-of-")
                .and_then(|(k, n)| Some((k.parse::<usize>().ok()?, n.parse::<usize>().ok()?)));
            let Some((k, n)) = parsed else {
                return Err(shards_error(format!(
                    "{name} is not named shard-K-of-N.csv"
                )));
            };
            found.insert(k, (n, entry.path()));
        }
        let n = match found.values().next() {
            None => return Err(shards_error("no shard files (shard-K-of-N.csv)".into())),
            Some((n, _)) => *n,
        };
        if let Some((k, (m, _))) = found.iter().find(|(_, (m, _))| *m != n) {
            return Err(shards_error(format!(
                "shard {k} is one of {m}, others of {n}: shards of two splits"
            )));
        }
        let missing: Vec<String> = (0..n)
            .filter(|k| !found.contains_key(k))
            .map(|k| k.to_string())
            .collect();
        if !missing.is_empty() {
            return Err(shards_error(format!(
                "{} of {n} shards missing: {}",
                missing.len(),
                missing.join(", ")
            )));
        }
        let (names, metrics) = (self.parameter_names(), self.spec.metrics.clone());
        let read = |path: &Path| -> Result<Vec<Row>, SweepError> {
            let text = std::fs::read_to_string(path)
                .map_err(|e| SweepError::Shards(format!("{}: {e}", path.display())))?;
            table::parse_shard(&text, &names, &metrics)
                .map_err(|e| SweepError::Shards(format!("{}: {e}", path.display())))
        };
        let mut rows = Vec::with_capacity(self.count());
        for (k, (_, path)) in &found {
            let expected = Shard { k: *k, n }.range(self.count());
            let shard_rows = read(path)?;
            let indices: Vec<usize> = shard_rows.iter().map(|r| r.index).collect();
            if indices != expected.clone().collect::<Vec<_>>() {
                return Err(SweepError::Shards(format!(
                    "{}: holds samples {:?}…, expected {}..{} of {} (a shard of another sweep or split?)",
                    path.display(),
                    indices.iter().take(3).collect::<Vec<_>>(),
                    expected.start,
                    expected.end,
                    self.count()
                )));
            }
            rows.extend(shard_rows);
        }
        let nominal_path = folder.join(NOMINAL_FILE);
        let nominal = if nominal_path.is_file() {
            let r = read(&nominal_path)?;
            <[Row; 3]>::try_from(r).ok()
        } else {
            None
        };
        Ok((rows, nominal))
    }

    /// Writes `samples.csv`, `summary.json`, `summary.md` and the CDF plots into `out`.
    pub fn write_outputs(
        &self,
        out: &Path,
        rows: &[Row],
        nominal: Option<&[Row; 3]>,
    ) -> Result<Summary, SweepError> {
        let summary = Summary::of(&self.spec, self.step, rows, nominal);
        let write = |name: &str, text: &str| {
            write_atomic(&out.join(name), text).map_err(SweepError::Output)
        };
        write("samples.csv", &summary::samples_csv(&self.spec, rows))?;
        let json = serde_json::to_string_pretty(&summary)
            .map_err(|e| SweepError::Output(format!("summary.json: {e}")))?;
        write("summary.json", &(json + "\n"))?;
        write("summary.md", &summary.markdown())?;
        for (k, metric) in self.spec.metrics.iter().enumerate() {
            let path = out.join(format!("cdf_{}.svg", summary::file_stem(metric)));
            if rows.iter().any(|r| r.metrics[k].is_finite()) {
                summary::plot_cdf(&path, &self.spec.title, metric, rows, k)
                    .map_err(SweepError::Output)?;
            }
        }
        Ok(summary)
    }
}
