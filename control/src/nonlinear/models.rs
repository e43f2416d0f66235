//! The thesis's nonlinear models as control-affine systems: Test Problem C (§7.4.1), the
//! dimensionless CSTR (§7.4.2, §9.4), the continuous fermenter in centered coordinates
//! (§8.3.2) and the quadruple tank (§10.3, Table 10.3.2).

use super::Values;
use super::{c, ControlAffine, Scalar};
use serde::{Deserialize, Serialize};

fn names(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

/// Test Problem C [Goodwin2009] (eq. 7.4.1): ẋ1 = x2 + x2³, ẋ2 = −2x1 − 3x2 + (1 + 0.1x1²)u,
/// y = x2 (relative degree 1).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TestProblemC;

impl ControlAffine for TestProblemC {
    fn states(&self) -> Vec<String> {
        names(&["x1", "x2"])
    }
    fn inputs(&self) -> Vec<String> {
        names(&["u"])
    }
    fn outputs(&self) -> Vec<String> {
        names(&["y"])
    }
    fn f<T: Scalar>(&self, x: &[T]) -> Values<T> {
        smallvec::smallvec![
            x[1] + x[1].powi(3),
            -x[0] * c::<T>(2.0) - x[1] * c::<T>(3.0),
        ]
    }
    fn g<T: Scalar>(&self, x: &[T], _j: usize) -> Values<T> {
        smallvec::smallvec![c(0.0), c::<T>(1.0) + x[0].powi(2) * c::<T>(0.1)]
    }
    fn h<T: Scalar>(&self, x: &[T]) -> Values<T> {
        smallvec::smallvec![x[1]]
    }
    fn output<T: Scalar>(&self, x: &[T], _i: usize) -> T {
        x[1]
    }
    fn output_state(&self, _i: usize) -> Option<(usize, f64)> {
        Some((1, 1.0))
    }
}

/// The dimensionless CSTR [Henson1997] of §7.4.2 with the parameter B of §7.4.2.3 and §9.4:
/// ẋ1 = −α x1 + D_a (1 − x1) κ(x2), ẋ2 = −α x2 + B D_a (1 − x1) κ(x2) + β (u − x2),
/// κ(x2) = exp(x2/(1 + x2/γ)), y = x2 (relative degree 1, L_g h = β).
///
/// Eq. 7.4.2 adds the disturbance as α·d(t) in ẋ2; Fig. 7.3.1 and the DOB of eq. 7.3.1 take
/// it at the input (v = u + d), which is what the plants here do (β·d): the observer then
/// estimates the d that was injected.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cstr {
    /// Damköhler number D_a (nominal 1).
    pub damkohler: f64,
    /// α (nominal 1).
    pub alpha: f64,
    /// Heat-transfer coefficient β (nominal 0.3).
    pub beta: f64,
    /// Activation energy γ (nominal 20).
    pub gamma: f64,
    /// Heat of reaction B (nominal 1, so that the §7.4.2 equations hold).
    pub b: f64,
}

impl Default for Cstr {
    fn default() -> Self {
        Self {
            damkohler: 1.0,
            alpha: 1.0,
            beta: 0.3,
            gamma: 20.0,
            b: 1.0,
        }
    }
}

impl Cstr {
    /// The equilibrium the thesis starts from, x = (0.625, 0.48) at u = 0 (approximately).
    pub const OPERATING_POINT: [f64; 2] = [0.625, 0.48];

    fn rate<T: Scalar>(&self, x: &[T]) -> T {
        let k = (x[1] / (c::<T>(1.0) + x[1] / c::<T>(self.gamma))).exp();
        (c::<T>(1.0) - x[0]) * k * c::<T>(self.damkohler)
    }

    fn drift<T: Scalar>(&self, x: &[T]) -> [T; 2] {
        let r = self.rate(x);
        [
            -x[0] * c::<T>(self.alpha) + r,
            -x[1] * c::<T>(self.alpha) + r * c::<T>(self.b) - x[1] * c::<T>(self.beta),
        ]
    }
}

impl ControlAffine for Cstr {
    fn states(&self) -> Vec<String> {
        names(&["x1", "x2"])
    }
    fn inputs(&self) -> Vec<String> {
        names(&["u"])
    }
    fn outputs(&self) -> Vec<String> {
        names(&["y"])
    }
    fn f<T: Scalar>(&self, x: &[T]) -> Values<T> {
        Values::from_slice(&self.drift(x))
    }
    fn g<T: Scalar>(&self, _x: &[T], _j: usize) -> Values<T> {
        smallvec::smallvec![c(0.0), c(self.beta)]
    }
    fn fields_into(&self, x: &[f64], _j: usize, f: &mut [f64], g: &mut [f64]) {
        f.copy_from_slice(&self.drift(x));
        g.copy_from_slice(&[0.0, self.beta]);
    }
    fn derivative_into(&self, x: &[f64], v: &[f64], dx: &mut [f64]) {
        // f + g·u term by term, as the default derivative sums them.
        let [f0, f1] = self.drift(x);
        dx[0] = f0 + 0.0 * v[0];
        dx[1] = f1 + self.beta * v[0];
    }
    fn h<T: Scalar>(&self, x: &[T]) -> Values<T> {
        smallvec::smallvec![x[1]]
    }
    fn output<T: Scalar>(&self, x: &[T], _i: usize) -> T {
        x[1]
    }
    fn output_state(&self, _i: usize) -> Option<(usize, f64)> {
        Some((1, 1.0))
    }
}

/// The continuous fermenter [Szederkényi2002] of §8.3.2 in centered coordinates x = (X − X0,
/// S − S0), u = F − F0: μ(S) = μ_max S/(K2 S² + S + K1),
/// ẋ1 = μ X − X F0/V − (X/V) u, ẋ2 = −μ X/Y + (S_F − S) F0/V + ((S_F − S)/V) u, y = x2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Fermenter {
    /// Volume V (4).
    pub volume: f64,
    /// Substrate feed concentration S_F (10).
    pub feed: f64,
    /// Yield Y (0.5).
    pub yield_coefficient: f64,
    /// μ_max (1).
    pub mu_max: f64,
    /// K1 (0.03).
    pub k1: f64,
    /// K2 (0.5).
    pub k2: f64,
    /// Operating point X0 (4.8907).
    pub x0: f64,
    /// Operating point S0 (0.2187).
    pub s0: f64,
    /// Operating point F0 (3.2089).
    pub f0: f64,
}

impl Default for Fermenter {
    fn default() -> Self {
        Self {
            volume: 4.0,
            feed: 10.0,
            yield_coefficient: 0.5,
            mu_max: 1.0,
            k1: 0.03,
            k2: 0.5,
            x0: 4.8907,
            s0: 0.2187,
            f0: 3.2089,
        }
    }
}

impl Fermenter {
    fn mu<T: Scalar>(&self, s: T) -> T {
        s * c::<T>(self.mu_max) / (s * s * c::<T>(self.k2) + s + c::<T>(self.k1))
    }
}

impl ControlAffine for Fermenter {
    fn states(&self) -> Vec<String> {
        names(&["x1", "x2"])
    }
    fn inputs(&self) -> Vec<String> {
        names(&["u"])
    }
    fn outputs(&self) -> Vec<String> {
        names(&["y"])
    }
    fn f<T: Scalar>(&self, x: &[T]) -> Values<T> {
        let (bx, s) = (x[0] + c::<T>(self.x0), x[1] + c::<T>(self.s0));
        let growth = self.mu(s) * bx;
        smallvec::smallvec![
            growth - bx * c::<T>(self.f0 / self.volume),
            -growth / c::<T>(self.yield_coefficient)
                + (c::<T>(self.feed) - s) * c::<T>(self.f0 / self.volume),
        ]
    }
    fn g<T: Scalar>(&self, x: &[T], _j: usize) -> Values<T> {
        let (bx, s) = (x[0] + c::<T>(self.x0), x[1] + c::<T>(self.s0));
        smallvec::smallvec![
            -bx / c::<T>(self.volume),
            (c::<T>(self.feed) - s) / c::<T>(self.volume),
        ]
    }
    fn h<T: Scalar>(&self, x: &[T]) -> Values<T> {
        smallvec::smallvec![x[1]]
    }
    fn output<T: Scalar>(&self, x: &[T], _i: usize) -> T {
        x[1]
    }
    fn output_state(&self, _i: usize) -> Option<(usize, f64)> {
        Some((1, 1.0))
    }
}

/// The quadruple tank [Johansson2000] of §10.3 (minimum-phase setting, Table 10.3.2):
/// ẋ1 = −(a1/A1)√(2g x1) + (a3/A1)√(2g x3) + (γ1 k1/A1) u1, ẋ2 likewise with tanks 2 and 4,
/// ẋ3 = −(a3/A3)√(2g x3) + ((1 − γ2) k2/A3) u2, ẋ4 = −(a4/A4)√(2g x4) + ((1 − γ1) k1/A4) u1,
/// y = k_c (x1, x2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct QuadrupleTank {
    /// Tank cross-sections A1 … A4 (cm²).
    pub area: [f64; 4],
    /// Outlet cross-sections a1 … a4 (cm²).
    pub outlet: [f64; 4],
    /// Pump gains k1, k2 (cm³/(V s)).
    pub pump: [f64; 2],
    /// Valve settings γ1, γ2.
    pub valve: [f64; 2],
    /// Level sensor gain k_c (V/cm).
    pub sensor: f64,
    /// Gravity g (cm/s²).
    pub gravity: f64,
}

impl Default for QuadrupleTank {
    fn default() -> Self {
        Self {
            area: [28.0, 32.0, 28.0, 32.0],
            outlet: [0.071, 0.057, 0.071, 0.057],
            pump: [3.33, 3.35],
            valve: [0.70, 0.60],
            sensor: 0.5,
            gravity: 981.0,
        }
    }
}

impl QuadrupleTank {
    /// The operating levels of Table 10.3.2 (cm).
    pub const OPERATING_POINT: [f64; 4] = [12.4, 12.7, 1.8, 1.4];

    fn outflow<T: Scalar>(&self, x: &[T], tank: usize, area: usize) -> T {
        (x[tank] * c::<T>(2.0 * self.gravity)).sqrt() * c::<T>(self.outlet[tank] / self.area[area])
    }
}

impl ControlAffine for QuadrupleTank {
    fn states(&self) -> Vec<String> {
        names(&["x1", "x2", "x3", "x4"])
    }
    fn inputs(&self) -> Vec<String> {
        names(&["u1", "u2"])
    }
    fn outputs(&self) -> Vec<String> {
        names(&["y1", "y2"])
    }
    fn f<T: Scalar>(&self, x: &[T]) -> Values<T> {
        smallvec::smallvec![
            -self.outflow(x, 0, 0) + self.outflow(x, 2, 0),
            -self.outflow(x, 1, 1) + self.outflow(x, 3, 1),
            -self.outflow(x, 2, 2),
            -self.outflow(x, 3, 3),
        ]
    }
    fn g<T: Scalar>(&self, _x: &[T], j: usize) -> Values<T> {
        let [k1, k2] = self.pump;
        let [g1, g2] = self.valve;
        let a = self.area;
        if j == 0 {
            smallvec::smallvec![c(g1 * k1 / a[0]), c(0.0), c(0.0), c((1.0 - g1) * k1 / a[3])]
        } else {
            smallvec::smallvec![c(0.0), c(g2 * k2 / a[1]), c((1.0 - g2) * k2 / a[2]), c(0.0)]
        }
    }
    fn h<T: Scalar>(&self, x: &[T]) -> Values<T> {
        smallvec::smallvec![x[0] * c::<T>(self.sensor), x[1] * c::<T>(self.sensor)]
    }
    fn output<T: Scalar>(&self, x: &[T], i: usize) -> T {
        x[i] * c::<T>(self.sensor)
    }
    fn output_state(&self, i: usize) -> Option<(usize, f64)> {
        Some((i, self.sensor))
    }
}
