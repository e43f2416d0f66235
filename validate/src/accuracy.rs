//! The accuracy of every reported metric: its step error (the case rerun at h/2, with the
//! Richardson value), its agreement with the continuous-time reference
//! ([`crate::reference`]), the observed convergence order (h, h/2, h/4), and the claims whose
//! verdict could flip within those errors.

use crate::master::Coupling;
use crate::metrics::Metrics;
use crate::scenario::{ClaimResult, Scenario};
use std::collections::BTreeMap;
use std::fmt::Write;

/// The metric kinds whose accuracy is reported.
pub const KINDS: [&str; 3] = ["iae", "ise", "rmse"];

/// A metric whose value moves by less than this fraction from h to h/2 has converged; no
/// order is read from it.
pub const CONVERGED: f64 = 2e-6;

/// The agreement the default step must reach with the reference: 0.1 %.
pub const TARGET: f64 = 1e-3;

/// Metrics by metric name.
pub type CaseMetrics = BTreeMap<String, Metrics>;

/// What is known of one case's accuracy.
#[derive(Debug, Clone, Default)]
pub struct CaseAccuracy {
    /// The case's name.
    pub case: String,
    /// Its label.
    pub label: String,
    /// Its communication step h.
    pub step: f64,
    /// Metrics at h.
    pub at_h: CaseMetrics,
    /// At h/2.
    pub half: Option<CaseMetrics>,
    /// At h/4 (the case that shows the convergence order).
    pub quarter: Option<CaseMetrics>,
    /// The continuous-time reference, or why there is none.
    pub reference: Option<Result<CaseMetrics, String>>,
}

/// The convergence order of the coupling: 1 holding inputs, 2 ramping them.
pub fn order(coupling: Coupling) -> i32 {
    match coupling {
        Coupling::Hold => 1,
        Coupling::Ramp => 2,
    }
}

/// The estimated error of a metric at step h from its value at h/2, for a coupling of order
/// `p`: |m(h) − m(h/2)|·2^p/(2^p − 1).
pub fn step_error(at_h: f64, half: f64, p: i32) -> f64 {
    let gain = 2f64.powi(p);
    (at_h - half).abs() * gain / (gain - 1.0)
}

/// The estimated error of a metric at step h from its value at 2h, for a coupling of order
/// `p`: |m(2h) − m(h)|/(2^p − 1) (with m(h) = m* + C·h^p, the difference is C·h^p·(2^p − 1)).
/// A check run at 2h costs half the run at h, one at h/2 twice as much.
pub fn step_error_from_coarser(coarser: f64, at_h: f64, p: i32) -> f64 {
    (coarser - at_h).abs() / (2f64.powi(p) - 1.0)
}

fn value(m: &CaseMetrics, metric: &str, kind: &str) -> Option<f64> {
    m.get(metric).and_then(|x| x.get(kind))
}

/// One row of the accuracy table.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Case name.
    pub case: String,
    /// Metric name.
    pub metric: String,
    /// Kind (iae, ise, rmse).
    pub kind: String,
    /// The case's step h.
    pub step: f64,
    /// Value at h.
    pub at_h: f64,
    /// Value at h/2.
    pub half: Option<f64>,
    /// Estimated error of the value at h: |m(h) − m(h/2)|·2^p/(2^p − 1).
    pub step_error: Option<f64>,
    /// Richardson extrapolation m(h/2) + (m(h/2) − m(h))/(2^p − 1).
    pub richardson: Option<f64>,
    /// The reference value.
    pub reference: Option<f64>,
    /// |m(h) − reference| relative to max(|reference|, the metric's scale floor).
    pub relative: Option<f64>,
}

/// The rows of a scenario's accuracy table. The relative difference of a metric near zero
/// (an output a decoupler keeps still) is taken against 0.1 % of the largest value of that
/// kind (IAE, ISE or RMSE) over all the scenario's metrics and cases, the size of the
/// responses it is measured beside, so that a step-size residue on a vanishing value does
/// not count as a large relative error.
pub fn rows(scenario: &Scenario, cases: &[CaseAccuracy]) -> Vec<Row> {
    let p = order(scenario.coupling);
    let gain = 2f64.powi(p);
    let scale = |kind: &str| {
        cases
            .iter()
            .flat_map(|c| {
                let source = match &c.reference {
                    Some(Ok(r)) => r,
                    _ => &c.at_h,
                };
                scenario
                    .metrics
                    .iter()
                    .filter_map(move |m| value(source, &m.name, kind))
            })
            .fold(0.0f64, |a, v| a.max(v.abs()))
    };
    let mut out = Vec::new();
    for m in &scenario.metrics {
        for kind in KINDS {
            let scale = scale(kind);
            for c in cases {
                let Some(at_h) = value(&c.at_h, &m.name, kind) else {
                    continue;
                };
                let half = c.half.as_ref().and_then(|h| value(h, &m.name, kind));
                let reference = match &c.reference {
                    Some(Ok(r)) => value(r, &m.name, kind),
                    _ => None,
                };
                out.push(Row {
                    case: c.case.clone(),
                    metric: m.name.clone(),
                    kind: kind.into(),
                    step: c.step,
                    at_h,
                    half,
                    step_error: half.map(|h2| step_error(at_h, h2, p)),
                    richardson: half.map(|h2| h2 + (h2 - at_h) / (gain - 1.0)),
                    reference,
                    relative: reference
                        .map(|r| (at_h - r).abs() / r.abs().max(TARGET * scale).max(1e-300)),
                });
            }
        }
    }
    out
}

/// Observed orders log2(|m(h) − m(h/2)| / |m(h/2) − m(h/4)|) of the case that has an h/4
/// run, by metric (its IAE); NaN where the metric moved by less than [`CONVERGED`] from h to
/// h/2.
pub fn observed_orders(scenario: &Scenario, cases: &[CaseAccuracy]) -> Vec<(String, String, f64)> {
    let mut out = Vec::new();
    for c in cases {
        let (Some(half), Some(quarter)) = (&c.half, &c.quarter) else {
            continue;
        };
        for m in &scenario.metrics {
            let (Some(a), Some(b), Some(q)) = (
                value(&c.at_h, &m.name, "iae"),
                value(half, &m.name, "iae"),
                value(quarter, &m.name, "iae"),
            ) else {
                continue;
            };
            let (d1, d2) = ((a - b).abs(), (b - q).abs());
            if d1 <= CONVERGED * a.abs() {
                // The step error is below what the order could be read from (the metric's
                // own quadrature and rounding): reported as converged, NaN here.
                out.push((c.case.clone(), m.name.clone(), f64::NAN));
            } else if d2 > 0.0 {
                out.push((c.case.clone(), m.name.clone(), (d1 / d2).log2()));
            }
        }
    }
    out
}

/// The claims whose verdict could flip within the errors of their values (the larger of
/// the step error and the difference from the reference, on each side).
pub fn could_flip(claims: &[ClaimResult], table: &[Row]) -> Vec<String> {
    let error = |case: &str, metric_kind: &str| -> f64 {
        let (metric, kind) = metric_kind.split_once('.').unwrap_or((metric_kind, ""));
        table
            .iter()
            .find(|r| r.case == case && r.metric == metric && r.kind == kind)
            .map(|r| {
                let by_reference = r.reference.map(|x| (r.at_h - x).abs()).unwrap_or(0.0);
                r.step_error.unwrap_or(0.0).max(by_reference)
            })
            .unwrap_or(0.0)
    };
    let mut out = Vec::new();
    for c in claims {
        let claim = &c.claim;
        let small = error(&claim.smaller, &claim.metric);
        let large = match (&claim.larger, claim.below.or(claim.above)) {
            (_, Some(_)) => 0.0,
            (case, _) => {
                error(
                    case.as_deref().unwrap_or(&claim.smaller),
                    claim.larger_metric.as_deref().unwrap_or(&claim.metric),
                ) * claim.factor
            }
        };
        let margin = (c.values.1
            * if claim.below.or(claim.above).is_some() {
                1.0
            } else {
                claim.factor
            })
            - c.values.0;
        if margin.abs() <= small + large {
            out.push(format!(
                "{} (margin {:.3e}, errors {:.3e} + {:.3e})",
                claim.text, margin, small, large
            ));
        }
    }
    out
}

fn number(x: Option<f64>) -> String {
    x.map_or("–".into(), |v| format!("{v:.6}"))
}

/// The Markdown accuracy section of a scenario.
pub fn section(
    scenario: &Scenario,
    cases: &[CaseAccuracy],
    table: &[Row],
    flips: &[String],
) -> String {
    let mut s = String::new();
    let p = order(scenario.coupling);
    let _ = writeln!(
        s,
        "### Accuracy\n\nEach metric at its case's communication step h (the scenario's is {} s), at h/2, the estimated step error |m(h) − m(h/2)|·2^p/(2^p − 1) with p = {p} ({} coupling), the Richardson value, and the continuous-time reference (the same designs integrated as one system, rtol {:e}, dead times exact); the difference is relative to the reference (or, for values near zero such as a decoupled output's, to 0.1 % of the largest value of that kind in the scenario). Target: 0.1 %.\n",
        scenario.step,
        scenario.coupling,
        crate::reference::TOLERANCE.rtol,
    );
    let _ = writeln!(
        s,
        "| case | metric | h | at h | at h/2 | step error | Richardson | reference | difference | within 0.1 % |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    for r in table {
        let label = cases
            .iter()
            .find(|c| c.case == r.case)
            .map_or(r.case.clone(), |c| c.label.clone());
        let _ = writeln!(
            s,
            "| {} | {}.{} | {} | {:.6} | {} | {} | {} | {} | {} | {} |",
            label,
            r.metric,
            r.kind,
            r.step,
            r.at_h,
            number(r.half),
            r.step_error.map_or("–".into(), |e| format!("{e:.2e}")),
            number(r.richardson),
            number(r.reference),
            r.relative
                .map_or("–".into(), |d| format!("{:.3} %", 100.0 * d)),
            match r.relative {
                Some(d) if d <= TARGET => "yes",
                Some(_) => "**no**",
                None => "–",
            }
        );
    }
    let missing: Vec<String> = cases
        .iter()
        .filter_map(|c| match &c.reference {
            Some(Err(why)) => Some(format!("{}: {why}", c.label)),
            _ => None,
        })
        .collect();
    if !missing.is_empty() {
        let _ = writeln!(s, "\nNo reference for: {}.", missing.join("; "));
    }
    let orders = observed_orders(scenario, cases);
    if !orders.is_empty() {
        let text: Vec<String> = orders
            .iter()
            .map(|(case, metric, p)| {
                if p.is_nan() {
                    format!("{case} {metric}.iae: converged (h to h/2 below 2e-6)")
                } else {
                    format!("{case} {metric}.iae: {p:.2}")
                }
            })
            .collect();
        let _ = writeln!(
            s,
            "\nObserved convergence order (h, h/2, h/4): {}.",
            text.join(", ")
        );
    }
    if flips.is_empty() {
        let _ = writeln!(s, "\nNo claim's verdict could flip within these errors.\n");
    } else {
        let _ = writeln!(
            s,
            "\nClaims whose verdict could flip within these errors:\n"
        );
        for f in flips {
            let _ = writeln!(s, "- {f}");
        }
        s.push('\n');
    }
    s
}

/// CSV rows (without header) of the accuracy table, for results/accuracy.csv.
pub fn csv_rows(scenario: &Scenario, table: &[Row]) -> String {
    let mut s = String::new();
    let f = |x: Option<f64>| x.map_or(String::new(), |v| format!("{v:e}"));
    for r in table {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{:e},{},{},{},{},{}",
            scenario.name,
            r.case,
            r.metric,
            r.kind,
            r.step,
            r.at_h,
            f(r.half),
            f(r.step_error),
            f(r.richardson),
            f(r.reference),
            f(r.relative)
        );
    }
    s
}
