//! Decoupling IMC for 2×2 plants with time delay: the direct method of Dasgupta §5.5.1.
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

/// The direct-method decoupling IMC controller of a 2×2 FOPDT model with filter time
/// constants λ1, λ2 (see the module documentation).
pub fn direct_2x2(g: &TfMatrix, lambda: [f64; 2]) -> Result<TfMatrix, DesignError> {
    if g.outputs() != 2 || g.inputs() != 2 {
        return Err(DesignError::Degenerate {
            element: "G".into(),
            why: "the direct method here is for 2×2 models",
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
    let (g11, g12, g21, g22) = (
        element(0, 0)?,
        element(0, 1)?,
        element(1, 0)?,
        element(1, 1)?,
    );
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
