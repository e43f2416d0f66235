//! The nonlinear IMC / MAADC sampled, in manual, across DOB switches and at a steady start:
//! the sampled controller on a linear model against difference equations written here by
//! hand; the bumpless re-initialization for relative degrees 1 and 2; a CSTR loop with a
//! mismatched model started at its operating point stays there.

use quell_control::nonlinear::builtin::Builtin;
use quell_control::nonlinear::expression::ExpressionSpec;
use quell_control::nonlinear::integrate::{integrate, Tolerance};
use quell_control::nonlinear::maadc::{Drive, NonlinearMaadc, NonlinearMaadcDesign};
use quell_control::nonlinear::ControlAffine;

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

/// dz/dt = a z + b u, y = z.
fn first_order(a: f64, b: f64) -> Builtin {
    let spec = ExpressionSpec {
        states: strings(&["z"]),
        inputs: strings(&["u"]),
        outputs: strings(&["y"]),
        parameters: vec![("a".into(), a), ("b".into(), b)],
        f: strings(&["a*z"]),
        g: vec![strings(&["b"])],
        h: strings(&["z"]),
        initial: vec![0.4],
    };
    Builtin::from_spec("expression", Some(&spec)).unwrap()
}

fn design(relative_degree: usize, dob: bool) -> NonlinearMaadcDesign {
    NonlinearMaadcDesign {
        relative_degree,
        lambda: 0.7,
        tau: 0.2,
        dob,
        limits: None,
        anti_windup: true,
    }
}

fn tight() -> Tolerance {
    Tolerance {
        rtol: 1e-12,
        atol: 1e-14,
        ..Tolerance::default()
    }
}

#[test]
fn the_sampled_maadc_on_a_linear_model_is_its_difference_equation() {
    // Over a period T with r_k, y_k and the outputs held, the controller's ODE solves in closed
    // form: the model z_c under u_c,k, the IMC filter w driven by r − y + z_c(t), the
    // observer's y filter q, its state z_o (dz_o/dt = (y_k − q)/τ) and the u filter p.
    let (a, b, lambda, tau, period) = (-0.5, 2.0, 0.7, 0.2, 0.3);
    for dob in [false, true] {
        let model = first_order(a, b);
        let mut c = NonlinearMaadc::new(model, design(1, dob), &[0.4], tight()).unwrap();
        let (ea, el, et) = (
            (a * period).exp(),
            (-period / lambda).exp(),
            (-period / tau).exp(),
        );
        let signal = |k: usize| (0.3 * k as f64).sin();
        let y0 = 0.4;
        let (mut z, mut w) = (0.4, 0.4);
        let (mut q, mut zo, mut p) = (y0, y0, -a * y0 / b);
        let mut worst = 0.0f64;
        for k in 0..100 {
            let r = 0.5 + 0.2 * signal(k);
            let y = if k == 0 {
                y0
            } else {
                0.4 + 0.1 * signal(3 * k + 1)
            };
            let e = r - y + z;
            let u_c = ((e - w) / lambda - a * z) / b;
            let d_hat = if dob {
                ((y - q) / tau - a * zo) / b - p
            } else {
                0.0
            };
            let u = u_c - d_hat;
            let out = c.outputs(r, y);
            for (got, want) in [(out.u, u), (out.u_c, u_c), (out.d_hat, d_hat)] {
                worst = worst.max((got - want).abs() / (1.0 + want.abs()));
            }
            c.advance_with(
                period,
                r,
                y,
                0.0,
                0.0,
                Drive::Held {
                    u: out.u,
                    u_c: out.u_c,
                    d_hat: out.d_hat,
                    tracking: false,
                },
                100_000,
            )
            .unwrap();
            let z_ss = -b * u_c / a;
            let (c0, c1) = (r - y + z_ss, z - z_ss);
            w = w * el + c0 * (1.0 - el) + c1 * (ea - el) / (lambda * a + 1.0);
            z = z_ss + (z - z_ss) * ea;
            if dob {
                zo += (y - q) * (1.0 - et);
                q = y + (q - y) * et;
                p = u + (p - u) * et;
            }
        }
        println!("dob {dob}: largest relative difference {worst:e}");
        assert!(worst < 1e-10, "dob {dob}: {worst:e}");
    }
}

/// dz1/dt = z2, dz2/dt = −z1 − z2 + u, y = z1: relative degree 2.
fn second_order() -> Builtin {
    let spec = ExpressionSpec {
        states: strings(&["z1", "z2"]),
        inputs: strings(&["u"]),
        outputs: strings(&["y"]),
        parameters: vec![],
        f: strings(&["z2", "-z1 - z2"]),
        g: vec![strings(&["0", "1"])],
        h: strings(&["z1"]),
        initial: vec![0.0, 0.0],
    };
    Builtin::from_spec("expression", Some(&spec)).unwrap()
}

#[test]
fn rebase_continues_the_plant_input_in_manual_and_across_dob_switches() {
    let cstr = Builtin::named("cstr").unwrap();
    let cases = [
        (cstr.clone(), 1, cstr.initial_state(), 0.5, 0.47),
        (second_order(), 2, vec![0.0, 0.0], 1.0, 0.2),
    ];
    for (model, r, x0, setpoint, y) in cases {
        let mut c = NonlinearMaadc::new(model, design(r, true), &x0, tight()).unwrap();
        for _ in 0..50 {
            c.step(0.01, setpoint, y).unwrap();
        }
        // Manual: the model and the DOB track u_manual; the switch back continues it.
        let u_manual = c.outputs(setpoint, y).u + 0.3;
        for _ in 0..50 {
            let drive = Drive::Applied {
                u: u_manual,
                du: 0.0,
            };
            c.advance_with(0.01, setpoint, y, 0.0, 0.0, drive, 100_000)
                .unwrap();
        }
        let automatic = c.outputs(setpoint, y).u;
        assert!(
            (automatic - u_manual).abs() > 1e-3,
            "r = {r}: no real switch"
        );
        assert!(c.rebase(setpoint, y, u_manual));
        let after = c.outputs(setpoint, y).u;
        assert!(
            (after - u_manual).abs() <= 1e-12 * (1.0 + u_manual.abs()),
            "r = {r}: {after} vs {u_manual}"
        );
        for _ in 0..30 {
            c.step(0.01, setpoint, y).unwrap();
        }
        // The DOB off (its estimate leaves u) and on again (it starts at rest).
        for on in [false, true] {
            let before = c.outputs(setpoint, y);
            c.set_dob(on);
            assert!(c.rebase(setpoint, y, before.u));
            let after = c.outputs(setpoint, y);
            assert!(
                (after.u - before.u).abs() <= 1e-12 * (1.0 + before.u.abs()),
                "r = {r}, DOB {on}: {} vs {}",
                after.u,
                before.u
            );
            if on {
                assert!(
                    after.d_hat.abs() < 1e-12,
                    "the DOB starts at rest: {}",
                    after.d_hat
                );
            } else {
                assert!(
                    before.d_hat.abs() > 1e-6 && after.d_hat == 0.0,
                    "{before:?} {after:?}"
                );
            }
            for _ in 0..30 {
                c.step(0.01, setpoint, y).unwrap();
            }
        }
    }
}

#[test]
fn a_mismatched_cstr_loop_started_at_its_operating_point_stays_there() {
    // The plant's heat-transfer coefficient is 10 % off; at rest under u_ss it sits where the
    // nominal model would not, so the settled controller must hold exactly that point.
    let nominal = Builtin::named("cstr").unwrap();
    let mut values: Vec<f64> = nominal.parameters().iter().map(|p| p.1).collect();
    let beta = nominal
        .parameters()
        .iter()
        .position(|p| p.0 == "beta")
        .unwrap();
    values[beta] *= 1.1;
    let plant = nominal.with_parameters(&values).unwrap();
    let u_ss = 0.35;
    let mut x = nominal.initial_state();
    integrate(
        |x| plant.derivative(x, &[u_ss]),
        &mut x,
        300.0,
        0.0,
        &tight(),
    )
    .unwrap();
    let y_ss = plant.h(&x)[0];
    for (dob, settled) in [(true, true), (false, true), (true, false)] {
        let mut c = NonlinearMaadc::new(
            nominal.clone(),
            design(1, dob),
            &nominal.initial_state(),
            tight(),
        )
        .unwrap();
        if settled {
            assert!(c.settle(u_ss, y_ss));
        }
        let (mut xp, mut s, mut worst) = (x.clone(), 0.0, 0.0f64);
        for _ in 0..500 {
            let y = plant.h(&xp)[0];
            let o = c.outputs(y_ss, y);
            worst = worst.max((o.u - u_ss).abs()).max((y - y_ss).abs());
            c.step(0.01, y_ss, y).unwrap();
            s = integrate(|x| plant.derivative(x, &[o.u]), &mut xp, 0.01, s, &tight()).unwrap();
        }
        println!("dob {dob}, settled {settled}: largest move {worst:e}");
        if settled {
            assert!(worst < 1e-9, "dob {dob}: {worst:e}");
        } else {
            // Started from the spec's state instead, the same loop moves.
            assert!(worst > 1e-4, "{worst:e}");
        }
    }
}
