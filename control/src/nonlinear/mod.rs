//! Nonlinear control-affine models and their differential geometry (Dasgupta chapters 7-10):
//! ẋ = f(x) + Σ_j g_j(x)·v_j, y_i = h_i(x).
//!
//! Models are written once, generic over the scalar type ([`Scalar`]: `f64` or a dual number
//! of `num-dual`), so that Quell computes every Lie derivative L_f^k h_i and L_{g_j} L_f^k h_i,
//! the relative degrees, the characteristic matrix and the linearized zero dynamics from the
//! model alone, exactly (forward-mode automatic differentiation, no finite differences), see
//! [`lie`]. The thesis's models are in [`models`].

pub mod builtin;
pub mod chen;
pub mod dob;
pub mod dop853;
pub mod expression;
pub mod integrate;
pub mod lie;
pub mod maadc;
pub mod models;

use num_dual::DualNum;

/// The scalar types a model is evaluated with: `f64` and (nested) dual numbers over it.
pub trait Scalar: DualNum<Primitive = f64> + Copy {}

impl<T: DualNum<Primitive = f64> + Copy> Scalar for T {}

/// The values of f, g_j or h at a point: inline up to eight, so that evaluating a model
/// of up to eight states (at any dual-number level) does not allocate.
pub type Values<T> = smallvec::SmallVec<[T; 8]>;

/// A control-affine model ẋ = f(x) + Σ_j g_j(x) v_j, y = h(x), generic over the scalar type.
pub trait ControlAffine {
    /// State names, in order (their number is the state dimension n).
    fn states(&self) -> Vec<String>;
    /// Input names (m).
    fn inputs(&self) -> Vec<String>;
    /// Output names (p).
    fn outputs(&self) -> Vec<String>;
    /// The drift f(x), n values.
    fn f<T: Scalar>(&self, x: &[T]) -> Values<T>;
    /// The input vector field g_j(x) of input `j`, n values.
    fn g<T: Scalar>(&self, x: &[T], j: usize) -> Values<T>;
    /// The outputs h(x), p values.
    fn h<T: Scalar>(&self, x: &[T]) -> Values<T>;
    /// Output `i` alone, h_i(x): the Lie derivatives need one output at a time, and models
    /// whose outputs are cheap return it without building the whole vector.
    fn output<T: Scalar>(&self, x: &[T], i: usize) -> T {
        self.h(x)[i]
    }

    /// `Some((k, c))` when output `i` is a state times a constant, h_i(x) = c·x_k: its Lie
    /// derivative along any v is then c·v_k, which [`lie`] takes without differentiating
    /// (the value differentiation gives).
    fn output_state(&self, _i: usize) -> Option<(usize, f64)> {
        None
    }

    /// f(x) and g_j(x) into `f` and `g` (n values each, plain numbers): the values of
    /// [`ControlAffine::f`] and [`ControlAffine::g`], for callers that need both at every
    /// stage of an integration; a model may write them without building vectors.
    fn fields_into(&self, x: &[f64], j: usize, f: &mut [f64], g: &mut [f64]) {
        f.copy_from_slice(&self.f(x));
        g.copy_from_slice(&self.g(x, j));
    }

    /// [`ControlAffine::derivative`] into `dx` (n values): the same values, without a
    /// vector built per evaluation where the model writes them itself.
    fn derivative_into(&self, x: &[f64], v: &[f64], dx: &mut [f64]) {
        dx.copy_from_slice(&self.derivative(x, v));
    }

    /// ẋ for state `x` and inputs `v` (plain numbers).
    fn derivative(&self, x: &[f64], v: &[f64]) -> Values<f64> {
        let mut dx = self.f(x);
        for (j, vj) in v.iter().enumerate() {
            for (d, gj) in dx.iter_mut().zip(self.g(x, j)) {
                *d += gj * vj;
            }
        }
        dx
    }
}

/// A constant of a model as a scalar of type `T`.
pub fn c<T: Scalar>(value: f64) -> T {
    T::from(value)
}
