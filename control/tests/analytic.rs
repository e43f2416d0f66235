//! The control blocks against analytic responses.

use quell_control::aadc::{FopdtMaadc, FopdtMaadcDesign};
use quell_control::held::HeldSystem;
use quell_control::history::DelayLine;
use quell_control::network::NetworkBuilder;
use quell_control::tf::FirstOrder;

/// A held FOPDT K e^{-θs}/(T s + 1) as a network plus history.
fn fopdt(k: f64, t: f64, theta: f64) -> HeldSystem {
    let mut net = NetworkBuilder::new(1);
    let input = net.input(0);
    let y = net.block(&FirstOrder::lag(k, t).realize(), input);
    HeldSystem::new(
        net.build(&[y]),
        0,
        DelayLine::new(theta, vec![0.0]).unwrap(),
    )
}

#[test]
fn step_response_of_a_first_order_lag_is_exact_at_every_step_size() {
    let (k, t) = (12.6, 53.6);
    for h in [1e-3, 0.01, 0.37, 5.0] {
        let mut plant = fopdt(k, t, 0.0);
        let n = (60.0 / h) as usize;
        for i in 0..n {
            plant.step(i as f64 * h, h, &[], &[1.0]);
        }
        let time = n as f64 * h;
        let want = k * (1.0 - (-time / t).exp());
        let got = plant.outputs(time, &[])[0];
        assert!((got - want).abs() <= 1e-12 * k, "h = {h}: {got} vs {want}");
    }
}

#[test]
fn dead_time_is_exact_when_it_is_not_a_multiple_of_the_step() {
    // θ = 2.05 s with h = 0.3 s: the delayed step switches inside a step (at 2.05 s).
    let (k, t, theta, h) = (2.0, 4.0, 2.05, 0.3);
    let mut plant = fopdt(k, t, theta);
    for i in 0..40 {
        let ti = i as f64 * h;
        let y = plant.outputs(ti, &[])[0];
        let want = if ti <= theta {
            0.0
        } else {
            k * (1.0 - (-(ti - theta) / t).exp())
        };
        assert!((y - want).abs() <= 1e-12, "t = {ti}: {y} vs {want}");
        plant.step(ti, h, &[], &[1.0]);
    }
}

#[test]
fn dead_time_is_exact_for_variable_steps_and_pulses() {
    // A pulse of height 1 on [0.5, 1.7) delayed by 0.9 through a unit lag, steps of varying size.
    let (t, theta) = (1.5, 0.9);
    let mut plant = fopdt(1.0, t, theta);
    let steps = [0.5, 0.13, 0.41, 0.66, 0.07, 0.9, 0.33, 1.2, 0.25];
    let response = |time: f64| {
        let rise = |s: f64| {
            if time > s {
                1.0 - (-(time - s) / t).exp()
            } else {
                0.0
            }
        };
        rise(0.5 + theta) - rise(1.7 + theta)
    };
    let mut time = 0.0;
    let mut starts = vec![0.0];
    for h in steps {
        starts.push(starts.last().unwrap() + h);
    }
    for (i, h) in steps.iter().enumerate() {
        // The input is held over each step: 1 on the steps that start in [0.5, 1.7).
        let u = if (0.5..1.7).contains(&starts[i]) {
            1.0
        } else {
            0.0
        };
        plant.step(time, *h, &[], &[u]);
        time += h;
    }
    // Held pulse: on from t = 0.5 (step start) to the first step start ≥ 1.7 (= 1.7 here).
    assert!((starts[1] - 0.5).abs() < 1e-15 && (starts[4] - 1.7).abs() < 1e-12);
    let y = plant.outputs(time, &[])[0];
    assert!(
        (y - response(time)).abs() <= 1e-12,
        "t = {time}: {y} vs {}",
        response(time)
    );
}

/// Closed loop of the §4.3 controller with a held FOPDT plant at step h; returns y at `at`.
fn closed_loop(design: &FopdtMaadcDesign, h: f64, stop: f64, at: &[f64], d1: f64) -> Vec<f64> {
    let mut c = FopdtMaadc::new(design.clone()).unwrap();
    let mut plant = fopdt(design.gain, design.time_constant, design.delay);
    let n = (stop / h).round() as usize;
    let mut samples = Vec::new();
    let mut next = 0;
    for i in 0..=n {
        let t = i as f64 * h;
        let y = plant.outputs(t, &[])[0];
        while next < at.len() && (at[next] - t).abs() < h / 2.0 {
            samples.push(y);
            next += 1;
        }
        let u = c.outputs(t, 1.0, y).u;
        c.step(t, h, 1.0, y);
        plant.step(t, h, &[], &[u + d1]);
    }
    samples
}

#[test]
fn model_matched_imc_closed_loop_is_the_filter_times_the_dead_time() {
    // Nominal IMC: y = q e^{-θs} r, so a unit setpoint step gives 1 − e^{-(t−θ)/λ} after θ.
    // The sampled loop converges to it at first order in h; Richardson extrapolation of the
    // h and h/2 runs removes the first-order term.
    let mut design = FopdtMaadcDesign::conical_tank();
    design.dob = false;
    design.lambda = 0.5;
    let at = [2.3, 2.6, 3.5, 5.0];
    let analytic: Vec<f64> = at
        .iter()
        .map(|t| 1.0 - (-(t - design.delay) / design.lambda).exp())
        .collect();
    let coarse = closed_loop(&design, 2e-3, 5.0, &at, 0.0);
    let fine = closed_loop(&design, 1e-3, 5.0, &at, 0.0);
    for i in 0..at.len() {
        let (e_coarse, e_fine) = (coarse[i] - analytic[i], fine[i] - analytic[i]);
        let ratio = e_coarse / e_fine;
        assert!(
            (1.8..2.2).contains(&ratio),
            "t = {}: error ratio {ratio} ({e_coarse} / {e_fine}) is not first order",
            at[i]
        );
        let richardson = 2.0 * fine[i] - coarse[i];
        assert!(
            (richardson - analytic[i]).abs() < 1e-6,
            "t = {}: {richardson} vs {}",
            at[i],
            analytic[i]
        );
    }
}

#[test]
fn the_dob_estimate_converges_to_a_constant_input_disturbance() {
    // Nominal plant, constant d at the plant input: D̂ → d and y → r for both loop structures.
    // The input-disturbance response keeps the plant pole (1/(53.6 s + 1)), so the run is long.
    for feedback_from_model in [false, true] {
        let mut design = FopdtMaadcDesign::conical_tank();
        design.q_order = 6;
        design.feedback_from_model = feedback_from_model;
        let mut c = FopdtMaadc::new(design.clone()).unwrap();
        let mut plant = fopdt(design.gain, design.time_constant, design.delay);
        // The loop runs 20 ms filters: the step must stay well below them (0.05 s is unstable).
        let h = 0.01;
        let mut last = None;
        for i in 0..=150_000 {
            let t = i as f64 * h;
            let y = plant.outputs(t, &[])[0];
            let out = c.outputs(t, 0.4, y);
            last = Some((out.d_hat, y));
            c.step(t, h, 0.4, y);
            plant.step(t, h, &[], &[out.u + 0.3]);
        }
        let (d_hat, y) = last.unwrap();
        assert!((d_hat - 0.3).abs() < 1e-8, "D̂ = {d_hat}");
        assert!((y - 0.4).abs() < 1e-8, "y = {y}");
    }
}

#[test]
fn designs_reject_bad_parameters_by_name() {
    let mut d = FopdtMaadcDesign::conical_tank();
    d.q_order = 0;
    assert!(FopdtMaadc::new(d.clone())
        .unwrap_err()
        .to_string()
        .contains("q_order"));
    d.q_order = 1;
    d.gain = 0.0;
    assert!(FopdtMaadc::new(d.clone())
        .unwrap_err()
        .to_string()
        .contains("gain"));
    d.gain = 1.0;
    d.lambda = -1.0;
    assert!(FopdtMaadc::new(d.clone())
        .unwrap_err()
        .to_string()
        .contains("lambda"));
    d.lambda = 1.0;
    d.delay = f64::NAN;
    assert!(FopdtMaadc::new(d)
        .unwrap_err()
        .to_string()
        .contains("delay"));
}

/// A lag driven by one external input (no dead time).
fn external_lag(k: f64, t: f64) -> HeldSystem {
    let mut net = NetworkBuilder::new(1);
    let input = net.input(0);
    let y = net.block(&FirstOrder::lag(k, t).realize(), input);
    HeldSystem::with_lines(net.build(&[y]), 1, Vec::new())
}

#[test]
fn asking_for_output_rates_with_a_slope_leaves_a_held_step_held() {
    // A master may ask for output derivatives under one input slope and then step with the
    // input held: the held step must not take the slope from the rates' evaluation.
    let (k, t, h, u) = (2.0, 4.0, 0.5, 1.5);
    let mut asked = external_lag(k, t);
    let mut plain = external_lag(k, t);
    asked.outputs(0.0, &[u]);
    asked.output_rates(0.0, &[u], &[3.0]);
    asked.advance(0.0, h, &[u], &[]);
    plain.outputs(0.0, &[u]);
    plain.advance(0.0, h, &[u], &[]);
    let want = k * u * (1.0 - (-h / t).exp());
    assert_eq!(asked.outputs(h, &[u])[0], plain.outputs(h, &[u])[0]);
    assert!((plain.outputs(h, &[u])[0] - want).abs() <= 1e-12 * want);
}

#[test]
fn output_rates_asked_again_are_kept_and_follow_the_state_inputs_and_slopes() {
    // ẏ = (k·u − y)/T for the lag, at every asked instant, input and slope; a repeated
    // question is answered from the cache, and anything that moves the state refreshes it.
    let (k, t, h) = (2.0, 4.0, 0.5);
    let mut lag = external_lag(k, t);
    let rate = |lag: &mut HeldSystem, at: f64, u: f64, du: f64| {
        let y = lag.outputs(at, &[u])[0];
        let got = lag.output_rates(at, &[u], &[du])[0];
        let want = (k * u - y) / t;
        assert!((got - want).abs() <= 1e-14, "at {at}: {got} against {want}");
        got
    };
    let first = rate(&mut lag, 0.0, 1.0, 0.5);
    assert_eq!(rate(&mut lag, 0.0, 1.0, 0.5), first, "asked again");
    rate(&mut lag, 0.0, 1.5, 0.5);
    lag.advance(0.0, h, &[1.0], &[0.5]);
    let moved = rate(&mut lag, h, 1.0, 0.5);
    assert_ne!(moved, first, "the state moved over the step");
    lag.shift_state(0, &[1.0], 0.25);
    assert_ne!(rate(&mut lag, h, 1.0, 0.5), moved, "a shifted state");
}

#[test]
fn output_rates_after_the_outputs_of_the_same_instant_are_those_asked_alone() {
    // A master reads an output and then its derivative at each exchange: the rates then take
    // the dead-time line's values from the outputs' evaluation. They must be those computed
    // from scratch, bit for bit, with ramped inputs and the dead-time line ramping too.
    let mut design = FopdtMaadcDesign::conical_tank();
    design.delay = 0.3;
    let mut both = FopdtMaadc::new(design.clone()).unwrap();
    let mut alone = FopdtMaadc::new(design).unwrap();
    let h = 0.1;
    for i in 0..40 {
        let t = f64::from(i) * h;
        let (r, dr) = (1.0 + 0.2 * (0.7 * t).sin(), 0.14 * (0.7 * t).cos());
        let (y, dy) = (0.4 * (1.3 * t).sin(), 0.52 * (1.3 * t).cos());
        let c = both.controller();
        let out = c.outputs(t, r, y);
        let rates = c.rates(t, r, y, dr, dy);
        let held = c.rates(t, r, y, 0.0, 0.0);
        let c0 = alone.controller();
        let alone_rates = c0.rates(t, r, y, dr, dy);
        assert_eq!(rates.u.to_bits(), alone_rates.u.to_bits(), "u̇ at t = {t}");
        assert_eq!(
            rates.d_hat.to_bits(),
            alone_rates.d_hat.to_bits(),
            "d̂̇ at t = {t}"
        );
        assert_eq!(
            rates.u_c.to_bits(),
            alone_rates.u_c.to_bits(),
            "u̇_c at t = {t}"
        );
        assert_eq!(
            c0.outputs(t, r, y).u.to_bits(),
            out.u.to_bits(),
            "u at t = {t}"
        );
        let held_alone = c0.rates(t, r, y, 0.0, 0.0);
        assert_eq!(
            held.u.to_bits(),
            held_alone.u.to_bits(),
            "held u̇ at t = {t}"
        );
        for c in [both.controller(), alone.controller()] {
            let applied = c.unlimited(t, r, y, dr, dy, true);
            c.advance(t, h, r, y, dr, dy, applied);
        }
    }
}
