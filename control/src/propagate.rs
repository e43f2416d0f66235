//! Exact advance of a linear system whose inputs are constant or ramps over an interval.
//!
//! For ẋ = A x + B w with w(τ) = w₀ + ṡ·τ on [0, dt] the solution is
//! x(dt) = Φ x(0) + Γ₀ w₀ + Γ₁ ṡ, with Φ = e^{A dt}, Γ₀ = ∫₀^dt e^{Aσ} dσ B and
//! Γ₁ = ∫₀^dt e^{Aσ} (dt − σ) dσ B, read off the exponentials of the augmented matrices
//! [[A, B], [0, 0]]·dt and [[A, B, 0], [0, 0, I], [0, 0, 0]]·dt (Van Loan). The matrices of
//! recently used durations are cached, so a steady step computes no exponential and
//! allocates nothing. Φ and Γ₀ always come from the first exponential and Γ₁ from the
//! second, so results never depend on which durations happen to be cached.

use crate::rows::Rows;
use nalgebra::DMatrix;

/// Dead-time switching offsets inside a step are rounded to this grid (2⁻⁴⁰ s ≈ 0.9 ps), so
/// that a step split at the same offset every step reuses the same matrices despite rounding
/// noise in t_k + θ − t; the rounding moves a switching instant by under a picosecond. Step
/// sizes themselves are never rounded.
pub const TIME_QUANTUM: f64 = 1.0 / (1u64 << 40) as f64;

/// Rounds a duration to [`TIME_QUANTUM`].
pub fn quantize(dt: f64) -> f64 {
    // dt/TIME_QUANTUM is exact (a power of two); below 2^50 adding and subtracting
    // 1.5·2^52 rounds it to the nearest integer without a libm call.
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    let x = dt / TIME_QUANTUM;
    if x.abs() < 1_125_899_906_842_624.0 {
        ((x + MAGIC) - MAGIC) * TIME_QUANTUM
    } else {
        x.round() * TIME_QUANTUM
    }
}

/// Durations whose matrices are kept.
const CACHE_SIZE: usize = 8;

#[derive(Debug, Clone)]
struct Entry {
    key: u64,
    used: u64,
    /// Φ, n × n.
    phi: Rows,
    /// Γ₀, n × m.
    gamma0: Rows,
    /// Γ₁, n × m, column by column (computed the first time a ramp needs it): a ramping
    /// input's column is one contiguous run.
    gamma1: Option<Vec<f64>>,
}

/// Advances ẋ = A x + B w exactly over intervals on which w is constant or a ramp.
#[derive(Debug, Clone)]
pub struct Discretizer {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    entries: Vec<Entry>,
    clock: u64,
    /// The entry used last (a steady step finds it without a search).
    last: usize,
}

/// Largest 1-norm handed to nalgebra's Padé exponential directly: its backward-error
/// estimate forms ‖|M|²⁷‖, which overflows for norms beyond 2^37.9 and then asks for 2⁶⁴
/// squarings. Below the bound nalgebra picks its own (optimal) scaling.
const PADE_NORM: f64 = 137_438_953_472.0; // 2^37

/// e^M in bounded time: nalgebra's scaling and squaring on M/2^k with ‖M/2^k‖₁ ≤ 2^37,
/// then k squarings (k ≤ 1024 for any finite norm). All NaN when M holds a non-finite entry, so the
/// failure surfaces as the numerical failure it is.
fn exp_finite(m: DMatrix<f64>) -> DMatrix<f64> {
    let norm = m
        .column_iter()
        .map(|c| c.iter().map(|x| x.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    if !norm.is_finite() || m.iter().any(|x| !x.is_finite()) {
        return DMatrix::from_element(m.nrows(), m.ncols(), f64::NAN);
    }
    if norm <= PADE_NORM {
        return m.exp();
    }
    let k = (norm / PADE_NORM).log2().ceil() as i32;
    let mut e = (m * 2f64.powi(-k)).exp();
    for _ in 0..k {
        e = &e * &e;
    }
    e
}

/// Φ = e^{A dt} and Γ₀ = ∫₀^dt e^{A s} ds · B (u held), via the exponential of
/// [[A, B], [0, 0]]·dt (Van Loan), accurate to rounding for the well-conditioned sections
/// Quell builds; NaN when A dt or B dt is not finite.
pub fn zoh(a: &DMatrix<f64>, b: &DMatrix<f64>, dt: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = a.nrows();
    let m = b.ncols();
    if m > n {
        // Many inputs: Γ₀ = Ψ B with Ψ = ∫₀^dt e^{A s} ds from the 2n × 2n exponential.
        let (phi, psi) = zoh(a, &DMatrix::identity(n, n), dt);
        return (phi, psi * b);
    }
    let mut aug = DMatrix::<f64>::zeros(n + m, n + m);
    aug.view_mut((0, 0), (n, n)).copy_from(&(a * dt));
    aug.view_mut((0, n), (n, m)).copy_from(&(b * dt));
    let e = exp_finite(aug);
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    )
}

/// Γ₁ = ∫₀^dt e^{Aσ}(dt − σ) dσ B: the response to a unit ramp of each input, via the
/// exponential of [[A, B, 0], [0, 0, I], [0, 0, 0]]·dt; NaN when that is not finite.
pub fn foh_ramp(a: &DMatrix<f64>, b: &DMatrix<f64>, dt: f64) -> DMatrix<f64> {
    let n = a.nrows();
    let m = b.ncols();
    if m > n {
        return foh_ramp(a, &DMatrix::identity(n, n), dt) * b;
    }
    let mut aug = DMatrix::<f64>::zeros(n + 2 * m, n + 2 * m);
    aug.view_mut((0, 0), (n, n)).copy_from(&(a * dt));
    aug.view_mut((0, n), (n, m)).copy_from(&(b * dt));
    for k in 0..m {
        aug[(n + k, n + m + k)] = dt;
    }
    exp_finite(aug).view((0, n + m), (n, m)).into_owned()
}

impl Discretizer {
    /// A discretizer for the pair (A, B).
    pub fn new(a: DMatrix<f64>, b: DMatrix<f64>) -> Self {
        Self {
            a,
            b,
            entries: Vec::new(),
            clock: 0,
            last: 0,
        }
    }

    /// Number of states.
    pub fn states(&self) -> usize {
        self.a.nrows()
    }

    /// Number of inputs.
    pub fn inputs(&self) -> usize {
        self.b.ncols()
    }

    fn entry(&mut self, dt: f64, ramp: bool) -> usize {
        let key = dt.to_bits();
        if let Some(e) = self.entries.get(self.last) {
            if e.key == key && (!ramp || e.gamma1.is_some()) {
                return self.last;
            }
        }
        self.clock += 1;
        let pos = match self.entries.iter().position(|e| e.key == key) {
            Some(pos) => pos,
            None => {
                let (phi, gamma0) = zoh(&self.a, &self.b, dt);
                let entry = Entry {
                    key,
                    used: 0,
                    phi: Rows::of(&phi),
                    gamma0: Rows::of(&gamma0),
                    gamma1: None,
                };
                if self.entries.len() < CACHE_SIZE {
                    self.entries.push(entry);
                    self.entries.len() - 1
                } else {
                    let oldest = (0..self.entries.len())
                        .min_by_key(|&i| self.entries[i].used)
                        .unwrap_or(0);
                    self.entries[oldest] = entry;
                    oldest
                }
            }
        };
        if ramp && self.entries[pos].gamma1.is_none() {
            let g1 = foh_ramp(&self.a, &self.b, dt);
            self.entries[pos].gamma1 = Some(g1.as_slice().to_vec());
        }
        self.entries[pos].used = self.clock;
        self.last = pos;
        pos
    }

    /// Advances `x` by `dt` with the input starting at `w` and rising at `slope` (None: held).
    /// `work` must have room for the states; it is scratch space (of exactly n states, it
    /// is exchanged with `x` instead of copied).
    pub fn advance(
        &mut self,
        x: &mut Vec<f64>,
        w: &[f64],
        slope: Option<&[f64]>,
        dt: f64,
        work: &mut Vec<f64>,
    ) {
        let n = x.len();
        if dt <= 0.0 || n == 0 {
            return;
        }
        let m = w.len();
        debug_assert_eq!(n, self.states());
        debug_assert_eq!(m, self.inputs());
        let pos = self.entry(dt, slope.is_some());
        let e = &self.entries[pos];
        // Φx, then + Γ₀w, then + Γ₁ṡ term by term: each matrix's form is decided once, not
        // per row.
        let out = &mut work[..n];
        e.phi.product(x, out);
        if m > 0 {
            e.gamma0.add_product(w, out);
            if let (Some(s), Some(g1)) = (slope, &e.gamma1) {
                // Column by column, each state still adds its terms in input order; a held
                // input's column adds nothing (zero times a finite entry) and is skipped.
                for (k, sk) in s.iter().enumerate() {
                    if *sk == 0.0 {
                        continue;
                    }
                    for (o, g) in out.iter_mut().zip(&g1[k * n..(k + 1) * n]) {
                        *o += g * sk;
                    }
                }
            }
        }
        if work.len() == n {
            // The new state is the work buffer: exchanged, not copied.
            std::mem::swap(x, work);
        } else {
            x.copy_from_slice(&work[..n]);
        }
    }

    /// Replaces the matrices (a retuned design of the same dimensions) and empties the cache.
    pub fn retune(&mut self, a: DMatrix<f64>, b: DMatrix<f64>) {
        self.a = a;
        self.b = b;
        self.entries.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ramp_through_a_first_order_lag_is_exact() {
        // ẋ = −x/T + u/T with u = u0 + s τ: x(h) = e^{-h/T} x0 + (1 − e^{-h/T}) u0
        //   + s (h − T (1 − e^{-h/T})).
        let t = 3.0;
        let a = DMatrix::from_element(1, 1, -1.0 / t);
        let b = DMatrix::from_element(1, 1, 1.0 / t);
        let mut d = Discretizer::new(a, b);
        for h in [1e-3, 0.1, 2.0, 40.0] {
            let (x0, u0, s) = (0.7, -0.3, 0.25);
            let mut x = vec![x0];
            let mut work = vec![0.0];
            d.advance(&mut x, &[u0], Some(&[s]), h, &mut work);
            let e = (-h / t).exp();
            let want = e * x0 + (1.0 - e) * u0 + s * (h - t * (1.0 - e));
            assert!((x[0] - want).abs() <= 1e-13 * (1.0 + want.abs()), "h = {h}");
            let mut held = vec![x0];
            d.advance(&mut held, &[u0], None, h, &mut work);
            assert!((held[0] - (e * x0 + (1.0 - e) * u0)).abs() <= 1e-14);
        }
    }

    #[test]
    fn a_zero_slope_gives_the_held_result_bit_for_bit() {
        let a = DMatrix::from_row_slice(2, 2, &[-1.0, 0.5, 0.0, -3.0]);
        let b = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.2, 1.0]);
        let mut d = Discretizer::new(a, b);
        let mut x = vec![0.3, -0.1];
        let mut y = x.clone();
        let mut work = vec![0.0; 2];
        d.advance(&mut x, &[1.0, 2.0], None, 0.01, &mut work);
        d.advance(&mut y, &[1.0, 2.0], Some(&[0.0, 0.0]), 0.01, &mut work);
        assert_eq!(x, y);
    }
}

#[cfg(test)]
mod exp_tests {
    use super::*;

    #[test]
    fn quantize_rounds_to_the_time_quantum_at_every_magnitude() {
        for dt in [
            0.0,
            1e-13,
            0.01,
            -0.3,
            1.0 / 3.0,
            1023.9,
            2047.9,
            5000.1,
            -1e7,
        ] {
            let q = quantize(dt);
            assert!((q - dt).abs() <= TIME_QUANTUM / 2.0 * (1.0 + 1e-9), "{dt}");
            assert_eq!(q, (dt / TIME_QUANTUM).round() * TIME_QUANTUM, "{dt}");
            assert_eq!(quantize(q), q);
        }
    }

    #[test]
    fn non_finite_or_overflowing_matrices_give_nan_at_once() {
        let b = DMatrix::from_element(1, 1, 1.0);
        for a in [f64::INFINITY, f64::NAN, -1e308] {
            let a = DMatrix::from_element(1, 1, a);
            let (phi, gamma) = zoh(&a, &b, 10.0);
            assert!(phi[(0, 0)].is_nan() && gamma[(0, 0)].is_nan());
            assert!(foh_ramp(&a, &b, 10.0)[(0, 0)].is_nan());
        }
        let a = DMatrix::from_element(1, 1, -1e5);
        let (phi, _) = zoh(&a, &b, 10.0);
        assert_eq!(phi[(0, 0)], 0.0, "a large finite stable step decays");
        // Norms far beyond the Padé estimate's range: bounded work and the right answer.
        let a = DMatrix::from_row_slice(2, 2, &[-1e200, 0.0, 1.0, -2.0]);
        let (phi, gamma) = zoh(&a, &DMatrix::from_row_slice(2, 1, &[1e200, 0.0]), 1.0);
        assert_eq!(phi[(0, 0)], 0.0);
        assert!((gamma[(0, 0)] - 1.0).abs() < 1e-9, "{gamma}");
        let a = DMatrix::from_row_slice(2, 2, &[-3.0, 1.0, 0.0, -2.0]);
        let scaled = exp_finite(&a * 1e12);
        assert_eq!(scaled.amax(), 0.0, "e^(-1e12) underflows");
    }
}
