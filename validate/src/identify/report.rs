//! The identify report: the record, both fits with their confidence, the chosen model, the
//! controller's tuning and margins, the model error's effect, and the validation.

use super::design::Designed;
use super::record::Record;
use crate::report::plot_lines;
use quell_control::identify::Fit;
use std::fmt::Write as _;
use std::path::Path;

/// `v` to 10 significant digits, in exponent form outside [10⁻⁴, 10⁶).
pub fn short(v: f64) -> String {
    if !v.is_finite() || v == 0.0 {
        return format!("{v}");
    }
    let rounded: f64 = format!("{v:.9e}").parse().unwrap_or(v);
    if (1e-4..1e6).contains(&rounded.abs()) {
        format!("{rounded}")
    } else {
        format!("{rounded:e}")
    }
}

/// Writes `fit.svg` (measured against fitted) and `residuals.svg` into `dir`.
pub fn plot_fit(dir: &Path, record: &Record, fits: &[&Fit]) -> Result<(), String> {
    let t = &record.time;
    let points = |v: &[f64]| t.iter().copied().zip(v.iter().copied()).collect::<Vec<_>>();
    let mut series = vec![(
        format!("{} (measured)", record.output_name),
        points(&record.output),
    )];
    for f in fits {
        series.push((format!("{} fit", f.structure.label()), points(&f.fitted)));
    }
    plot_lines(
        &dir.join("fit.svg"),
        "Step test: measured output and fitted models",
        "time [s]",
        &record.output_name,
        series,
    )?;
    let residuals = fits
        .iter()
        .map(|f| {
            (
                format!("{} residual", f.structure.label()),
                points(&f.residuals),
            )
        })
        .collect();
    plot_lines(
        &dir.join("residuals.svg"),
        "Residuals (measured − fitted)",
        "time [s]",
        "residual",
        residuals,
    )
}

fn fit_table(s: &mut String, fit: &Fit) {
    let _ = writeln!(
        s,
        "**{}**: R² = {:.9}, RMS residual {:.3e}, {} evaluations ({}).\n",
        fit.structure.label(),
        fit.r_squared,
        fit.rms_residual,
        fit.evaluations,
        fit.termination
    );
    let _ = writeln!(
        s,
        "| parameter | estimate | standard error | 95 % interval |\n|---|---|---|---|"
    );
    for p in &fit.parameters {
        let _ = writeln!(
            s,
            "| {} | {} | {:.3e} | [{}, {}] |",
            p.name,
            short(p.value),
            p.standard_error,
            short(p.value - p.half_width),
            short(p.value + p.half_width)
        );
    }
    let _ = writeln!(s);
}

/// Everything the report shows.
pub struct Contents<'a> {
    /// The record fitted.
    pub record: &'a Record,
    /// How the record was made (a file, or the step test's settings).
    pub origin: String,
    /// Every fit made.
    pub fits: &'a [Fit],
    /// The chosen one.
    pub chosen: &'a Fit,
    /// Why it was chosen.
    pub choice: String,
    /// The design.
    pub designed: &'a Designed,
    /// The target Ms.
    pub ms: f64,
    /// Files written (spec, FMUs).
    pub files: Vec<String>,
    /// The validation's Markdown section and verdict lines, if it ran.
    pub validation: Option<String>,
    /// The verdict on the robustness target.
    pub verdict: String,
}

/// The report's Markdown.
pub fn markdown(c: &Contents) -> String {
    let mut s = String::new();
    let r = c.record;
    let _ = writeln!(s, "# Identification of {}\n", r.source);
    let _ = writeln!(s, "{}\n", c.verdict);
    let _ = writeln!(
        s,
        "## Record\n\n{}. {} samples from t = {} to {}; input `{}` (held between samples), output `{}`.\n",
        c.origin,
        r.time.len(),
        short(*r.time.first().unwrap_or(&0.0)),
        short(*r.time.last().unwrap_or(&0.0)),
        r.input_name,
        r.output_name
    );
    let _ = writeln!(s, "## Fits\n\nLeast squares on the exact response to the recorded input (grid start, Levenberg-Marquardt); intervals from σ²(JᵀJ)⁻¹, normal approximation (optimistic for correlated residuals).\n");
    for f in c.fits {
        fit_table(&mut s, f);
    }
    let _ = writeln!(
        s,
        "Chosen: **{}** ({}).\n\n![fit](fit.svg)\n\n![residuals](residuals.svg)\n",
        c.chosen.structure.label(),
        c.choice
    );
    let d = &c.designed.design;
    let m = &c.designed.nominal;
    let _ = writeln!(
        s,
        "## Controller\n\n{} with λ = {}, q_tau = {}, q_order = {}; tuning: {}.\n",
        if !d.dob {
            "IMC"
        } else if d.feedback_from_model {
            "MAADC"
        } else {
            "AADC"
        },
        short(d.lambda),
        short(d.q_tau),
        d.q_order,
        c.designed.rule
    );
    let _ = writeln!(s, "| on the fitted model | value |\n|---|---|");
    let _ = writeln!(s, "| Ms (target {}) | {:.4} |", c.ms, m.ms);
    let _ = writeln!(s, "| Mt | {:.4} |", m.mt);
    let _ = writeln!(
        s,
        "| gain margin | {:.4} (at {:.4} rad/s) |",
        m.gain_margin, m.phase_crossover
    );
    let _ = writeln!(
        s,
        "| phase margin | {:.2}° (at {:.4} rad/s) |",
        m.phase_margin, m.gain_crossover
    );
    let _ = writeln!(
        s,
        "| bandwidth ω_B (\\|S\\| = 1/√2) | {:.4} rad/s |",
        m.bandwidth
    );
    let _ = writeln!(
        s,
        "| worst Ms over the 95 % corner models | {:.4} |\n| robust-stability margin 1/max\\|T·ℓ\\| over the corners | {} |\n",
        c.designed.worst_corner_ms, short(c.designed.robust_margin)
    );
    let _ = writeln!(s, "Files: {}.\n", c.files.join(", "));
    match &c.validation {
        Some(v) => {
            let _ = writeln!(s, "{v}");
        }
        None => {
            let _ = writeln!(s, "## Validation\n\nNot run: give `--plant-fmu` to co-simulate the controller with the plant.");
        }
    }
    s
}
