//! Actuator limits and anti-windup in the SISO controller FMUs: limits that never bind leave
//! every trace bit for bit as without them; the applied input respects the range and the rate
//! limit; with anti-windup the DOB estimate stays the injected disturbance in saturation
//! (the naive clamp's drifts); bad limits are refused naming the parameter; the spec's
//! `[limits]` become the FMU's start values.

use quell_tests::{fmu_dir, root};
use quell_validate::master::Coupling;
use quell_validate::scenario::{RunOptions, Scenario};

fn scenario(name: &str) -> Scenario {
    Scenario::load(&root().join(name)).unwrap()
}

fn with(
    case: &quell_validate::scenario::Case,
    settings: &[(&str, toml::Value)],
) -> quell_validate::scenario::Case {
    let mut c = case.clone();
    for (k, v) in settings {
        c.parameters.insert(k.to_string(), v.clone());
    }
    c
}

#[test]
fn limits_that_never_bind_change_nothing_bit_for_bit() {
    let s = scenario("tests/scenarios/closed_loop_short.toml");
    let fmus = s.import(&fmu_dir()).unwrap();
    let wide = [
        ("controller.u_min", toml::Value::Float(-1e6)),
        ("controller.u_max", toml::Value::Float(1e6)),
        ("controller.rate_max", toml::Value::Float(1e9)),
    ];
    for case in &s.cases {
        for coupling in [Coupling::Hold, Coupling::Ramp] {
            let options = RunOptions {
                coupling: Some(coupling),
                ..RunOptions::default()
            };
            let free = s.run_case(case, &fmus, &options).unwrap();
            let limited = s.run_case(&with(case, &wide), &fmus, &options).unwrap();
            assert_eq!(free.trace.rows.len(), limited.trace.rows.len());
            for (a, b) in free.trace.rows.iter().zip(&limited.trace.rows) {
                let bits = |r: &Vec<f64>| r.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    bits(a),
                    bits(b),
                    "{} {coupling:?} at t = {}",
                    case.name,
                    a[0]
                );
            }
        }
    }
}

#[test]
fn the_applied_input_respects_range_and_rate() {
    let s = scenario("validate/scenarios/windup_conical.toml");
    let fmus = s.import(&fmu_dir()).unwrap();
    let case = with(
        s.case("maadc_aw").unwrap(),
        &[("controller.rate_max", toml::Value::Float(0.002))],
    );
    for coupling in [Coupling::Hold, Coupling::Ramp] {
        let options = RunOptions {
            coupling: Some(coupling),
            ..RunOptions::default()
        };
        let r = s.run_case(&case, &fmus, &options).unwrap();
        let u = r.trace.column("controller.u").unwrap();
        assert!(u.iter().all(|x| (0.0..=0.1).contains(x)), "{coupling:?}");
        let h = s.step;
        let steepest = u
            .windows(2)
            .map(|w| (w[1] - w[0]).abs() / h)
            .fold(0.0, f64::max);
        assert!(steepest <= 0.002 * (1.0 + 1e-9), "{coupling:?}: {steepest}");
        // The rate limit binds: the valve needs 50 s to open fully.
        assert!(steepest > 0.0019, "{coupling:?}: {steepest}");
    }
}

#[test]
fn with_anti_windup_the_estimate_stays_the_disturbance_in_saturation() {
    let s = scenario("validate/scenarios/windup_conical.toml");
    let fmus = s.import(&fmu_dir()).unwrap();
    let at = |case: &str, t: f64, column: &str| {
        let r = s
            .run_case(s.case(case).unwrap(), &fmus, &RunOptions::default())
            .unwrap();
        let time = r.trace.time();
        let i = time.iter().position(|x| (x - t).abs() < 1e-9).unwrap();
        r.trace.column(column).unwrap()[i]
    };
    // Saturated at u = 0.1 through the pulse d1 = -0.12 (150-250 s).
    assert_eq!(at("maadc_aw", 240.0, "controller.u"), 0.1);
    let aw = at("maadc_aw", 240.0, "controller.d_hat");
    let naive = at("maadc_naive", 240.0, "controller.d_hat");
    assert!((aw + 0.12).abs() < 1e-6, "{aw}");
    assert!((naive + 0.12).abs() > 0.2, "{naive}");
}

#[test]
fn bad_limits_are_refused_naming_the_parameter() {
    let s = scenario("tests/scenarios/closed_loop_short.toml");
    let fmus = s.import(&fmu_dir()).unwrap();
    let bad = with(
        s.case("imc").unwrap(),
        &[
            ("controller.u_min", toml::Value::Float(1.0)),
            ("controller.u_max", toml::Value::Float(0.0)),
        ],
    );
    let e = s
        .run_case(&bad, &fmus, &RunOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("u_min") && e.contains("u_max"), "{e}");
}

#[test]
fn a_spec_s_limits_are_the_fmu_s_start_values() {
    use quell_controllers::{SisoControllerSpec, SisoSpecController};
    use quell_fmu::Config as _;
    let text = std::fs::read_to_string(root().join("fmu/specs/test_problem_b_aadc.toml")).unwrap();
    let text = format!(
        "{text}\n[limits]\nu_min = -2.0\nu_max = 3.5\nrate_max = 0.5\nanti_windup = false\n"
    );
    let spec = SisoControllerSpec::parse(&text).unwrap();
    let md = quell_fmu::describe::model_description::<SisoSpecController>(&spec, None);
    let start = |name: &str| {
        let v = md
            .model_variables
            .variables
            .iter()
            .find(|v| v.name == name)
            .unwrap_or_else(|| panic!("no {name}"));
        (
            v.real.as_ref().and_then(|r| r.start),
            v.boolean.as_ref().and_then(|b| b.start),
        )
    };
    assert_eq!(start("u_min").0, Some(-2.0));
    assert_eq!(start("u_max").0, Some(3.5));
    assert_eq!(start("rate_max").0, Some(0.5));
    assert_eq!(start("anti_windup").1, Some(false));
    let bad = text.replace("u_max = 3.5", "u_max = -3.5");
    let e = SisoControllerSpec::parse(&bad).unwrap_err();
    assert!(e.contains("limits"), "{e}");
}

#[test]
fn mimo_limits_that_never_bind_change_nothing_and_binding_ones_hold() {
    let s = scenario("validate/scenarios/windup_four_tank.toml");
    let fmus = s.import(&fmu_dir()).unwrap();
    let free = s.case("free").unwrap();
    let names: Vec<(String, f64)> = ["u1", "u2"]
        .iter()
        .flat_map(|u| {
            [
                (format!("direct.u_min_{u}"), -1e6),
                (format!("direct.u_max_{u}"), 1e6),
                (format!("direct.rate_max_{u}"), 1e9),
            ]
        })
        .collect();
    let wide: Vec<(&str, toml::Value)> = names
        .iter()
        .map(|(k, v)| (k.as_str(), toml::Value::Float(*v)))
        .collect();
    for coupling in [Coupling::Hold, Coupling::Ramp] {
        let options = RunOptions {
            coupling: Some(coupling),
            ..RunOptions::default()
        };
        let a = s.run_case(free, &fmus, &options).unwrap();
        let b = s.run_case(&with(free, &wide), &fmus, &options).unwrap();
        for (x, y) in a.trace.rows.iter().zip(&b.trace.rows) {
            let bits = |r: &Vec<f64>| r.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(x), bits(y), "{coupling:?} at t = {}", x[0]);
        }
        for case in ["aw", "aw_direction", "naive"] {
            let r = s.run_case(s.case(case).unwrap(), &fmus, &options).unwrap();
            for u in ["plant.u1", "plant.u2"] {
                let v = r.trace.column(u).unwrap();
                assert!(v.iter().all(|x| (-4.0..=4.0).contains(x)), "{case} {u}");
            }
            let u1 = r.trace.column("plant.u1").unwrap();
            assert!(u1.contains(&4.0), "{case}: the limit binds");
        }
    }
}

#[test]
fn nonlinear_limits_never_binding_change_nothing_and_anti_windup_recovers() {
    let s = scenario("validate/scenarios/windup_cstr.toml");
    let fmus = s.import(&fmu_dir()).unwrap();
    let free = s.case("free").unwrap();
    let wide = [
        ("controller.u_min", toml::Value::Float(-1e6)),
        ("controller.u_max", toml::Value::Float(1e6)),
    ];
    let a = s.run_case(free, &fmus, &RunOptions::default()).unwrap();
    let b = s
        .run_case(&with(free, &wide), &fmus, &RunOptions::default())
        .unwrap();
    for (x, y) in a.trace.rows.iter().zip(&b.trace.rows) {
        let bits = |r: &Vec<f64>| r.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(x), bits(y), "at t = {}", x[0]);
    }
    let end = |case: &str| {
        let r = s
            .run_case(s.case(case).unwrap(), &fmus, &RunOptions::default())
            .unwrap();
        let u = r.trace.column("controller.u").unwrap();
        assert!(u.iter().all(|x| (0.0..=0.75).contains(x)), "{case}");
        let y = r.trace.column("plant.y").unwrap();
        let d = r.trace.column("controller.d_hat_u").unwrap();
        (*y.last().unwrap(), *d.last().unwrap())
    };
    let (y_aw, d_aw) = end("aw");
    let (y_naive, d_naive) = end("naive");
    assert!((y_aw - 0.65).abs() < 1e-6, "{y_aw}");
    assert!(d_aw.abs() < 1e-6, "{d_aw}");
    assert!(y_naive > 0.67, "{y_naive}");
    assert!(d_naive < -100.0, "{d_naive}");
}

#[test]
fn nonlinear_specs_take_a_range_on_maadc_only() {
    use quell_package::{check_spec, SpecKind};
    let read = |name: &str| std::fs::read_to_string(root().join("fmu/specs").join(name)).unwrap();
    let label = std::path::Path::new("spec.toml");
    let maadc = read("cstr_maadc.toml");
    check_spec(
        SpecKind::Controller,
        label,
        &format!("{maadc}\n[limits]\nu_min = 0.0\nu_max = 0.75\n"),
    )
    .unwrap();
    let e = check_spec(
        SpecKind::Controller,
        label,
        &format!("{maadc}\n[limits]\nrate_max = 1.0\n"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("limits.rate_max"), "{e}");
    let observer = read("cstr_observer_dob.toml");
    let e = check_spec(
        SpecKind::Controller,
        label,
        &format!("{observer}\n[limits]\nu_max = 1.0\n"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("maadc only"), "{e}");
}

/// Takes `n` steps of `h` from t = 0; returns the time reached.
fn steps_from_zero(inst: &quell_validate::import::Instance, n: usize, h: f64) -> f64 {
    let mut t = 0.0;
    for _ in 0..n {
        inst.do_step(t, h).unwrap();
        t += h;
    }
    t
}

#[test]
fn the_nonlinear_maadc_limits_are_tunable_and_a_rate_limit_needs_a_sample_period() {
    use quell_tests::{open, stepping, vr};
    let fmu = open("CstrMaadc.fmu");
    let inst = stepping(&fmu, "tune");
    let (r, y, u) = (vr(&fmu, "r_y"), vr(&fmu, "y"), vr(&fmu, "u"));
    inst.set_real(&[r, y], &[0.6, 0.47]).unwrap();
    let t = steps_from_zero(&inst, 20, 0.01);
    let free = inst.get_real(&[u]).unwrap()[0];
    // A range that binds, set while running: the output is the bound at once.
    let bound = 0.5 * free;
    inst.set_real(&[vr(&fmu, "u_max")], &[bound]).unwrap();
    assert_eq!(inst.get_real(&[u]).unwrap()[0], bound, "free {free}");
    inst.do_step(t, 0.01).unwrap();
    assert_eq!(inst.get_real(&[u]).unwrap()[0], bound);
    // A rate limit on the continuous controller is refused naming it and why.
    let err = inst
        .set_real(&[vr(&fmu, "rate_max")], &[1.0])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("rate_max") && err.contains("sample_period > 0"),
        "{err}"
    );
    // Refused, it changed nothing: the instance steps on at the bound.
    inst.do_step(t + 0.01, 0.01).unwrap();
    assert_eq!(inst.get_real(&[u]).unwrap()[0], bound);
}

#[test]
fn siso_limits_tuned_while_running_act_at_once_and_a_refused_tuning_keeps_them() {
    use quell_tests::{open, stepping, vr};
    let fmu = open("FopdtImcMdob.fmu");
    let inst = stepping(&fmu, "tune");
    let (r, y, u) = (vr(&fmu, "r"), vr(&fmu, "y"), vr(&fmu, "u"));
    let (u_min, u_max) = (vr(&fmu, "u_min"), vr(&fmu, "u_max"));
    inst.set_real(&[r, y], &[1.0, 0.0]).unwrap();
    let mut t = steps_from_zero(&inst, 20, 0.01);
    let free = inst.get_real(&[u]).unwrap()[0];
    assert!(free > 0.0, "{free}");
    // A range that binds, set while running: the output is the bound at once and stays.
    let bound = 0.5 * free;
    inst.set_real(&[u_max], &[bound]).unwrap();
    assert_eq!(inst.get_real(&[u]).unwrap()[0], bound, "free {free}");
    inst.do_step(t, 0.01).unwrap();
    t += 0.01;
    assert_eq!(inst.get_real(&[u]).unwrap()[0], bound);
    // An inverted range is refused naming both limits, and the bound stays in force.
    let err = inst
        .set_real(&[u_min, u_max], &[1.0, 0.0])
        .unwrap_err()
        .to_string();
    assert!(err.contains("u_min") && err.contains("u_max"), "{err}");
    assert_eq!(inst.get_real(&[u_max]).unwrap()[0], bound);
    inst.do_step(t, 0.01).unwrap();
    t += 0.01;
    assert_eq!(inst.get_real(&[u]).unwrap()[0], bound);
    // Lifted again, the controller moves off the bound.
    inst.set_real(&[u_max], &[f64::MAX]).unwrap();
    inst.do_step(t, 0.01).unwrap();
    assert!(inst.get_real(&[u]).unwrap()[0] > bound);
}
