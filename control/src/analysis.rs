//! Interaction analysis of MIMO models: relative gain array, Gershgorin bands over a
//! frequency grid, logarithmic grids (thesis §5.4, §5.5, §6.3).

use crate::error::DesignError;
use crate::tfm::TfMatrix;
use nalgebra::DMatrix;
use num_complex::Complex64;

/// `per_decade` points per decade from `lo` to `hi` rad/s (both included).
pub fn log_grid(lo: f64, hi: f64, per_decade: usize) -> Vec<f64> {
    let (a, b) = (lo.log10(), hi.log10());
    let n = ((b - a) * per_decade as f64).round() as usize;
    (0..=n)
        .map(|k| 10f64.powf(a + (b - a) * k as f64 / n.max(1) as f64))
        .collect()
}

impl TfMatrix {
    /// Steady-state gains G(0).
    pub fn dc_gain(&self) -> DMatrix<f64> {
        DMatrix::from_fn(self.outputs(), self.inputs(), |i, j| {
            self.element(i, j).map_or(0.0, |g| g.dc_gain())
        })
    }
}

/// Relative gain array Λ = G ∘ (G⁻¹)ᵀ of a square, non-singular gain matrix.
pub fn rga(g: &DMatrix<f64>) -> Result<DMatrix<f64>, DesignError> {
    if !g.is_square() {
        return Err(DesignError::Degenerate {
            element: "RGA".into(),
            why: "the gain matrix is not square",
        });
    }
    let inverse = g.clone().try_inverse().ok_or(DesignError::Degenerate {
        element: "RGA".into(),
        why: "the gain matrix is singular at s = 0",
    })?;
    Ok(g.component_mul(&inverse.transpose()))
}

/// One point of a row's Gershgorin band: the disc centred on the diagonal element with the
/// sum of the off-diagonal magnitudes as radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GershgorinDisc {
    /// Frequency in rad/s.
    pub omega: f64,
    /// Diagonal element Q_ii(jω).
    pub center: Complex64,
    /// Σ_{j≠i} |Q_ij(jω)|.
    pub radius: f64,
}

impl GershgorinDisc {
    /// Whether the disc excludes the origin (row diagonal dominance at this frequency).
    pub fn dominant(&self) -> bool {
        self.radius < self.center.norm()
    }
}

/// Row-wise Gershgorin bands of the square matrix function `q` (an open-loop model, or a
/// compensated one such as G·C) over `grid`: one band (list of discs) per row.
pub fn gershgorin_bands(
    q: impl Fn(Complex64) -> DMatrix<Complex64>,
    grid: &[f64],
) -> Vec<Vec<GershgorinDisc>> {
    let mut bands: Vec<Vec<GershgorinDisc>> = Vec::new();
    for &omega in grid {
        let m = q(Complex64::new(0.0, omega));
        if bands.is_empty() {
            bands = vec![Vec::with_capacity(grid.len()); m.nrows()];
        }
        for (i, band) in bands.iter_mut().enumerate() {
            let radius = (0..m.ncols())
                .filter(|j| *j != i)
                .map(|j| m[(i, j)].norm())
                .sum();
            band.push(GershgorinDisc {
                omega,
                center: m[(i, i)],
                radius,
            });
        }
    }
    bands
}
