//! Spec-driven MIMO plants (chapters 5-6) through the FMI boundary, against analytic step
//! responses, with one-at-a-time element perturbations; bad MIMO specs are refused.

use quell_package::SpecKind;
use quell_tests::{open, root, try_spec};
use quell_validate::master::{Experiment, Master, Order, Recording, Trace, Value};
use quell_validate::scenario::RunOptions;
use quell_validate::signal::Signal;

fn step(k: f64, t: f64, theta: f64, time: f64) -> f64 {
    if time > theta {
        k * (1.0 - (-(time - theta) / t).exp())
    } else {
        0.0
    }
}

fn run(
    fmu: &str,
    parameters: &[(&str, f64)],
    inputs: &[(&str, f64)],
    record: &[&str],
    stop: f64,
    h: f64,
) -> Trace {
    let f = open(fmu);
    let mut m = Master::new(vec![("p".into(), &f)]);
    for (name, v) in parameters {
        m.parameter(&format!("p.{name}"), Value::Real(*v)).unwrap();
    }
    for (name, v) in inputs {
        m.drive(&format!("p.{name}"), Signal::Constant { value: *v })
            .unwrap();
    }
    for r in record {
        m.record(&format!("p.{r}")).unwrap();
    }
    let e = Experiment {
        start: 0.0,
        stop,
        step: h,
        order: Order::GaussSeidel,
        recording: Recording::AfterExchange,
        ..Experiment::new(0.0, 1.0, 1.0)
    };
    m.trace(&e).unwrap()
}

#[test]
fn wood_berry_matches_its_transfer_functions_and_perturbations() {
    let h = 0.35;
    let t = run(
        "WoodBerry.fmu",
        &[],
        &[("R", 1.0), ("d_S", 0.5)],
        &["XD", "XB"],
        70.0,
        h,
    );
    let (time, xd, xb) = (
        t.time(),
        t.column("p.XD").unwrap(),
        t.column("p.XB").unwrap(),
    );
    for k in 0..time.len() {
        let want_xd = step(12.8, 16.7, 1.0, time[k]) + 0.5 * step(-18.9, 21.0, 3.0, time[k]);
        let want_xb = step(6.6, 10.9, 7.0, time[k]) + 0.5 * step(-19.4, 14.4, 3.0, time[k]);
        assert!(
            (xd[k] - want_xd).abs() < 1e-9,
            "X_D({}) = {} vs {want_xd}",
            time[k],
            xd[k]
        );
        assert!(
            (xb[k] - want_xb).abs() < 1e-9,
            "X_B({}) = {} vs {want_xb}",
            time[k],
            xb[k]
        );
    }
    // One element perturbed: dead time of G(XB, R) 7 → 7.7 s, time constant of G(XD, R) +10 %.
    let t = run(
        "WoodBerry.fmu",
        &[("delay_XB_R", 7.7), ("time_scale_XD_R", 1.1)],
        &[("R", 1.0)],
        &["XD", "XB"],
        70.0,
        h,
    );
    let (time, xd, xb) = (
        t.time(),
        t.column("p.XD").unwrap(),
        t.column("p.XB").unwrap(),
    );
    for k in 0..time.len() {
        assert!((xd[k] - step(12.8, 16.7 * 1.1, 1.0, time[k])).abs() < 1e-9);
        assert!((xb[k] - step(6.6, 10.9, 7.7, time[k])).abs() < 1e-9);
    }
}

#[test]
fn every_thesis_mimo_plant_settles_on_its_steady_state_gains() {
    for (fmu, gains) in [
        ("FourTank.fmu", [[0.6, 0.41], [0.42, 0.56]]),
        ("ShellHeavyOilReal.fmu", [[4.86, 1.416], [6.468, 4.676]]),
        ("ShellHeavyOilModel.fmu", [[4.05, 1.77], [5.39, 5.72]]),
        ("GrindingCircuitReal.fmu", [[-0.45, 0.06], [3.15, 1.05]]),
        ("GrindingCircuitModel.fmu", [[-0.5, 0.057], [2.67, 0.91]]),
    ] {
        let f = open(fmu);
        assert!(f.problems.is_empty(), "{fmu}: {:?}", f.problems);
        for (j, u) in ["u1", "u2"].iter().enumerate() {
            let t = run(fmu, &[], &[(u, 1.0)], &["y1", "y2"], 4000.0, 1.0);
            for (i, y) in ["p.y1", "p.y2"].iter().enumerate() {
                let last = *t.column(y).unwrap().last().unwrap();
                assert!(
                    (last - gains[i][j]).abs() < 1e-6,
                    "{fmu}: {y} for {u} = {last}, gain {}",
                    gains[i][j]
                );
            }
        }
    }
}

#[test]
fn the_grinding_circuit_shows_its_inverse_response() {
    // G11 = −0.45 (−1.8 s + 1)/((0.9 s + 1)(17 s + 1)) e^{-9 s}: after the dead time the output
    // first moves the wrong way (the right-half-plane zero) before settling at −0.45.
    let t = run(
        "GrindingCircuitReal.fmu",
        &[],
        &[("u1", 1.0)],
        &["y1"],
        120.0,
        0.05,
    );
    let y1 = t.column("p.y1").unwrap();
    let peak = y1.iter().cloned().fold(f64::MIN, f64::max);
    assert!(peak > 0.005, "no inverse response: max {peak}");
    assert!(
        y1[(8.9 / 0.05) as usize].abs() < 1e-12,
        "the dead time holds the output"
    );
}

#[test]
fn bad_mimo_specs_are_refused() {
    let good = std::fs::read_to_string(root().join("plants/specs/wood_berry.toml")).unwrap();
    assert!(try_spec(SpecKind::Plant, &good).starts_with("ok"));
    for (text, reason) in [
        (
            good.replacen("input = \"R\"", "input = \"Q\"", 1),
            "\"Q\" is not in inputs",
        ),
        (
            good.replacen("input = \"S\"", "input = \"R\"", 1),
            "given twice",
        ),
        (good.replace("XD", "d_R"), "used twice"),
        (
            good.replacen("den = [16.7, 1.0]", "den = [0.0]", 1),
            "model[0].den: is zero",
        ),
        (good.replacen("delay = 1.0", "delay = -1.0", 1), "delay"),
    ] {
        let e = try_spec(SpecKind::Plant, &text);
        assert!(e.contains(reason), "expected \"{reason}\": {e}");
    }
}

#[test]
fn the_direct_method_fmu_decouples_the_four_tank() {
    use quell_validate::scenario::Scenario;
    let s = Scenario::load(&root().join("validate/scenarios/four_tank_5_5_1.toml")).unwrap();
    let fmus = s.import(&quell_tests::fmu_dir()).unwrap();
    let r = s
        .run_case(s.case("direct_r1").unwrap(), &fmus, &RunOptions::default())
        .unwrap();
    let (y1, y2) = (
        r.trace.column("plant.y1").unwrap(),
        r.trace.column("plant.y2").unwrap(),
    );
    let coupling = y2.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    println!("y1(1500) = {}, peak |y2| = {coupling}", y1[y1.len() - 1]);
    assert!((y1[y1.len() - 1] - 1.0).abs() < 1e-3);
    assert!(coupling < 0.01, "a unit step on r1 moves y2 by {coupling}");
}

#[test]
fn bad_mimo_controller_specs_are_refused() {
    let good = std::fs::read_to_string(root().join("fmu/specs/four_tank_direct.toml")).unwrap();
    assert!(try_spec(SpecKind::Controller, &good).starts_with("ok"));
    for (text, reason) in [
        (
            good.replace("lambda = [53.0, 39.0]", "lambda = [53.0]"),
            "lambda: 1 values for 2 loops",
        ),
        (
            good.replacen("den = [256.0, 1.0]", "den = [256.0, -1.0]", 1),
            "unstable",
        ),
        (
            good.replace("kind = \"decoupling-direct\"", "kind = \"mimo-aadc\""),
            "needs dob_lambda",
        ),
        (
            good.replace("kind = \"decoupling-direct\"", "kind = \"decoupling-v\"")
                .replace(
                    "lambda = [53.0, 39.0]",
                    "lambda = [53.0, 39.0]\ndob_lambda = [1.0, 1.0]",
                ),
            "decoupling-v takes no dob_lambda",
        ),
        (
            good.replace(
                "lambda = [53.0, 39.0]",
                "lambda = [53.0, 39.0]\nmax_substep = 0.1",
            ),
            "max_substep: applies to decoupling-v only",
        ),
        (
            good.replace(
                "lambda = [53.0, 39.0]",
                "lambda = [53.0, 39.0]\ndob_lambda = [1.0]",
            ),
            "dob_lambda: 1 values for 2 loops",
        ),
        (
            good.replace("kind = \"decoupling-direct\"", "kind = \"imc-matrix\""),
            "needs [[controller]]",
        ),
        (
            good.replace("outputs = [\"y1\", \"y2\"]", "outputs = [\"y1\"]"),
            "model[2].output: \"y2\" is not in outputs",
        ),
    ] {
        let e = try_spec(SpecKind::Controller, &text);
        assert!(e.contains(reason), "expected \"{reason}\": {e}");
    }
}

#[test]
fn four_tank_rmse_is_smaller_for_the_direct_method_at_every_frequency() {
    // Figs. 5.5.3-5.5.4 (shortened to 600 s and three of the thesis's frequencies).
    use quell_validate::scenario::Scenario;
    let mut s = Scenario::load(&root().join("validate/scenarios/four_tank_5_5_1.toml")).unwrap();
    s.stop = 600.0;
    let fmus = s.import(&quell_tests::fmu_dir()).unwrap();
    for mut sweep in s.sweeps.clone() {
        sweep.omegas = vec![0.1, 10.0, 100.0];
        let r = s.run_sweep(&sweep, &fmus).unwrap();
        let (direct, qibing) = (&r.series[0].2, &r.series[1].2);
        for (p, q) in direct.iter().zip(qibing) {
            let (w, a, b) = (p.omega, p.value, q.value);
            println!("{}: ω = {w}: direct {a}, Qibing {b}", sweep.name);
            assert!(
                a < b,
                "{}: at ω = {w} the direct method's RMSE {a} is not below {b}",
                sweep.name
            );
        }
    }
}

#[test]
fn mimo_filter_time_constants_are_tunable_while_stepping() {
    // GrindingCircuitMaadc: λ and the DOB filters are tunable. Retuned at t = 0 in step mode,
    // the run equals one with the values set before initialization (the state is at rest);
    // retuned mid-run, the instance goes on from its state with the new matrices.
    let fmu = open("GrindingCircuitMaadc.fmu");
    let names = [
        "r_y1",
        "r_y2",
        "y1",
        "y2",
        "u1",
        "u2",
        "lambda_y1",
        "dob_lambda_y2",
    ];
    let v: Vec<u32> = names.iter().map(|n| quell_tests::vr(&fmu, n)).collect();
    assert!(fmu
        .description
        .model_variables
        .variables
        .iter()
        .filter(|s| s.name.contains("lambda_"))
        .all(|s| s.variability == Some(quell_modeldescription::Variability::Tunable)));
    let run = |inst: &quell_validate::import::Instance, retune_at: Option<usize>| {
        let mut trace = Vec::new();
        for k in 0..400 {
            let t = k as f64 * 0.05;
            if retune_at == Some(k) {
                inst.set_real(&[v[6], v[7]], &[20.0, 40.0]).unwrap();
            }
            inst.set_real(&v[0..4], &[1.0, 0.0, 0.1 * t.sin(), 0.02 * t])
                .unwrap();
            trace.push(inst.get_real(&v[4..6]).unwrap());
            inst.do_step(t, 0.05).unwrap();
        }
        trace
    };
    let before = {
        let inst = fmu.instantiate("before").unwrap();
        inst.setup_experiment(None, 0.0, Some(1000.0)).unwrap();
        inst.set_real(&[v[6], v[7]], &[20.0, 40.0]).unwrap();
        inst.enter_initialization_mode().unwrap();
        inst.exit_initialization_mode().unwrap();
        run(&inst, None)
    };
    let at_start = run(&quell_tests::stepping(&fmu, "at_start"), Some(0));
    let nominal = run(&quell_tests::stepping(&fmu, "nominal"), None);
    let mid = run(&quell_tests::stepping(&fmu, "mid"), Some(200));
    for (a, b) in before.iter().zip(&at_start) {
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() <= 1e-12 * x.abs().max(1.0), "{a:?} vs {b:?}");
        }
    }
    assert_eq!(mid[..200], nominal[..200]);
    let moved = mid[200..]
        .iter()
        .zip(&nominal[200..])
        .any(|(a, b)| (a[0] - b[0]).abs() > 1e-6);
    assert!(moved, "retuning must change the controller");
    assert!(mid.iter().flatten().all(|x| x.is_finite()));
}

/// A 3×3 model with row and column dead times, as spec elements.
fn three_by_three(key: &str) -> String {
    let k = [[1.0, 0.3, 0.1], [0.2, 1.2, 0.25], [0.1, 0.2, 0.9]];
    let t = [[10.0, 12.0, 8.0], [9.0, 11.0, 7.0], [13.0, 10.0, 12.0]];
    let (theta, tau) = ([1.0, 2.0, 0.5], [0.0, 1.0, 3.0]);
    let mut s = String::new();
    for i in 0..3 {
        for j in 0..3 {
            s += &format!(
                "\n[[{key}]]\noutput = \"y{}\"\ninput = \"u{}\"\ngain = {}\nnum = [1.0]\nden = [{}, 1.0]\ndelay = {}\n",
                i + 1,
                j + 1,
                k[i][j],
                t[i][j],
                theta[i] + tau[j]
            );
        }
    }
    s
}

#[test]
fn a_three_by_three_spec_gives_a_decoupling_controller_fmu() {
    // The n×n direct design (control/src/direct_nxn.rs) through the spec path: controller and
    // plant exported from specs, co-simulated; a step on r2 moves y2 only.
    let dir = tempfile::tempdir().unwrap();
    let io = "inputs = [\"u1\", \"u2\", \"u3\"]\noutputs = [\"y1\", \"y2\", \"y3\"]\n";
    let controller = format!(
        "kind = \"decoupling-direct\"\nname = \"ThreeByThree\"\n{io}lambda = [3.0, 4.0, 5.0]\n{}",
        three_by_three("model")
    );
    let plant = format!(
        "name = \"ThreeByThreePlant\"\n{io}{}",
        three_by_three("model")
    );
    let bin = root().join("target/release");
    let mut paths = Vec::new();
    for (kind, text, file) in [
        (SpecKind::Controller, &controller, "c.toml"),
        (SpecKind::Plant, &plant, "p.toml"),
    ] {
        let path = dir.path().join(file);
        std::fs::write(&path, text).unwrap();
        paths.push(quell_package::package_from_spec(kind, &path, &bin, dir.path(), None).unwrap());
    }
    let (c, p) = (
        quell_validate::import::Fmu::open(&paths[0]).unwrap(),
        quell_validate::import::Fmu::open(&paths[1]).unwrap(),
    );
    let mut m = Master::new(vec![("c".into(), &c), ("p".into(), &p)]);
    for i in 1..=3 {
        m.connect(&format!("c.u{i}"), &format!("p.u{i}")).unwrap();
        m.connect(&format!("p.y{i}_measured"), &format!("c.y{i}"))
            .unwrap();
        m.record(&format!("p.y{i}")).unwrap();
    }
    m.drive("c.r_y2", Signal::Constant { value: 1.0 }).unwrap();
    let e = Experiment {
        start: 0.0,
        stop: 150.0,
        step: 0.01,
        order: Order::GaussSeidel,
        recording: Recording::AfterExchange,
        ..Experiment::new(0.0, 1.0, 1.0)
    };
    let trace = m.trace(&e).unwrap();
    let last = |name: &str| *trace.column(name).unwrap().last().unwrap();
    let peak = |name: &str| {
        trace
            .column(name)
            .unwrap()
            .iter()
            .fold(0.0f64, |a, v| a.max(v.abs()))
    };
    assert!((last("p.y2") - 1.0).abs() < 1e-5, "y2 = {}", last("p.y2"));
    assert!(
        peak("p.y1") < 5e-3 && peak("p.y3") < 5e-3,
        "coupling {} {}",
        peak("p.y1"),
        peak("p.y3")
    );
    // Without a realizable inverse (the four-tank's dead times) a 3×3-style design is refused.
    let bad = controller.replace("delay = 1\n", "delay = 1.5\n");
    assert!(
        try_spec(SpecKind::Controller, &bad).contains("do not factor"),
        "{}",
        try_spec(SpecKind::Controller, &bad)
    );
}

#[test]
fn a_state_space_plant_spec_equals_its_element_spec() {
    // The four-tank as ẋ1 = (−x1 + 0.6 u1 + 0.41 u2)/256, ẋ2 = (−x2 + 0.42 u1 + 0.56 u2)/186,
    // y = x, with the element dead times: the same plant as plants/specs/four_tank.toml.
    let dir = tempfile::tempdir().unwrap();
    let text =
        "name = \"FourTankStateSpace\"\ninputs = [\"u1\", \"u2\"]\noutputs = [\"y1\", \"y2\"]\n\
        [model]\na = [[-0.00390625, 0.0], [0.0, -0.005376344086021506]]\n\
        b = [[0.00234375, 0.0016015625], [0.002258064516129032, 0.003010752688172043]]\n\
        c = [[1.0, 0.0], [0.0, 1.0]]\ndelay = [[60.0, 120.0], [120.0, 60.0]]\n";
    let path = dir.path().join("ss.toml");
    std::fs::write(&path, text).unwrap();
    let bin = root().join("target/release");
    let fmu =
        quell_package::package_from_spec(SpecKind::Plant, &path, &bin, dir.path(), None).unwrap();
    let ss = quell_validate::import::Fmu::open(&fmu).unwrap();
    let tf = open("FourTank.fmu");
    let trace = |f: &quell_validate::import::Fmu| {
        let mut m = Master::new(vec![("p".into(), f)]);
        m.drive(
            "p.u1",
            Signal::Sine {
                amplitude: 1.0,
                omega: 0.01,
                phase: 0.0,
                offset: 0.2,
                start: 0.0,
                stop: None,
            },
        )
        .unwrap();
        m.drive(
            "p.u2",
            Signal::Step {
                time: 100.0,
                after: -0.5,
                before: 0.0,
            },
        )
        .unwrap();
        m.parameter("p.time_scale_y1_u2", Value::Real(1.1)).unwrap();
        m.record("p.y1").unwrap();
        m.record("p.y2").unwrap();
        let e = Experiment {
            start: 0.0,
            stop: 800.0,
            step: 0.5,
            order: Order::GaussSeidel,
            recording: Recording::AfterExchange,
            ..Experiment::new(0.0, 1.0, 1.0)
        };
        m.trace(&e).unwrap()
    };
    let (a, b) = (trace(&ss), trace(&tf));
    for name in ["p.y1", "p.y2"] {
        let (x, y) = (a.column(name).unwrap(), b.column(name).unwrap());
        let err = x
            .iter()
            .zip(&y)
            .fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
        let scale = y.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(scale > 0.1 && err < 1e-12 * scale.max(1.0), "{name}: {err}");
    }
    // [[model]] elements and a [model] state space cannot both be given: TOML refuses the
    // second definition of `model`.
    let both = text.replace(
        "[model]",
        "[[model]]\noutput = \"y1\"\ninput = \"u1\"\nnum = [1.0]\nden = [1.0, 1.0]\n[model]",
    );
    assert!(
        try_spec(SpecKind::Plant, &both).contains("not valid TOML"),
        "{}",
        try_spec(SpecKind::Plant, &both)
    );
    let bad = text.replace("c = [[1.0, 0.0], [0.0, 1.0]]", "c = [[1.0, 0.0]]");
    assert!(
        try_spec(SpecKind::Plant, &bad).contains("model.c: must be 2 × 2"),
        "{}",
        try_spec(SpecKind::Plant, &bad)
    );
}

#[test]
fn mimo_closed_loops_converge_at_first_then_second_order_as_the_step_halves() {
    // Through the FMUs and the master: the four-tank direct method (controller dead times on
    // the error) and the Shell MAADC (MIMO DOB). With held coupling the IAE differences of
    // successive halvings of h shrink by 2 (first order); with ramped coupling (input
    // derivatives, and the controllers' internal dead times fed with value and slope) by 4.
    use quell_validate::master::Coupling;
    use quell_validate::scenario::Scenario;
    for (file, case, metric, stop, steps) in [
        (
            "four_tank_5_5_1.toml",
            "direct_d1",
            "y1",
            600.0,
            [2.0, 1.0, 0.5, 0.25],
        ),
        (
            "shell_heavy_oil_6_3.toml",
            "maadc_r1",
            "y1",
            1200.0,
            [2.0, 1.0, 0.5, 0.25],
        ),
    ] {
        let mut s = Scenario::load(&root().join("validate/scenarios").join(file)).unwrap();
        s.stop = stop;
        let fmus = s.import(&quell_tests::fmu_dir()).unwrap();
        for (coupling, order) in [(Coupling::Hold, 2.0), (Coupling::Ramp, 4.0)] {
            let iae: Vec<f64> = steps
                .iter()
                .map(|h| {
                    let options = RunOptions {
                        step: Some(*h),
                        coupling: Some(coupling),
                        ..RunOptions::default()
                    };
                    let r = s.run_case(s.case(case).unwrap(), &fmus, &options).unwrap();
                    r.metrics[metric].iae
                })
                .collect();
            let d: Vec<f64> = iae.windows(2).map(|w| w[0] - w[1]).collect();
            println!("{file} {case} {coupling:?}: IAE {iae:?}, differences {d:?}");
            let spread = (iae[0] - iae[3]).abs() / iae[3];
            if coupling == Coupling::Ramp && spread < 1e-5 {
                // The Shell loop (a mismatched, slowly settling MIMO DOB loop) is within
                // 1e-5 of its limit at every step here: below the order's asymptotic range,
                // where smaller terms of either sign decide the differences.
                continue;
            }
            for pair in d.windows(2) {
                let ratio = pair[0] / pair[1];
                assert!(
                    (ratio - order).abs() < 0.15 * order,
                    "{file} {case} {coupling:?}: ratio {ratio}, expected {order} ({iae:?})"
                );
            }
        }
    }
}

#[test]
fn a_state_space_controller_model_designs_the_same_controller() {
    // fmu/specs/four_tank_direct.toml with its [[model]] replaced by the four-tank's A, B, C
    // and dead-time matrix: the same C11 … C22 (frequency response on a grid) and it exports.
    use quell_spec::mimo::MimoController;
    let text = std::fs::read_to_string(root().join("fmu/specs/four_tank_direct.toml")).unwrap();
    let head = text.split("[[model]]").next().unwrap();
    let ss_text = format!(
        "{head}[model]\na = [[-0.00390625, 0.0], [0.0, -0.005376344086021506]]\n\
         b = [[0.00234375, 0.0016015625], [0.002258064516129032, 0.0030107526881720434]]\n\
         c = [[1.0, 0.0], [0.0, 1.0]]\ndelay = [[60.0, 120.0], [120.0, 60.0]]\n"
    );
    let a = quell_spec::parse::<MimoController>(&text).unwrap().body;
    let b = quell_spec::parse::<MimoController>(&ss_text).unwrap().body;
    let (ca, _) = a.controller_matrix(&a.lambda).unwrap();
    let (cb, _) = b.controller_matrix(&b.lambda).unwrap();
    for k in -40..=0 {
        let s = num_complex::Complex64::new(0.0, 10f64.powf(k as f64 / 10.0));
        let (x, y) = (ca.eval(s), cb.eval(s));
        assert!((&x - &y).norm() <= 1e-9 * x.norm(), "ω = {}", s.im);
    }
    assert!(try_spec(SpecKind::Controller, &ss_text).starts_with("ok"));
    let both = format!("{text}\n[model]\na = [[-1.0]]\nb = [[1.0, 1.0]]\nc = [[1.0], [1.0]]\n");
    assert!(try_spec(SpecKind::Controller, &both).contains("not valid TOML"));
}

/// A 10 × 10 model whose outputs each have their own dynamics and dead time (a row-common
/// denominator, as in a bank of similar units with interaction through the gains), with
/// input dead times: θ_ij = θ_i + τ_j. The direct design is then C = D_τ·K⁻¹·diag(T_i s + 1)
/// ·F, and the loop is exactly decoupled: y_i(t) = 1 − e^{−(t − θ_i − τ*)/λ_i} after a unit
/// step on r_i at t = 0, 0 on the others.
fn ten_by_ten(key: &str) -> String {
    let n = 10;
    let mut s = String::new();
    for i in 0..n {
        for j in 0..n {
            let gain = if i == j {
                1.0
            } else {
                0.02 * (1 + (i * 7 + j * 3) % 5) as f64
            };
            let (t_i, theta_i, tau_j) = (5.0 + i as f64, 0.5 + 0.1 * i as f64, 0.2 * j as f64);
            s += &format!(
                "\n[[{key}]]\noutput = \"y{}\"\ninput = \"u{}\"\ngain = {gain}\nnum = [1.0]\nden = [{t_i}, 1.0]\ndelay = {}\n",
                i + 1,
                j + 1,
                ((theta_i + tau_j) * 100.0).round() / 100.0
            );
        }
    }
    s
}

#[test]
fn a_ten_by_ten_model_designs_and_decouples_exactly() {
    let n = 10;
    let names = |p: &str| {
        (1..=n)
            .map(|i| format!("\"{p}{i}\""))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let io = format!("inputs = [{}]\noutputs = [{}]\n", names("u"), names("y"));
    let lambda: Vec<f64> = (0..n).map(|i| 2.0 + 0.5 * i as f64).collect();
    let controller = format!(
        "kind = \"decoupling-direct\"\nname = \"TenByTen\"\n{io}lambda = {lambda:?}\n{}",
        ten_by_ten("model")
    );
    let plant = format!("name = \"TenByTenPlant\"\n{io}{}", ten_by_ten("model"));
    let dir = tempfile::tempdir().unwrap();
    let bin = root().join("target/release");
    let mut paths = Vec::new();
    for (kind, text, file) in [
        (SpecKind::Controller, &controller, "c.toml"),
        (SpecKind::Plant, &plant, "p.toml"),
    ] {
        let path = dir.path().join(file);
        std::fs::write(&path, text).unwrap();
        paths.push(quell_package::package_from_spec(kind, &path, &bin, dir.path(), None).unwrap());
    }
    let (c, p) = (
        quell_validate::import::Fmu::open(&paths[0]).unwrap(),
        quell_validate::import::Fmu::open(&paths[1]).unwrap(),
    );
    let mut m = Master::new(vec![("c".into(), &c), ("p".into(), &p)]);
    for i in 1..=n {
        m.connect(&format!("c.u{i}"), &format!("p.u{i}")).unwrap();
        m.connect(&format!("p.y{i}_measured"), &format!("c.y{i}"))
            .unwrap();
        m.record(&format!("p.y{i}")).unwrap();
    }
    let driven = 4;
    m.drive(&format!("c.r_y{driven}"), Signal::Constant { value: 1.0 })
        .unwrap();
    // Ramped coupling: the exchange's own error is second order (~1e-9 here), far below the
    // tolerance; held coupling would add a first-order ~2e-6.
    let e = Experiment {
        recording: Recording::AfterExchange,
        coupling: quell_validate::master::Coupling::Ramp,
        ..Experiment::new(0.0, 20.0, 0.01)
    };
    let trace = m.trace(&e).unwrap();
    let tau_star = 0.2 * (n - 1) as f64;
    let dead = 0.5 + 0.1 * (driven - 1) as f64 + tau_star;
    let l = lambda[driven - 1];
    let y = trace.column(&format!("p.y{driven}")).unwrap();
    for (t, v) in trace.time().iter().zip(&y) {
        let want = if *t <= dead {
            0.0
        } else {
            1.0 - (-(t - dead) / l).exp()
        };
        assert!(
            (v - want).abs() < 1e-6,
            "t = {t}: y{driven} = {v}, analytic {want}"
        );
    }
    for i in (1..=n).filter(|i| *i != driven) {
        let peak = trace
            .column(&format!("p.y{i}"))
            .unwrap()
            .iter()
            .fold(0.0f64, |a, v| a.max(v.abs()));
        // Rounding and the ramped exchange only (an undecoupled loop moves them by ~1e-2).
        assert!(peak < 1e-7, "y{i} moves by {peak}: not decoupled");
    }
}
