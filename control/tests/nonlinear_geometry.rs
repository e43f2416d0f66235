//! Automatic Lie derivatives against the thesis's hand-derived expressions, at many points, to
//! 1e-12; relative degrees, characteristic matrices and zero dynamics.

mod common;

use common::Differentiated;
use quell_control::nonlinear::lie::*;
use quell_control::nonlinear::models::{Cstr, Fermenter, QuadrupleTank, TestProblemC};
use quell_control::nonlinear::ControlAffine;

/// Points on a grid of the box [lo, hi]² (or ⁴).
fn grid(lo: &[f64], hi: &[f64], per_axis: usize) -> Vec<Vec<f64>> {
    Region {
        lower: lo.to_vec(),
        upper: hi.to_vec(),
        point: lo.iter().zip(hi).map(|(a, b)| 0.5 * (a + b)).collect(),
    }
    .samples(per_axis)
}

fn close(a: f64, b: f64, what: &str, x: &[f64]) {
    assert!(
        (a - b).abs() <= 1e-12 * (1.0 + b.abs()),
        "{what} at {x:?}: {a} vs {b}"
    );
}

#[test]
fn cstr_lie_derivatives_equal_section_7_4_2_2() {
    // L_f h = −α x2 + D_a (1 − x1) e^{x2/(1 + x2/γ)} − β x2 and L_g h = β (with B = 1).
    let m = Cstr::default();
    for x in grid(&[0.0, -0.5], &[0.99, 3.0], 12) {
        let k = (x[1] / (1.0 + x[1] / 20.0)).exp();
        close(
            lie_f(&m, &x, 0, 1),
            -x[1] + (1.0 - x[0]) * k - 0.3 * x[1],
            "L_f h",
            &x,
        );
        close(lie_g_lie_f(&m, &x, 0, 0, 0), 0.3, "L_g h", &x);
        // Second order by hand: d/dx of L_f h along f.
        let f = m.f(&x);
        let dk = k / (1.0 + x[1] / 20.0).powi(2);
        let grad = [-k, -1.0 + (1.0 - x[0]) * dk - 0.3];
        close(
            lie_f(&m, &x, 0, 2),
            grad[0] * f[0] + grad[1] * f[1],
            "L_f² h",
            &x,
        );
    }
    let region = Region {
        lower: vec![0.3, 0.0],
        upper: vec![0.9, 3.0],
        point: Cstr::OPERATING_POINT.to_vec(),
    };
    assert_eq!(relative_degrees(&m, &region).unwrap(), vec![1]);
}

#[test]
fn test_problem_c_lie_derivatives_equal_section_7_4_1_2() {
    // L_f h = −2x1 − 3x2, L_g h = 1 + 0.1 x1²; the Hirschorn input (dy/dt + 2x1 + 3x2)/(1 + 0.1x1²).
    let m = TestProblemC;
    for x in grid(&[-3.0, -3.0], &[3.0, 3.0], 13) {
        close(lie_f(&m, &x, 0, 1), -2.0 * x[0] - 3.0 * x[1], "L_f h", &x);
        close(
            lie_g_lie_f(&m, &x, 0, 0, 0),
            1.0 + 0.1 * x[0] * x[0],
            "L_g h",
            &x,
        );
        let dy = 0.7;
        let v = hirschorn(&m, &x, &[1], &[dy]).unwrap()[0];
        close(
            v,
            (dy + 2.0 * x[0] + 3.0 * x[1]) / (1.0 + 0.1 * x[0] * x[0]),
            "v",
            &x,
        );
        // L_f² h = ∇(−2x1 − 3x2)·f = −2(x2 + x2³) − 3(−2x1 − 3x2).
        close(
            lie_f(&m, &x, 0, 2),
            -2.0 * (x[1] + x[1].powi(3)) + 6.0 * x[0] + 9.0 * x[1],
            "L_f² h",
            &x,
        );
    }
}

#[test]
fn fermenter_input_field_equals_section_8_3_2_2() {
    // L_g h = g2(x) = (S_F − (x2 + S0))/V = (9.7813 − x2)/4 (the thesis rounds to 9.78), and
    // L_f h = f2(x).
    let m = Fermenter::default();
    for x in grid(&[-2.0, -0.2], &[2.0, 2.0], 12) {
        close(
            lie_g_lie_f(&m, &x, 0, 0, 0),
            (9.7813 - x[1]) / 4.0,
            "L_g h",
            &x,
        );
        close(lie_f(&m, &x, 0, 1), m.f(&x)[1], "L_f h", &x);
    }
}

#[test]
fn quadruple_tank_characteristic_matrix_equals_section_10_3_2() {
    // C(x) = diag(k_c γ1 k1/A1, k_c γ2 k2/A2) = diag(0.0416, 0.0314) (printed to 3 digits);
    // L_f h1 = k_c(−0.1123 √x1 + 0.1123 √x3) with 0.1123 = (a1/A1)√(2g).
    let m = QuadrupleTank::default();
    let kc = 0.5;
    let (a1, a2) = (
        0.071 / 28.0 * (2.0f64 * 981.0).sqrt(),
        0.057 / 32.0 * (2.0f64 * 981.0).sqrt(),
    );
    // The thesis truncates 0.078899 to 0.07889.
    assert!((a1 - 0.1123).abs() < 5e-5 && (a2 - 0.07889).abs() < 1e-5);
    for x in grid(&[1.0, 1.0, 0.5, 0.5], &[20.0, 20.0, 5.0, 5.0], 4) {
        let c = characteristic_matrix(&m, &x, &[1, 1]);
        close(c[0][0], kc * 0.7 * 3.33 / 28.0, "C11", &x);
        close(c[1][1], kc * 0.6 * 3.35 / 32.0, "C22", &x);
        close(c[0][1], 0.0, "C12", &x);
        close(c[1][0], 0.0, "C21", &x);
        close(
            lie_f(&m, &x, 0, 1),
            kc * a1 * (x[2].sqrt() - x[0].sqrt()),
            "L_f h1",
            &x,
        );
        close(
            lie_f(&m, &x, 1, 1),
            kc * a2 * (x[3].sqrt() - x[1].sqrt()),
            "L_f h2",
            &x,
        );
    }
    assert!((0.5f64 * 0.7 * 3.33 / 28.0 - 0.0416).abs() < 5e-5);
    assert!((0.5f64 * 0.6 * 3.35 / 32.0 - 0.0314).abs() < 5e-5);
    let region = Region {
        lower: vec![5.0, 5.0, 0.5, 0.5],
        upper: vec![20.0, 20.0, 5.0, 5.0],
        point: QuadrupleTank::OPERATING_POINT.to_vec(),
    };
    let r = relative_degrees(&m, &region).unwrap();
    assert_eq!(r, vec![1, 1]);
    check_characteristic_matrix(&m, &region, &r).unwrap();
}

#[test]
fn zero_dynamics_of_the_cstr_and_the_quadruple_tank() {
    // CSTR (§7.4.2.3): η = x1, η' = −η + D_a (1 − η) κ(ξ); at ξ = x2(0) its linearization is
    // −(1 + D_a κ(ξ0)). Quadruple tank: the zeros of the linearized plant (below).
    let m = Cstr::default();
    let x0 = Cstr::OPERATING_POINT;
    let z = zero_dynamics_eigenvalues(&m, &x0, &[1]).unwrap();
    let k0 = (x0[1] / (1.0 + x0[1] / 20.0)).exp();
    assert_eq!(z.len(), 1);
    assert!(
        (z[0].re + 1.0 + k0).abs() < 1e-9 && z[0].im.abs() < 1e-12,
        "{z:?}"
    );
    check_minimum_phase(&z).unwrap();
    let q = QuadrupleTank::default();
    let x0 = QuadrupleTank::OPERATING_POINT;
    let mut z = zero_dynamics_eigenvalues(&q, &x0, &[1, 1]).unwrap();
    z.sort_by(|a, b| a.re.total_cmp(&b.re));
    // Johansson (2000): the linearization's transmission zeros solve
    // (1 + s T3)(1 + s T4) = (1 − γ1)(1 − γ2)/(γ1 γ2), T_i = (A_i/a_i) √(2 x_i/g).
    let t3 = 28.0 / 0.071 * (2.0 * x0[2] / 981.0).sqrt();
    let t4 = 32.0 / 0.057 * (2.0 * x0[3] / 981.0).sqrt();
    let eta = 0.3 * 0.4 / (0.7 * 0.6);
    let (a, b, c) = (t3 * t4, t3 + t4, 1.0 - eta);
    let root = (b * b - 4.0 * a * c).sqrt();
    let expected = [(-b - root) / (2.0 * a), (-b + root) / (2.0 * a)];
    for (a, b) in z.iter().zip(expected) {
        assert!(
            (a.re - b).abs() < 1e-9 && a.im.abs() < 1e-12,
            "{z:?} vs {expected:?}"
        );
    }
}

#[test]
fn undefined_relative_degrees_and_unstable_zero_dynamics_are_refused() {
    // y = x1 of the CSTR: L_g h = 0 and L_g L_f h = β D_a (1 − x1) κ'(x2), which vanishes at
    // x1 = 1: over a region reaching x1 = 1 the relative degree is not constant.
    struct Output1(Cstr);
    impl ControlAffine for Output1 {
        fn states(&self) -> Vec<String> {
            self.0.states()
        }
        fn inputs(&self) -> Vec<String> {
            self.0.inputs()
        }
        fn outputs(&self) -> Vec<String> {
            vec!["x1".into()]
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
            quell_control::nonlinear::Values::from_vec(vec![x[0]])
        }
    }
    let m = Output1(Cstr::default());
    let ok = Region {
        lower: vec![0.3, 0.0],
        upper: vec![0.9, 2.0],
        point: vec![0.625, 0.48],
    };
    assert_eq!(relative_degrees(&m, &ok).unwrap(), vec![2]);
    let crossing = Region {
        lower: vec![0.5, 0.0],
        upper: vec![1.0, 2.0],
        point: vec![0.625, 0.48],
    };
    let e = relative_degrees(&m, &crossing).unwrap_err().to_string();
    assert!(e.contains("relative degree 3") && e.contains("x1"), "{e}");
    // A linear check of the zero dynamics: ẋ = [−a + u, −b + a], y = b − 2a.
    struct Nmp;
    impl ControlAffine for Nmp {
        fn states(&self) -> Vec<String> {
            vec!["a".into(), "b".into()]
        }
        fn inputs(&self) -> Vec<String> {
            vec!["u".into()]
        }
        fn outputs(&self) -> Vec<String> {
            vec!["y".into()]
        }
        fn f<T: quell_control::nonlinear::Scalar>(
            &self,
            x: &[T],
        ) -> quell_control::nonlinear::Values<T> {
            quell_control::nonlinear::Values::from_vec(vec![-x[0], -x[1] + x[0]])
        }
        fn g<T: quell_control::nonlinear::Scalar>(
            &self,
            _x: &[T],
            _j: usize,
        ) -> quell_control::nonlinear::Values<T> {
            quell_control::nonlinear::Values::from_vec(vec![T::from(1.0), T::from(0.0)])
        }
        fn h<T: quell_control::nonlinear::Scalar>(
            &self,
            x: &[T],
        ) -> quell_control::nonlinear::Values<T> {
            quell_control::nonlinear::Values::from_vec(vec![x[1] - x[0] * T::from(2.0)])
        }
    }
    // G(s) = 1/(s+1)² − 2/(s+1) = (1 − 2(s + 1))/(s+1)² = (−2s − 1)/(s+1)²: zero at −1/2, stable.
    let z = zero_dynamics_eigenvalues(&Nmp, &[0.0, 0.0], &[1]).unwrap();
    assert!((z[0].re + 0.5).abs() < 1e-9, "{z:?}");
    check_minimum_phase(&z).unwrap();
    let bad = [num_complex::Complex64::new(0.5, 0.0)];
    let e = check_minimum_phase(&bad).unwrap_err().to_string();
    assert!(e.contains("zero dynamics") && e.contains("0.5"), "{e}");
}

/// Every Lie derivative of `m` equals, bit for bit, the one differentiation gives.
fn shortcut_matches_differentiation<M: ControlAffine>(m: M, lo: &[f64], hi: &[f64]) {
    let outputs = m.outputs().len();
    let inputs = m.inputs().len();
    assert!(
        (0..outputs).all(|i| m.output_state(i).is_some()),
        "every output of this model is a state"
    );
    let plain = Differentiated(m);
    let m = &plain.0;
    for x in grid(lo, hi, 5) {
        let v: Vec<f64> = (0..x.len()).map(|k| 0.3 - 0.7 * k as f64).collect();
        for i in 0..outputs {
            let same = |a: f64, b: f64, what: &str| {
                assert_eq!(
                    a.to_bits(),
                    b.to_bits(),
                    "{what} of output {i} at {x:?}: {a} vs {b}"
                )
            };
            same(
                lie_along(m, &x, &v, i),
                lie_along(&plain, &x, &v, i),
                "L_v h",
            );
            for k in 0..=3 {
                same(lie_f(m, &x, i, k), lie_f(&plain, &x, i, k), "L_f^k h");
                for j in 0..inputs {
                    same(
                        lie_g_lie_f(m, &x, i, j, k),
                        lie_g_lie_f(&plain, &x, i, j, k),
                        "L_g L_f^k h",
                    );
                }
            }
        }
    }
}

#[test]
fn lie_derivatives_of_state_outputs_skip_differentiation_and_keep_every_bit() {
    shortcut_matches_differentiation(TestProblemC, &[-1.0, -1.0], &[1.0, 1.0]);
    shortcut_matches_differentiation(Cstr::default(), &[0.0, -0.5], &[0.99, 3.0]);
    shortcut_matches_differentiation(Fermenter::default(), &[-0.2, -0.2], &[0.2, 0.2]);
    shortcut_matches_differentiation(QuadrupleTank::default(), &[1.0; 4], &[20.0; 4]);
}
