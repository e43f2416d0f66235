//! Models from expressions: the CSTR written as text gives the built-in model's vector fields
//! and Lie derivatives to rounding, and the same closed-loop trace; bad expressions are refused
//! with the reason.

use quell_control::nonlinear::builtin::Builtin;
use quell_control::nonlinear::expression::{ExpressionModel, ExpressionSpec};
use quell_control::nonlinear::integrate::{integrate, Tolerance};
use quell_control::nonlinear::lie::{lie_f, lie_g_lie_f};
use quell_control::nonlinear::maadc::{NonlinearMaadc, NonlinearMaadcDesign};
use quell_control::nonlinear::ControlAffine;

fn cstr_spec() -> ExpressionSpec {
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    ExpressionSpec {
        states: s(&["x1", "x2"]),
        inputs: s(&["u"]),
        outputs: s(&["y"]),
        parameters: vec![
            ("Da".into(), 1.0),
            ("alpha".into(), 1.0),
            ("beta".into(), 0.3),
            ("gamma".into(), 20.0),
            ("B".into(), 1.0),
        ],
        f: s(&[
            "-alpha*x1 + Da*(1 - x1)*exp(x2/(1 + x2/gamma))",
            "-alpha*x2 + B*Da*(1 - x1)*exp(x2/(1 + x2/gamma)) - beta*x2",
        ]),
        g: vec![s(&["0", "beta"])],
        h: s(&["x2"]),
        initial: vec![0.6132116511589768, 0.47170127012228985],
    }
}

#[test]
fn the_expression_cstr_equals_the_built_in_one() {
    let text = ExpressionModel::new(&cstr_spec()).unwrap();
    let rust = Builtin::named("cstr").unwrap();
    for i in 0..=10 {
        for j in 0..=10 {
            let x = [0.1 + 0.08 * i as f64, -0.5 + 0.3 * j as f64];
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-14 * (1.0 + b.abs());
            for k in 0..2 {
                assert!(close(text.f(&x)[k], rust.f(&x)[k]));
                assert!(close(text.g(&x, 0)[k], rust.g(&x, 0)[k]));
            }
            for order in 0..=3 {
                assert!(
                    close(lie_f(&text, &x, 0, order), lie_f(&rust, &x, 0, order)),
                    "L_f^{order} h at {x:?}"
                );
            }
            assert!(close(
                lie_g_lie_f(&text, &x, 0, 0, 1),
                lie_g_lie_f(&rust, &x, 0, 0, 1)
            ));
        }
    }
}

#[test]
fn the_expression_and_built_in_paths_give_the_same_closed_loop_trace() {
    // MAADC on the CSTR with a disturbance pulse: the expression model as plant and in the
    // controller against the built-in one, to 1e-10.
    let run = |model: Builtin| {
        let x0 = model.initial_state();
        let design = NonlinearMaadcDesign {
            relative_degree: 1,
            lambda: 0.7,
            tau: 0.02,
            dob: true,
            limits: None,
            anti_windup: true,
        };
        let mut c = NonlinearMaadc::new(model.clone(), design, &x0, Tolerance::default()).unwrap();
        let mut x = x0.clone();
        let (mut s, mut out) = (0.0, Vec::new());
        for k in 0..3000 {
            let t = k as f64 * 0.002;
            let y = model.h(&x)[0];
            let o = c.outputs(0.5, y);
            out.push(y);
            c.step(0.002, 0.5, y).unwrap();
            let v = [o.u + if (1.0..2.0).contains(&t) { 0.4 } else { 0.0 }];
            s = integrate(
                |x| model.derivative(x, &v),
                &mut x,
                0.002,
                s,
                &Tolerance::default(),
            )
            .unwrap();
        }
        out
    };
    let a = run(Builtin::from_spec("expression", Some(&cstr_spec())).unwrap());
    let b = run(Builtin::named("cstr").unwrap());
    let worst = a
        .iter()
        .zip(&b)
        .fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
    assert!(worst <= 1e-10, "max |y_expression − y_rust| = {worst:e}");
    assert!(
        b.iter().fold(0.0f64, |m, y| m.max((y - b[0]).abs())) > 1e-3,
        "the run must move"
    );
}

#[test]
fn bad_expressions_are_refused_with_the_reason() {
    let with = |f0: &str| {
        let mut s = cstr_spec();
        s.f[0] = f0.into();
        ExpressionModel::new(&s).unwrap_err()
    };
    assert!(with("-alpha*x1 + k*x2").contains("unknown name \"k\""));
    assert!(with("abs(x1)").contains("non-smooth function \"abs\""));
    assert!(with("x1 > 0").contains("not allowed"));
    assert!(with("x1 +").contains("x1 +"));
    assert!(with("\"text\"").contains("not allowed"));
    assert!(with("(x1 + x2").contains("without its ')'"));
    assert!(with("x1 x2").contains("operator is missing"));
    // Sizes are bounded and deep nesting cannot exhaust the stack: refused, not crashed.
    let deep = format!("{}x1", "-".repeat(100_000));
    assert!(with(&deep).contains("at most 10000"), "{}", with(&deep));
    let nested = format!("{}x1{}", "(".repeat(1_000), ")".repeat(1_000));
    assert!(with(&nested).contains("nested more than 64"));
    let wide: String = (0..70).map(|_| "x1+(").collect::<String>() + "x1" + &")".repeat(70);
    assert!(
        with(&wide).contains("nested more than 64") || with(&wide).contains("intermediate values")
    );
    // Precedence: −x^2 = −(x²), 2^3^2 = 2^(3^2), a − b − c = (a − b) − c.
    let eval = |text: &str| {
        let names = vec!["a".to_string()];
        quell_control::nonlinear::expression::Expr::compile(text, &names)
            .unwrap()
            .eval(&[3.0f64])
    };
    assert_eq!(eval("-a^2"), -9.0);
    assert!((eval("2^3^2") - 512.0).abs() < 1e-12);
    assert_eq!(eval("10 - a - 2"), 5.0);
    assert_eq!(eval("+a * -2"), -6.0);
    assert!((eval("exp(ln(a)) / 1.5e0") - 2.0).abs() < 1e-15);
    let mut s = cstr_spec();
    s.g = vec![];
    assert!(ExpressionModel::new(&s)
        .unwrap_err()
        .contains("g (one list per input)"));
    let mut s = cstr_spec();
    s.parameters.push(("x1".into(), 1.0));
    assert!(ExpressionModel::new(&s).unwrap_err().contains("used twice"));
    // A model whose relative degree is undefined (no input reaches the output).
    let mut s = cstr_spec();
    s.g = vec![vec!["0".into(), "0".into()]];
    let m = Builtin::from_spec("expression", Some(&s)).unwrap();
    let region = quell_control::nonlinear::lie::Region {
        lower: vec![0.3, 0.0],
        upper: vec![0.9, 2.0],
        point: vec![0.6, 0.5],
    };
    let e = quell_control::nonlinear::lie::relative_degrees(&m, &region)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("output y") && e.contains("no input appears"),
        "{e}"
    );
}

#[test]
fn an_output_that_is_a_bare_state_is_recognised_and_no_other() {
    let bare = ExpressionModel::new(&cstr_spec()).unwrap();
    assert_eq!(bare.output_state(0), Some((1, 1.0)));
    assert_eq!(bare.output_state(1), None);
    for h in ["2*x2", "x2 + 0", "Da", "x1*x2"] {
        let mut spec = cstr_spec();
        spec.h = vec![h.to_string()];
        let m = ExpressionModel::new(&spec).unwrap();
        assert_eq!(m.output_state(0), None, "h = {h}");
        // Differentiation still gives the derivative the expression has.
        let x = [0.4, 0.7];
        let lf: f64 = lie_f(&m, &x, 0, 1);
        assert!(lf.is_finite(), "h = {h}: L_f h = {lf}");
    }
}
