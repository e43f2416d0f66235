//! §4.3 conical tank, closed loop through the packaged FMUs and the harness: the thesis's
//! claims as numeric assertions, the steady state, and convergence as the step halves.

use quell_tests::{fmu_dir, root};
use quell_validate::import::Fmu;
use quell_validate::master::Coupling;
use quell_validate::scenario::{Case, CaseResult, RunOptions, Scenario};
use quell_validate::signal::Signal;
use std::collections::BTreeMap;

fn scenario() -> Scenario {
    Scenario::load(&root().join("validate/scenarios/conical_tank_4_3.toml")).unwrap()
}

fn run(s: &Scenario, fmus: &BTreeMap<String, Fmu>, case: &str, step: Option<f64>) -> CaseResult {
    let options = quell_validate::scenario::RunOptions {
        step,
        ..Default::default()
    };
    s.run_case(s.case(case).unwrap(), fmus, &options).unwrap()
}

fn iae(r: &CaseResult) -> f64 {
    r.metrics["tracking"].iae
}

#[test]
fn aadc_rejects_better_than_imc_and_fig_4_2_3_aadc_is_imc() {
    let s = scenario();
    let fmus = s.import(&fmu_dir()).unwrap();
    let imc = run(&s, &fmus, "imc", None);
    let aadc = run(&s, &fmus, "aadc", None);
    let aadc_nr = run(&s, &fmus, "aadc_fig_4_2_3", None);
    let maadc = run(&s, &fmus, "maadc", None);
    println!(
        "IAE: IMC {:.6}, AADC {:.6}, AADC Fig. 4.2.3 {:.6}, MAADC {:.6}",
        iae(&imc),
        iae(&aadc),
        iae(&aadc_nr),
        iae(&maadc)
    );
    assert!(
        iae(&aadc) < 0.5 * iae(&imc),
        "AADC must reject clearly better than IMC"
    );
    assert!(
        iae(&aadc) < iae(&maadc),
        "NR-MDOB gives up low-frequency rejection"
    );
    // u = c r − q g⁻¹ (y − G_n u) in both: the traces agree to rounding.
    let (a, b) = (
        imc.trace.column("plant.y").unwrap(),
        aadc_nr.trace.column("plant.y").unwrap(),
    );
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "IMC and Fig. 4.2.3 AADC differ by {worst}");
    // The DOB estimate follows the equivalent input disturbance d1 + g⁻¹·d2 (delayed by θ):
    // 0 before the step at 50 s, 0.3 after it, plus g⁻¹·d2 whose amplitude is
    // 0.1·|1 + 53.6·jπ/25|/12.6 = 0.054.
    let t = aadc.trace.time();
    let d_hat = aadc.trace.column("controller.d_hat").unwrap();
    let at = |time: f64| d_hat[t.iter().position(|x| (*x - time).abs() < 1e-9).unwrap()];
    let ripple = 0.1 * (1.0 + (53.6 * std::f64::consts::PI / 25.0).powi(2)).sqrt() / 12.6;
    for time in [20.0, 49.0] {
        assert!(at(time).abs() < ripple + 0.005, "D̂({time}) = {}", at(time));
    }
    for time in [120.0, 200.0, 400.0] {
        assert!(
            (at(time) - 0.3).abs() < ripple + 0.005,
            "D̂({time}) = {}",
            at(time)
        );
    }
}

#[test]
fn with_noise_nr_mdob_maadc_beats_aadc_and_imc_also_off_nominal() {
    let s = scenario();
    let fmus = s.import(&fmu_dir()).unwrap();
    let results: Vec<CaseResult> = [
        "imc_noise",
        "aadc_noise",
        "maadc_noise",
        "maadc_noise_t_minus_10",
        "maadc_noise_t_plus_10",
    ]
    .iter()
    .map(|c| run(&s, &fmus, c, None))
    .collect();
    for r in &results {
        println!("{}: IAE {:.6}", r.name, iae(r));
    }
    let (imc, aadc) = (iae(&results[0]), iae(&results[1]));
    for maadc in &results[2..] {
        assert!(
            iae(maadc) < 0.2 * imc && iae(maadc) < 0.2 * aadc,
            "{}",
            maadc.name
        );
    }
    // All the thesis claims of the scenario file hold on these numbers too.
    let mut all: Vec<CaseResult> = results;
    for c in ["imc", "aadc", "maadc"] {
        all.push(run(&s, &fmus, c, None));
    }
    for claim in s.judge(&all) {
        assert!(
            claim.holds,
            "claim fails: {} ({:?})",
            claim.claim.text, claim.values
        );
    }
}

#[test]
fn steady_state_reaches_the_setpoint_independently_of_the_step() {
    // Without the persistent sinusoidal output disturbance, and run long enough for the plant
    // pole (53.6 s) that input-disturbance responses keep, every variant settles on r = 0.3
    // with the 0.3 input disturbance still acting; the settled values do not depend on the
    // communication step (h and h/2 agree to 1e-9).
    let mut s = scenario();
    s.stop = 1500.0;
    let fmus = s.import(&fmu_dir()).unwrap();
    for (name, q_order, dob, from_model) in [
        ("imc", 1, false, false),
        ("aadc", 1, true, false),
        ("maadc", 6, true, true),
    ] {
        let case = Case {
            name: name.into(),
            label: name.into(),
            parameters: BTreeMap::from([
                (
                    "controller.q_order".to_string(),
                    toml::Value::Integer(q_order),
                ),
                (
                    "controller.dob_enabled".to_string(),
                    toml::Value::Boolean(dob),
                ),
                (
                    "controller.feedback_from_model".to_string(),
                    toml::Value::Boolean(from_model),
                ),
            ]),
            signals: BTreeMap::from([("plant.d2".to_string(), Signal::Constant { value: 0.0 })]),
            connections: Vec::new(),
            order: None,
            step: None,
            thesis: BTreeMap::new(),
        };
        let settled: Vec<(f64, f64)> = [0.004, 0.002]
            .iter()
            .map(|h| {
                let r = s.run_case(&case, &fmus, &RunOptions::at(*h)).unwrap();
                let last = |c: &str| *r.trace.column(c).unwrap().last().unwrap();
                (last("plant.y"), last("controller.u"))
            })
            .collect();
        let (y, u) = settled[0];
        println!(
            "{name}: y(1500) = {y:.12}, u(1500) = {u:.12}, h/2: {:?}",
            settled[1]
        );
        assert!(
            (y - 0.3).abs() < 1e-8,
            "{name}: steady-state error {}",
            y - 0.3
        );
        // u settles on r/K − d1 = 0.3/12.6 − 0.3.
        assert!((u - (0.3 / 12.6 - 0.3)).abs() < 1e-8, "{name}: u = {u}");
        assert!((settled[1].0 - y).abs() < 1e-9 && (settled[1].1 - u).abs() < 1e-9);
    }
}

#[test]
fn results_converge_at_first_order_held_and_second_order_ramped() {
    // Held coupling keeps each exchanged signal constant over a step, an O(h) approximation
    // of the continuous loop (the FMUs themselves are exact for held inputs), so a transient
    // metric such as the IAE behaves as I(h) = I* + a·h + b·h² + …: successive differences
    // halve, those of the Richardson values R1 = 2 I(h/2) − I(h) quarter, and the second
    // Richardson level R2 is stable to 1e-6 (relative). Ramped coupling (input derivatives,
    // the scenarios' default) removes the O(h) term: the differences quarter, and at the
    // default step the IAE is within 1e-6 of the extrapolated value.
    let mut s = scenario();
    s.stop = 200.0;
    let fmus = s.import(&fmu_dir()).unwrap();
    let steps = [1e-3, 5e-4, 2.5e-4, 1.25e-4];
    let series = |case: &str, coupling: Coupling| -> Vec<f64> {
        steps
            .iter()
            .map(|h| {
                let options = quell_validate::scenario::RunOptions {
                    step: Some(*h),
                    coupling: Some(coupling),
                    ..Default::default()
                };
                iae(&s.run_case(s.case(case).unwrap(), &fmus, &options).unwrap())
            })
            .collect()
    };
    let diff = |v: &[f64]| -> Vec<f64> { v.windows(2).map(|w| w[0] - w[1]).collect() };

    let imc = series("imc", Coupling::Hold);
    let r1: Vec<f64> = imc.windows(2).map(|w| 2.0 * w[1] - w[0]).collect();
    let r2: Vec<f64> = r1.windows(2).map(|w| (4.0 * w[1] - w[0]) / 3.0).collect();
    for (h, v) in steps.iter().zip(&imc) {
        println!("IMC held h = {h:e}: IAE = {v:.12}");
    }
    println!("IMC R1 = {r1:?}\nIMC R2 = {r2:?}");
    for w in diff(&imc).windows(2) {
        let ratio = w[0] / w[1];
        assert!(
            (1.9..2.1).contains(&ratio),
            "held: IAE difference ratio {ratio}, expected 2 (first order)"
        );
    }
    let d1 = diff(&r1);
    let ratio = d1[0] / d1[1];
    assert!(
        (3.6..4.4).contains(&ratio),
        "held: R1 difference ratio {ratio}, expected 4 (second order)"
    );
    let spread = ((r2[1] - r2[0]) / r2[1]).abs();
    println!("IMC: relative change of R2 as h halves: {spread:e}");
    assert!(spread < 1e-6, "extrapolated IAE moves by {spread:e}");

    let ramped = series("imc", Coupling::Ramp);
    let d = diff(&ramped);
    println!("IMC ramped IAE {ramped:?}, differences {d:?}");
    for w in d.windows(2) {
        let ratio = w[0] / w[1];
        assert!(
            (3.5..4.5).contains(&ratio),
            "ramped: IAE difference ratio {ratio}, expected 4 (second order)"
        );
    }
    let error = ((ramped[0] - r2[1]) / r2[1]).abs();
    assert!(
        error < 1e-6,
        "ramped IAE at 1 ms is {error:e} from the extrapolated value"
    );

    let maadc = series("maadc", Coupling::Hold);
    let d = diff(&maadc);
    println!("MAADC held IAE {maadc:?}, differences {d:?}");
    for w in d.windows(2) {
        assert!(
            w[1].abs() < w[0].abs(),
            "MAADC differences must shrink: {d:?}"
        );
    }
    let last = d[d.len() - 2] / d[d.len() - 1];
    assert!((1.8..2.6).contains(&last), "MAADC difference ratio {last}");
}

#[test]
fn a_run_kept_to_its_metrics_records_only_their_columns_and_gives_the_same_metrics() {
    // Metrics-only runs (the h/2 and h/4 runs, sweeps) read just the metrics' signals from
    // the FMUs: their metrics are those of the full run to the bit, and they keep no trace.
    let mut s = scenario();
    s.stop = 60.0;
    let fmus = s.import(&fmu_dir()).unwrap();
    for case in ["maadc_noise", "aadc"] {
        let full = run(&s, &fmus, case, None);
        let options = RunOptions {
            metrics_only: true,
            ..Default::default()
        };
        let lean = s.run_case(s.case(case).unwrap(), &fmus, &options).unwrap();
        assert_eq!(lean.metrics, full.metrics, "{case}");
        assert!(
            full.trace.rows.len() > 1000,
            "{case}: the full run keeps its trace"
        );
        assert!(lean.trace.rows.is_empty(), "{case}: nothing kept");
        assert_eq!(lean.trace.columns, ["time", "controller.r", "plant.y"]);
    }
}
