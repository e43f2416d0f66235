//! The comparison observer of [Chen2004] (W.-H. Chen, "Disturbance observer based control
//! for nonlinear systems", IEEE/ASME Trans. Mechatronics 9(4), 2004) as the thesis configures
//! it for the CSTR (§7.4.2.4 case IV, §8.3.3.3 case III): a harmonic disturbance model
//! ξ̇ = A ξ, d = C ξ, A = [0 ω; −ω 0], C = [1 0], tuned at ω = 2.4 rad/s, and the observer
//!
//! ż = (A − l(x) g(x) C) z + A p(x) − l(x) (g(x) C p(x) + f(x) + g(x) u),
//! ξ̂ = z + p(x), D̂ = C ξ̂, l(x) = ∂p/∂x,
//!
//! for a disturbance entering with the input (v = u + d, as in Quell's plants).
//!
//! **How far the thesis defines it.** It gives ω = 2.4 rad/s and the Lyapunov matrix
//! P = [0.1 −0.12; −0.12 0.2] of Chen's condition (his eq. 20), but neither p(x) nor the gain.
//! Quell's reading: p(x) = k·h(x) (the usual choice when the disturbance acts through the
//! measured output's equation), so l(x) g(x) = k L_g h, and the error dynamics
//! ė = (A − L_g h k C) e; the condition is taken as the Lyapunov *equation*
//! MᵀP + PM = −q I with M = A − L_g h k C, which for the given P has exactly one solution
//! (k L_g h = (15.43, 8.057), q = −2 p12 ω = 0.576), the error eigenvalues −1.85 and −13.6.
//! The observer starts at z = 0 (the thesis notes its large initial error).

use super::lie::{lie_f, lie_g_lie_f};
use super::{ControlAffine, Values};
use crate::error::DesignError;
use crate::persist::{Persist, PersistError, Reader};
use nalgebra::{Matrix2, Vector2};

/// A running [Chen2004] observer for a SISO model with measured states.
#[derive(Debug, Clone)]
pub struct ChenObserver<M> {
    model: M,
    omega: f64,
    /// The gain k of p(x) = k h(x).
    k: [f64; 2],
    z: [f64; 2],
}

/// The gain k L_g h that makes MᵀP + PM = −q I for M = A − (k L_g h) C, and q.
pub fn lyapunov_gain(p: [[f64; 2]; 2], omega: f64) -> Result<([f64; 2], f64), DesignError> {
    let (p11, p12, p22) = (p[0][0], p[0][1], p[1][1]);
    if p[1][0] != p12 || !(p11 > 0.0 && p11 * p22 - p12 * p12 > 0.0) {
        return Err(DesignError::Degenerate {
            element: "P".into(),
            why: "the Lyapunov matrix must be symmetric positive definite",
        });
    }
    let q = -2.0 * p12 * omega;
    if q.is_nan() || q <= 0.0 {
        return Err(DesignError::Degenerate {
            element: "P".into(),
            why: "with this P and ω no gain gives a negative definite Lyapunov derivative (needs p12·ω < 0)",
        });
    }
    // S12 = 0 and S11 = S22 for S = MᵀP + PM.
    let a = Matrix2::new(-p12, -p22, -p11, -p12);
    let rhs = Vector2::new(omega * (p22 - p11), 2.0 * p12 * omega);
    let bk = a.lu().solve(&rhs).ok_or(DesignError::Degenerate {
        element: "P".into(),
        why: "the Lyapunov equation has no unique gain for this P",
    })?;
    Ok(([bk[0], bk[1]], q))
}

impl<M: ControlAffine + Clone> ChenObserver<M> {
    /// The observer for `model` (SISO, relative degree 1, L_g h evaluated at `x0`) tuned at
    /// `omega` with Lyapunov matrix `p`, started at z = 0.
    pub fn new(model: M, omega: f64, p: [[f64; 2]; 2], x0: &[f64]) -> Result<Self, DesignError> {
        crate::imc::check_positive("omega", omega)?;
        if model.inputs().len() != 1 || model.outputs().len() != 1 {
            return Err(DesignError::Degenerate {
                element: "model".into(),
                why: "the [Chen2004] observer here is for SISO models",
            });
        }
        let b = lie_g_lie_f(&model, x0, 0, 0, 0);
        if b.abs() < 1e-12 {
            return Err(DesignError::Degenerate {
                element: "model".into(),
                why: "L_g h is zero at the operating point (relative degree above 1)",
            });
        }
        let (bk, _) = lyapunov_gain(p, omega)?;
        Ok(Self {
            model,
            omega,
            k: [bk[0] / b, bk[1] / b],
            z: [0.0, 0.0],
        })
    }

    /// The gain k of p(x) = k·h(x).
    pub fn gain(&self) -> [f64; 2] {
        self.k
    }

    /// D̂ = C (z + p(x)) at the measured state `x`.
    pub fn estimate(&self, x: &[f64]) -> f64 {
        self.z[0] + self.k[0] * self.model.h(x)[0]
    }

    /// The time derivative of the estimate at the measured state `x` rising at `dx` with
    /// input `u`: ż₀ + k₀ ∇h·ẋ.
    pub fn estimate_rate(&self, x: &[f64], dx: &[f64], u: f64) -> f64 {
        let dz = self.rate(&self.z, x, u);
        let eps = 1e-7;
        let shifted = |sign: f64| -> Values<f64> {
            x.iter()
                .enumerate()
                .map(|(k, v)| v + sign * eps * dx.get(k).copied().unwrap_or(0.0))
                .collect()
        };
        let dh = (self.model.h(&shifted(1.0))[0] - self.model.h(&shifted(-1.0))[0]) / (2.0 * eps);
        dz[0] + self.k[0] * dh
    }

    /// Advances by `h` with the measured state `x` and input `u` held (the observer is linear
    /// in z with a constant input over the step: integrated exactly via its 2×2 exponential).
    pub fn step(&mut self, h: f64, x: &[f64], u: f64) {
        let (m, forcing) = self.dynamics(x, u);
        // z(h) = e^{Mh} z + M⁻¹ (e^{Mh} − I) forcing.
        let e = (m * h).exp();
        let z = Vector2::new(self.z[0], self.z[1]);
        let next = match m.try_inverse() {
            Some(mi) => e * z + mi * (e - Matrix2::identity()) * forcing,
            None => e * z + forcing * h,
        };
        self.z = [next[0], next[1]];
    }
}

impl<M> Persist for ChenObserver<M> {
    fn save(&self, out: &mut Vec<f64>) {
        out.extend_from_slice(&self.z);
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        let z = input.finite(2, "observer state")?;
        self.z = [z[0], z[1]];
        Ok(())
    }
}

impl<M: ControlAffine + Clone> ChenObserver<M> {
    /// The observer's dynamics at the measured state `x` with input `u`: ż = M z + forcing,
    /// l(x)(g C p + f + g u) = k (L_g h·C p + L_f h + L_g h·u).
    fn dynamics(&self, x: &[f64], u: f64) -> (Matrix2<f64>, Vector2<f64>) {
        let w = self.omega;
        let b = lie_g_lie_f(&self.model, x, 0, 0, 0);
        let y = self.model.h(x)[0];
        let p = Vector2::new(self.k[0] * y, self.k[1] * y);
        let a = Matrix2::new(0.0, w, -w, 0.0);
        let m = Matrix2::new(-b * self.k[0], w, -w - b * self.k[1], 0.0);
        let forcing = a * p
            - Vector2::new(self.k[0], self.k[1]) * (b * p[0] + lie_f(&self.model, x, 0, 1) + b * u);
        (m, forcing)
    }

    /// ż for the state `z` at the measured state `x` with input `u`.
    fn rate(&self, z: &[f64], x: &[f64], u: f64) -> Vector2<f64> {
        let (m, forcing) = self.dynamics(x, u);
        m * Vector2::new(z[0], z[1]) + forcing
    }
}

/// The observer as a block of a continuous-time loop ([`crate::ode_loop`]): inputs
/// [x (measured states), u], output [D̂].
impl<M: ControlAffine + Clone> crate::ode_loop::Block for ChenObserver<M> {
    fn states(&self) -> usize {
        2
    }
    fn inputs(&self) -> usize {
        self.model.states().len() + 1
    }
    fn outputs(&self) -> usize {
        1
    }
    fn initial(&self) -> Vec<f64> {
        self.z.to_vec()
    }
    fn outputs_at(&self, z: &[f64], u: &[f64], y: &mut [f64]) {
        let n = u.len() - 1;
        y[0] = z[0] + self.k[0] * self.model.h(&u[..n])[0];
    }
    fn derivative(&self, z: &[f64], u: &[f64], dz: &mut [f64]) {
        let n = u.len() - 1;
        let r = self.rate(z, &u[..n], u[n]);
        dz.copy_from_slice(&[r[0], r[1]]);
    }
    fn feedthrough(&self, _output: usize, input: usize) -> bool {
        input < self.model.states().len()
    }
}
