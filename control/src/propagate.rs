//! Exact advance of a linear system whose inputs are piecewise constant.

use nalgebra::{DMatrix, DVector};

/// Dead-time switching offsets inside a step are rounded to this grid (2⁻⁴⁰ s ≈ 0.9 ps), so
/// that a step split at the same offset every step reuses the same matrices despite rounding
/// noise in t_k + θ − t; the rounding moves a switching instant by under a picosecond. Step
/// sizes themselves are never rounded.
pub const TIME_QUANTUM: f64 = 1.0 / (1u64 << 40) as f64;

/// Rounds a duration to [`TIME_QUANTUM`].
pub fn quantize(dt: f64) -> f64 {
    (dt / TIME_QUANTUM).round() * TIME_QUANTUM
}

/// Advances ẋ = A x + B w over intervals on which w is constant, with the exact solution
/// x⁺ = e^{A dt} x + Γ(dt) w. The (Φ, Γ) pairs of recently used durations are cached.
#[derive(Debug, Clone)]
pub struct HeldPropagator {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    cache: Vec<(u64, DMatrix<f64>, DMatrix<f64>)>,
}

const CACHE_SIZE: usize = 8;

impl HeldPropagator {
    /// A propagator for the pair (A, B).
    pub fn new(a: DMatrix<f64>, b: DMatrix<f64>) -> Self {
        Self {
            a,
            b,
            cache: Vec::new(),
        }
    }

    /// Advances `x` by `dt` with the input held at `w`.
    pub fn advance(&mut self, x: &mut DVector<f64>, w: &DVector<f64>, dt: f64) {
        if dt <= 0.0 || x.is_empty() {
            return;
        }
        let key = dt.to_bits();
        let pos = match self.cache.iter().position(|(k, _, _)| *k == key) {
            Some(pos) => pos,
            None => {
                let (phi, gamma) = crate::statespace::zoh(&self.a, &self.b, dt);
                if self.cache.len() == CACHE_SIZE {
                    self.cache.remove(0);
                }
                self.cache.push((key, phi, gamma));
                self.cache.len() - 1
            }
        };
        let (_, phi, gamma) = &self.cache[pos];
        *x = phi * &*x + gamma * w;
    }
}
