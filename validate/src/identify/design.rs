//! From a fitted model to a tuned controller spec and its robustness analysis.
//!
//! Tuning rule ([`quell_control::identify::tuning::tune_for_ms`]): the fastest loop whose
//! peak sensitivity on the fitted model stays at or below the target Ms (default
//! [`DEFAULT_MS`], inside the 1.2-2 range Skogestad & Postlethwaite §2.4.3 recommend). The time
//! constant it sets depends on where the kind closes its loop: λ for IMC, the DOB's q_tau
//! for the MAADC (whose λ only shapes the setpoint response and follows the λ ≥ θ rule:
//! λ = max(θ, q_tau, T₁/10)), λ = q_tau for the AADC. A speed limit bounds every filter
//! 1/(τ s + 1)^n from below, τ ≥ T₁/(10 n) (the loop at most ten times faster than the
//! model's dominant time constant T₁): without dead time the Ms target alone sets no speed.
//! `--lambda` and `--q-tau` override the rule.
//!
//! Model error the fit leaves: the models at the corners of the 95 % box of K, the time
//! constants and θ. The report gives the worst Ms over them and the robust-stability margin
//! 1/max_ω |T(jω)|·ℓ(jω), ℓ the largest relative error |G_c/G − 1| over the corners: above 1,
//! the loop is stable for every corner model (the small-gain test for multiplicative
//! uncertainty), and its size is the factor by which that error could grow.

use num_complex::Complex64;
use quell_control::identify::tuning::{
    analysis_range, loop_margins, lowest_ms, time_scale, tune_for_ms, Feedback, LoopMargins, Tuned,
};
use quell_control::identify::Fit;
use quell_control::siso::SisoMaadcDesign;
use quell_control::tf::TransferFunction;
use quell_spec::siso::SisoKind;
use std::fmt::Write as _;

/// The default target peak sensitivity: 1.6, about what Skogestad's SIMC rule (τ_c = θ)
/// gives on FOPDT plants, and reachable by the MAADC, whose order-6 DOB filter alone keeps Ms
/// above about 1.45.
pub const DEFAULT_MS: f64 = 1.6;

/// How to design the controller.
#[derive(Debug, Clone)]
pub struct Options {
    /// Controller kind.
    pub kind: SisoKind,
    /// Target Ms.
    pub ms: f64,
    /// λ, instead of the rule's.
    pub lambda: Option<f64>,
    /// q_tau, instead of the rule's.
    pub q_tau: Option<f64>,
    /// Actuator limits (u_min, u_max, rate_max) for the spec.
    pub limits: (Option<f64>, Option<f64>, Option<f64>),
    /// Name of the controller FMU.
    pub name: String,
}

/// A designed controller.
#[derive(Debug, Clone)]
pub struct Designed {
    /// The design.
    pub design: SisoMaadcDesign,
    /// How λ and q_tau were chosen, in words.
    pub rule: String,
    /// Margins on the fitted model.
    pub nominal: LoopMargins,
    /// The largest Ms over the 95 % corner models.
    pub worst_corner_ms: f64,
    /// 1/max|T·ℓ| over frequency (> 1: stable for every corner model).
    pub robust_margin: f64,
    /// The controller spec (TOML).
    pub spec: String,
}

fn base(fit: &Fit, kind: SisoKind) -> SisoMaadcDesign {
    let model = fit.transfer_function();
    let scale = time_scale(&model);
    let relative = model.relative_degree() as u32;
    SisoMaadcDesign {
        model,
        lambda: scale,
        imc_order: None,
        dob: kind != SisoKind::Imc,
        q_tau: scale,
        q_order: if kind == SisoKind::Maadc {
            6
        } else {
            relative.max(1)
        },
        feedback_from_model: kind == SisoKind::Maadc,
        invert_origin_zeros: false,
    }
}

/// The robust-stability margin and the worst corner Ms of `design` (see the module docs).
pub fn robustness(
    design: &SisoMaadcDesign,
    nominal: &TransferFunction,
    corners: &[TransferFunction],
) -> Result<(f64, f64), String> {
    let feedback = Feedback::new(design).map_err(|e| e.to_string())?;
    let (lo, hi) = analysis_range(design, nominal);
    let one = Complex64::new(1.0, 0.0);
    let mut worst = 0.0f64;
    for w in quell_control::analysis::log_grid(lo, hi, 200) {
        let s = Complex64::new(0.0, w);
        let g = nominal.eval(s);
        let l = feedback.eval(s) * g;
        let t = (l / (one + l)).norm();
        let error = corners
            .iter()
            .map(|c| (c.eval(s) / g - one).norm())
            .fold(0.0, f64::max);
        worst = worst.max(t * error);
    }
    let mut corner_ms = 0.0f64;
    for c in corners {
        let m = loop_margins(design, c).map_err(|e| e.to_string())?;
        corner_ms = corner_ms.max(m.ms);
    }
    Ok((1.0 / worst, corner_ms))
}

/// Designs the controller for `fit` (operating point u₀, y₀ of the fit).
pub fn design(fit: &Fit, source: &str, options: &Options) -> Result<Designed, String> {
    let base = base(fit, options.kind);
    let plant = fit.transfer_function();
    let (mut design, _) = tune_for_ms(&base, &plant, options.ms).map_err(|e| match e {
        quell_control::DesignError::Parameter { name: "ms", .. } => {
            let (tau, lowest) = lowest_ms(&base, &plant);
            format!(
                "--ms {}: the lowest Ms this {} design reaches on the fitted model is {lowest:.4} (time constant {tau:.4}); ask for a larger --ms, or another --kind",
                options.ms, options.kind
            )
        }
        other => other.to_string(),
    })?;
    let mut rule = match Tuned::of(&base) {
        Tuned::Lambda => format!("λ: the smallest with Ms ≤ {} on the fitted model, at least T₁/(10 n)", options.ms),
        Tuned::QTau => format!(
            "q_tau: the smallest with Ms ≤ {} on the fitted model (the MAADC closes its loop through the DOB), at least T₁/(10 q_order); λ = max(θ, q_tau, T₁/10)",
            options.ms
        ),
        Tuned::Both => format!("λ = q_tau: the smallest with Ms ≤ {} on the fitted model, at least T₁/(10 q_order)", options.ms),
    };
    if let Some(l) = options.lambda {
        design.lambda = l;
        rule.push_str(&format!("; λ = {l} given"));
    }
    if let Some(q) = options.q_tau {
        design.q_tau = q;
        rule.push_str(&format!("; q_tau = {q} given"));
    }
    let nominal = loop_margins(&design, &plant).map_err(|e| e.to_string())?;
    let (robust_margin, worst_corner_ms) = robustness(&design, &plant, &fit.corners())?;
    let spec = spec_text(fit, source, options, &design, &rule, &nominal);
    Ok(Designed {
        design,
        rule,
        nominal,
        worst_corner_ms,
        robust_margin,
        spec,
    })
}

fn list(values: &[f64]) -> String {
    let items: Vec<String> = values.iter().map(|v| format!("{v:?}")).collect();
    format!("[{}]", items.join(", "))
}

fn spec_text(
    fit: &Fit,
    source: &str,
    options: &Options,
    design: &SisoMaadcDesign,
    rule: &str,
    m: &LoopMargins,
) -> String {
    let mut s = String::new();
    let params: Vec<String> = fit
        .parameters
        .iter()
        .map(|p| format!("{} = {} ± {:.3e}", p.name, p.value, p.half_width))
        .collect();
    let _ = writeln!(s, "# Designed by `quell identify` from {source}:");
    let _ = writeln!(
        s,
        "# {} fit, R² = {:.6}, {} (95 %).",
        fit.structure.label(),
        fit.r_squared,
        params.join(", ")
    );
    let _ = writeln!(s, "# Tuning: {rule}.");
    let _ = writeln!(
        s,
        "# On the fitted model: Ms = {:.3}, Mt = {:.3}, gain margin {:.3}, phase margin {:.1}°, bandwidth {:.4} rad/s.",
        m.ms, m.mt, m.gain_margin, m.phase_margin, m.bandwidth
    );
    let _ = writeln!(s, "kind = \"{}\"", options.kind);
    let _ = writeln!(s, "name = \"{}\"", options.name);
    let _ = writeln!(
        s,
        "description = \"{} controller for the {} model identified from {}\"",
        options.kind.to_string().to_uppercase(),
        fit.structure.label(),
        source.replace(['"', '\\'], "")
    );
    let g = &design.model;
    let _ = writeln!(
        s,
        "\n[model]\nnum = {}\nden = {}\ndelay = {:?}",
        list(&g.num),
        list(&g.den),
        g.delay
    );
    let _ = writeln!(
        s,
        "\n[tuning]\nlambda = {:?}\nq_tau = {:?}\nq_order = {}",
        design.lambda, design.q_tau, design.q_order
    );
    let (lo, hi, rate) = options.limits;
    if lo.is_some() || hi.is_some() || rate.is_some() {
        let _ = writeln!(s, "\n[limits]");
        for (key, value) in [("u_min", lo), ("u_max", hi), ("rate_max", rate)] {
            if let Some(v) = value {
                let _ = writeln!(s, "{key} = {v:?}");
            }
        }
    }
    let _ = writeln!(s, "\n[start]\nu = {:?}\ny = {:?}", fit.u0, fit.y0());
    s
}

/// A SISO plant spec of the fitted model in absolute variables for the validation: the
/// plant FMU's d1 carries −u₀ and d2 carries y₀, so y = y₀ + G·(u − u₀) from rest.
pub fn model_plant_spec(fit: &Fit, name: &str) -> String {
    let g = fit.transfer_function();
    format!(
        "# The {} model fitted by `quell identify`, as a plant for the validation.\nname = \"{name}\"\ndescription = \"Identified {} model\"\n\n[model]\nnum = {}\nden = {}\ndelay = {:?}\n",
        fit.structure.label(),
        fit.structure.label(),
        list(&g.num),
        list(&g.den),
        g.delay
    )
}
