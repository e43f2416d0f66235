//! The adaptive Dormand-Prince integrator: analytic solutions, tolerance-controlled accuracy
//! independent of the communication step, and bounded failure.

use quell_control::nonlinear::integrate::{integrate, IntegrationError, Tolerance};

#[test]
fn linear_decay_matches_the_exact_solution_for_any_step() {
    // ẋ = −2x + 1: x(t) = 1/2 + (x0 − 1/2) e^{-2t}.
    for h in [0.001, 0.1, 1.0, 5.0] {
        let mut x = vec![3.0];
        let mut t = 0.0;
        let mut suggestion = 0.0;
        while t < 10.0 - 1e-12 {
            suggestion = integrate(
                |x| vec![-2.0 * x[0] + 1.0],
                &mut x,
                h,
                suggestion,
                &Tolerance::default(),
            )
            .unwrap();
            t += h;
        }
        let exact = 0.5 + 2.5 * (-20.0f64).exp();
        assert!((x[0] - exact).abs() < 1e-10, "h = {h}: {} vs {exact}", x[0]);
    }
}

#[test]
fn nonlinear_oscillator_agrees_with_a_tighter_tolerance() {
    // Van der Pol, μ = 1, over 10 s in steps of 0.5 s: rtol 1e-8 vs 1e-12 agree to ~1e-7.
    let vdp = |x: &[f64]| vec![x[1], (1.0 - x[0] * x[0]) * x[1] - x[0]];
    let run = |rtol: f64| {
        let tol = Tolerance {
            rtol,
            atol: rtol * 1e-2,
            max_steps: 100_000,
        };
        let mut x = vec![2.0, 0.0];
        let mut s = 0.0;
        for _ in 0..20 {
            s = integrate(vdp, &mut x, 0.5, s, &tol).unwrap();
        }
        x
    };
    let (a, b) = (run(1e-8), run(1e-12));
    for i in 0..2 {
        assert!((a[i] - b[i]).abs() < 1e-6, "{a:?} vs {b:?}");
    }
    // A finer tolerance changes the result by far less than a coarse one.
    let c = run(1e-6);
    assert!((c[0] - b[0]).abs() > (a[0] - b[0]).abs());
}

#[test]
fn blow_up_and_bad_tolerances_fail_with_a_reason() {
    let mut x = vec![1.0];
    let e = integrate(
        |x| vec![x[0] * x[0]],
        &mut x,
        2.0,
        0.0,
        &Tolerance::default(),
    )
    .unwrap_err();
    assert!(
        matches!(
            e,
            IntegrationError::NonFinite { .. } | IntegrationError::TooManySteps(_)
        ),
        "{e}"
    );
    let mut x = vec![1.0];
    let bad = Tolerance {
        rtol: 0.0,
        ..Tolerance::default()
    };
    assert!(matches!(
        integrate(|x| vec![-x[0]], &mut x, 1.0, 0.0, &bad),
        Err(IntegrationError::BadTolerance { .. })
    ));
    let mut x = vec![f64::NAN];
    assert!(integrate(|x| vec![-x[0]], &mut x, 1.0, 0.0, &Tolerance::default()).is_err());
    let mut x = vec![1.0];
    let few = Tolerance {
        max_steps: 3,
        ..Tolerance::default()
    };
    assert!(matches!(
        integrate(|x| vec![-1000.0 * x[0]], &mut x, 10.0, 0.0, &few),
        Err(IntegrationError::TooManySteps(3))
    ));
}
