//! The state-measuring nonlinear DOB (§7.3) on the CSTR and Test Problem C: exact for a
//! constant disturbance at rest, and D̂ = Q·d through the filter (to the held-signal error,
//! first order in h) when L_g h is constant.

use quell_control::nonlinear::builtin::Builtin;
use quell_control::nonlinear::dob::StateDob;
use quell_control::nonlinear::integrate::{integrate, Tolerance};
use quell_control::nonlinear::ControlAffine;

/// Runs plant + DOB with u = 0 and input disturbance d(t); returns (t, d̂, Q·d) samples.
fn run(
    model: Builtin,
    d: impl Fn(f64) -> f64,
    h: f64,
    stop: f64,
    tau: f64,
) -> Vec<(f64, f64, f64)> {
    let mut x = model.initial_state();
    let mut dob = StateDob::new(model, vec![1], tau).unwrap();
    dob.initialize(&model.h(&x), &x, &[0.0]);
    let tol = Tolerance::default();
    let (mut s, mut qd) = (0.0, 0.0);
    let mut out = Vec::new();
    for k in 0..(stop / h).round() as usize {
        let t = k as f64 * h;
        let y = model.h(&x);
        let est = dob.estimate(t, &y, &x, &[0.0]).unwrap()[0];
        out.push((t, est, qd));
        dob.step(t, h, &y, &x, &[0.0]);
        let v = [d(t)];
        s = integrate(|x| model.derivative(x, &v), &mut x, h, s, &tol).unwrap();
        // Q·d for d held over the step, exactly.
        qd = v[0] + (qd - v[0]) * (-h / tau).exp();
    }
    out
}

#[test]
fn constant_disturbances_are_estimated_to_1e_8_at_rest() {
    // (The fermenter is left out: open loop, a feed step washes it out, S → S_F, where
    // L_g h = (S_F − S)/V vanishes and no input-inverting observer can work.)
    for (name, d) in [("cstr", 0.3), ("test-problem-c", -0.5)] {
        let model = Builtin::named(name).unwrap();
        let trace = run(model, |_| d, 1e-3, 40.0, 0.02);
        let (_, est, _) = *trace.last().unwrap();
        assert!((est - d).abs() <= 1e-8, "{name}: D̂ = {est}, d = {d}");
    }
}

#[test]
fn with_a_constant_input_gain_the_estimate_is_the_filtered_disturbance() {
    // CSTR (L_g h = β): D̂ − Q·d is only the held-output error, first order in h.
    let d = |t: f64| if (0.5..1.5).contains(&t) { 1.0 } else { 0.0 } + if t >= 2.0 { (6.0 * t).sin() } else { 0.0 };
    let worst = |h: f64| {
        run(Builtin::named("cstr").unwrap(), d, h, 4.0, 0.02)
            .iter()
            .map(|(_, e, q)| (e - q).abs())
            .fold(0.0f64, f64::max)
    };
    let (a, b) = (worst(1e-3), worst(5e-4));
    println!("max |D̂ − Q d|: {a:e} at h = 1 ms, {b:e} at 0.5 ms");
    assert!(a < 0.05 && (a / b - 2.0).abs() < 0.3, "{a:e} {b:e}");
}
