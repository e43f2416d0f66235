//! Lie derivatives by automatic differentiation, relative degrees, the characteristic matrix,
//! the Hirschorn inverse (eq. 7.2.4, and its MIMO form of §10.2) and the linearized zero
//! dynamics (§7.4.2.3, §9.3.1).
//!
//! L_f^k h is the directional derivative of L_f^{k−1} h along f: one forward-mode dual number
//! per order, nested ([`num_dual::Dual`] over the scalar of the level below), so the values are
//! exact to rounding for any smooth model. Orders up to [`MAX_ORDER`] are supported.

use super::{ControlAffine, Scalar};
use nalgebra::{DMatrix, DVector};
use num_complex::Complex64;
use num_dual::Dual;

/// The highest Lie-derivative order (and so relative degree) supported.
pub const MAX_ORDER: usize = 4;

/// Why a model's geometry does not allow an inverse-based design; each names the output,
/// point or value concerned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    /// No input reaches the output within [`MAX_ORDER`] differentiations.
    #[error("output {output}: no input appears in its first {MAX_ORDER} derivatives (relative degree undefined or above {MAX_ORDER})")]
    NoRelativeDegree {
        /// Output name.
        output: String,
    },
    /// The relative degree differs between points of the operating region.
    #[error("output {output}: relative degree {here} at x = {point:?} but {elsewhere} elsewhere in the region; it must be constant over the operating region")]
    RelativeDegreeNotConstant {
        /// Output name.
        output: String,
        /// The point where it differs.
        point: Vec<f64>,
        /// Relative degree there.
        here: usize,
        /// Relative degree at the operating point.
        elsewhere: usize,
    },
    /// The characteristic matrix is singular somewhere in the region.
    #[error("the characteristic matrix C(x) is singular at x = {point:?} (det = {det:e}); the MIMO inverse does not exist there")]
    SingularCharacteristicMatrix {
        /// The point.
        point: Vec<f64>,
        /// Its determinant.
        det: f64,
    },
    /// The zero dynamics are not asymptotically stable at the operating point.
    #[error("the zero dynamics at the operating point have eigenvalues {eigenvalues:?}, not all in the open left half-plane: an inverse-based controller or observer would be unstable (set allow_unstable_zero_dynamics to override)")]
    UnstableZeroDynamics {
        /// The eigenvalues, as text.
        eigenvalues: Vec<String>,
    },
    /// The region or point does not fit the model.
    #[error("{0}")]
    Invalid(String),
}

fn directional<T: Scalar>(x: &[T], v: &[T], fun: impl Fn(&[Dual<T>]) -> Dual<T>) -> T {
    const INLINE: usize = 8;
    if x.len() <= INLINE {
        // A plain array: collecting into a small vector and moving it costs more than the
        // model evaluation itself for small models.
        let mut xs = [Dual::new(T::zero(), T::zero()); INLINE];
        for ((d, a), b) in xs.iter_mut().zip(x).zip(v) {
            *d = Dual::new(*a, *b);
        }
        return fun(&xs[..x.len()]).eps;
    }
    let xs: Vec<Dual<T>> = x.iter().zip(v).map(|(a, b)| Dual::new(*a, *b)).collect();
    fun(&xs).eps
}

fn lf0<M: ControlAffine, T: Scalar>(m: &M, x: &[T], i: usize) -> T {
    m.output(x, i)
}

/// c·v_k when output `i` is c·x_k (see [`ControlAffine::output_state`]): L_v h_i without
/// differentiating.
fn along_state<M: ControlAffine, T: Scalar>(m: &M, v: &[T], i: usize) -> Option<T> {
    along_output_state(m.output_state(i)?, v)
}

/// c·v_k for an output c·x_k given as `(k, c)` (what [`ControlAffine::output_state`] says):
/// L_v h without differentiating, None when v has no component k.
pub(crate) fn along_output_state<T: Scalar>((k, gain): (usize, f64), v: &[T]) -> Option<T> {
    let vk = *v.get(k)?;
    Some(if gain == 1.0 { vk } else { vk * T::from(gain) })
}

fn lf1<M: ControlAffine, T: Scalar>(m: &M, x: &[T], i: usize) -> T {
    let v = m.f(x);
    along_state(m, &v, i).unwrap_or_else(|| directional(x, &v, |y| lf0(m, y, i)))
}

fn lf2<M: ControlAffine, T: Scalar>(m: &M, x: &[T], i: usize) -> T {
    let v = m.f(x);
    directional(x, &v, |y| lf1(m, y, i))
}

fn lf3<M: ControlAffine, T: Scalar>(m: &M, x: &[T], i: usize) -> T {
    let v = m.f(x);
    directional(x, &v, |y| lf2(m, y, i))
}

fn lf4<M: ControlAffine, T: Scalar>(m: &M, x: &[T], i: usize) -> T {
    let v = m.f(x);
    directional(x, &v, |y| lf3(m, y, i))
}

/// L_v h_i(x), the derivative of output i along a given vector `v` at x (with v = f(x), the
/// same value as L_f h_i; with v = g_j(x), as L_{g_j} h_i).
pub fn lie_along<M: ControlAffine, T: Scalar>(m: &M, x: &[T], v: &[T], i: usize) -> T {
    along_state(m, v, i).unwrap_or_else(|| directional(x, v, |y| lf0(m, y, i)))
}

/// L_f^k h_i(x) for k ≤ [`MAX_ORDER`].
pub fn lie_f<M: ControlAffine, T: Scalar>(m: &M, x: &[T], i: usize, k: usize) -> T {
    match k {
        0 => lf0(m, x, i),
        1 => lf1(m, x, i),
        2 => lf2(m, x, i),
        3 => lf3(m, x, i),
        4 => lf4(m, x, i),
        _ => panic!("Lie derivative order {k} above MAX_ORDER = {MAX_ORDER}"),
    }
}

/// L_{g_j} L_f^k h_i(x) for k < [`MAX_ORDER`].
pub fn lie_g_lie_f<M: ControlAffine, T: Scalar>(m: &M, x: &[T], i: usize, j: usize, k: usize) -> T {
    let v = m.g(x, j);
    if k == 0 {
        if let Some(value) = along_state(m, &v, i) {
            return value;
        }
    }
    directional(x, &v, |y| lie_f(m, y, i, k))
}

/// The relative degree of each output at one point: the smallest r with some
/// L_{g_j} L_f^{r−1} h_i(x) ≠ 0.
pub fn relative_degrees_at<M: ControlAffine>(m: &M, x: &[f64]) -> Vec<Option<usize>> {
    let (p, inputs) = (m.outputs().len(), m.inputs().len());
    (0..p)
        .map(|i| {
            (0..MAX_ORDER).find_map(|k| {
                let row: Vec<f64> = (0..inputs).map(|j| lie_g_lie_f(m, x, i, j, k)).collect();
                let scale = 1.0 + lie_f(m, x, i, k).abs() + lie_f(m, x, i, k + 1).abs();
                row.iter().any(|v| v.abs() > 1e-12 * scale).then_some(k + 1)
            })
        })
        .collect()
}

/// An operating region: a box of states, with the operating point inside it.
#[derive(Debug, Clone, PartialEq)]
pub struct Region {
    /// Lower corner.
    pub lower: Vec<f64>,
    /// Upper corner.
    pub upper: Vec<f64>,
    /// The operating point (an equilibrium).
    pub point: Vec<f64>,
}

impl Region {
    /// Grid points of the box (`per_axis` per state, at most 5000 in all) and the operating
    /// point.
    pub fn samples(&self, per_axis: usize) -> Vec<Vec<f64>> {
        let n = self.point.len();
        let per_axis = per_axis.max(2);
        let count = per_axis.pow(n as u32).min(5000);
        let mut out = vec![self.point.clone()];
        for index in 0..count {
            let mut rest = index;
            let x: Vec<f64> = (0..n)
                .map(|d| {
                    let k = rest % per_axis;
                    rest /= per_axis;
                    self.lower[d]
                        + (self.upper[d] - self.lower[d]) * k as f64 / (per_axis - 1) as f64
                })
                .collect();
            out.push(x);
        }
        out
    }

    fn check(&self, n: usize) -> Result<(), GeometryError> {
        let ok = self.lower.len() == n
            && self.upper.len() == n
            && self.point.len() == n
            && (0..n).all(|d| {
                self.lower[d].is_finite()
                    && self.upper[d].is_finite()
                    && self.lower[d] <= self.point[d]
                    && self.point[d] <= self.upper[d]
            });
        if ok {
            Ok(())
        } else {
            Err(GeometryError::Invalid(format!(
                "the operating region needs {n} finite lower and upper bounds around the operating point {:?}",
                self.point
            )))
        }
    }
}

/// The relative degree of each output, checked to be defined and the same at every sample of
/// `region`.
pub fn relative_degrees<M: ControlAffine>(
    m: &M,
    region: &Region,
) -> Result<Vec<usize>, GeometryError> {
    region.check(m.states().len())?;
    let names = m.outputs();
    let at_point = relative_degrees_at(m, &region.point);
    let r: Vec<usize> = at_point
        .iter()
        .zip(&names)
        .map(|(r, name)| {
            r.ok_or_else(|| GeometryError::NoRelativeDegree {
                output: name.clone(),
            })
        })
        .collect::<Result<_, _>>()?;
    for x in region.samples(5) {
        for (i, here) in relative_degrees_at(m, &x).into_iter().enumerate() {
            if here != Some(r[i]) {
                return Err(GeometryError::RelativeDegreeNotConstant {
                    output: names[i].clone(),
                    point: x,
                    here: here.unwrap_or(0),
                    elsewhere: r[i],
                });
            }
        }
    }
    Ok(r)
}

/// The characteristic matrix C(x)_ij = L_{g_j} L_f^{r_i − 1} h_i(x) (p × m).
pub fn characteristic_matrix<M: ControlAffine, T: Scalar>(
    m: &M,
    x: &[T],
    r: &[usize],
) -> Vec<Vec<T>> {
    let inputs = m.inputs().len();
    characteristic_rows(m, x, r, inputs)
}

fn characteristic_rows<M: ControlAffine, T: Scalar>(
    m: &M,
    x: &[T],
    r: &[usize],
    inputs: usize,
) -> Vec<Vec<T>> {
    r.iter()
        .enumerate()
        .map(|(i, ri)| {
            (0..inputs)
                .map(|j| lie_g_lie_f(m, x, i, j, ri - 1))
                .collect()
        })
        .collect()
}

/// Checks that C(x) is square and non-singular at every sample of `region`.
pub fn check_characteristic_matrix<M: ControlAffine>(
    m: &M,
    region: &Region,
    r: &[usize],
) -> Result<(), GeometryError> {
    if m.inputs().len() != m.outputs().len() {
        return Err(GeometryError::Invalid(format!(
            "the inverse needs as many inputs as outputs ({} inputs, {} outputs)",
            m.inputs().len(),
            m.outputs().len()
        )));
    }
    for x in region.samples(5) {
        let c = characteristic_matrix(m, &x, r);
        let n = c.len();
        let mat = DMatrix::from_fn(n, n, |i, j| c[i][j]);
        let det = mat.determinant();
        let scale = mat
            .iter()
            .fold(0.0f64, |s, v| s.max(v.abs()))
            .powi(n as i32);
        if det.is_nan() || det.abs() <= 1e-10 * scale || scale == 0.0 {
            return Err(GeometryError::SingularCharacteristicMatrix { point: x, det });
        }
    }
    Ok(())
}

/// Solves a x = b for a small square system in any scalar type (Gaussian elimination with
/// partial pivoting on the real parts).
fn solve<T: Scalar>(mut a: Vec<Vec<T>>, mut b: Vec<T>) -> Option<Vec<T>> {
    let n = b.len();
    for col in 0..n {
        let pivot =
            (col..n).max_by(|&i, &j| a[i][col].re().abs().total_cmp(&a[j][col].re().abs()))?;
        if a[pivot][col].re() == 0.0 {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        let (upper, lower) = a.split_at_mut(col + 1);
        let pivot_row = &upper[col];
        for (offset, row) in lower.iter_mut().enumerate() {
            let factor = row[col] / pivot_row[col];
            for (target, v) in row.iter_mut().zip(pivot_row).skip(col) {
                *target -= factor * *v;
            }
            let v = b[col];
            b[col + 1 + offset] -= factor * v;
        }
    }
    let mut x = vec![T::from(0.0); n];
    for row in (0..n).rev() {
        let mut s = b[row];
        for k in row + 1..n {
            s -= a[row][k] * x[k];
        }
        x[row] = s / a[row][row];
    }
    Some(x)
}

/// The Hirschorn inverse (eq. 7.2.4; MIMO §10.2): the input v that gives the output
/// derivatives `y_r` (y_i^{(r_i)}) at state x, v = C(x)⁻¹ (y^{(r)} − L_f^r h(x)).
pub fn hirschorn_input<M: ControlAffine, T: Scalar>(
    m: &M,
    x: &[T],
    r: &[usize],
    y_r: &[T],
) -> Option<super::Values<T>> {
    if r.len() == 1 {
        // SISO: v = (y^{(r)} − L_f^r h)/L_g L_f^{r−1} h, without building matrices.
        let lg = lie_g_lie_f(m, x, 0, 0, r[0] - 1);
        if lg.re() == 0.0 {
            return None;
        }
        return Some(smallvec::smallvec![(y_r[0] - lie_f(m, x, 0, r[0])) / lg]);
    }
    // Square by construction (checked at design): as many inputs as outputs.
    let c = characteristic_rows(m, x, r, r.len());
    let rhs: Vec<T> = r
        .iter()
        .enumerate()
        .map(|(i, ri)| y_r[i] - lie_f(m, x, i, *ri))
        .collect();
    solve(c, rhs).map(super::Values::from_vec)
}

/// Eigenvalues of the linearized zero dynamics at the equilibrium `x0` (n − Σ r_i values):
/// the Jacobian of the closed loop that holds each output on y_i(x0) with its derivatives
/// decaying at rate p, ẋ = f + g·C⁻¹(w − L_f^r h), w_i = −Σ_k binom(r_i, k) p^{r_i−k}
/// (L_f^k h_i − y_i(x0)·[k = 0]), has the eigenvalues −p (Σ r_i times) and those of the zero
/// dynamics; two values of p separate them.
pub fn zero_dynamics_eigenvalues<M: ControlAffine>(
    m: &M,
    x0: &[f64],
    r: &[usize],
) -> Result<Vec<Complex64>, GeometryError> {
    let n = x0.len();
    let y0 = m.h(x0);
    let jacobian = |p: f64| -> Result<DMatrix<f64>, GeometryError> {
        let field = |x: &[Dual<f64>]| -> Option<Vec<Dual<f64>>> {
            let w: Vec<Dual<f64>> = r
                .iter()
                .enumerate()
                .map(|(i, ri)| {
                    let mut s = Dual::from(0.0);
                    for k in 0..*ri {
                        let binom = (0..k).fold(1.0, |b, q| b * (*ri - q) as f64 / (q + 1) as f64);
                        let coeff = binom * p.powi((*ri - k) as i32);
                        let mut term = lie_f(m, x, i, k);
                        if k == 0 {
                            term -= Dual::from(y0[i]);
                        }
                        s -= term * coeff;
                    }
                    s
                })
                .collect();
            let v = hirschorn_input(m, x, r, &w)?;
            let mut dx = m.f(x);
            for (j, vj) in v.iter().enumerate() {
                for (d, gj) in dx.iter_mut().zip(m.g(x, j)) {
                    *d += gj * *vj;
                }
            }
            Some(dx.to_vec())
        };
        let mut jac = DMatrix::zeros(n, n);
        for k in 0..n {
            let x: Vec<Dual<f64>> = (0..n)
                .map(|d| Dual::new(x0[d], if d == k { 1.0 } else { 0.0 }))
                .collect();
            let col = field(&x).ok_or(GeometryError::SingularCharacteristicMatrix {
                point: x0.to_vec(),
                det: 0.0,
            })?;
            for (d, v) in col.iter().enumerate() {
                jac[(d, k)] = v.eps;
            }
        }
        Ok(jac)
    };
    let scale = 1.0 + jacobian(1.0)?.norm();
    let (p1, p2) = (1.7 * scale, 3.1 * scale);
    let eigen = |jac: DMatrix<f64>| {
        crate::roots::eigenvalues(&jac).ok_or_else(|| {
            GeometryError::Invalid(format!(
                "the linearization at {x0:?} is not finite or its eigenvalues do not converge"
            ))
        })
    };
    let e1 = eigen(jacobian(p1)?)?;
    let e2 = eigen(jacobian(p2)?)?;
    let zero: Vec<Complex64> = e1
        .into_iter()
        .filter(|z| (z + p1).norm() > 1e-6 * scale)
        .filter(|z| e2.iter().any(|w| (w - z).norm() <= 1e-6 * scale))
        .collect();
    let expected = n - r.iter().sum::<usize>();
    if zero.len() != expected {
        return Err(GeometryError::Invalid(format!(
            "could not separate the zero dynamics at {x0:?}: found {} of {expected} eigenvalues",
            zero.len()
        )));
    }
    Ok(zero)
}

/// Refuses zero dynamics with an eigenvalue in the closed right half-plane.
pub fn check_minimum_phase(eigenvalues: &[Complex64]) -> Result<(), GeometryError> {
    if eigenvalues.iter().all(|z| z.re < 0.0) {
        Ok(())
    } else {
        Err(GeometryError::UnstableZeroDynamics {
            eigenvalues: eigenvalues.iter().map(|z| format!("{z}")).collect(),
        })
    }
}

/// The Hirschorn inverse's input v for plain numbers, as a vector.
pub fn hirschorn(
    m: &impl ControlAffine,
    x: &[f64],
    r: &[usize],
    y_r: &[f64],
) -> Option<DVector<f64>> {
    hirschorn_input(m, x, r, y_r).map(|v| DVector::from_column_slice(&v))
}
