//! Helpers shared by the integration tests.

use quell_control::nonlinear::ControlAffine;

/// `M` with its outputs' state shortcut hidden: every Lie derivative by differentiation.
#[derive(Clone)]
pub struct Differentiated<M>(pub M);

impl<M: ControlAffine> ControlAffine for Differentiated<M> {
    fn states(&self) -> Vec<String> {
        self.0.states()
    }
    fn inputs(&self) -> Vec<String> {
        self.0.inputs()
    }
    fn outputs(&self) -> Vec<String> {
        self.0.outputs()
    }
    fn f<T: quell_control::nonlinear::Scalar>(
        &self,
        x: &[T],
    ) -> quell_control::nonlinear::Values<T> {
        self.0.f(x)
    }
    fn g<T: quell_control::nonlinear::Scalar>(
        &self,
        x: &[T],
        j: usize,
    ) -> quell_control::nonlinear::Values<T> {
        self.0.g(x, j)
    }
    fn h<T: quell_control::nonlinear::Scalar>(
        &self,
        x: &[T],
    ) -> quell_control::nonlinear::Values<T> {
        self.0.h(x)
    }
    fn output<T: quell_control::nonlinear::Scalar>(&self, x: &[T], i: usize) -> T {
        self.0.output(x, i)
    }
}
