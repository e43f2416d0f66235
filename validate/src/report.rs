//! The report: per scenario a metrics table, the thesis's claims with verdicts, and plots
//! like the thesis figures (SVG), collected in `report.md`.

use crate::scenario::{CaseResult, ClaimResult, Scenario};
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// Most points drawn per curve (longer traces are thinned by a stride).
pub const MAX_POINTS: usize = 6000;

/// Draws `column` of every case over time into an SVG file.
pub fn plot(
    path: &Path,
    title: &str,
    column: &str,
    reference: Option<&str>,
    results: &[CaseResult],
) -> Result<(), String> {
    plot_series(path, title, "time [s]", column, column, reference, results)
}

fn plot_xy(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    results: &[CaseResult],
) -> Result<(), String> {
    plot_series(path, title, x_label, y_label, "value", None, results)
}

fn plot_series(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    column: &str,
    reference: Option<&str>,
    results: &[CaseResult],
) -> Result<(), String> {
    let mut series: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    if let (Some(reference), Some(first)) = (reference, results.first()) {
        if let Some(r) = first.trace.column(reference) {
            series.push((
                format!("{reference} (reference)"),
                first.trace.time().into_iter().zip(r).collect(),
            ));
        }
    }
    for r in results {
        if let Some(y) = r.trace.column(column) {
            series.push((r.label.clone(), r.trace.time().into_iter().zip(y).collect()));
        }
    }
    if series.is_empty() {
        return Err(format!("nothing to plot for {column}"));
    }
    plot_lines(path, title, x_label, y_label, series)
}

/// Draws named (x, y) series into an SVG file.
pub fn plot_lines(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: Vec<(String, Vec<(f64, f64)>)>,
) -> Result<(), String> {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (_, pts) in &series {
        for (x, y) in pts {
            x0 = x0.min(*x);
            x1 = x1.max(*x);
            if y.is_finite() {
                y0 = y0.min(*y);
                y1 = y1.max(*y);
            }
        }
    }
    let pad = ((y1 - y0) * 0.05).max(1e-9);
    let root = SVGBackend::new(path, (960, 440)).into_drawing_area();
    let e = |err: &dyn std::fmt::Display| err.to_string();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .draw()
        .map_err(|x| e(&x))?;
    for (i, (label, pts)) in series.into_iter().enumerate() {
        let stride = pts.len().div_ceil(MAX_POINTS).max(1);
        let color = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(
                pts.into_iter().step_by(stride),
                color.stroke_width(1),
            ))
            .map_err(|x| e(&x))?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

/// The Markdown section of one scenario (plots are referenced relative to the report).
pub fn section(
    scenario: &Scenario,
    results: &[CaseResult],
    claims: &[ClaimResult],
    plots: &[(String, String)],
) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "## {}\n\nThesis: {}. Step {} s, stop {} s, {} exchange, {} coupling.\n",
        scenario.title,
        scenario.thesis,
        scenario.step,
        scenario.stop,
        scenario.order,
        scenario.coupling
    );
    for note in &scenario.notes {
        let _ = writeln!(s, "- {note}");
    }
    if !scenario.notes.is_empty() {
        s.push('\n');
    }
    for m in &scenario.metrics {
        let _ = writeln!(
            s,
            "Metric `{}`: e = {} − {} over [{}, {}] s.\n\n| case | IAE | ISE | RMSE | max abs(e) | overshoot | thesis |\n|---|---|---|---|---|---|---|",
            m.name,
            m.reference,
            m.signal,
            m.from.unwrap_or(scenario.start),
            m.to.unwrap_or(scenario.stop)
        );
        for r in results {
            if let Some(x) = r.metrics.get(&m.name) {
                let thesis: Vec<String> = r
                    .thesis
                    .iter()
                    .filter(|(k, _)| k.starts_with(&format!("{}.", m.name)))
                    .map(|(k, v)| format!("{k} = {v}"))
                    .collect();
                let _ = writeln!(
                    s,
                    "| {} | {:.6} | {:.6} | {:.6} | {:.6} | {:.6} | {} |",
                    r.label,
                    x.iae,
                    x.ise,
                    x.rmse,
                    x.max_abs,
                    x.overshoot,
                    if thesis.is_empty() {
                        "–".into()
                    } else {
                        thesis.join(", ")
                    }
                );
            }
        }
        s.push('\n');
    }
    if !claims.is_empty() {
        let _ = writeln!(
            s,
            "| thesis claim | metric | values | holds |\n|---|---|---|---|"
        );
        for c in claims {
            let _ = writeln!(
                s,
                "| {} | {} | {} = {:.6} {} {}{} = {:.6} | {} |",
                c.claim.text,
                c.claim.metric,
                c.claim.smaller,
                c.values.0,
                if c.claim.above.is_some() { ">" } else { "<" },
                if c.claim.factor == 1.0 {
                    String::new()
                } else {
                    format!("{} × ", c.claim.factor)
                },
                match (
                    &c.claim.larger,
                    &c.claim.larger_metric,
                    c.claim.below.or(c.claim.above)
                ) {
                    (_, _, Some(_)) => "bound".to_string(),
                    (case, Some(m), None) =>
                        format!("{} ({m})", case.as_deref().unwrap_or(&c.claim.smaller)),
                    (Some(case), None, None) => case.clone(),
                    (None, None, None) => String::new(),
                },
                c.values.1,
                match (c.holds, c.claim.holds) {
                    (true, true) => "yes".to_string(),
                    (false, false) => format!(
                        "no, as documented: {}",
                        c.claim.note.clone().unwrap_or_default()
                    ),
                    (true, false) => "**yes, though documented as not holding**".to_string(),
                    (false, true) => "**no**".to_string(),
                }
            );
        }
        s.push('\n');
    }
    for (title, file) in plots {
        let _ = writeln!(s, "![{title}]({file})\n");
    }
    s
}

/// Draws a sweep (metric against log10 ω) into an SVG file.
pub fn plot_sweep(path: &Path, result: &crate::scenario::SweepResult) -> Result<(), String> {
    let cases: Vec<CaseResult> = result
        .series
        .iter()
        .map(|(name, label, values)| CaseResult {
            name: name.clone(),
            label: label.clone(),
            trace: crate::master::Trace {
                columns: vec!["time".into(), "value".into()],
                rows: values
                    .iter()
                    .map(|p| vec![p.omega.log10(), p.value])
                    .collect(),
            },
            metrics: Default::default(),
            thesis: Default::default(),
            ending: crate::master::Ending::Completed,
            warnings: Vec::new(),
        })
        .collect();
    plot_xy(
        path,
        &result.sweep.title,
        "log10 ω [rad/s]",
        &result.sweep.metric,
        &cases,
    )
}

/// The Markdown table of a sweep: per case the value, the step it is at and its relative
/// step error, † where that exceeds the accuracy target.
pub fn sweep_table(result: &crate::scenario::SweepResult) -> String {
    let mut s = format!(
        "Sweep `{}`: {} with a sine of amplitude {} on `{}`.\n\n| ω [rad/s] |",
        result.sweep.name, result.sweep.metric, result.sweep.amplitude, result.sweep.signal
    );
    for (_, label, _) in &result.series {
        s.push_str(&format!(" {label} | h [s] | step error [%] |"));
    }
    s.push_str("\n|---|");
    for _ in &result.series {
        s.push_str("---|---|---|");
    }
    s.push('\n');
    let mut measured = false;
    let mut over = false;
    for (k, w) in result.sweep.omegas.iter().enumerate() {
        s.push_str(&format!("| {w} |"));
        for (_, _, points) in &result.series {
            let p = &points[k];
            let error = if p.step_error.is_nan() {
                "–".to_string()
            } else {
                measured = true;
                over |= !p.within_target();
                let mark = if p.within_target() { "" } else { " †" };
                if p.value == 0.0 {
                    // No relative error of a vanishing value: the absolute one.
                    format!("{:.1e} (absolute){mark}", p.step_error)
                } else {
                    format!("{:.1e}{mark}", 100.0 * p.step_error / p.value.abs())
                }
            };
            s.push_str(&format!(" {:.6} | {} | {error} |", p.value, p.step));
        }
        s.push('\n');
    }
    s.push('\n');
    if measured {
        s.push_str("Each value is at the step h chosen for its frequency: twice the scenario's step, halved until ω·h < π/2 and then while its step error exceeds 0.1 % of the value. The step error is estimated from a run at 2h, |m(2h) − m(h)|/(2^p − 1), p the coupling's order, when 2h still resolves the sine (ω·2h < π) and the loop runs at it; otherwise from a run at h/2 as in the accuracy tables, |m(h) − m(h/2)|·2^p/(2^p − 1).");
        if over {
            s.push_str(" † marks a step error still above 0.1 % at the sweep's finest step.");
        }
        s.push_str("\n\n");
    }
    s
}

/// Draws a Gershgorin analysis: log10 of radius/|diagonal| per row over log10 ω, open loop
/// and compensated (values below 1e-16 drawn at −16).
pub fn plot_gershgorin(
    path: &Path,
    result: &crate::gershgorin::GershgorinResult,
) -> Result<(), String> {
    let mut cases = Vec::new();
    for (what, bands) in [
        ("open loop G", &result.open_loop),
        ("compensated G·C", &result.compensated),
    ] {
        for (i, row) in bands.iter().enumerate() {
            cases.push(CaseResult {
                name: format!("{what} row {}", i + 1),
                label: format!("row {}, {what}", i + 1),
                trace: crate::master::Trace {
                    columns: vec!["time".into(), "value".into()],
                    rows: result
                        .omegas
                        .iter()
                        .zip(row)
                        .map(|(w, r)| vec![w.log10(), r.max(1e-16).log10()])
                        .collect(),
                },
                metrics: Default::default(),
                thesis: Default::default(),
                ending: crate::master::Ending::Completed,
                warnings: Vec::new(),
            });
        }
    }
    plot_xy(
        path,
        &result.spec.title,
        "log10 ω [rad/s]",
        "log10 (radius / |diagonal|)",
        &cases,
    )
}

/// The Markdown summary of a Gershgorin analysis: the ratios at each decade and the verdict.
pub fn gershgorin_table(result: &crate::gershgorin::GershgorinResult) -> String {
    let rows = result.open_loop.len();
    let mut s = format!(
        "Gershgorin bands `{}` (row-wise radius / |diagonal|; below 1 is diagonal dominance).\n\n| ω [rad/s] |",
        result.spec.name
    );
    for i in 1..=rows {
        let _ = write!(s, " row {i} open loop | row {i} compensated |");
    }
    s.push_str("\n|---|");
    for _ in 0..rows {
        s.push_str("---|---|");
    }
    s.push('\n');
    for (k, w) in result.omegas.iter().enumerate() {
        let decade = w.log10();
        if (decade - decade.round()).abs() > 1e-9 {
            continue;
        }
        let _ = write!(s, "| {w:e} |");
        for i in 0..rows {
            let _ = write!(
                s,
                " {:.3e} | {:.3e} |",
                result.open_loop[i][k], result.compensated[i][k]
            );
        }
        s.push('\n');
    }
    let verdict = match (result.holds, result.spec.holds) {
        (true, true) => "yes".to_string(),
        (false, false) => format!(
            "no, as documented: {}",
            result.spec.note.clone().unwrap_or_default()
        ),
        (true, false) => "yes, but documented as not holding".to_string(),
        (false, true) => "**no**".to_string(),
    };
    let _ = write!(
        s,
        "\n| thesis claim | check | value | holds |\n|---|---|---|---|\n| {} | compensated ratio < {} for ω ≤ {} rad/s | {:.3e} | {} |\n\n",
        result.spec.text, result.spec.ratio, result.spec.up_to, result.worst, verdict
    );
    s
}

/// The Markdown report as one self-contained HTML file: the tables rendered, every plot's SVG
/// (a file under `dir`) inlined where the report links it.
pub fn html(markdown: &str, dir: &std::path::Path) -> String {
    use pulldown_cmark::{html, CowStr, Event, Options, Parser, Tag, TagEnd};
    let mut in_image = false;
    let events = Parser::new_ext(markdown, Options::ENABLE_TABLES).filter_map(|e| match e {
        Event::Start(Tag::Image { dest_url, .. }) => {
            in_image = true;
            let path = dir.join(dest_url.as_ref());
            // Only the report's own plots: relative, inside the output folder.
            let inside = std::path::Path::new(dest_url.as_ref())
                .components()
                .all(|c| matches!(c, std::path::Component::Normal(_)));
            let svg = if inside {
                std::fs::read_to_string(&path).ok()
            } else {
                None
            };
            Some(Event::Html(CowStr::from(match svg {
                Some(svg) => format!("<figure>{}</figure>", strip_xml_declaration(&svg)),
                None => format!("<p>(missing plot {dest_url})</p>"),
            })))
        }
        Event::End(TagEnd::Image) => {
            in_image = false;
            None
        }
        _ if in_image => None,
        other => Some(other),
    });
    let mut body = String::new();
    html::push_html(&mut body, events);
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>Quell validation report</title>\n<style>body{{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}}table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #bbb;padding:2px 6px;font-size:90%}}figure{{margin:1em 0}}svg{{max-width:100%;height:auto}}</style>\n</head><body>\n{body}</body></html>\n"
    )
}

fn strip_xml_declaration(svg: &str) -> &str {
    match svg.find("<svg") {
        Some(i) => &svg[i..],
        None => svg,
    }
}

#[cfg(test)]
mod tests {
    use super::sweep_table;
    use crate::scenario::{Sweep, SweepPoint, SweepResult};

    #[test]
    fn a_sweep_table_gives_relative_step_errors_and_an_absolute_one_for_a_zero_value() {
        let point = |value: f64, step_error: f64| SweepPoint {
            omega: 1.0,
            step: 0.5,
            value,
            step_error,
        };
        let result = SweepResult {
            sweep: Sweep {
                name: "s".into(),
                title: "t".into(),
                cases: vec!["a".into()],
                signal: "plant.d".into(),
                amplitude: 0.1,
                omegas: vec![1.0, 2.0, 3.0],
                metric: "y.rmse".into(),
                step: None,
            },
            series: vec![(
                "a".into(),
                "A".into(),
                vec![point(2.0, 1e-4), point(0.0, 3e-9), point(1.0, 0.5)],
            )],
        };
        let table = sweep_table(&result);
        assert!(table.contains("| 1 | 2.000000 | 0.5 | 5.0e-3 |"), "{table}");
        assert!(
            table.contains("| 2 | 0.000000 | 0.5 | 3.0e-9 (absolute) † |"),
            "{table}"
        );
        assert!(
            table.contains("| 3 | 1.000000 | 0.5 | 5.0e1 † |"),
            "{table}"
        );
        assert!(!table.contains("inf") && !table.contains("NaN"), "{table}");
    }
}
