//! Nonlinear IMC and MAADC on the CSTR: the model-matched IMC loop is the filter
//! (analytic first-order response, first-order convergence in h); the MAADC estimates and
//! rejects a constant input disturbance.

use quell_control::nonlinear::builtin::Builtin;
use quell_control::nonlinear::integrate::{integrate, Tolerance};
use quell_control::nonlinear::maadc::{NonlinearMaadc, NonlinearMaadcDesign};
use quell_control::nonlinear::ControlAffine;

fn run(dob: bool, d: f64, setpoint: f64, h: f64, stop: f64) -> Vec<(f64, f64, f64)> {
    let model = Builtin::named("cstr").unwrap();
    let x0 = model.initial_state();
    let design = NonlinearMaadcDesign {
        relative_degree: 1,
        lambda: 0.7,
        tau: 0.02,
        dob,
        limits: None,
        anti_windup: true,
    };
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
    let design = NonlinearMaadcDesign {
        relative_degree: 1,
        lambda: 0.7,
        tau: 0.02,
        dob: true,
        limits: None,
        anti_windup: true,
    };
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
