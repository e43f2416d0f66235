//! The sweep spec (TOML): which case of which scenario, which parameters vary and how, what
//! is reported and what each sample must meet.
//!
//! Unknown keys are errors, as in scenarios.

use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Most samples a sweep may have (a grid's product, a Monte-Carlo's `samples`).
pub const MAX_SAMPLES: usize = 10_000_000;

/// Most values one parameter may list.
pub const MAX_VALUES: usize = 100_000;

/// Most parameters a sweep may vary.
pub const MAX_PARAMETERS: usize = 256;

/// How the samples are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Design {
    /// Sample 0 is the nominal case; then each parameter takes each of its values in turn,
    /// the others nominal (the thesis's ±10 % robustness runs).
    OneAtATime,
    /// Every combination of the parameters' values (the first parameter varies slowest).
    Grid,
    /// `samples` independent draws from each parameter's distribution, seeded.
    MonteCarlo,
}

/// A distribution of a Monte-Carlo parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Distribution {
    /// Uniform on [`low`, `high`).
    Uniform,
    /// Normal with `mean` and standard deviation `sd`.
    Normal,
    /// Log-normal with `median` and `sigma`, the standard deviation of the logarithm.
    LogNormal,
}

/// One varied parameter.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParameterSpec {
    /// "fmu.variable", a Real parameter of one of the scenario's FMUs.
    pub name: String,
    /// Values taken (one-at-a-time and grid designs).
    #[serde(default)]
    pub values: Option<Vec<f64>>,
    /// Multiples of the nominal value taken (one-at-a-time and grid designs).
    #[serde(default)]
    pub factors: Option<Vec<f64>>,
    /// Distribution drawn from (Monte-Carlo design).
    #[serde(default)]
    pub distribution: Option<Distribution>,
    /// Uniform: lower end.
    #[serde(default)]
    pub low: Option<f64>,
    /// Uniform: upper end.
    #[serde(default)]
    pub high: Option<f64>,
    /// Normal: mean.
    #[serde(default)]
    pub mean: Option<f64>,
    /// Normal: standard deviation.
    #[serde(default)]
    pub sd: Option<f64>,
    /// Log-normal: median.
    #[serde(default)]
    pub median: Option<f64>,
    /// Log-normal: standard deviation of the logarithm.
    #[serde(default)]
    pub sigma: Option<f64>,
    /// Monte-Carlo: the drawn number multiplies the nominal value (e.g. a normal with mean 1
    /// and sd 0.05 for ±5 % scatter) instead of being the value.
    #[serde(default)]
    pub relative: bool,
}

/// A bound every sample's metric is checked against.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SampleAssertion {
    /// The assertion in words (default: made from the bound).
    #[serde(default)]
    pub text: Option<String>,
    /// "metric.kind", e.g. "tracking.iae".
    pub metric: String,
    /// The value must stay under this bound.
    #[serde(default)]
    pub below: Option<f64>,
    /// The value must stay above this bound.
    #[serde(default)]
    pub above: Option<f64>,
    /// Largest fraction of samples allowed to fail it before the sweep fails (default 0).
    #[serde(default)]
    pub max_fail_fraction: f64,
}

impl SampleAssertion {
    /// Its text: the given one, or one made from the bounds.
    pub fn describe(&self) -> String {
        if let Some(t) = &self.text {
            return t.clone();
        }
        let mut parts = Vec::new();
        if let Some(b) = self.above {
            parts.push(format!("> {b}"));
        }
        if let Some(b) = self.below {
            parts.push(format!("< {b}"));
        }
        format!("{} {}", self.metric, parts.join(" and "))
    }

    /// The position of its metric among the spec's reported metrics.
    pub fn index_in(&self, spec: &SweepSpec) -> usize {
        spec.metrics
            .iter()
            .position(|m| *m == self.metric)
            .expect("checked: an assertion's metric is reported")
    }

    /// Whether `value` meets it (a missing value, NaN, never does).
    pub fn holds(&self, value: f64) -> bool {
        !value.is_nan()
            && self.below.is_none_or(|b| value < b)
            && self.above.is_none_or(|b| value > b)
    }
}

fn one_seed() -> u64 {
    1
}

/// A sweep file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    /// Identifier (file names).
    pub name: String,
    /// Title for the summary.
    pub title: String,
    /// The scenario, relative to the sweep file.
    pub scenario: PathBuf,
    /// The case of the scenario every sample starts from.
    pub case: String,
    /// Another stop time (default: the scenario's).
    #[serde(default)]
    pub stop: Option<f64>,
    /// Another communication step (default: the case's).
    #[serde(default)]
    pub step: Option<f64>,
    /// Parameters set in every sample (on top of the case's), by "fmu.variable".
    #[serde(default)]
    pub fixed: std::collections::BTreeMap<String, toml::Value>,
    /// How the samples are laid out.
    pub design: Design,
    /// Monte-Carlo: the number of samples.
    #[serde(default)]
    pub samples: Option<usize>,
    /// Monte-Carlo: the seed (default 1); sample i's draws depend only on the seed and i.
    #[serde(default = "one_seed")]
    pub seed: u64,
    /// Reported metrics, "metric.kind" of the scenario's metrics.
    pub metrics: Vec<String>,
    /// The varied parameters.
    pub parameters: Vec<ParameterSpec>,
    /// Bounds checked on every sample.
    #[serde(default)]
    pub assertions: Vec<SampleAssertion>,
    /// The file it was read from, for messages.
    #[serde(skip)]
    pub source: String,
    /// The scenario's path resolved against the sweep file's folder.
    #[serde(skip)]
    pub scenario_path: PathBuf,
}

/// Why a sweep spec could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// The file could not be read.
    #[error("{0}: {1}")]
    Io(String, std::io::Error),
    /// The TOML is not a sweep spec.
    #[error("{0}: {1}")]
    Parse(String, String),
    /// The spec is inconsistent.
    #[error("{0}: {1}")]
    Invalid(String, String),
}

/// Most bytes a sweep file may have.
const MAX_FILE_BYTES: u64 = 4 << 20;

impl SweepSpec {
    /// Reads and checks a sweep file.
    pub fn load(path: &Path) -> Result<Self, SpecError> {
        let label = path.display().to_string();
        let size = std::fs::metadata(path)
            .map_err(|e| SpecError::Io(label.clone(), e))?
            .len();
        if size > MAX_FILE_BYTES {
            return Err(SpecError::Invalid(
                label,
                format!("{size} bytes; a sweep file has at most {MAX_FILE_BYTES}"),
            ));
        }
        let text = std::fs::read_to_string(path).map_err(|e| SpecError::Io(label.clone(), e))?;
        let mut spec = Self::parse(&text, &label)?;
        spec.scenario_path = path.parent().unwrap_or(Path::new(".")).join(&spec.scenario);
        Ok(spec)
    }

    /// Parses and checks a sweep from TOML text (`label` names it in messages).
    pub fn parse(text: &str, label: &str) -> Result<Self, SpecError> {
        let mut spec: SweepSpec =
            toml::from_str(text).map_err(|e| SpecError::Parse(label.into(), e.to_string()))?;
        spec.source = label.into();
        spec.scenario_path = spec.scenario.clone();
        spec.check()?;
        Ok(spec)
    }

    fn invalid(&self, message: String) -> SpecError {
        SpecError::Invalid(self.source.clone(), message)
    }

    /// The number of samples the design makes.
    pub fn count(&self) -> usize {
        let sizes = self
            .parameters
            .iter()
            .map(|p| p.levels().map_or(0, <[_]>::len));
        match self.design {
            Design::OneAtATime => 1 + sizes.sum::<usize>(),
            Design::Grid => sizes.fold(1usize, |n, k| n.saturating_mul(k)),
            Design::MonteCarlo => self.samples.unwrap_or(0),
        }
    }

    fn check(&self) -> Result<(), SpecError> {
        let safe = |what: &str, s: &str| {
            if s.is_empty()
                || !s
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
            {
                Err(self.invalid(format!(
                    "{what} \"{s}\": use letters, digits, '_' and '-' only"
                )))
            } else {
                Ok(())
            }
        };
        safe("name", &self.name)?;
        for (what, v) in [("stop", self.stop), ("step", self.step)] {
            if let Some(x) = v {
                if !(x.is_finite() && x > 0.0) {
                    return Err(self.invalid(format!("{what} = {x}; expected a finite value > 0")));
                }
            }
        }
        if self.metrics.is_empty() {
            return Err(self.invalid("metrics is empty; name at least one \"metric.kind\"".into()));
        }
        for m in &self.metrics {
            let kind = m.rsplit_once('.').map(|(_, k)| k);
            if !kind.is_some_and(|k| crate::metrics::METRIC_NAMES.contains(&k)) {
                return Err(self.invalid(format!(
                    "metric \"{m}\": expected <metric>.<kind>, kind one of {}",
                    crate::metrics::METRIC_NAMES.join(", ")
                )));
            }
        }
        if self.parameters.is_empty() {
            return Err(self.invalid("parameters is empty; vary at least one".into()));
        }
        if self.parameters.len() > MAX_PARAMETERS {
            return Err(self.invalid(format!(
                "{} parameters; at most {MAX_PARAMETERS}",
                self.parameters.len()
            )));
        }
        for (i, p) in self.parameters.iter().enumerate() {
            if self.fixed.contains_key(&p.name) {
                return Err(
                    self.invalid(format!("parameter \"{}\" is both fixed and varied", p.name))
                );
            }
            if self.parameters[..i].iter().any(|q| q.name == p.name) {
                return Err(self.invalid(format!("parameter \"{}\" is listed twice", p.name)));
            }
            p.check(self.design)
                .map_err(|e| self.invalid(format!("parameter \"{}\": {e}", p.name)))?;
        }
        match (self.design, self.samples) {
            (Design::MonteCarlo, None | Some(0)) => {
                return Err(self.invalid("a monte-carlo design needs samples ≥ 1".into()))
            }
            (Design::MonteCarlo, _) => {}
            (_, Some(_)) => {
                return Err(self.invalid(
                    "samples is for the monte-carlo design; the other designs take each parameter's values".into(),
                ))
            }
            _ => {}
        }
        let n = self.count();
        if n > MAX_SAMPLES {
            return Err(self.invalid(format!("{n} samples; at most {MAX_SAMPLES}")));
        }
        for a in &self.assertions {
            if !self.metrics.contains(&a.metric) {
                return Err(self.invalid(format!(
                    "assertion on \"{}\": not one of the reported metrics ({})",
                    a.metric,
                    self.metrics.join(", ")
                )));
            }
            if a.below.is_none() && a.above.is_none() {
                return Err(self.invalid(format!(
                    "assertion on \"{}\": give below or above",
                    a.metric
                )));
            }
            if a.below.iter().chain(&a.above).any(|b| b.is_nan()) {
                return Err(self.invalid(format!("assertion on \"{}\": bound is NaN", a.metric)));
            }
            if !(0.0..=1.0).contains(&a.max_fail_fraction) {
                return Err(self.invalid(format!(
                    "assertion on \"{}\": max_fail_fraction = {}; expected in [0, 1]",
                    a.metric, a.max_fail_fraction
                )));
            }
        }
        Ok(())
    }
}

impl ParameterSpec {
    /// The values or factors listed (one-at-a-time and grid designs).
    pub fn levels(&self) -> Option<&[f64]> {
        self.values.as_deref().or(self.factors.as_deref())
    }

    /// Whether its levels or draws multiply the nominal value.
    pub fn is_relative(&self) -> bool {
        self.factors.is_some() || self.relative
    }

    fn check(&self, design: Design) -> Result<(), String> {
        let finite = |what: &str, v: Option<f64>| match v {
            Some(x) if x.is_finite() => Ok(x),
            Some(x) => Err(format!("{what} = {x} is not finite")),
            None => Err(format!("the {what} is missing")),
        };
        let given = |v: &Option<f64>| v.is_some();
        let moments = [
            &self.low,
            &self.high,
            &self.mean,
            &self.sd,
            &self.median,
            &self.sigma,
        ];
        if design == Design::MonteCarlo {
            if self.values.is_some() || self.factors.is_some() {
                return Err(
                    "a monte-carlo parameter takes a distribution, not values or factors".into(),
                );
            }
            let expected: [&Option<f64>; 2] = match self.distribution {
                None => return Err("give its distribution (uniform, normal or log-normal)".into()),
                Some(Distribution::Uniform) => {
                    let (low, high) = (finite("low", self.low)?, finite("high", self.high)?);
                    if low >= high {
                        return Err(format!("uniform low = {low} must be below high = {high}"));
                    }
                    [&self.low, &self.high]
                }
                Some(Distribution::Normal) => {
                    finite("mean", self.mean)?;
                    let sd = finite("sd", self.sd)?;
                    if sd < 0.0 {
                        return Err(format!("sd = {sd}; expected ≥ 0"));
                    }
                    [&self.mean, &self.sd]
                }
                Some(Distribution::LogNormal) => {
                    let median = finite("median", self.median)?;
                    let sigma = finite("sigma", self.sigma)?;
                    if median <= 0.0 || sigma < 0.0 {
                        return Err(format!(
                            "median = {median}, sigma = {sigma}; expected median > 0 and sigma ≥ 0"
                        ));
                    }
                    [&self.median, &self.sigma]
                }
            };
            if let Some(extra) = moments
                .iter()
                .zip(["low", "high", "mean", "sd", "median", "sigma"])
                .find(|(m, _)| given(m) && !expected.iter().any(|e| std::ptr::eq(**m, *e)))
            {
                return Err(format!(
                    "{} does not belong to its {:?} distribution",
                    extra.1,
                    self.distribution.expect("matched")
                ));
            }
            return Ok(());
        }
        if self.distribution.is_some() || moments.iter().any(|m| given(m)) || self.relative {
            return Err(
                "a distribution is for the monte-carlo design; give values or factors".into(),
            );
        }
        let levels = match (&self.values, &self.factors) {
            (Some(_), Some(_)) => return Err("give values or factors, not both".into()),
            (None, None) => return Err("give values or factors".into()),
            (Some(v), None) | (None, Some(v)) => v,
        };
        if levels.is_empty() || levels.len() > MAX_VALUES {
            return Err(format!(
                "{} levels; expected 1 to {MAX_VALUES}",
                levels.len()
            ));
        }
        if let Some(x) = levels.iter().find(|x| !x.is_finite()) {
            return Err(format!("level {x} is not finite"));
        }
        Ok(())
    }
}
