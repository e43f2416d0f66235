//! The direct decoupling IMC for n×n models whose inverse is realizable (the n×n case of
//! §5.5.1, where the 2×2 design's Δ(0) approximation is not needed).
//!
//! The model must factor as G(s) = D_out(s)·R(s)·D_in(s) with R rational and stable and
//! D_out = diag(e^{-θ_i s}), D_in = diag(e^{-τ_j s}) (every element's dead time is an output
//! delay plus an input delay, θ_ij = θ_i + τ_j; a common dead time per row or per column is the
//! usual case). Then
//!
//! C = diag(e^{-(τ* − τ_j) s})·R⁻¹·F,  F = diag(1/(λ_k s + 1)^{n_k}),  τ* = max τ_j,
//!
//! gives G·C = diag(e^{-(θ_i + τ*) s}·F_i): exact decoupling. R⁻¹ = d·adj(N)/det(N) for R = N/d
//! with d the least common denominator, computed on polynomials; common roots of numerator
//! and denominator (d's poles, which R⁻¹ does not have) are cancelled. n_k is the lowest order
//! that makes column k proper. The design is refused, naming the reason, when the dead times
//! do not factor, when an element is unstable, or when det R has a zero in the closed right
//! half-plane (R⁻¹ would be unstable: a non-minimum-phase model needs the all-pass handling of
//! [`crate::decoupling::direct_2x2`]).

use crate::error::DesignError;
use crate::roots::roots;
use crate::tf::{poly_mul, TransferFunction};
use crate::tfm::TfMatrix;
use num_complex::Complex64;

fn poly_add(a: &[f64], b: &[f64]) -> Vec<f64> {
    let n = a.len().max(b.len());
    let mut out = vec![0.0; n];
    for (i, x) in a.iter().enumerate() {
        out[n - a.len() + i] += x;
    }
    for (i, x) in b.iter().enumerate() {
        out[n - b.len() + i] += x;
    }
    out
}

fn poly_scale(a: &[f64], c: f64) -> Vec<f64> {
    a.iter().map(|x| x * c).collect()
}

fn poly_from_roots(gain: f64, r: &[Complex64]) -> Vec<f64> {
    let mut p = vec![Complex64::new(gain, 0.0)];
    for z in r {
        let mut next = vec![Complex64::new(0.0, 0.0); p.len() + 1];
        for (k, c) in p.iter().enumerate() {
            next[k] += c;
            next[k + 1] -= c * z;
        }
        p = next;
    }
    p.iter().map(|c| c.re).collect()
}

/// Determinant of a square polynomial matrix by cofactor expansion (n is small).
fn det(m: &[Vec<Vec<f64>>]) -> Vec<f64> {
    let n = m.len();
    if n == 1 {
        return m[0][0].clone();
    }
    let mut total = vec![0.0];
    for j in 0..n {
        let minor: Vec<Vec<Vec<f64>>> = m[1..]
            .iter()
            .map(|row| {
                row.iter()
                    .enumerate()
                    .filter(|(k, _)| *k != j)
                    .map(|(_, p)| p.clone())
                    .collect()
            })
            .collect();
        let term = poly_mul(&m[0][j], &det(&minor));
        let sign = if j.is_multiple_of(2) { 1.0 } else { -1.0 };
        total = poly_add(&total, &poly_scale(&term, sign));
    }
    total
}

/// Cofactor (j, i) of `m`, i.e. element (i, j) of adj(m).
fn adjugate_element(m: &[Vec<Vec<f64>>], i: usize, j: usize) -> Vec<f64> {
    let n = m.len();
    if n == 1 {
        return vec![1.0];
    }
    let minor: Vec<Vec<Vec<f64>>> = (0..n)
        .filter(|r| *r != j)
        .map(|r| {
            (0..n)
                .filter(|c| *c != i)
                .map(|c| m[r][c].clone())
                .collect()
        })
        .collect();
    let sign = if (i + j).is_multiple_of(2) { 1.0 } else { -1.0 };
    poly_scale(&det(&minor), sign)
}

fn trim(p: &[f64], scale: f64) -> Vec<f64> {
    let first = p
        .iter()
        .position(|c| c.abs() > 1e-13 * scale)
        .unwrap_or(p.len() - 1);
    p[first..].to_vec()
}

/// p/(s − r) by composite deflation (Peters and Wilkinson): the forward recursion (from the
/// leading coefficient) for the high-order coefficients and the backward one (from the
/// constant term) for the low-order ones, joined where the terms |p_k r^k| peak, so that
/// rounding does not pile up at either end.
fn deflate(p: &[Complex64], r: Complex64) -> Vec<Complex64> {
    let a: Vec<Complex64> = p.iter().rev().copied().collect(); // ascending
    let m = a.len() - 1;
    let mut forward = vec![Complex64::new(0.0, 0.0); m];
    forward[m - 1] = a[m];
    for k in (0..m - 1).rev() {
        forward[k] = a[k + 1] + r * forward[k + 1];
    }
    let mut backward = vec![Complex64::new(0.0, 0.0); m];
    backward[0] = -a[0] / r;
    for k in 1..m {
        backward[k] = (backward[k - 1] - a[k]) / r;
    }
    let split = (0..=m)
        .max_by(|&i, &j| {
            let t = |k: usize| a[k].norm() * r.norm().powi(k as i32);
            t(i).total_cmp(&t(j))
        })
        .unwrap_or(0);
    let b: Vec<Complex64> = (0..m)
        .map(|k| if k < split { backward[k] } else { forward[k] })
        .collect();
    b.into_iter().rev().collect()
}

/// Whether r is a root of p to rounding: |p(r)| against Σ |p_k| |r|^k, the size of the terms
/// that cancel.
fn vanishes_at(p: &[Complex64], r: Complex64) -> bool {
    let (mut value, mut bound) = (Complex64::new(0.0, 0.0), 0.0f64);
    for c in p {
        value = value * r + c;
        bound = bound * r.norm() + c.norm();
    }
    p.len() > 1 && value.norm() <= 1e-9 * bound
}

/// num/den with the candidate roots that both share divided out (each candidate as often as
/// it divides both).
fn cancel_known(num: &[f64], den: &[f64], candidates: &[Complex64]) -> (Vec<f64>, Vec<f64>) {
    let complex = |p: &[f64]| {
        p.iter()
            .map(|c| Complex64::new(*c, 0.0))
            .collect::<Vec<_>>()
    };
    let (mut n, mut d) = (complex(num), complex(den));
    for &r in candidates {
        while vanishes_at(&n, r) && vanishes_at(&d, r) {
            n = deflate(&n, r);
            d = deflate(&d, r);
        }
    }
    let real = |p: Vec<Complex64>| p.iter().map(|c| c.re).collect::<Vec<_>>();
    (real(n), real(d))
}

/// p(ω0·σ) as a polynomial in σ (`factor` = ω0), or back with 1/ω0.
fn rescale(p: &[f64], factor: f64) -> Vec<f64> {
    let m = p.len();
    p.iter()
        .enumerate()
        .map(|(k, c)| c * factor.powi((m - 1 - k) as i32))
        .collect()
}

/// The dead-time factorization θ_ij = θ_i + τ_j with min τ_j = 0, if it exists.
fn factor_delays(delay: &[Vec<f64>]) -> Option<(Vec<f64>, Vec<f64>)> {
    let n = delay.len();
    let tau0: Vec<f64> = (0..n).map(|j| delay[0][j] - delay[0][0]).collect();
    let shift = tau0.iter().copied().fold(f64::INFINITY, f64::min);
    let tau: Vec<f64> = tau0.iter().map(|t| t - shift).collect();
    let theta: Vec<f64> = (0..n).map(|i| delay[i][0] - tau[0]).collect();
    let scale = delay.iter().flatten().fold(1.0f64, |m, d| m.max(d.abs()));
    let fits = (0..n)
        .all(|i| (0..n).all(|j| (delay[i][j] - theta[i] - tau[j]).abs() <= 1e-12 * scale))
        && theta.iter().all(|t| *t >= -1e-12 * scale);
    fits.then(|| (theta.iter().map(|t| t.max(0.0)).collect(), tau))
}

/// The n×n direct decoupling IMC (see the module documentation) for filter time constants
/// `lambda`, one per loop.
pub fn direct_nxn(g: &TfMatrix, lambda: &[f64]) -> Result<TfMatrix, DesignError> {
    let n = g.outputs();
    if g.inputs() != n || n == 0 {
        return Err(DesignError::Degenerate {
            element: "G".into(),
            why: "the direct decoupling design needs a square model",
        });
    }
    if lambda.len() != n {
        return Err(DesignError::Degenerate {
            element: "lambda".into(),
            why: "one filter time constant per loop is needed",
        });
    }
    for l in lambda {
        crate::imc::check_positive("lambda", *l)?;
    }
    let zero = TransferFunction {
        num: vec![0.0],
        den: vec![1.0],
        delay: 0.0,
    };
    let mut delays = vec![vec![0.0; n]; n];
    let mut elements = vec![vec![zero.clone(); n]; n];
    for i in 0..n {
        for j in 0..n {
            if let Some(e) = g.element(i, j) {
                for p in e.poles() {
                    if p.re >= -1e-9 * p.norm().max(1.0) {
                        return Err(DesignError::UnstablePole {
                            element: format!("G{}{}", i + 1, j + 1),
                            pole: format!("{p}"),
                        });
                    }
                }
                delays[i][j] = e.delay;
                elements[i][j] = e.clone();
            }
        }
    }
    // Zero elements take any dead time: fill them in from the structure of the others.
    let (_theta, tau) = factor_delays(&fill_zero_delays(g, &delays)).ok_or(DesignError::Degenerate {
        element: "G".into(),
        why: "the dead times do not factor as an output delay plus an input delay (θ_ij = θ_i + τ_j), so the inverse is not realizable; use the 2×2 direct method (Δ at s = 0) instead",
    })?;
    // R = N/d with d the product of every element's denominator root set (least common
    // denominator by roots).
    // Work in σ = s/ω0 with ω0 the geometric mean of the pole magnitudes, so that the
    // polynomials' roots are of order one and their coefficients well scaled.
    let magnitudes: Vec<f64> = elements
        .iter()
        .flatten()
        .flat_map(|e| roots(&e.den))
        .map(|r| r.norm())
        .filter(|m| *m > 0.0)
        .collect();
    let omega0 = if magnitudes.is_empty() {
        1.0
    } else {
        (magnitudes.iter().map(|m| m.ln()).sum::<f64>() / magnitudes.len() as f64).exp()
    };
    for e in elements.iter_mut().flatten() {
        e.num = rescale(&e.num, omega0);
        e.den = rescale(&e.den, omega0);
    }
    let mut common: Vec<Complex64> = Vec::new();
    let near = |a: Complex64, b: Complex64| (a - b).norm() <= 1e-9 * a.norm().max(1.0);
    for e in elements.iter().flatten() {
        let mine = roots(&e.den);
        for &r in &mine {
            let in_element = mine.iter().filter(|x| near(**x, r)).count();
            let in_common = common.iter().filter(|x| near(**x, r)).count();
            if in_common < in_element {
                common.push(r);
            }
        }
    }
    let d = poly_from_roots(1.0, &common);
    let nmat: Vec<Vec<Vec<f64>>> = elements
        .iter()
        .map(|row| {
            row.iter()
                .map(|e| {
                    // N_ij = num_ij · d / den_ij, exact division through the shared roots.
                    let mut rest = common.clone();
                    for r in roots(&e.den) {
                        if let Some(k) = rest.iter().position(|c| near(*c, r)) {
                            rest.remove(k);
                        }
                    }
                    poly_mul(&e.num, &poly_from_roots(1.0 / e.den[0], &rest))
                })
                .collect()
        })
        .collect();
    // R⁻¹ = d·adj(N)/det(N); the roots of d are the only candidates for common factors
    // (R⁻¹ has no poles where R has them), so those are divided out where both vanish.
    let det_n = det(&nmat);
    if det_n.iter().all(|c| *c == 0.0) {
        return Err(DesignError::Degenerate {
            element: "G".into(),
            why: "det G is identically zero: the model is singular",
        });
    }
    let candidates: Vec<Complex64> = std::iter::repeat_n(common.iter().copied(), n)
        .flatten()
        .collect();
    let t_star = tau.iter().copied().fold(0.0f64, f64::max);
    let mut inverse = vec![vec![(Vec::new(), Vec::new()); n]; n];
    for (j, row) in inverse.iter_mut().enumerate() {
        for (k, slot) in row.iter_mut().enumerate() {
            let a = poly_mul(&d, &adjugate_element(&nmat, j, k));
            if a.iter().all(|c| *c == 0.0) {
                *slot = (vec![0.0], vec![1.0]);
                continue;
            }
            let (num, den) = cancel_known(&a, &det_n, &candidates);
            let scale = den.iter().fold(0.0f64, |m, c| m.max(c.abs()));
            let den = trim(&den, scale);
            if den.iter().all(|c| c.abs() <= 1e-12 * scale) {
                return Err(DesignError::Degenerate {
                    element: "G".into(),
                    why: "det G is zero to rounding: the model is singular",
                });
            }
            let nscale = num.iter().fold(0.0f64, |m, c| m.max(c.abs()));
            let num = trim(&num, nscale);
            for z in roots(&den) {
                if z.re >= -1e-9 * z.norm().max(1.0) {
                    return Err(DesignError::Degenerate {
                        element: format!("C{}{}", j + 1, k + 1),
                        why: "det G has a zero in the closed right half-plane, so G⁻¹ is unstable; this design needs a minimum-phase model",
                    });
                }
            }
            *slot = (rescale(&num, 1.0 / omega0), rescale(&den, 1.0 / omega0));
        }
    }
    let mut out = vec![vec![None; n]; n];
    for k in 0..n {
        let order = (0..n)
            .map(|j| {
                let (num, den) = &inverse[j][k];
                (num.len() as i64 - den.len() as i64).max(0)
            })
            .max()
            .unwrap_or(0)
            .max(1) as u32;
        let filter = TransferFunction::lowpass(lambda[k], order)?;
        for j in 0..n {
            let (num, den) = &inverse[j][k];
            if num.iter().all(|c| *c == 0.0) {
                continue;
            }
            out[j][k] = Some(TransferFunction::new(
                &format!("C{}{}", j + 1, k + 1),
                num,
                &poly_mul(den, &filter.den),
                t_star - tau[j],
            )?);
        }
    }
    TfMatrix::new(out)
}

/// Dead times with those of zero elements replaced by values that fit θ_i + τ_j when the
/// non-zero ones do (a zero element constrains nothing).
fn fill_zero_delays(g: &TfMatrix, delays: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let n = delays.len();
    let mut out = delays.to_vec();
    for _ in 0..n {
        for i in 0..n {
            for j in 0..n {
                if g.element(i, j).is_some() {
                    continue;
                }
                // θ_ij = θ_ik + θ_lj − θ_lk for any k, l with the three known.
                'search: for k in 0..n {
                    for l in 0..n {
                        let known = |a: usize, b: usize| g.element(a, b).is_some();
                        if k != j && l != i && known(i, k) && known(l, j) && known(l, k) {
                            out[i][j] = out[i][k] + out[l][j] - out[l][k];
                            break 'search;
                        }
                    }
                }
            }
        }
    }
    out
}
