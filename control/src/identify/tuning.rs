//! Loop analysis of a SISO IMC/AADC/MAADC design on a plant, and the tuning rule that picks
//! its time constant from a target peak sensitivity.
//!
//! The controller of [`crate::siso`] is linear in (r, y): u = C_r·r − C_y·y. With the
//! model's IMC controller c, the model G_m, the DOB filter Q and the factors G⁻, G⁺:
//!
//! * IMC (DOB off): C_y = c/(1 − c G_m);
//! * MAADC (DOB on, IMC around the nominal model): u_c = c·r, so the loop closes only
//!   through the DOB: C_y = (Q/G⁻)/(1 − Q G⁺);
//! * AADC (DOB on, IMC on the measured error): C_y = (c/(1 − c G_m) + Q/G⁻)/(1 − Q G⁺).
//!
//! The loop L = C_y·G_p gives S = 1/(1 + L), T = L/(1 + L), Ms = max|S|, Mt = max|T|, the
//! gain margin 1/|L| where L crosses the negative real axis, the phase margin π − |arg L|
//! where |L| = 1 (the smallest of each over every crossing), and the bandwidth ω_B where
//! |S| first reaches 1/√2 (Skogestad & Postlethwaite's definition). Crossings and peaks are
//! found on a grid of 200 points per decade and refined by bisection and golden section.

use crate::error::DesignError;
use crate::siso::SisoMaadcDesign;
use crate::tf::TransferFunction;
use num_complex::Complex64;

/// The controller's feedback path C_y(jω) for a design (see the module documentation).
#[derive(Debug, Clone)]
pub struct Feedback {
    design: SisoMaadcDesign,
    controller: TransferFunction,
    model: TransferFunction,
    invertible: TransferFunction,
    non_invertible: TransferFunction,
    filter: TransferFunction,
}

impl Feedback {
    /// The feedback path of `design` (errors as the design's own).
    pub fn new(design: &SisoMaadcDesign) -> Result<Self, DesignError> {
        design.network()?;
        let imc = design.imc()?;
        Ok(Self {
            design: design.clone(),
            controller: imc.controller,
            model: design.model.clone(),
            invertible: imc.invertible,
            non_invertible: imc.non_invertible,
            filter: TransferFunction::lowpass(design.q_tau, design.q_order)?,
        })
    }

    /// C_y at s.
    pub fn eval(&self, s: Complex64) -> Complex64 {
        let one = Complex64::new(1.0, 0.0);
        let c = self.controller.eval(s);
        let imc = c / (one - c * self.model.eval(s));
        if !self.design.dob {
            return imc;
        }
        let q = self.filter.eval(s);
        let dob = q / self.invertible.eval(s);
        let loop_ = one - q * self.non_invertible.eval(s);
        if self.design.feedback_from_model {
            dob / loop_
        } else {
            (imc + dob) / loop_
        }
    }
}

/// Margins and peaks of one loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopMargins {
    /// Gain margin (factor; infinite when L never crosses the negative real axis).
    pub gain_margin: f64,
    /// Frequency of the gain-margin crossing in rad/s (NaN without one).
    pub phase_crossover: f64,
    /// Phase margin in degrees (infinite when |L| < 1 everywhere).
    pub phase_margin: f64,
    /// Gain-crossover frequency in rad/s (NaN without one).
    pub gain_crossover: f64,
    /// Peak sensitivity max|S|.
    pub ms: f64,
    /// Peak complementary sensitivity max|T|.
    pub mt: f64,
    /// Closed-loop bandwidth ω_B in rad/s (|S| first reaches 1/√2).
    pub bandwidth: f64,
}

fn bisect(f: &dyn Fn(f64) -> f64, mut a: f64, mut b: f64) -> f64 {
    let fa = f(a);
    for _ in 0..80 {
        let m = (a * b).sqrt();
        if (f(m) > 0.0) == (fa > 0.0) {
            a = m;
        } else {
            b = m;
        }
    }
    (a * b).sqrt()
}

fn golden_max(f: &dyn Fn(f64) -> f64, a: f64, b: f64) -> f64 {
    let (mut a, mut b) = (a.ln(), b.ln());
    let r = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..80 {
        let (c, d) = (b - r * (b - a), a + r * (b - a));
        if f(c.exp()) > f(d.exp()) {
            b = d;
        } else {
            a = c;
        }
    }
    f((0.5 * (a + b)).exp())
}

fn peak(f: &dyn Fn(f64) -> f64, grid: &[f64]) -> f64 {
    let values: Vec<f64> = grid.iter().map(|w| f(*w)).collect();
    let Some(k) = (0..values.len()).max_by(|a, b| values[*a].total_cmp(&values[*b])) else {
        return f64::NAN;
    };
    if k == 0 || k + 1 == grid.len() {
        return values[k];
    }
    golden_max(f, grid[k - 1], grid[k + 1]).max(values[k])
}

/// The margins of the loop `l(ω)` = L(jω) over [lo, hi] rad/s.
pub fn margins(l: &dyn Fn(f64) -> Complex64, lo: f64, hi: f64) -> LoopMargins {
    let grid = crate::analysis::log_grid(lo, hi, 200);
    let one = Complex64::new(1.0, 0.0);
    let s = |w: f64| (one / (one + l(w))).norm();
    let t = |w: f64| (l(w) / (one + l(w))).norm();
    let (mut gm, mut wpc) = (f64::INFINITY, f64::NAN);
    let (mut pm, mut wgc) = (f64::INFINITY, f64::NAN);
    let mut bandwidth = f64::NAN;
    let target = std::f64::consts::FRAC_1_SQRT_2;
    for w in grid.windows(2) {
        let (a, b) = (l(w[0]), l(w[1]));
        if (a.im > 0.0) != (b.im > 0.0) && (a.re < 0.0 || b.re < 0.0) {
            let at = bisect(&|x| l(x).im, w[0], w[1]);
            let v = l(at);
            if v.re < 0.0 && 1.0 / v.norm() < gm {
                (gm, wpc) = (1.0 / v.norm(), at);
            }
        }
        if (a.norm() > 1.0) != (b.norm() > 1.0) {
            let at = bisect(&|x| l(x).norm() - 1.0, w[0], w[1]);
            let margin = (std::f64::consts::PI - l(at).arg().abs()).to_degrees();
            if margin < pm {
                (pm, wgc) = (margin, at);
            }
        }
        if bandwidth.is_nan() && s(w[0]) < target && s(w[1]) >= target {
            bandwidth = bisect(&|x| s(x) - target, w[0], w[1]);
        }
    }
    LoopMargins {
        gain_margin: gm,
        phase_crossover: wpc,
        phase_margin: pm,
        gain_crossover: wgc,
        ms: peak(&s, &grid),
        mt: peak(&t, &grid),
        bandwidth,
    }
}

/// The frequency range analysed for `design` on `plant`: six decades around the faster of
/// the plant's time scale and the design's fastest filter time constant in the loop.
pub fn analysis_range(design: &SisoMaadcDesign, plant: &TransferFunction) -> (f64, f64) {
    let tau = design.lambda.min(if design.dob {
        design.q_tau
    } else {
        f64::INFINITY
    });
    let scale = time_scale(plant);
    (1e-3 / scale.max(tau), 1e3 / tau.min(scale))
}

/// The margins of `design` on `plant`.
pub fn loop_margins(
    design: &SisoMaadcDesign,
    plant: &TransferFunction,
) -> Result<LoopMargins, DesignError> {
    let feedback = Feedback::new(design)?;
    let (lo, hi) = analysis_range(design, plant);
    let l = |w: f64| {
        let s = Complex64::new(0.0, w);
        feedback.eval(s) * plant.eval(s)
    };
    Ok(margins(&l, lo, hi))
}

/// Sum of the plant's time constants and dead time: its open-loop time scale.
pub fn time_scale(plant: &TransferFunction) -> f64 {
    let lead = plant.den.last().copied().unwrap_or(1.0);
    let first = if plant.den.len() >= 2 {
        (plant.den[plant.den.len() - 2] / lead).abs()
    } else {
        0.0
    };
    (first + plant.delay).max(1e-9)
}

/// The largest time constant of `model` (1/|Re p| over its poles; 0 without poles).
pub fn dominant_time_constant(model: &TransferFunction) -> f64 {
    model
        .poles()
        .iter()
        .filter(|p| p.re != 0.0)
        .map(|p| 1.0 / p.re.abs())
        .fold(0.0, f64::max)
}

/// The speed limit of the tuning rule: a filter 1/(τ s + 1)^n (mean time n·τ) may make the
/// loop at most ten times faster than the model's dominant time constant T₁, so τ ≥
/// T₁/(10·n). Without it a model with no dead time meets any Ms at any speed (the MAADC's
/// S = 1 − Q does not depend on τ), and the first setpoint move would be T₁/λ times the
/// steady-state one.
pub fn speed_floor(model: &TransferFunction, order: u32) -> f64 {
    dominant_time_constant(model) / (10.0 * order.max(1) as f64)
}

/// Which of the design's time constants a tuning rule sets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Tuned {
    /// λ (IMC: the only time constant in the loop).
    Lambda,
    /// q_tau (MAADC: the loop closes through the DOB only), with λ = max(θ, q_tau, the
    /// speed floor of the IMC filter).
    QTau,
    /// λ = q_tau (AADC: both are in the loop).
    Both,
}

impl Tuned {
    /// What the rule sets for `design`'s structure.
    pub fn of(design: &SisoMaadcDesign) -> Self {
        match (design.dob, design.feedback_from_model) {
            (false, _) => Tuned::Lambda,
            (true, true) => Tuned::QTau,
            (true, false) => Tuned::Both,
        }
    }

    /// The order of the filter whose time constant is tuned.
    pub fn order(self, design: &SisoMaadcDesign) -> u32 {
        match self {
            Tuned::Lambda => design.imc().map_or(1, |imc| imc.order),
            Tuned::QTau | Tuned::Both => design.q_order,
        }
    }

    /// `design` with its time constant(s) set from `tau`.
    pub fn apply(self, design: &SisoMaadcDesign, tau: f64) -> SisoMaadcDesign {
        let mut d = design.clone();
        match self {
            Tuned::Lambda => d.lambda = tau,
            Tuned::QTau => {
                d.q_tau = tau;
                let imc_order = design.imc().map_or(1, |imc| imc.order);
                d.lambda = tau
                    .max(design.model.delay)
                    .max(speed_floor(&design.model, imc_order));
            }
            Tuned::Both => {
                d.lambda = tau;
                d.q_tau = tau;
            }
        }
        d
    }
}

/// The smallest time constant (the fastest loop) at which `design` (its tuned time constant
/// as [`Tuned::of`] says) keeps Ms ≤ `target` on `plant` at that value and every larger one
/// on a grid of 40 points per decade from 10⁻³ to 10² times the plant's time scale, refined
/// by bisection, and at least the [`speed_floor`] of the design's model. Returns the tuned
/// design and its margins.
pub fn tune_for_ms(
    design: &SisoMaadcDesign,
    plant: &TransferFunction,
    target: f64,
) -> Result<(SisoMaadcDesign, LoopMargins), DesignError> {
    if !(target.is_finite() && target > 1.0) {
        return Err(DesignError::Parameter {
            name: "ms",
            value: target,
            expected: "a target peak sensitivity above 1",
        });
    }
    let tuned = Tuned::of(design);
    let scale = time_scale(plant);
    let ms = |tau: f64| -> f64 {
        loop_margins(&tuned.apply(design, tau), plant).map_or(f64::INFINITY, |m| m.ms)
    };
    let grid = crate::analysis::log_grid(1e-3 * scale, 1e2 * scale, 40);
    let passes: Vec<bool> = grid.iter().map(|t| ms(*t) <= target).collect();
    let Some(first) = (0..grid.len()).rev().take_while(|k| passes[*k]).last() else {
        return Err(DesignError::Parameter {
            name: "ms",
            value: target,
            expected: "a peak sensitivity this design reaches (see lowest_ms)",
        });
    };
    let tau = if first == 0 {
        grid[0]
    } else {
        let (mut a, mut b) = (grid[first - 1], grid[first]);
        for _ in 0..50 {
            let m = (a * b).sqrt();
            if ms(m) <= target {
                b = m;
            } else {
                a = m;
            }
        }
        b
    };
    let tau = tau.max(speed_floor(&design.model, tuned.order(design)));
    let tuned_design = tuned.apply(design, tau);
    let margins = loop_margins(&tuned_design, plant)?;
    Ok((tuned_design, margins))
}

/// The lowest Ms `design` reaches on `plant` over the tuning grid of [`tune_for_ms`], and
/// the time constant where: a filter of high order has a floor of its own (its phase lag).
pub fn lowest_ms(design: &SisoMaadcDesign, plant: &TransferFunction) -> (f64, f64) {
    let tuned = Tuned::of(design);
    let scale = time_scale(plant);
    crate::analysis::log_grid(1e-3 * scale, 1e2 * scale, 40)
        .into_iter()
        .map(|tau| {
            let ms = loop_margins(&tuned.apply(design, tau), plant).map_or(f64::INFINITY, |m| m.ms);
            (tau, ms)
        })
        .fold((f64::NAN, f64::INFINITY), |best, x| {
            if x.1 < best.1 {
                x
            } else {
                best
            }
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn imc(model: TransferFunction, lambda: f64) -> SisoMaadcDesign {
        SisoMaadcDesign {
            model,
            lambda,
            imc_order: None,
            dob: false,
            q_tau: 1.0,
            q_order: 1,
            feedback_from_model: false,
            invert_origin_zeros: false,
        }
    }

    #[test]
    fn imc_with_an_exact_model_has_the_analytic_sensitivity() {
        // S = 1 − e^{-θs}/(λ s + 1) for the FOPDT IMC with an exact model.
        let g = TransferFunction::fopdt(2.0, 10.0, 1.0).unwrap();
        let m = loop_margins(
            &imc(g, 1.0),
            &TransferFunction::fopdt(2.0, 10.0, 1.0).unwrap(),
        )
        .unwrap();
        let grid = crate::analysis::log_grid(1e-4, 1e3, 20000);
        let ms = grid
            .iter()
            .map(|w| {
                let s = Complex64::new(0.0, *w);
                (Complex64::new(1.0, 0.0) - (-s).exp() / (s + 1.0)).norm()
            })
            .fold(0.0, f64::max);
        assert!((m.ms - ms).abs() < 1e-6 * ms, "{} vs {ms}", m.ms);
        // L = q e^{-θs}/(1 − q e^{-θs}): |L| = 1 where |1 − q e^{-θs}| = |q|.
        assert!(m.phase_margin > 0.0 && m.gain_margin > 1.0);
        let s = Complex64::new(0.0, m.gain_crossover);
        let q = (-s).exp() / (s + 1.0);
        assert!(((q / (Complex64::new(1.0, 0.0) - q)).norm() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn without_dead_time_the_speed_floor_sets_the_maadc() {
        // S = 1 − Q for any q_tau: the Ms target alone would take the fastest grid point.
        let g = TransferFunction::fopdt(4.0, 8.0, 0.0).unwrap();
        let design = SisoMaadcDesign {
            dob: true,
            feedback_from_model: true,
            q_order: 6,
            ..imc(g.clone(), 1.0)
        };
        let (d, m) = tune_for_ms(&design, &g, 1.6).unwrap();
        assert!((d.q_tau - 8.0 / 60.0).abs() < 1e-12, "{}", d.q_tau);
        assert!((d.lambda - 0.8).abs() < 1e-12, "{}", d.lambda);
        assert!(m.ms < 1.6);
    }

    #[test]
    fn the_tuned_lambda_meets_the_target_and_a_smaller_one_does_not() {
        let g = TransferFunction::fopdt(2.0, 10.0, 1.0).unwrap();
        let (d, m) = tune_for_ms(&imc(g.clone(), 1.0), &g, 1.4).unwrap();
        assert!((m.ms - 1.4).abs() < 1e-6, "{}", m.ms);
        let faster = loop_margins(&imc(g.clone(), 0.95 * d.lambda), &g).unwrap();
        assert!(faster.ms > 1.4);
    }
}
