//! Sampled controller FMUs through the C ABI: at every sample instant the FMU's plant input
//! is the sampled controller's (checked against difference equations in
//! `control/tests/sampled.rs`), held in between, for communication steps that are a
//! fraction, a non-divisor and a multiple of the period; the closed loop converges to the
//! continuous one as the period goes to 0, at first order.

use quell_control::sampled::Discretization;
use quell_control::siso::{Applied, SisoMaadc, SisoMaadcDesign};
use quell_control::tf::TransferFunction;
use quell_tests::{fmu_dir, open, root, vr};
use quell_validate::scenario::Scenario;

const PERIOD: f64 = 0.5;

/// The FMU's default structure (the §4.3 AADC on Fig. 4.2.3: q_order 1, feedback from the
/// model) with the parameters set below.
fn design() -> SisoMaadcDesign {
    SisoMaadcDesign {
        model: TransferFunction::fopdt(2.0, 10.0, 1.0).unwrap(),
        lambda: 3.0,
        imc_order: None,
        dob: true,
        q_tau: 1.0,
        q_order: 1,
        feedback_from_model: true,
        invert_origin_zeros: false,
    }
}

fn measurement(t: f64) -> f64 {
    0.3 * (0.4 * t).sin() + 0.02 * t
}

/// Runs the FMU with communication step `h` for `n` steps (y set at each communication
/// point) and checks every output against the sampled controller run here.
fn check(h: f64, n: usize, method: Discretization) {
    let fmu = open("FopdtImcMdob.fmu");
    let inst = fmu.instantiate("sampled").unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    let reals = [
        ("K", 2.0),
        ("T", 10.0),
        ("theta", 1.0),
        ("lambda", 3.0),
        ("q_tau", 1.0),
        ("sample_period", PERIOD),
    ];
    for (name, value) in reals {
        inst.set_real(&[vr(&fmu, name)], &[value]).unwrap();
    }
    inst.set_boolean(&[vr(&fmu, "tustin")], &[method == Discretization::Tustin])
        .unwrap();
    inst.exit_initialization_mode().unwrap();
    let mut reference = SisoMaadc::new(design()).unwrap();
    reference.set_sampling(PERIOD, method).unwrap();
    let (mut held, mut next) = (f64::NAN, 0usize);
    let (r_vr, y_vr, u_vr) = (vr(&fmu, "r"), vr(&fmu, "y"), vr(&fmu, "u"));
    let mut t = 0.0;
    for _ in 0..n {
        let y = measurement(t);
        inst.set_real(&[r_vr, y_vr], &[1.0, y]).unwrap();
        // The reference takes every instant in [t, t + h) with the inputs set at t.
        while (next as f64) * PERIOD < t + h - 1e-9 * PERIOD {
            let at = next as f64 * PERIOD;
            let out = reference.sample_outputs(at, 1.0, y);
            let applied = Applied {
                model_input: (out.u_c, 0.0),
                plant_input: (out.u, 0.0),
            };
            reference.sample_advance(at, PERIOD, 1.0, y, applied);
            if (at - t).abs() <= 1e-9 * PERIOD {
                let u = inst.get_real(&[u_vr]).unwrap()[0];
                assert!(
                    (u - out.u).abs() <= 1e-12 * (1.0 + out.u.abs()),
                    "h = {h}: at the sample t = {at}: {u} vs {}",
                    out.u
                );
            }
            held = out.u;
            next += 1;
        }
        inst.do_step(t, h).unwrap();
        t += h;
        let u = inst.get_real(&[u_vr]).unwrap()[0];
        let due = (next as f64) * PERIOD <= t + 1e-9 * PERIOD;
        if !due {
            assert!(
                (u - held).abs() <= 1e-12 * (1.0 + held.abs()),
                "h = {h}, t = {t}: {u} held vs {held}"
            );
        }
    }
}

#[test]
fn the_fmu_samples_at_its_own_instants_whatever_the_communication_step() {
    for method in [Discretization::Zoh, Discretization::Tustin] {
        check(0.1, 300, method); // five steps per period
        check(0.3, 100, method); // a period that is not a whole number of steps
        check(1.0, 30, method); // two periods per step
    }
}

#[test]
fn the_sampled_loop_converges_to_the_continuous_one_at_first_order() {
    let s = Scenario::load(&root().join("tests/scenarios/sampled_short.toml")).unwrap();
    let fmus = s.import(&fmu_dir()).unwrap();
    let results = s.run(&fmus).unwrap();
    let iae = |name: &str| results.iter().find(|r| r.name == name).unwrap().metrics["loop"].iae;
    let continuous = iae("continuous");
    let errors: Vec<f64> = ["t0_4", "t0_2", "t0_1", "t0_05"]
        .iter()
        .map(|c| (iae(c) - continuous).abs())
        .collect();
    for pair in errors.windows(2) {
        let ratio = pair[0] / pair[1];
        assert!(
            (1.6..2.5).contains(&ratio),
            "halving the period divides the IAE error by {ratio} ({errors:?})"
        );
    }
    assert!(
        errors[3] < 0.05 * continuous,
        "{errors:?} against {continuous}"
    );
    // Tustin at 0.1 s is as close to the continuous loop as the zero-order hold there.
    let tustin = (iae("tustin0_1") - continuous).abs();
    assert!(
        tustin < 2.0 * errors[2],
        "Tustin {tustin}, ZOH {}",
        errors[2]
    );
}

#[test]
fn the_sampled_mimo_loop_holds_its_inputs_and_converges_to_the_continuous_one() {
    let s = Scenario::load(&root().join("tests/scenarios/sampled_mimo_short.toml")).unwrap();
    let fmus = s.import(&fmu_dir()).unwrap();
    let results = s.run(&fmus).unwrap();
    let case = |name: &str| results.iter().find(|r| r.name == name).unwrap();
    // The distance to the continuous loop: Σ over both outputs of |ISE(T) − ISE(0)|.
    let distance = |name: &str| -> f64 {
        ["y1", "y2"]
            .iter()
            .map(|m| (case(name).metrics[*m].ise - case("continuous").metrics[*m].ise).abs())
            .sum()
    };
    let errors: Vec<f64> = ["t4", "t2", "t1", "t0_5"]
        .iter()
        .map(|c| distance(c))
        .collect();
    for pair in errors.windows(2) {
        let ratio = pair[0] / pair[1];
        assert!(
            (1.6..2.5).contains(&ratio),
            "halving the period divides the ISE error by {ratio} ({errors:?})"
        );
    }
    // At T = 4 s (80 communication steps) the plant inputs change only at the sample instants.
    let trace = &case("t4").trace;
    let (time, u1) = (trace.time(), trace.column("controller.u1").unwrap());
    for k in 1..time.len() {
        let at_sample = (time[k] / 4.0 - (time[k] / 4.0).round()).abs() < 1e-9;
        if !at_sample {
            assert_eq!(
                u1[k],
                u1[k - 1],
                "u1 moved between samples at t = {}",
                time[k]
            );
        }
    }
}

#[test]
fn a_period_far_below_the_step_is_refused_by_the_step_naming_it() {
    for file in ["FopdtImcMdob.fmu", "FourTankDirect.fmu"] {
        let fmu = open(file);
        let inst = fmu.instantiate("tiny").unwrap();
        inst.setup_experiment(None, 0.0, None).unwrap();
        inst.enter_initialization_mode().unwrap();
        inst.set_real(&[vr(&fmu, "sample_period")], &[1e-12])
            .unwrap();
        inst.exit_initialization_mode().unwrap();
        let err = inst.do_step(0.0, 1.0).unwrap_err();
        assert!(
            err.to_string().contains("sample_period = 0.000000000001")
                || err.to_string().contains("sample_period = 1e-12"),
            "{file}: {err}"
        );
    }
}

#[test]
fn the_sampled_nonlinear_maadc_converges_to_the_continuous_loop_and_keeps_its_rate_limit() {
    let s = Scenario::load(&root().join("tests/scenarios/sampled_cstr_short.toml")).unwrap();
    let fmus = s.import(&fmu_dir()).unwrap();
    let results = s.run(&fmus).unwrap();
    let case = |name: &str| results.iter().find(|r| r.name == name).unwrap();
    let continuous = case("continuous").metrics["loop"].iae;
    let errors: Vec<f64> = ["t0_08", "t0_04", "t0_02", "t0_01"]
        .iter()
        .map(|c| (case(c).metrics["loop"].iae - continuous).abs())
        .collect();
    println!("continuous IAE {continuous}, errors {errors:?}");
    for pair in errors.windows(2) {
        let ratio = pair[0] / pair[1];
        assert!(
            (1.6..2.5).contains(&ratio),
            "halving the period divides the IAE error by {ratio} ({errors:?})"
        );
    }
    // Held between the samples, and each sample moves u by at most rate_max·T = 0.02.
    for (name, bound) in [("t0_04", f64::INFINITY), ("rate", 0.02)] {
        let trace = &case(name).trace;
        let (time, u) = (trace.time(), trace.column("controller.u").unwrap());
        let mut largest = 0.0f64;
        for k in 1..time.len() {
            let at_sample = (time[k] / 0.04 - (time[k] / 0.04).round()).abs() < 1e-6;
            if at_sample {
                largest = largest.max((u[k] - u[k - 1]).abs());
            } else {
                assert_eq!(
                    u[k],
                    u[k - 1],
                    "{name}: u moved between samples at t = {}",
                    time[k]
                );
            }
        }
        assert!(
            largest <= bound * (1.0 + 1e-12),
            "{name}: a sample moved u by {largest}"
        );
        if bound.is_finite() {
            assert!(
                largest > 0.99 * bound,
                "{name}: the rate limit never bound ({largest})"
            );
        }
    }
}
