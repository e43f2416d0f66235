//! IMC designs derived by Quell against the controllers the thesis prints, and against the
//! defining identities (c·G⁻ = q, G⁻·G⁺ = G, |G⁺(jω)| = 1), on a log frequency grid.

use num_complex::Complex64;
use quell_control::imc::design;
use quell_control::tf::{poly_mul, TransferFunction};
use quell_control::DesignError;

/// 1e-3 … 1e3 rad/s, 10 points per decade.
fn grid() -> impl Iterator<Item = Complex64> {
    (-30..=30).map(|k| Complex64::new(0.0, 10f64.powf(k as f64 / 10.0)))
}

fn assert_same(a: &TransferFunction, b: impl Fn(Complex64) -> Complex64, tol: f64, what: &str) {
    for s in grid() {
        let (x, y) = (a.eval(s), b(s));
        let rel = (x - y).norm() / y.norm();
        assert!(
            rel <= tol,
            "{what} at ω = {}: {x} vs {y} (relative error {rel:e})",
            s.im
        );
    }
}

fn cascade_response(tf: &TransferFunction, s: Complex64) -> Complex64 {
    tf.cascade()
        .iter()
        .map(|b| b.frequency_response(s, 0, 0).unwrap())
        .product()
}

#[test]
fn conical_tank_controller_of_section_4_3() {
    // Printed: C(s) = (53.6 s + 1)/(12.6 (0.02 s + 1)).
    let g = TransferFunction::fopdt(12.6, 53.6, 2.05).unwrap();
    let d = design(&g, "G", 0.02, None).unwrap();
    assert_same(
        &d.controller,
        |s| (s * 53.6 + 1.0) / ((s * 0.02 + 1.0) * 12.6),
        1e-9,
        "§4.3 C",
    );
    for s in grid() {
        let c: Complex64 = d
            .controller_cascade()
            .iter()
            .map(|b| b.frequency_response(s, 0, 0).unwrap())
            .product();
        assert!((c - d.controller.eval(s)).norm() <= 1e-9 * c.norm());
    }
    assert_eq!(d.non_invertible.delay, 2.05);
}

#[test]
fn test_problem_b_controller_of_section_4_4() {
    // G(s) = (2s + 1) e^{-s}/(s + 1)²; printed C(s) = (s² + 2s + 1)/((2s + 1)(0.025 s + 1)).
    let g = TransferFunction::new("G", &[2.0, 1.0], &[1.0, 2.0, 1.0], 1.0).unwrap();
    let d = design(&g, "G", 0.025, None).unwrap();
    assert_same(
        &d.controller,
        |s| (s * s + s * 2.0 + 1.0) / ((s * 2.0 + 1.0) * (s * 0.025 + 1.0)),
        1e-9,
        "§4.4 C",
    );
}

#[test]
fn test_problem_a_needs_a_second_order_filter_as_the_thesis_says() {
    // §3.3: G_p = 30 (s + 7.5)(s² + 150 s + 22500) / (s (s² + 150 s + 22500)(s + 0.75)(s/30 + 1)
    //        + 30 (s + 7.5)·22500), Q = 1/(0.02 s + 1)².
    let quad = [1.0, 150.0, 22500.0];
    let num = poly_mul(&[30.0, 225.0], &quad);
    let mut den = poly_mul(
        &poly_mul(&poly_mul(&[1.0, 0.0], &quad), &[1.0, 0.75]),
        &[1.0 / 30.0, 1.0],
    );
    let feedback = poly_mul(&[30.0, 225.0], &[22500.0]);
    let offset = den.len() - feedback.len();
    for (i, c) in feedback.iter().enumerate() {
        den[offset + i] += c;
    }
    let g = TransferFunction::new("G_p", &num, &den, 0.0).unwrap();
    let d = design(&g, "G_p", 0.02, None).unwrap();
    assert_eq!(
        d.filter.relative_degree(),
        2,
        "the thesis's (λs+1)² is the lowest order"
    );
    assert_same(
        &d.controller.series(&g),
        |s| 1.0 / (s * 0.02 + 1.0).powi(2),
        1e-9,
        "c·G_p = q",
    );
    for s in grid() {
        let c: Complex64 = d
            .controller_cascade()
            .iter()
            .map(|b| b.frequency_response(s, 0, 0).unwrap())
            .product();
        assert!(
            (c - d.controller.eval(s)).norm() <= 1e-9 * c.norm(),
            "controller cascade at ω = {}",
            s.im
        );
    }
    // The cascade realization of the plant reproduces it (five states, badly scaled coefficients).
    for s in grid() {
        let rel = (cascade_response(&g, s) - g.eval(s)).norm() / g.eval(s).norm();
        assert!(rel < 1e-10, "cascade at ω = {}: {rel:e}", s.im);
    }
}

#[test]
fn right_half_plane_zeros_become_an_all_pass_factor() {
    // G = (−s + 1)(s² − 2s + 5) e^{-0.5 s}/((s + 1)²(s + 2)(s + 3)).
    let num = poly_mul(&[-1.0, 1.0], &[1.0, -2.0, 5.0]);
    let den = poly_mul(&poly_mul(&[1.0, 2.0, 1.0], &[1.0, 2.0]), &[1.0, 3.0]);
    let g = TransferFunction::new("G", &num, &den, 0.5).unwrap();
    let d = design(&g, "G", 0.1, None).unwrap();
    assert_same(
        &d.invertible.series(&d.non_invertible),
        |s| g.eval(s),
        1e-9,
        "G⁻·G⁺ = G",
    );
    for s in grid() {
        assert!(
            (d.non_invertible.eval(s).norm() - 1.0).abs() < 1e-12,
            "G⁺ all-pass"
        );
        for z in d.invertible.zeros() {
            assert!(z.re < 0.0, "G⁻ minimum phase");
        }
    }
    assert!((d.non_invertible.dc_gain() - 1.0).abs() < 1e-12);
    // Nominal closed loop = G⁺·q.
    assert_same(
        &d.controller.series(&g),
        |s| d.non_invertible.eval(s) * d.filter.eval(s),
        1e-9,
        "c·G",
    );
}

#[test]
fn models_that_cannot_be_inverted_are_refused_by_name() {
    let unstable = TransferFunction::new("G21", &[1.0], &[1.0, -1.0], 0.0).unwrap();
    let e = design(&unstable, "G21", 0.1, None).unwrap_err();
    assert!(
        matches!(e, DesignError::UnstablePole { .. }) && e.to_string().contains("G21"),
        "{e}"
    );
    let integrator = TransferFunction::new("G", &[1.0], &[1.0, 0.0], 0.0).unwrap();
    assert!(matches!(
        design(&integrator, "G", 0.1, None),
        Err(DesignError::UnstablePole { .. })
    ));
    // §3.4's mass-spring velocity output, s/(s² + s + 1): a zero at s = 0.
    let mass_spring =
        TransferFunction::new("mass-spring", &[1.0, 0.0], &[1.0, 1.0, 1.0], 0.0).unwrap();
    let e = design(&mass_spring, "mass-spring", 3.0, None).unwrap_err();
    assert!(
        matches!(e, DesignError::ImaginaryAxisZero { .. }) && e.to_string().contains("s = 0"),
        "{e}"
    );
    let oscillating_zero =
        TransferFunction::new("G", &[1.0, 0.0, 4.0], &[1.0, 3.0, 3.0, 1.0], 0.0).unwrap();
    assert!(matches!(
        design(&oscillating_zero, "G", 0.1, None),
        Err(DesignError::ImaginaryAxisZero { .. })
    ));
    let g = TransferFunction::new("G", &[1.0], &[1.0, 3.0, 2.0], 0.0).unwrap();
    assert!(
        design(&g, "G", 0.1, Some(1)).is_err(),
        "order below the relative degree"
    );
    assert!(design(&g, "G", 0.0, None).is_err(), "λ must be positive");
    assert_eq!(
        design(&g, "G", 0.1, Some(4))
            .unwrap()
            .filter
            .relative_degree(),
        4
    );
}

#[test]
fn high_order_filters_realize_accurately_as_cascades() {
    let q6 = TransferFunction::lowpass(0.02, 6).unwrap();
    for s in grid() {
        let rel = (cascade_response(&q6, s) - q6.eval(s)).norm() / q6.eval(s).norm();
        assert!(rel < 1e-9, "ω = {}: {rel:e}", s.im);
    }
    // Complex zeros with only real poles: two first-order sections merge into one.
    let tf = TransferFunction::new(
        "T",
        &[1.0, 1.0, 4.0],
        &poly_mul(&[1.0, 1.0], &[1.0, 5.0]),
        0.0,
    )
    .unwrap();
    for s in grid() {
        assert!((cascade_response(&tf, s) - tf.eval(s)).norm() < 1e-10 * tf.eval(s).norm());
    }
}
