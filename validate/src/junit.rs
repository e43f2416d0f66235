//! Verdicts of a run as a JUnit XML report (`quell run --junit FILE`), the format CI systems
//! read: one test suite per scenario, one test case per claim or assertion. A failure carries
//! the measured value and the bound or the other case's value; a thesis claim documented as
//! not holding (and not holding) is skipped with its note; one documented as not holding that
//! now holds passes with a message saying so.

use crate::scenario::ClaimResult;
use quick_xml::escape::escape;
use std::fmt::Write;

/// One claim or assertion checked on a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// Scenario name.
    pub scenario: String,
    /// The claim's text.
    pub text: String,
    /// "case metric.kind = value" compared with "… = value" or "bound", in words.
    pub comparison: String,
    /// Whether it holds.
    pub holds: bool,
    /// Whether the scenario expects it to hold.
    pub expected: bool,
    /// The scenario's note, where it gives one.
    pub note: Option<String>,
}

impl Verdict {
    /// The verdict of `c` in `scenario`.
    pub fn of(scenario: &str, c: &ClaimResult) -> Self {
        let claim = &c.claim;
        let left = format!("{} {} = {:e}", claim.smaller, claim.metric, c.values.0);
        let comparison = if let Some(b) = claim.above {
            format!("{left}, expected above {b:e}")
        } else if let Some(b) = claim.below {
            format!("{left}, expected below {b:e}")
        } else {
            let other = format!(
                "{} {}",
                claim.larger.as_deref().unwrap_or(&claim.smaller),
                claim.larger_metric.as_deref().unwrap_or(&claim.metric)
            );
            if claim.factor == 1.0 {
                format!("{left}, expected below {other} = {:e}", c.values.1)
            } else {
                format!(
                    "{left}, expected below {} × {other} = {:e}",
                    claim.factor,
                    claim.factor * c.values.1
                )
            }
        };
        Verdict {
            scenario: scenario.to_string(),
            text: claim.text.clone(),
            comparison,
            holds: c.holds,
            expected: claim.holds,
            note: claim.note.clone(),
        }
    }

    /// Whether CI should fail on it: expected to hold and does not.
    pub fn failed(&self) -> bool {
        self.expected && !self.holds
    }

    /// Documented as not holding, and does not.
    pub fn skipped(&self) -> bool {
        !self.expected && !self.holds
    }
}

/// The JUnit XML document of `verdicts` (grouped by scenario in their order); `seconds` per
/// scenario where known.
pub fn document(verdicts: &[Verdict], seconds: &[(String, f64)]) -> String {
    let mut suites: Vec<(&str, Vec<&Verdict>)> = Vec::new();
    for v in verdicts {
        match suites.iter_mut().find(|(name, _)| *name == v.scenario) {
            Some((_, list)) => list.push(v),
            None => suites.push((&v.scenario, vec![v])),
        }
    }
    let count = |list: &[&Verdict], f: fn(&Verdict) -> bool| list.iter().filter(|v| f(v)).count();
    let all: Vec<&Verdict> = verdicts.iter().collect();
    let mut s = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        s,
        "<testsuites name=\"quell\" tests=\"{}\" failures=\"{}\" skipped=\"{}\">",
        all.len(),
        count(&all, Verdict::failed),
        count(&all, Verdict::skipped)
    );
    for (name, list) in &suites {
        let time = seconds
            .iter()
            .find(|(n, _)| n == name)
            .map_or(0.0, |(_, t)| *t);
        let _ = writeln!(
            s,
            "  <testsuite name=\"{}\" tests=\"{}\" failures=\"{}\" skipped=\"{}\" time=\"{time:.3}\">",
            escape(*name),
            list.len(),
            count(list, Verdict::failed),
            count(list, Verdict::skipped)
        );
        for v in list {
            let _ = write!(
                s,
                "    <testcase classname=\"{}\" name=\"{}\"",
                escape(*name),
                escape(v.text.as_str())
            );
            if v.failed() {
                let _ = writeln!(
                    s,
                    ">\n      <failure type=\"assertion\" message=\"{}\">{}</failure>\n    </testcase>",
                    escape(v.comparison.as_str()),
                    escape(format!("{}: {}", v.text, v.comparison).as_str())
                );
            } else if v.skipped() {
                let _ = writeln!(
                    s,
                    ">\n      <skipped message=\"{}\"/>\n    </testcase>",
                    escape(
                        format!(
                            "documented as not holding: {} ({})",
                            v.note.as_deref().unwrap_or(""),
                            v.comparison
                        )
                        .as_str()
                    )
                );
            } else if !v.expected {
                let _ = writeln!(
                    s,
                    ">\n      <system-out>{}</system-out>\n    </testcase>",
                    escape(
                        format!("documented as not holding, but holds: {}", v.comparison).as_str()
                    )
                );
            } else {
                let _ = writeln!(s, "/>");
            }
        }
        let _ = writeln!(s, "  </testsuite>");
    }
    s.push_str("</testsuites>\n");
    s
}
