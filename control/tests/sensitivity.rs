//! The §6.2 model-mismatch sensitivity against finite differences of the responses it
//! differentiates, and the thesis's printed approximations.

use num_complex::Complex64;
use quell_control::analysis::log_grid;
use quell_control::sensitivity::*;
use quell_control::tf::TransferFunction;

/// Q = 1/(80 s + 1)³, the Shell filters of §6.3, on a log grid.
fn filter_values() -> Vec<(f64, Complex64)> {
    let q = TransferFunction::lowpass(80.0, 3).unwrap();
    log_grid(1e-5, 1.0, 10)
        .into_iter()
        .map(|w| (w, q.eval(Complex64::new(0.0, w))))
        .collect()
}

#[test]
fn sensitivities_equal_central_differences_of_the_responses() {
    let h = 1e-6;
    for (w, q) in filter_values() {
        for gamma in [0.9, 1.0, 1.1] {
            let fd = (imc_response(q, gamma + h) - imc_response(q, gamma - h)) / (2.0 * h);
            let exact = imc_sensitivity(q, gamma);
            assert!(
                (fd - exact).norm() < 1e-9 + 1e-7 * exact.norm(),
                "IMC ω = {w}"
            );
            let fd = (maadc_response(q, gamma + h) - maadc_response(q, gamma - h)) / (2.0 * h);
            let exact = maadc_sensitivity(q, gamma);
            assert!(
                (fd - exact).norm() < 1e-9 + 1e-7 * exact.norm(),
                "MAADC ω = {w}"
            );
        }
    }
}

#[test]
fn the_imc_approximation_holds_and_the_maadc_one_is_a_misprint() {
    let (mut maadc_below_imc_up_to, mut crossed) = (0.0, false);
    for (w, q) in filter_values() {
        let imc = imc_sensitivity(q, 1.0);
        assert!((imc - (q - q * q)).norm() <= 1e-12 * imc.norm().max(1e-300));
        let maadc = maadc_sensitivity(q, 1.0);
        let derived = q * (2.0 - q) * (1.0 - q) * (1.0 - q);
        assert!((maadc - derived).norm() <= 1e-12 * maadc.norm().max(1e-300));
        let printed = maadc_sensitivity_as_printed(q, 1.0);
        if q.norm() > 0.01 && (1.0 - q).norm() > 0.01 {
            assert!((maadc - printed).norm() > 0.1 * maadc.norm(), "ω = {w}");
        }
        if maadc.norm() < imc.norm() && !crossed {
            maadc_below_imc_up_to = w;
        } else {
            crossed = true;
        }
    }
    // The thesis's conclusion holds in the filter's pass band: with 1/(80s + 1)³ the MAADC is
    // less sensitive than IMC from the lowest frequency up to about 2.5e-3 rad/s, where
    // |(2 − Q)(1 − Q)| reaches 1.
    println!("MAADC less sensitive up to ω = {maadc_below_imc_up_to}");
    assert!(maadc_below_imc_up_to >= 2e-3, "{maadc_below_imc_up_to}");
    let (_, q_high) = *filter_values().last().unwrap();
    let ratio = maadc_sensitivity(q_high, 1.0).norm() / imc_sensitivity(q_high, 1.0).norm();
    assert!((ratio - 2.0).abs() < 0.01, "high-frequency ratio {ratio}");
}
