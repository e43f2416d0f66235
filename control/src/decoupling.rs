//! Decoupling IMC for 2×2 plants with time delay: the direct method of Dasgupta §5.5.1 and
//! the inverted decoupling of §5.5.2.
//!
//! For G = [G11 G12; G21 G22] the decoupling conditions G11 C12 + G12 C22 = 0 and
//! G21 C11 + G22 C21 = 0 with G·C = I give (eqs. 5.5.6-5.5.9)
//! C11 = 1/(G11 Δ), C22 = 1/(G22 Δ), C12 = −(G12/G11)·C22, C21 = −(G21/G22)·C11,
//! Δ = 1 − G12 G21/(G11 G22). For FOPDT elements G_ij = k e^{-T s}/(τ s + 1) the thesis
//! realizes them (eqs. 5.5.10-5.5.13) with
//!
//! * Δ evaluated at s = 0 (the printed four-tank controllers use Δ = 0.4875),
//! * the non-causal e^{+T s} of 1/G_ii replaced by (1 + s T/2)²,
//! * filters F_i = 1/(λ_i s + 1)^3 (the lowest order that makes C proper),
//! * the remaining dead times e^{-(T12 − T11) s} and e^{-(T21 − T22) s} in C12 and C21, which
//!   must not be negative.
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

/// The four FOPDT elements of a 2×2 model, after checking size and filter constants.
fn fopdt_2x2(g: &TfMatrix, lambda: [f64; 2], what: &str) -> Result<[Fopdt; 4], DesignError> {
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

/// The direct-method decoupling IMC controller of a 2×2 FOPDT model with filter time
/// constants λ1, λ2 (see the module documentation).
pub fn direct_2x2(g: &TfMatrix, lambda: [f64; 2]) -> Result<TfMatrix, DesignError> {
    let [g11, g12, g21, g22] = fopdt_2x2(g, lambda, "direct")?;
    let delta = 1.0 - g12.k * g21.k / (g11.k * g22.k);
    if delta.abs() < 1e-9 {
        return Err(DesignError::Degenerate {
            element: "G".into(),
            why: "Δ = 1 − G12 G21/(G11 G22) is zero at s = 0: the model is singular",
        });
    }
    let lag = |tau: f64| vec![tau, 1.0];
    let half_delay = |t: f64| poly_mul(&[t / 2.0, 1.0], &[t / 2.0, 1.0]);
    let filter = |l: f64| poly_mul(&poly_mul(&lag(l), &lag(l)), &lag(l));
    let dead_time = |name: &str, t: f64| -> Result<f64, DesignError> {
        if t < 0.0 {
            return Err(DesignError::Degenerate {
                element: name.into(),
                why:
                    "the element would need a negative dead time (non-causal); reorder the pairing",
            });
        }
        Ok(t)
    };
    let scale = |p: Vec<f64>, c: f64| p.into_iter().map(|x| x * c).collect::<Vec<_>>();
    // C11 = (1 + τ1 s)(1 + T1 s/2)²/(k1 Δ)·F1.
    let c11 = TransferFunction::new(
        "C11",
        &scale(
            poly_mul(&lag(g11.tau), &half_delay(g11.delay)),
            1.0 / (g11.k * delta),
        ),
        &filter(lambda[0]),
        0.0,
    )?;
    // C22 = (1 + τ4 s)(1 + T4 s/2)²/(k4 Δ)·F2.
    let c22 = TransferFunction::new(
        "C22",
        &scale(
            poly_mul(&lag(g22.tau), &half_delay(g22.delay)),
            1.0 / (g22.k * delta),
        ),
        &filter(lambda[1]),
        0.0,
    )?;
    // C12 = −(G12/G11)·C22 = −k2 e^{-(T2 − T1)s}(1 + τ1 s)(1 + τ4 s)(1 + T4 s/2)²/((1 + τ2 s) k1 k4 Δ)·F2.
    let c12 = TransferFunction::new(
        "C12",
        &scale(
            poly_mul(
                &poly_mul(&lag(g11.tau), &lag(g22.tau)),
                &half_delay(g22.delay),
            ),
            -g12.k / (g11.k * g22.k * delta),
        ),
        &poly_mul(&lag(g12.tau), &filter(lambda[1])),
        dead_time("C12", g12.delay - g11.delay)?,
    )?;
    // C21 = −(G21/G22)·C11 = −k3 e^{-(T3 − T4)s}(1 + τ4 s)(1 + τ1 s)(1 + T1 s/2)²/((1 + τ3 s) k4 k1 Δ)·F1.
    let c21 = TransferFunction::new(
        "C21",
        &scale(
            poly_mul(
                &poly_mul(&lag(g22.tau), &lag(g11.tau)),
                &half_delay(g11.delay),
            ),
            -g21.k / (g11.k * g22.k * delta),
        ),
        &poly_mul(&lag(g21.tau), &filter(lambda[0])),
        dead_time("C21", g21.delay - g22.delay)?,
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
