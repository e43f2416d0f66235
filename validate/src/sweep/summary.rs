//! What a sweep reports: per metric its distribution (mean, percentiles, worst sample with
//! its parameters), per assertion the fraction of samples failing it, the nominal sample's
//! step error; as `samples.csv`, `summary.json`, `summary.md` and one CDF plot per metric.

use super::spec::SweepSpec;
use super::table::{field, number, Row};
use plotters::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// The worst sample of a metric: its largest value.
#[derive(Debug, Clone, Serialize)]
pub struct Worst {
    /// Sample index.
    pub sample: usize,
    /// The metric's value.
    pub value: f64,
    /// The sample's parameters by name.
    pub parameters: BTreeMap<String, f64>,
}

/// The distribution of one metric over the samples whose run gave a value.
#[derive(Debug, Clone, Serialize)]
pub struct MetricSummary {
    /// "metric.kind".
    pub metric: String,
    /// Samples with a finite value.
    pub count: usize,
    /// Mean.
    pub mean: f64,
    /// Smallest value.
    pub min: f64,
    /// 5th percentile (linear interpolation between order statistics).
    pub p5: f64,
    /// Median.
    pub p50: f64,
    /// 95th percentile.
    pub p95: f64,
    /// Largest value.
    pub max: f64,
    /// The sample with the largest value.
    pub worst: Option<Worst>,
}

/// How many samples failed one assertion.
#[derive(Debug, Clone, Serialize)]
pub struct AssertionSummary {
    /// The assertion in words.
    pub text: String,
    /// "metric.kind".
    pub metric: String,
    /// Samples failing it (a failed run fails every assertion).
    pub failed: usize,
    /// failed / samples.
    pub fail_fraction: f64,
    /// The largest fraction allowed.
    pub max_fail_fraction: f64,
    /// Whether the fraction stays within the allowed one.
    pub holds: bool,
}

/// The accuracy of the nominal sample's metrics: at the sweep's step, at half of it (the
/// step error every sample's metric carries, to first order) and against the continuous-time
/// reference of the same closed loop, computed without co-simulation.
#[derive(Debug, Clone, Serialize)]
pub struct NominalAccuracy {
    /// "metric.kind".
    pub metric: String,
    /// At the step h.
    pub at_h: f64,
    /// At h/2.
    pub at_half_h: f64,
    /// at_h − at_half_h.
    pub difference: f64,
    /// |difference| / |at_half_h|.
    pub relative: f64,
    /// The continuous-time reference's value (NaN where the case has none).
    pub reference: f64,
    /// |at_h − reference| / |reference|.
    pub reference_relative: f64,
}

/// The sweep's summary.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Sweep name.
    pub name: String,
    /// Title.
    pub title: String,
    /// Design.
    pub design: String,
    /// Seed (Monte-Carlo).
    pub seed: Option<u64>,
    /// Communication step of every sample.
    pub step: f64,
    /// Number of samples.
    pub samples: usize,
    /// Samples whose run failed.
    pub failed_runs: usize,
    /// Samples that failed nothing.
    pub pass_fraction: f64,
    /// Per metric.
    pub metrics: Vec<MetricSummary>,
    /// Per assertion.
    pub assertions: Vec<AssertionSummary>,
    /// The nominal sample's accuracy.
    pub nominal_accuracy: Vec<NominalAccuracy>,
    /// Why the nominal sample has no continuous-time reference, where it has none.
    pub reference_note: Option<String>,
}

/// A number for the tables: fixed point in a readable range, else scientific.
fn show(x: f64) -> String {
    if x == 0.0 || (1e-3..1e6).contains(&x.abs()) {
        format!("{x:.6}")
    } else {
        format!("{x:.4e}")
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

impl Summary {
    /// Summarizes `rows` (every sample, in index order); `nominal` holds the nominal sample's
    /// metrics at h, h/2 and by the continuous-time reference, when they were run.
    pub fn of(spec: &SweepSpec, step: f64, rows: &[Row], nominal: Option<&[Row; 3]>) -> Self {
        let names: Vec<&str> = spec.parameters.iter().map(|p| p.name.as_str()).collect();
        let metrics = spec
            .metrics
            .iter()
            .enumerate()
            .map(|(k, metric)| {
                let mut values: Vec<(f64, usize)> = rows
                    .iter()
                    .map(|r| (r.metrics[k], r.index))
                    .filter(|(x, _)| x.is_finite())
                    .collect();
                values.sort_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)));
                let sorted: Vec<f64> = values.iter().map(|v| v.0).collect();
                let worst = values.last().map(|&(value, sample)| Worst {
                    sample,
                    value,
                    parameters: names
                        .iter()
                        .zip(
                            &rows
                                .iter()
                                .find(|r| r.index == sample)
                                .expect("listed")
                                .parameters,
                        )
                        .map(|(n, v)| (n.to_string(), *v))
                        .collect(),
                });
                MetricSummary {
                    metric: metric.clone(),
                    count: sorted.len(),
                    mean: if sorted.is_empty() {
                        f64::NAN
                    } else {
                        sorted.iter().sum::<f64>() / sorted.len() as f64
                    },
                    min: sorted.first().copied().unwrap_or(f64::NAN),
                    p5: percentile(&sorted, 0.05),
                    p50: percentile(&sorted, 0.5),
                    p95: percentile(&sorted, 0.95),
                    max: sorted.last().copied().unwrap_or(f64::NAN),
                    worst,
                }
            })
            .collect();
        let n = rows.len().max(1) as f64;
        let assertions = spec
            .assertions
            .iter()
            .map(|a| {
                let k = a.index_in(spec);
                let failed = rows
                    .iter()
                    .filter(|r| r.error.is_some() || !a.holds(r.metrics[k]))
                    .count();
                let fail_fraction = failed as f64 / n;
                AssertionSummary {
                    text: a.describe(),
                    metric: a.metric.clone(),
                    failed,
                    fail_fraction,
                    max_fail_fraction: a.max_fail_fraction,
                    holds: fail_fraction <= a.max_fail_fraction,
                }
            })
            .collect();
        let passing = rows.iter().filter(|r| passes(spec, r)).count();
        let nominal_accuracy = nominal
            .map(|[h, h2, reference]| {
                spec.metrics
                    .iter()
                    .enumerate()
                    .map(|(k, metric)| {
                        let (a, b, r) = (h.metrics[k], h2.metrics[k], reference.metrics[k]);
                        NominalAccuracy {
                            metric: metric.clone(),
                            at_h: a,
                            at_half_h: b,
                            difference: a - b,
                            relative: (a - b).abs() / b.abs(),
                            reference: r,
                            reference_relative: (a - r).abs() / r.abs(),
                        }
                    })
                    .collect()
            })
            .unwrap_or_default();
        let reference_note = nominal.and_then(|n| n[2].error.clone());
        Summary {
            name: spec.name.clone(),
            title: spec.title.clone(),
            design: format!("{:?}", spec.design),
            seed: (spec.design == super::spec::Design::MonteCarlo).then_some(spec.seed),
            step,
            samples: rows.len(),
            failed_runs: rows.iter().filter(|r| r.error.is_some()).count(),
            pass_fraction: passing as f64 / n,
            metrics,
            assertions,
            nominal_accuracy,
            reference_note,
        }
    }

    /// Whether every assertion holds within its allowed fraction.
    pub fn holds(&self) -> bool {
        self.assertions.iter().all(|a| a.holds)
    }

    /// The Markdown summary.
    pub fn markdown(&self) -> String {
        let mut md = String::new();
        let _ = writeln!(md, "# {}\n", self.title);
        let _ = writeln!(
            md,
            "{} samples ({} design{}), communication step {} s; {} runs failed; {:.2} % of the samples pass every assertion.\n",
            self.samples,
            self.design,
            self.seed.map(|s| format!(", seed {s}")).unwrap_or_default(),
            self.step,
            self.failed_runs,
            100.0 * self.pass_fraction
        );
        md.push_str("| metric | samples | mean | min | p5 | p50 | p95 | max | worst sample |\n");
        md.push_str("|---|---:|---:|---:|---:|---:|---:|---:|---|\n");
        for m in &self.metrics {
            let worst = m
                .worst
                .as_ref()
                .map(|w| {
                    let p: Vec<String> = w
                        .parameters
                        .iter()
                        .map(|(k, v)| format!("{k} = {}", show(*v)))
                        .collect();
                    format!("#{}: {}", w.sample, p.join(", "))
                })
                .unwrap_or_default();
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                m.metric,
                m.count,
                show(m.mean),
                show(m.min),
                show(m.p5),
                show(m.p50),
                show(m.p95),
                show(m.max),
                worst
            );
        }
        if !self.assertions.is_empty() {
            md.push_str("\n| assertion | failing samples | fraction | allowed | verdict |\n");
            md.push_str("|---|---:|---:|---:|---|\n");
            for a in &self.assertions {
                let _ = writeln!(
                    md,
                    "| {} | {} | {:.4} | {} | {} |",
                    a.text,
                    a.failed,
                    a.fail_fraction,
                    a.max_fail_fraction,
                    if a.holds { "holds" } else { "FAILS" }
                );
            }
        }
        if !self.nominal_accuracy.is_empty() {
            md.push_str("\nAccuracy of the nominal sample: at h and h/2 (the step error every sample's metric carries, to first order) and against the continuous-time reference of the same loop, computed without co-simulation:\n\n");
            md.push_str("| metric | at h | at h/2 | step error | relative | reference | relative to reference |\n|---|---:|---:|---:|---:|---:|---:|\n");
            for e in &self.nominal_accuracy {
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {:.3e} | {:.3e} | {} | {:.3e} |",
                    e.metric,
                    show(e.at_h),
                    show(e.at_half_h),
                    e.difference,
                    e.relative,
                    show(e.reference),
                    e.reference_relative
                );
            }
            if let Some(note) = &self.reference_note {
                let _ = writeln!(md, "\n{note}");
            }
        }
        for m in &self.metrics {
            let _ = writeln!(md, "\n![{}](cdf_{}.svg)", m.metric, file_stem(&m.metric));
        }
        md
    }
}

/// Whether a sample ran and meets every assertion.
pub fn passes(spec: &SweepSpec, row: &Row) -> bool {
    row.error.is_none()
        && spec.assertions.iter().all(|a| {
            let k = a.index_in(spec);
            a.holds(row.metrics[k])
        })
}

/// A metric's name as a file stem.
pub fn file_stem(metric: &str) -> String {
    metric.replace('.', "_")
}

/// `samples.csv`: every sample with its parameters, metrics, a column per assertion, whether
/// it passes everything, and its error.
pub fn samples_csv(spec: &SweepSpec, rows: &[Row]) -> String {
    let mut out = String::from("sample");
    let assertion_columns: Vec<String> = spec
        .assertions
        .iter()
        .enumerate()
        .map(|(k, a)| format!("assertion_{}_{}", k + 1, file_stem(&a.metric)))
        .collect();
    for name in spec
        .parameters
        .iter()
        .map(|p| &p.name)
        .chain(&spec.metrics)
        .chain(&assertion_columns)
    {
        out.push(',');
        field(&mut out, name);
    }
    out.push_str(",pass,error\n");
    for row in rows {
        let _ = write!(out, "{}", row.index);
        for x in row.parameters.iter().chain(&row.metrics) {
            out.push(',');
            number(&mut out, *x);
        }
        for a in &spec.assertions {
            let k = a.index_in(spec);
            let ok = row.error.is_none() && a.holds(row.metrics[k]);
            out.push_str(if ok { ",true" } else { ",false" });
        }
        out.push_str(if passes(spec, row) {
            ",true,"
        } else {
            ",false,"
        });
        if let Some(e) = &row.error {
            field(&mut out, e);
        }
        out.push('\n');
    }
    out
}

/// Draws the empirical CDF of one metric into an SVG file.
pub fn plot_cdf(
    path: &Path,
    title: &str,
    metric: &str,
    rows: &[Row],
    k: usize,
) -> Result<(), String> {
    let mut values: Vec<f64> = rows
        .iter()
        .map(|r| r.metrics[k])
        .filter(|x| x.is_finite())
        .collect();
    if values.is_empty() {
        return Err(format!("{metric}: no sample has a value to plot"));
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    let stride = n.div_ceil(4000).max(1);
    let mut points: Vec<(f64, f64)> = values
        .iter()
        .enumerate()
        .step_by(stride)
        .map(|(i, x)| (*x, (i + 1) as f64 / n as f64))
        .collect();
    points.push((values[n - 1], 1.0));
    let (x0, x1) = (values[0], values[n - 1]);
    let pad = ((x1 - x0) * 0.05).max(x1.abs() * 1e-9).max(1e-12);
    let e = |err: &dyn std::fmt::Display| format!("{}: {err}", path.display());
    let root = SVGBackend::new(path, (720, 400)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(format!("{title}: {metric}"), ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(52)
        .build_cartesian_2d((x0 - pad)..(x1 + pad), 0.0..1.0)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc(metric)
        .y_desc("fraction of samples ≤ value")
        .draw()
        .map_err(|x| e(&x))?;
    chart
        .draw_series(LineSeries::new(points, BLUE.stroke_width(1)))
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_interpolate_between_order_statistics() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(percentile(&v, 0.5), 3.0);
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert_eq!(percentile(&v, 1.0), 5.0);
        assert!((percentile(&v, 0.05) - 1.2).abs() < 1e-15);
        assert!(percentile(&[], 0.5).is_nan());
    }
}
