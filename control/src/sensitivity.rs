//! The model-mismatch sensitivity of §6.2: how the response to a measurement disturbance
//! changes when the model is off by a gain, G_m = γ·G_p.
//!
//! With the IMC C = G_m⁻¹·Q1 and the DOB filter Q ≈ Q1 (the thesis's assumptions; per loop
//! when Q is the same scalar filter on every loop, so every matrix below commutes):
//!
//! * IMC: T = (1 − C G_m)/(1 + C (G_p − G_m)) = (1 − Q)/(1 + Q (1/γ − 1)), and
//!   ∂T/∂γ = Q (1 − Q)/γ² / (1 + Q (1/γ − 1))², which is the thesis's (Q − Q²)/γ² at γ = 1;
//! * MAADC (Fig. 6.2.2): T = G_m (1 − Q)/(G_m (1 + G_p C1) + Q (G_p − G_m)) with
//!   C1 = C/(1 − C G_m), i.e. T = (1 − Q)/D, D = 1 + Q/(γ (1 − Q)) + Q (1/γ − 1), and
//!   ∂T/∂γ = Q (2 − Q)/γ² / D².
//!
//! **Erratum.** The thesis gives ∂T/∂γ ≈ (Q − Q²)(1 − Q)²/γ² for the MAADC. At γ = 1 the
//! derivative of its own T is Q (2 − Q)(1 − Q)², larger by (2 − Q)/(1 − Q). The conclusion
//! survives where it matters: the MAADC is less sensitive than IMC wherever
//! |(2 − Q)(1 − Q)| < 1, which holds in the filter's pass band (Q → 1); at high frequency
//! (Q → 0) the ratio tends to 2.

use num_complex::Complex64;

fn one() -> Complex64 {
    Complex64::new(1.0, 0.0)
}

/// The IMC's measurement-disturbance response T(γ) for filter value `q`.
pub fn imc_response(q: Complex64, gamma: f64) -> Complex64 {
    (one() - q) / (one() + q * (1.0 / gamma - 1.0))
}

/// ∂T/∂γ of [`imc_response`].
pub fn imc_sensitivity(q: Complex64, gamma: f64) -> Complex64 {
    let d = one() + q * (1.0 / gamma - 1.0);
    q * (one() - q) / (gamma * gamma) / (d * d)
}

fn maadc_denominator(q: Complex64, gamma: f64) -> Complex64 {
    one() + q / (gamma * (one() - q)) + q * (1.0 / gamma - 1.0)
}

/// The MAADC's measurement-disturbance response T(γ) for filter value `q`.
pub fn maadc_response(q: Complex64, gamma: f64) -> Complex64 {
    (one() - q) / maadc_denominator(q, gamma)
}

/// ∂T/∂γ of [`maadc_response`].
pub fn maadc_sensitivity(q: Complex64, gamma: f64) -> Complex64 {
    let d = maadc_denominator(q, gamma);
    q * (2.0 * one() - q) / (gamma * gamma) / (d * d)
}

/// The thesis's approximation for the MAADC, (Q − Q²)(1 − Q)²/γ² (see the erratum above).
pub fn maadc_sensitivity_as_printed(q: Complex64, gamma: f64) -> Complex64 {
    (q - q * q) * (one() - q) * (one() - q) / (gamma * gamma)
}
