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
    let mut dob = StateDob::new(model.clone(), vec![1], tau).unwrap();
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

fn run_observer(
    model: Builtin,
    z0: &[f64],
    d: impl Fn(f64) -> f64,
    h: f64,
    stop: f64,
) -> Vec<(f64, f64, f64)> {
    use quell_control::nonlinear::dob::ObserverDob;
    let mut x = model.initial_state();
    let mut dob = ObserverDob::new(model.clone(), 1, 0.02, z0, Tolerance::default()).unwrap();
    let (mut s, mut out) = (0.0, Vec::new());
    for k in 0..(stop / h).round() as usize {
        let t = k as f64 * h;
        let y = model.h(&x)[0];
        out.push((t, dob.estimate(y, 0.0), d(t)));
        dob.step(h, y, 0.0).unwrap();
        let v = [d(t)];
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
fn the_observer_dob_estimates_constant_disturbances_from_matched_states() {
    // Test Problem C's zero dynamics are only marginally stable (η' = y + y³: eigenvalue 0),
    // so its unmeasured state keeps the O(h) error it picks up while y moves: the estimate
    // settles 5e-6 off. The CSTR's zero dynamics are stable and it converges to rounding.
    for (name, d, tolerance) in [("cstr", 0.3, 1e-8), ("test-problem-c", -0.5, 1e-4)] {
        let model = Builtin::named(name).unwrap();
        let z0 = model.initial_state();
        let trace = run_observer(model, &z0, |_| d, 1e-3, 40.0);
        let (_, est, _) = *trace.last().unwrap();
        assert!((est - d).abs() <= tolerance, "{name}: D̂ = {est}, d = {d}");
    }
}

#[test]
fn an_observer_initial_mismatch_decays_with_the_zero_dynamics() {
    // Fermenter (§8.3.2): the observer starts at z = (0.5, 0) while the plant is at the
    // operating point (0, 0); no disturbance. The output part matches, the biomass mismatch
    // decays with the stable zero dynamics, and so does the estimation error.
    let model = Builtin::named("fermenter").unwrap();
    let trace = run_observer(model, &[0.5, 0.0], |_| 0.0, 1e-3, 30.0);
    let early = trace[100].1.abs();
    let late = trace.last().unwrap().1.abs();
    println!("|D̂| at 0.1 h: {early:e}, at 30 h: {late:e}");
    assert!(
        early > 1e-3 && late < 1e-6 * early.max(1.0),
        "{early} {late}"
    );
}

#[test]
fn chen_observer_gain_solves_the_lyapunov_equation_and_tracks_its_tuned_frequency() {
    use nalgebra::Matrix2;
    use quell_control::nonlinear::chen::{lyapunov_gain, ChenObserver};
    let p = [[0.1, -0.12], [-0.12, 0.2]];
    let (bk, q) = lyapunov_gain(p, 2.4).unwrap();
    let m = Matrix2::new(-bk[0], 2.4, -2.4 - bk[1], 0.0);
    let pm = Matrix2::new(p[0][0], p[0][1], p[1][0], p[1][1]);
    let s = m.transpose() * pm + pm * m;
    assert!((s + Matrix2::identity() * q).norm() < 1e-12, "{s}");
    assert!(
        (bk[0] - 15.428571428571).abs() < 1e-9 && (bk[1] - 8.057142857142).abs() < 1e-9,
        "{bk:?}"
    );
    for e in m.complex_eigenvalues().iter() {
        assert!(e.re < -1.0, "{e}");
    }
    // On the CSTR with d = 0.5 sin(2.4 t) from rest, the estimate converges to d itself.
    let model = Builtin::named("cstr").unwrap();
    let mut x = model.initial_state();
    let mut chen = ChenObserver::new(model.clone(), 2.4, p, &x).unwrap();
    let (h, mut s, mut late) = (1e-3, 0.0, 0.0f64);
    for k in 0..20_000 {
        let t = k as f64 * h;
        let d = 0.5 * (2.4 * t).sin();
        if t > 15.0 {
            late = late.max((chen.estimate(&x) - d).abs());
        }
        chen.step(h, &x, 0.0);
        s = integrate(
            |x| model.derivative(x, &[d]),
            &mut x,
            h,
            s,
            &Tolerance::default(),
        )
        .unwrap();
    }
    assert!(late < 5e-3, "late error {late}");
}
