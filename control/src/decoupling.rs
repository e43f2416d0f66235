//! Decoupling IMC for 2×2 plants with time delay: the direct method of Dasgupta §5.5.1 and
//! the inverted decoupling of §5.5.2.
//!
//! For G = [G11 G12; G21 G22] the decoupling conditions G11 C12 + G12 C22 = 0 and
//! G21 C11 + G22 C21 = 0 with G·C = I give (eqs. 5.5.6-5.5.9)
//! C11 = 1/(G11 Δ), C22 = 1/(G22 Δ), C12 = −(G12/G11)·C22, C21 = −(G21/G22)·C11,
//! Δ = 1 − G12 G21/(G11 G22). For FOPDT elements G_ij = k e^{-T s}/(τ s + 1) the thesis
//! realizes them (eqs. 5.5.10-5.5.13) with the items below; §6.4.1 extends the same design to
//! elements with right-half-plane zeros and non-causal pairings ([`direct_2x2`] says how):
//!
//! * Δ evaluated at s = 0 (the printed four-tank controllers use Δ = 0.4875),
//! * the non-causal e^{+T s} of 1/G_ii replaced by (1 + s T/2)²,
//! * filters F_i = 1/(λ_i s + 1)^3 (the lowest order that makes C proper),
//! * the remaining dead times e^{-(T12 − T11) s} and e^{-(T21 − T22) s} in C12 and C21; where
//!   one would be negative, C22 (or C11) takes the missing dead time instead (§6.4.1's Q2).
//!
//! **Erratum.** Eq. 5.5.13 writes (1 + sτ1) in the denominator of C21; the derivation
//! C21 = −(G21/G22)·C11 gives (1 + sτ3) there, and the four-tank C21 the thesis prints
//! (§5.5.1.2) agrees with the derivation, not with the equation. Quell implements the
//! derivation.

use crate::error::DesignError;
use crate::tf::{poly_mul, TransferFunction};
use crate::tfm::TfMatrix;

/// One FOPDT element k e^{-T s}/(τ s + 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fopdt {
    /// Gain k.
    pub k: f64,
    /// Time constant τ.
    pub tau: f64,
    /// Dead time T.
    pub delay: f64,
}

impl Fopdt {
    /// Reads an element of the form k/(τ s + 1)·e^{-Ts}, or says which element is not.
    pub fn from_tf(element: &str, g: &TransferFunction) -> Result<Self, DesignError> {
        let ok = g.num.len() == 1 && g.den.len() == 2 && g.den[1] != 0.0;
        if !ok {
            return Err(DesignError::Degenerate {
                element: element.into(),
                why:
                    "the direct method needs first-order-plus-dead-time elements k e^(-Ts)/(τs + 1)",
            });
        }
        Ok(Self {
            k: g.num[0] / g.den[1],
            tau: g.den[0] / g.den[1],
            delay: g.delay,
        })
    }
}

/// Checks that `g` is 2×2 and the filter constants are positive.
fn check_2x2(g: &TfMatrix, lambda: [f64; 2], what: &str) -> Result<(), DesignError> {
    if g.outputs() != 2 || g.inputs() != 2 {
        return Err(DesignError::Degenerate {
            element: "G".into(),
            why: if what == "direct" {
                "the direct method here is for 2×2 models"
            } else {
                "the inverted decoupling here is for 2×2 models"
            },
        });
    }
    for (i, l) in lambda.iter().enumerate() {
        if !(l.is_finite() && *l > 0.0) {
            return Err(DesignError::Parameter {
                name: if i == 0 { "lambda1" } else { "lambda2" },
                value: *l,
                expected: "a finite positive filter time constant",
            });
        }
    }
    Ok(())
}

/// The four FOPDT elements of a 2×2 model, after checking size and filter constants.
fn fopdt_2x2(g: &TfMatrix, lambda: [f64; 2], what: &str) -> Result<[Fopdt; 4], DesignError> {
    check_2x2(g, lambda, what)?;
    let element = |i: usize, j: usize| -> Result<Fopdt, DesignError> {
        let name = format!("G{}{}", i + 1, j + 1);
        let tf = g.element(i, j).ok_or_else(|| DesignError::Degenerate {
            element: name.clone(),
            why: "a zero element; use a diagonal (decentralized) design instead",
        })?;
        Fopdt::from_tf(&name, tf)
    };
    Ok([
        element(0, 0)?,
        element(0, 1)?,
        element(1, 0)?,
        element(1, 1)?,
    ])
}

/// A diagonal model element in the factored form the direct method inverts:
/// G = k·(m(s)·n(s)/d(s))·e^{-θs} with m, n, d all equal to 1 at s = 0, m holding the
/// left-half-plane zeros (inverted) and n the right-half-plane zeros (not inverted).
struct DiagonalFactors {
    gain: f64,
    minimum_phase: Vec<f64>,
    non_minimum_phase: Vec<f64>,
    den: Vec<f64>,
    delay: f64,
}

fn at_zero(p: &[f64]) -> f64 {
    p[p.len() - 1]
}

fn normalized(p: &[f64]) -> Vec<f64> {
    let c = at_zero(p);
    p.iter().map(|x| x / c).collect()
}

fn check_stable(name: &str, g: &TransferFunction) -> Result<(), DesignError> {
    for p in g.poles() {
        if p.re >= -1e-9 * p.norm().max(1.0) {
            return Err(DesignError::UnstablePole {
                element: name.into(),
                pole: format!("{p}"),
            });
        }
    }
    Ok(())
}

fn diagonal_factors(name: &str, g: &TransferFunction) -> Result<DiagonalFactors, DesignError> {
    check_stable(name, g)?;
    let (mut minimum_phase, mut non_minimum_phase) = (vec![1.0], vec![1.0]);
    for f in crate::roots::factors(&g.zeros()) {
        let r = f.roots()[0];
        if r.re.abs() <= 1e-9 * r.norm().max(1.0) {
            return Err(DesignError::ImaginaryAxisZero {
                element: name.into(),
                zero: format!("{r}"),
            });
        }
        let c = normalized(&f.coefficients());
        if r.re > 0.0 {
            non_minimum_phase = poly_mul(&non_minimum_phase, &c);
        } else {
            minimum_phase = poly_mul(&minimum_phase, &c);
        }
    }
    Ok(DiagonalFactors {
        gain: at_zero(&g.num) / at_zero(&g.den),
        minimum_phase,
        non_minimum_phase,
        den: normalized(&g.den),
        delay: g.delay,
    })
}

fn degree(p: &[f64]) -> usize {
    p.len() - 1
}

/// The direct-method decoupling IMC controller (§5.5.1, eqs. 5.5.1-5.5.13; with non-minimum
/// phase elements as in §6.4.1) of a 2×2 model with stable rational elements and dead times,
/// for filter time constants λ1, λ2:
///
/// * C11 = A1·F1/(Δ·G11⁻), C22 = A2·F2/(Δ·G22⁻), C12 = −(G12/G11)·C22, C21 = −(G21/G22)·C11,
///   which makes G·C diagonal exactly;
/// * Δ = 1 − G12 G21/(G11 G22) at s = 0 (the thesis's 0.4875 for the four-tank, 0.5882 for
///   Shell, 1.3345 for the grinding circuit), so that each loop has unit gain at s = 0;
/// * G_ii⁻ is G_ii without its right-half-plane zeros, with e^{-θs} inverted as (1 + sθ/2)²;
/// * A1 holds what would make C21 unrealizable: the right-half-plane zeros of G22 (poles of
///   G21/G22) and e^{-(θ22 − θ21)s} when θ22 > θ21 (the Q1 of §6.4.1); A2 likewise for C12
///   from G11 and θ11 − θ12 (the Q2 = (−2.2s + 1)e^{-7s} of §6.4.1). For FOPDT elements with
///   a causal pairing A1 = A2 = 1 and the design is eqs. 5.5.10-5.5.13;
/// * F_i = 1/(λ_i s + 1)^{n_i} with n_i the lowest order that makes C_ii and C_ji proper
///   (3 for FOPDT elements, 5 for the grinding circuit).
pub fn direct_2x2(g: &TfMatrix, lambda: [f64; 2]) -> Result<TfMatrix, DesignError> {
    check_2x2(g, lambda, "direct")?;
    let element = |i: usize, j: usize| -> Result<TransferFunction, DesignError> {
        let name = format!("G{}{}", i + 1, j + 1);
        let tf = g.element(i, j).ok_or_else(|| DesignError::Degenerate {
            element: name.clone(),
            why: "a zero element; use a diagonal (decentralized) design instead",
        })?;
        check_stable(&name, tf)?;
        Ok(tf.clone())
    };
    let (g12, g21) = (element(0, 1)?, element(1, 0)?);
    let d1 = diagonal_factors("G11", &element(0, 0)?)?;
    let d2 = diagonal_factors("G22", &element(1, 1)?)?;
    let delta = 1.0 - g12.dc_gain() * g21.dc_gain() / (d1.gain * d2.gain);
    if delta.is_nan() || delta.abs() < 1e-9 {
        return Err(DesignError::Degenerate {
            element: "G".into(),
            why: "Δ = 1 − G12 G21/(G11 G22) is zero at s = 0: the model is singular",
        });
    }
    let half_delay = |t: f64| poly_mul(&[t / 2.0, 1.0], &[t / 2.0, 1.0]);
    // 1/G_ii⁻ = d·(1 + sθ/2)²/(k·m).
    let inverse_num = |d: &DiagonalFactors| poly_mul(&d.den, &half_delay(d.delay));
    let scale = |p: Vec<f64>, c: f64| p.into_iter().map(|x| x * c).collect::<Vec<_>>();
    let order = |num: &[f64], den: &[f64], num2: &[f64], den2: &[f64]| {
        (degree(num).saturating_sub(degree(den))).max(degree(num2).saturating_sub(degree(den2)))
            as u32
    };
    // C11 and C21 share F1 and A1 = n22·e^{-a1 s}; C22 and C12 share F2 and A2 = n11·e^{-a2 s}.
    let a1 = (d2.delay - g21.delay).max(0.0);
    let a2 = (d1.delay - g12.delay).max(0.0);
    let c11_num = scale(
        poly_mul(&inverse_num(&d1), &d2.non_minimum_phase),
        1.0 / (d1.gain * delta),
    );
    let c11_den = d1.minimum_phase.clone();
    let c22_num = scale(
        poly_mul(&inverse_num(&d2), &d1.non_minimum_phase),
        1.0 / (d2.gain * delta),
    );
    let c22_den = d2.minimum_phase.clone();
    // C12 = −(G12/G11)·C22, with n11 cancelled against A2.
    let c12_num = scale(
        poly_mul(&poly_mul(&g12.num, &d1.den), &inverse_num(&d2)),
        -1.0 / (d1.gain * d2.gain * delta),
    );
    let c12_den = poly_mul(&poly_mul(&g12.den, &d1.minimum_phase), &d2.minimum_phase);
    let c21_num = scale(
        poly_mul(&poly_mul(&g21.num, &d2.den), &inverse_num(&d1)),
        -1.0 / (d1.gain * d2.gain * delta),
    );
    let c21_den = poly_mul(&poly_mul(&g21.den, &d2.minimum_phase), &d1.minimum_phase);
    let n1 = order(&c11_num, &c11_den, &c21_num, &c21_den);
    let n2 = order(&c22_num, &c22_den, &c12_num, &c12_den);
    let f1 = TransferFunction::lowpass(lambda[0], n1)?.den;
    let f2 = TransferFunction::lowpass(lambda[1], n2)?.den;
    let c11 = TransferFunction::new("C11", &c11_num, &poly_mul(&c11_den, &f1), a1)?;
    let c22 = TransferFunction::new("C22", &c22_num, &poly_mul(&c22_den, &f2), a2)?;
    let c12 = TransferFunction::new(
        "C12",
        &c12_num,
        &poly_mul(&c12_den, &f2),
        (g12.delay - d1.delay + a2).max(0.0),
    )?;
    let c21 = TransferFunction::new(
        "C21",
        &c21_num,
        &poly_mul(&c21_den, &f1),
        (g21.delay - d2.delay + a1).max(0.0),
    )?;
    TfMatrix::new(vec![vec![Some(c11), Some(c12)], vec![Some(c21), Some(c22)]])
}

/// The inverted decoupling controller of §5.5.2 (eqs. 5.5.14-5.5.27), realized as
/// u1 = c11 (e1 + c12 u2), u2 = c22 (e2 + c21 u1) (Fig. 5.5.16B).
#[derive(Debug, Clone, PartialEq)]
pub struct InvertedDecoupler {
    /// c11 = (τ1 s + 1)/(k1 (λ1 s + 1)): the invertible part of G11 with its filter.
    pub c11: TransferFunction,
    /// c22 = (τ4 s + 1)/(k4 (λ2 s + 1)).
    pub c22: TransferFunction,
    /// c12 with c11·c12 = −G12/G11 (eq. 5.5.22): −k2 (λ1 s + 1) e^{-(T2 − T1)s}/(k1 … ) reduced.
    pub c12: TransferFunction,
    /// c21 with c22·c21 = −G21/G22 (eq. 5.5.23).
    pub c21: TransferFunction,
}

impl InvertedDecoupler {
    /// The controller in the form u = C e + K u of [`crate::mimo_imc::MimoImc`]:
    /// C = diag(c11, c22) and K = [0 c11 c12; c22 c21 0].
    pub fn matrices(&self) -> Result<(TfMatrix, TfMatrix), DesignError> {
        let c = TfMatrix::new(vec![
            vec![Some(self.c11.clone()), None],
            vec![None, Some(self.c22.clone())],
        ])?;
        let k = TfMatrix::new(vec![
            vec![None, Some(self.c11.series(&self.c12))],
            vec![Some(self.c22.series(&self.c21)), None],
        ])?;
        Ok((c, k))
    }
}

/// The inverted decoupling design for a 2×2 FOPDT model with filter time constants λ1, λ2.
/// The decoupler's dead times T2 − T1 and T3 − T4 must not be negative; they also break the
/// algebraic loop between u1 and u2, so both must be positive.
pub fn inverted_2x2(g: &TfMatrix, lambda: [f64; 2]) -> Result<InvertedDecoupler, DesignError> {
    let [g11, g12, g21, g22] = fopdt_2x2(g, lambda, "inverted")?;
    let loop_delay = |name: &str, t: f64| -> Result<f64, DesignError> {
        if t <= 0.0 {
            return Err(DesignError::Degenerate {
                element: name.into(),
                why: "the decoupler needs a positive dead time (a negative one is non-causal, zero closes an algebraic loop)",
            });
        }
        Ok(t)
    };
    let c11 = TransferFunction::new(
        "c11",
        &[g11.tau / g11.k, 1.0 / g11.k],
        &[lambda[0], 1.0],
        0.0,
    )?;
    let c22 = TransferFunction::new(
        "c22",
        &[g22.tau / g22.k, 1.0 / g22.k],
        &[lambda[1], 1.0],
        0.0,
    )?;
    // c12 = −(G12/G11)/c11 = −k2 (λ1 s + 1) e^{-(T2 − T1)s}/(τ2 s + 1).
    let c12 = TransferFunction::new(
        "c12",
        &[-g12.k * lambda[0], -g12.k],
        &[g12.tau, 1.0],
        loop_delay("c12", g12.delay - g11.delay)?,
    )?;
    // c21 = −(G21/G22)/c22 = −k3 (λ2 s + 1) e^{-(T3 − T4)s}/(τ3 s + 1).
    let c21 = TransferFunction::new(
        "c21",
        &[-g21.k * lambda[1], -g21.k],
        &[g21.tau, 1.0],
        loop_delay("c21", g21.delay - g22.delay)?,
    )?;
    Ok(InvertedDecoupler { c11, c22, c12, c21 })
}
