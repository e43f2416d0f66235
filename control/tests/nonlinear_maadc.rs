//! Nonlinear IMC and MAADC on the CSTR: the model-matched IMC loop is the filter
//! (analytic first-order response, first-order convergence in h); the MAADC estimates and
//! rejects a constant input disturbance.

mod common;

use common::Differentiated;
use quell_control::nonlinear::builtin::Builtin;
use quell_control::nonlinear::integrate::{integrate, Tolerance};
use quell_control::nonlinear::maadc::{NonlinearMaadc, NonlinearMaadcDesign};
use quell_control::nonlinear::ControlAffine;

/// The §9.4 design: relative degree 1, λ = 0.7, τ = 0.02, no limits.
fn design(dob: bool) -> NonlinearMaadcDesign {
    NonlinearMaadcDesign {
        relative_degree: 1,
        lambda: 0.7,
        tau: 0.02,
        dob,
        limits: None,
        anti_windup: true,
    }
}

fn run(dob: bool, d: f64, setpoint: f64, h: f64, stop: f64) -> Vec<(f64, f64, f64)> {
    let model = Builtin::named("cstr").unwrap();
    let x0 = model.initial_state();
    let design = design(dob);
    let mut c = NonlinearMaadc::new(model.clone(), design, &x0, Tolerance::default()).unwrap();
    let mut x = x0.clone();
    let (mut s, mut out) = (0.0, Vec::new());
    for k in 0..(stop / h).round() as usize {
        let t = k as f64 * h;
        let y = model.h(&x)[0];
        let o = c.outputs(setpoint, y);
        out.push((t, y, o.d_hat));
        c.step(h, setpoint, y).unwrap();
        let v = [o.u + d];
        s = integrate(
            |x| model.derivative(x, &v),
            &mut x,
            h,
            s,
            &Tolerance::default(),
        )
        .unwrap();
    }
    out
}

#[test]
fn model_matched_nonlinear_imc_is_the_filter() {
    // y(t) = r + (y0 − r) e^{-t/λ} for a setpoint step (the IMC filter 1/(0.7 s + 1)).
    let error = |h: f64| {
        let trace = run(false, 0.0, 0.6, h, 6.0);
        let y0 = trace[0].1;
        trace
            .iter()
            .map(|(t, y, _)| (y - (0.6 + (y0 - 0.6) * (-t / 0.7).exp())).abs())
            .fold(0.0f64, f64::max)
    };
    let (a, b) = (error(0.01), error(0.005));
    println!("max |y − analytic| = {a:e} (h = 0.01), {b:e} (h = 0.005)");
    assert!(a < 2e-3 && (a / b - 2.0).abs() < 0.2, "{a:e} {b:e}");
}

#[test]
fn maadc_rejects_a_constant_input_disturbance_and_estimates_it() {
    let trace = run(true, 0.3, 0.5, 0.001, 30.0);
    let (_, y, d_hat) = *trace.last().unwrap();
    assert!(
        (y - 0.5).abs() < 1e-8 && (d_hat - 0.3).abs() < 1e-8,
        "y = {y}, D̂ = {d_hat}"
    );
    // The IMC alone also removes a constant disturbance, but later: compare the IAE.
    let iae = |dob: bool| {
        let t = run(dob, 0.3, 0.4717012701222899, 0.001, 20.0);
        t.iter()
            .map(|(_, y, _)| (y - 0.4717012701222899).abs() * 0.001)
            .sum::<f64>()
    };
    let (with, without) = (iae(true), iae(false));
    println!("IAE with DOB {with}, IMC alone {without}");
    assert!(with < 0.1 * without, "{with} vs {without}");
}

#[test]
fn a_plant_at_rest_starts_with_no_estimate_and_its_steady_input() {
    // The CSTR at rest under u_ss: the MAADC with that setpoint must start with D̂(0) = 0
    // and u(0) = u_ss, and stay there (the settling of the DOB filters once made
    // D̂(0) = −51·(u_c − v̂)).
    let model = Builtin::named("cstr").unwrap();
    let u_ss = 0.35;
    let mut x = model.initial_state();
    integrate(
        |x| model.derivative(x, &[u_ss]),
        &mut x,
        200.0,
        0.0,
        &Tolerance::default(),
    )
    .unwrap();
    let rate: f64 = model.derivative(&x, &[u_ss]).iter().map(|v| v.abs()).sum();
    assert!(rate < 1e-10, "not at rest: |ẋ| = {rate:e}");
    let y_ss = model.h(&x)[0];
    let design = design(true);
    let mut c = NonlinearMaadc::new(model.clone(), design, &x, Tolerance::default()).unwrap();
    let first = c.outputs(y_ss, y_ss);
    assert!(
        (first.u - u_ss).abs() < 1e-9 && first.d_hat.abs() < 1e-9,
        "u(0) = {}, D̂(0) = {}",
        first.u,
        first.d_hat
    );
    // A setpoint step at t = 0: still no estimate, and u(0) is the IMC's own u_c(0).
    let step = c.clone().outputs(y_ss + 0.05, y_ss);
    assert!(
        step.d_hat.abs() < 1e-9 && (step.u - step.u_c).abs() < 1e-9 && step.u_c > u_ss,
        "{step:?}"
    );
    let (h, mut s) = (0.01, 0.0);
    for _ in 0..500 {
        let y = model.h(&x)[0];
        let o = c.outputs(y_ss, y);
        assert!((o.u - u_ss).abs() < 1e-8 && o.d_hat.abs() < 1e-8, "{o:?}");
        c.step(h, y_ss, y).unwrap();
        s = integrate(
            |x| model.derivative(x, &[o.u]),
            &mut x,
            h,
            s,
            &Tolerance::default(),
        )
        .unwrap();
    }
}

#[test]
fn a_state_output_takes_the_inverse_without_differentiating_and_keeps_every_bit() {
    // The CSTR's output is x2: the relative-degree-1 inverse reads f₂ and g₂ directly. The
    // same controller on a model that hides this (dual-number Lie derivatives) must give
    // the same bits, with a setpoint step and an input disturbance moving both model copies.
    let model = Builtin::named("cstr").unwrap();
    assert_eq!(model.output_state(0), Some((1, 1.0)));
    let x0 = model.initial_state();
    let design = design(true);
    let tol = Tolerance::default();
    let mut direct = NonlinearMaadc::new(model.clone(), design, &x0, tol).unwrap();
    let mut differentiated =
        NonlinearMaadc::new(Differentiated(model.clone()), design, &x0, tol).unwrap();
    let (h, mut s, mut x) = (0.01, 0.0, x0.clone());
    for k in 0..300 {
        let y = model.h(&x)[0];
        let r = if k < 50 { y } else { y + 0.05 };
        let (a, b) = (direct.outputs(r, y), differentiated.outputs(r, y));
        for (what, p, q) in [
            ("u", a.u, b.u),
            ("D̂", a.d_hat, b.d_hat),
            ("u_c", a.u_c, b.u_c),
        ] {
            assert_eq!(p.to_bits(), q.to_bits(), "{what} at step {k}: {p} vs {q}");
        }
        direct.step(h, r, y).unwrap();
        differentiated.step(h, r, y).unwrap();
        let v = [a.u + if k >= 150 { 0.2 } else { 0.0 }];
        s = integrate(|x| model.derivative(x, &v), &mut x, h, s, &tol).unwrap();
    }
    assert!(
        direct.outputs(0.0, model.h(&x)[0]).d_hat.abs() > 0.1,
        "the estimate moved"
    );
}

#[test]
fn outputs_read_after_a_step_reuse_its_final_stage_and_equal_a_fresh_evaluation() {
    // The last stage of a step is at the state the step ends in: with the inputs held (or at
    // the ends of their ramps) the outputs are that evaluation. A copy restored from the
    // saved state has nothing kept and evaluates afresh; both must agree bit for bit, with
    // held and ramped inputs and a moving disturbance estimate.
    use quell_control::persist::{Persist, Reader};
    let model = Builtin::named("cstr").unwrap();
    let x0 = model.initial_state();
    let tol = Tolerance::default();
    let mut c = NonlinearMaadc::new(model.clone(), design(true), &x0, tol).unwrap();
    let (h, mut s, mut x) = (0.01, 0.0, x0.clone());
    let mut y = model.h(&x)[0];
    let r = y + 0.05;
    let _ = c.outputs(r, y);
    for k in 0..200 {
        let ramp = k % 2 == 1;
        let (dr, dy) = if ramp { (0.3, -0.2) } else { (0.0, 0.0) };
        c.advance(h, r, y, dr, dy, tol.max_steps).unwrap();
        let (r_end, y_end) = (r + dr * h, y + dy * h);
        let reused = c.outputs(r_end, y_end);
        let mut saved = Vec::new();
        c.save(&mut saved);
        let mut fresh = NonlinearMaadc::new(model.clone(), design(true), &x0, tol).unwrap();
        fresh.load(&mut Reader::new(&saved)).unwrap();
        let want = fresh.outputs(r_end, y_end);
        for (what, p, q) in [
            ("u", reused.u, want.u),
            ("D̂", reused.d_hat, want.d_hat),
            ("u_c", reused.u_c, want.u_c),
            ("ŷ", reused.y_model, want.y_model),
        ] {
            assert_eq!(
                p.to_bits(),
                q.to_bits(),
                "{what} after step {k}: {p} vs {q}"
            );
        }
        let v = [reused.u + if k >= 100 { 0.2 } else { 0.0 }];
        s = integrate(|x| model.derivative(x, &v), &mut x, h, s, &tol).unwrap();
        y = model.h(&x)[0];
    }
}
