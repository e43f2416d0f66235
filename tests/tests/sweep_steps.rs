//! Frequency sweeps choose each frequency's communication step from its measured step error:
//! the value reported is the run at the chosen step h, its step error estimated from a run at
//! 2h (half the cost of one at h/2) when the loop runs there and 2h resolves the sine, from a
//! run at h/2 otherwise, and a step whose error exceeds 0.1 % is halved.

use quell_tests::{fmu_dir, root};
use quell_validate::accuracy::{order, step_error, step_error_from_coarser, TARGET};
use quell_validate::scenario::Scenario;

#[test]
fn a_sweep_point_halves_its_step_until_its_step_error_is_within_the_target() {
    // §9.4's MAADC sweep at ω = 20 rad/s on a 10 s horizon from a scenario step of 8 ms. The
    // first try, 16 ms, is one the loop cannot run at (the plant state leaves the model's
    // domain), so 8 ms is checked against 4 ms, not 16 ms again; its step error exceeds
    // 0.1 %; at 4 ms, checked against the 8 ms run, it is within.
    let mut s = Scenario::load(&root().join("validate/scenarios/cstr_9_4.toml")).unwrap();
    (s.step, s.stop) = (0.008, 10.0);
    let fmus = s.import(&fmu_dir()).unwrap();
    let w = s.sweeps[0].clone();
    let (name, omega) = (w.cases[0].clone(), 20.0);
    assert_eq!(s.sweep_step(&w, omega), 0.016);
    let case = s.sweep_case(&w, &name, omega);
    let at = |h: f64| s.sweep_value_at(&w, &case, &fmus, h);
    assert!(at(0.016).is_err(), "the loop runs at 16 ms");
    let p = order(s.coupling);
    let coarse = step_error(at(0.008).unwrap(), at(0.004).unwrap(), p);
    assert!(
        coarse > TARGET * at(0.008).unwrap().abs(),
        "the step error at 8 ms, {coarse}, is within the target"
    );

    let point = s.sweep_point(&w, &name, omega, &fmus, true).unwrap();
    assert_eq!(point.step, 0.004);
    assert_eq!(point.value.to_bits(), at(0.004).unwrap().to_bits());
    let expected = step_error_from_coarser(at(0.008).unwrap(), at(0.004).unwrap(), p);
    assert_eq!(point.step_error.to_bits(), expected.to_bits());
    assert!(point.within_target(), "{point:?}");

    // Without the accuracy runs: the first step the loop runs at, no step error.
    let quick = s.sweep_point(&w, &name, omega, &fmus, false).unwrap();
    assert_eq!(quick.step, 0.008);
    assert_eq!(quick.value.to_bits(), at(0.008).unwrap().to_bits());
    assert!(quick.step_error.is_nan());
}

#[test]
fn every_sweep_step_resolves_its_sine_and_meets_the_target_in_the_four_tank_sweeps() {
    // Figs. 5.5.3-5.5.4 on a 300 s horizon at three of the thesis's frequencies: the steps
    // are coarser at low frequencies than at high ones, and each is under π/2 per radian.
    let mut s = Scenario::load(&root().join("validate/scenarios/four_tank_5_5_1.toml")).unwrap();
    s.stop = 300.0;
    let fmus = s.import(&fmu_dir()).unwrap();
    for mut sweep in s.sweeps.clone() {
        sweep.omegas = vec![0.1, 10.0, 100.0];
        let r = s.run_sweep(&sweep, &fmus).unwrap();
        for (name, _, points) in &r.series {
            for p in points {
                assert!(
                    p.omega * p.step < 0.5 * std::f64::consts::PI,
                    "{name}: {p:?}"
                );
                assert!(
                    p.within_target() && p.step_error.is_finite(),
                    "{name}: {p:?}"
                );
            }
            assert!(points[0].step > points[1].step && points[1].step > points[2].step);
        }
    }
}

#[test]
fn a_sweep_point_takes_its_step_error_from_the_run_at_twice_its_step() {
    // Fig. 5.5.3 at ω = 100 rad/s on a 300 s horizon: the step is 1/64 s (ω·h < π/2), and
    // 1/32 s still resolves the sine (ω·2h < π), so the check run is at 1/32 s.
    let mut s = Scenario::load(&root().join("validate/scenarios/four_tank_5_5_1.toml")).unwrap();
    s.stop = 300.0;
    let fmus = s.import(&fmu_dir()).unwrap();
    let w = s.sweeps[0].clone();
    let (name, omega) = (w.cases[0].clone(), 100.0);
    let case = s.sweep_case(&w, &name, omega);
    let at = |h: f64| s.sweep_value_at(&w, &case, &fmus, h).unwrap();
    let point = s.sweep_point(&w, &name, omega, &fmus, true).unwrap();
    assert_eq!(point.step, 1.0 / 64.0);
    assert_eq!(point.value.to_bits(), at(1.0 / 64.0).to_bits());
    let p = order(s.coupling);
    let expected = step_error_from_coarser(at(1.0 / 32.0), at(1.0 / 64.0), p);
    assert_eq!(point.step_error.to_bits(), expected.to_bits());
    // The estimate from the finer pair agrees with it to within a factor of two (both
    // estimate the same error; the difference is the pair's distance from the limit).
    let finer = step_error(at(1.0 / 64.0), at(1.0 / 128.0), p);
    assert!(
        expected < 2.0 * finer && finer < 2.0 * expected,
        "from 2h: {expected}, from h/2: {finer}"
    );
    assert!(point.within_target(), "{point:?}");
}
