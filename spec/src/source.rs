//! Signal-source specs: an FMU whose Real outputs are time signals ([`Signal`]), so that a
//! scenario's inputs (setpoints, disturbances, noise) can travel inside an SSP archive and
//! run in any co-simulation tool.
//!
//! ```toml
//! name = "Signals_maadc"
//! description = "Signals of case maadc of conical_tank_4_3"
//! start = 0.0
//! stop = 450.0
//! step = 0.001
//!
//! [[outputs]]
//! name = "controller_r"
//! signal = { type = "step", time = 150.0, before = 0.5, after = 0.1 }
//! ```

use crate::bounds::MAX_SPEC_BYTES;
use crate::error::{Result, SpecError};
use crate::header::{invalid_signal_name, unsafe_file_name};
use crate::signal::Signal;
use serde::{Deserialize, Serialize};

/// Most outputs one signal source may have.
pub const MAX_OUTPUTS: usize = 1000;

/// One output and its signal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceOutput {
    /// The output's name (a signal name: letters, digits, '_').
    pub name: String,
    /// What it drives, for the description (e.g. "plant.d1").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drives: Option<String>,
    /// The signal.
    pub signal: Signal,
}

/// A signal-source FMU's spec.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SignalSourceSpec {
    /// The FMU's name (file name and, lower-cased, its modelIdentifier).
    pub name: String,
    /// One line for the description.
    #[serde(default)]
    pub description: String,
    /// Default experiment: start time.
    #[serde(default)]
    pub start: f64,
    /// Default experiment: stop time.
    pub stop: f64,
    /// Default experiment: step.
    pub step: f64,
    /// The outputs.
    pub outputs: Vec<SourceOutput>,
}

impl SignalSourceSpec {
    /// Parses and checks a spec; errors name the item.
    pub fn parse(text: &str) -> Result<Self> {
        if text.len() > MAX_SPEC_BYTES {
            return Err(SpecError::new(
                "spec",
                format!(
                    "{} bytes; a spec is at most {MAX_SPEC_BYTES} bytes",
                    text.len()
                ),
            ));
        }
        let spec: Self = toml::from_str(text).map_err(|e| {
            SpecError::new("spec", e.message().to_string() + &location(text, e.span()))
        })?;
        spec.check()?;
        Ok(spec)
    }

    /// The spec as TOML (what [`SignalSourceSpec::parse`] reads back).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| SpecError::new("spec", e.to_string()))
    }

    /// Checks names, sizes and every signal.
    pub fn check(&self) -> Result<()> {
        if let Some(why) = unsafe_file_name(&self.name) {
            return Err(SpecError::new("name", format!("\"{}\" {why}", self.name)));
        }
        if !(self.start.is_finite() && self.stop.is_finite() && self.stop > self.start) {
            return Err(SpecError::new(
                "stop",
                format!(
                    "start = {}, stop = {}; expected finite with stop > start",
                    self.start, self.stop
                ),
            ));
        }
        if !(self.step.is_finite() && self.step > 0.0) {
            return Err(SpecError::new(
                "step",
                format!("{}; expected a finite step > 0", self.step),
            ));
        }
        if self.outputs.is_empty() || self.outputs.len() > MAX_OUTPUTS {
            return Err(SpecError::new(
                "outputs",
                format!(
                    "{} outputs; expected 1 to {MAX_OUTPUTS}",
                    self.outputs.len()
                ),
            ));
        }
        for (i, o) in self.outputs.iter().enumerate() {
            let item = format!("outputs[{i}]");
            if let Some(why) = invalid_signal_name(&o.name) {
                return Err(SpecError::new(
                    format!("{item}.name"),
                    format!("\"{}\" {why}", o.name),
                ));
            }
            if self.outputs[..i].iter().any(|p| p.name == o.name) {
                return Err(SpecError::new(
                    format!("{item}.name"),
                    format!("\"{}\" is given twice", o.name),
                ));
            }
            o.signal
                .check()
                .map_err(|e| SpecError::new(format!("{item}.signal"), e))?;
        }
        Ok(())
    }
}

fn location(text: &str, span: Option<std::ops::Range<usize>>) -> String {
    match span {
        Some(r) => {
            let line = text[..r.start.min(text.len())].matches('\n').count() + 1;
            format!(" (line {line})")
        }
        None => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_spec_reads_back_what_it_writes() {
        let spec = SignalSourceSpec {
            name: "Signals_case".into(),
            description: "test".into(),
            start: 0.0,
            stop: 10.0,
            step: 0.01,
            outputs: vec![
                SourceOutput {
                    name: "controller_r".into(),
                    drives: Some("controller.r".into()),
                    signal: Signal::Sum {
                        terms: vec![
                            Signal::Constant { value: 0.5 },
                            Signal::Step {
                                time: 5.0,
                                after: -0.2,
                                before: 0.0,
                            },
                        ],
                    },
                },
                SourceOutput {
                    name: "plant_d2".into(),
                    drives: None,
                    signal: Signal::PiecewiseLinear {
                        points: vec![[0.0, 1.0], [2.0, 0.1 + 0.2]],
                    },
                },
            ],
        };
        let text = spec.to_toml().unwrap();
        assert_eq!(SignalSourceSpec::parse(&text).unwrap(), spec);
    }

    #[test]
    fn bad_specs_name_the_item() {
        let base = "name = \"S\"\nstop = 1.0\nstep = 0.1\n";
        let cases = [
            (format!("{base}outputs = []"), "outputs"),
            (
                format!("{base}[[outputs]]\nname = \"1x\"\nsignal = {{ type = \"constant\", value = 1.0 }}\n"),
                "outputs[0].name",
            ),
            (
                format!("{base}[[outputs]]\nname = \"x\"\nsignal = {{ type = \"pulse\", start = 0.0, width = -1.0, amplitude = 1.0 }}\n"),
                "outputs[0].signal",
            ),
            (
                "name = \"../x\"\nstop = 1.0\nstep = 0.1\noutputs = []".to_string(),
                "name",
            ),
            (format!("{base}bogus = 1\n"), "spec"),
        ];
        for (text, item) in cases {
            let e = SignalSourceSpec::parse(&text).unwrap_err();
            assert_eq!(e.item, item, "{text}: {e}");
        }
    }
}
