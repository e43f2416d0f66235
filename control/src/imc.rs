//! Internal Model Control design (Dasgupta §3.2.1, §4.1.1; Brosilow & Joseph 2002).
//!
//! The model G_n = G_n⁻·G_n⁺ is split into an invertible part and a non-invertible part (the
//! dead time here); the IMC controller is c = (G_n⁻)⁻¹·q with q = 1/(λ s + 1)^n, n the
//! relative degree of G_n⁻ so that c is proper. In unity-feedback form the controller is
//! C = c/(1 − c·G_n), realized in [`crate::aadc`] with an explicit internal model.

use crate::error::DesignError;
use crate::tf::FirstOrder;

/// IMC controller for the FOPDT model K e^{-θs}/(T s + 1): c(s) = (T s + 1)/(K (λ s + 1)).
/// The thesis's §4.3 controller (53.6 s + 1)/(12.6 (0.02 s + 1)) is this with K = 12.6,
/// T = 53.6, λ = 0.02.
pub fn fopdt_controller(
    gain: f64,
    time_constant: f64,
    lambda: f64,
) -> Result<FirstOrder, DesignError> {
    check_gain(gain)?;
    check_positive("time_constant", time_constant)?;
    check_positive("lambda", lambda)?;
    Ok(FirstOrder::lead_lag(1.0 / gain, time_constant, lambda))
}

pub(crate) fn check_gain(gain: f64) -> Result<(), DesignError> {
    if !gain.is_finite() || gain == 0.0 {
        return Err(DesignError::Parameter {
            name: "gain",
            value: gain,
            expected: "a finite non-zero model gain (the model must be invertible at s = 0)",
        });
    }
    Ok(())
}

pub(crate) fn check_positive(name: &'static str, value: f64) -> Result<(), DesignError> {
    if !(value.is_finite() && value > 0.0) {
        return Err(DesignError::Parameter {
            name,
            value,
            expected: "a finite positive time constant (a stable, causal block)",
        });
    }
    Ok(())
}
