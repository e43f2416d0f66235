//! The continuous-time reference (the designs joined as one system, integrated to 1e-10 with
//! exact dead times) against independent values: an analytic zero of the inverted
//! decoupler, and the co-simulation's own Richardson limit as the step halves.

use quell_tests::{fmu_dir, root};
use quell_validate::import::Fmu;
use quell_validate::metrics::Metrics;
use quell_validate::reference::reference_metrics;
use quell_validate::scenario::{Case, RunOptions, Scenario};
use std::collections::BTreeMap;

fn load(name: &str) -> Scenario {
    Scenario::load(&root().join("validate/scenarios").join(name)).unwrap()
}

/// The co-simulated `metric` of `case` at the scenario's step divided by `divisor`.
fn co_simulated(
    s: &Scenario,
    fmus: &BTreeMap<String, Fmu>,
    case: &Case,
    metric: &str,
    divisor: f64,
) -> Metrics {
    s.run_case(case, fmus, &RunOptions::at(s.step / divisor))
        .unwrap()
        .metrics[metric]
}

/// Richardson value of a second-order metric from h and h/2.
fn richardson(at_h: f64, half: f64) -> f64 {
    half + (half - at_h) / 3.0
}

#[test]
fn inverted_decoupling_keeps_xb_still_under_a_dead_time_mismatch_on_the_other_loop() {
    // u2 = c22 (e2 + c21 u1) with c21 = −G21/G22: X_B = G21 u1 + G22 u2 does not see u1
    // whatever u1 does, so a mismatch in G11 or G12 (loop 1 only) leaves X_B at zero for a
    // step on r1. The mismatch echoes jumps around the decoupling loop through every sum of
    // dead times; missing them made the reference 1.7e-3 off here.
    let s = load("wood_berry_5_5_2.toml");
    let fmus = s.import(&fmu_dir()).unwrap();
    for case in ["inverted_r1_delay_G11", "inverted_r1_delay_G12"] {
        let c = s.case(case).unwrap();
        let r = reference_metrics(&s, c, &fmus).unwrap();
        let xb = r["XB"].iae;
        assert!(xb < 2e-6, "{case}: X_B IAE {xb:e}, expected 0");
        // ∫e² of a vanishing error may round below zero; its RMSE is still a number ≥ 0.
        let rmse = r["XB"].rmse;
        assert!(
            (0.0..2e-7).contains(&rmse),
            "{case}: X_B RMSE {rmse:e}, expected 0"
        );
        let h = s.run_case(c, &fmus, &RunOptions::default()).unwrap();
        let h2 = s.run_case(c, &fmus, &RunOptions::at(s.step / 2.0)).unwrap();
        let xd = r["XD"].iae;
        let limit = richardson(h.metrics["XD"].iae, h2.metrics["XD"].iae);
        assert!(
            (limit / xd - 1.0).abs() < 2e-5,
            "{case}: X_D IAE reference {xd}, co-simulation limit {limit}"
        );
    }
}

#[test]
fn conical_tank_reference_is_the_limit_of_the_co_simulation_and_meets_the_default_step() {
    let s = load("conical_tank_4_3.toml");
    let fmus = s.import(&fmu_dir()).unwrap();
    for case in ["imc", "aadc", "maadc"] {
        let c = s.case(case).unwrap();
        let r = &reference_metrics(&s, c, &fmus).unwrap()["tracking"];
        let h = co_simulated(&s, &fmus, c, "tracking", 1.0);
        let h2 = co_simulated(&s, &fmus, c, "tracking", 2.0);
        for (kind, reference, at_h, half) in [
            ("iae", r.iae, h.iae, h2.iae),
            ("ise", r.ise, h.ise, h2.ise),
            ("rmse", r.rmse, h.rmse, h2.rmse),
        ] {
            let limit = richardson(at_h, half);
            assert!(
                (limit / reference - 1.0).abs() < 2e-5,
                "{case} {kind}: reference {reference}, co-simulation limit {limit}"
            );
            assert!(
                (at_h / reference - 1.0).abs() < 1e-3,
                "{case} {kind}: {at_h} at the default step, reference {reference}"
            );
        }
    }
}

#[test]
fn the_nonlinear_maadc_loop_reference_is_the_limit_of_the_co_simulation() {
    // §9.4 case (i): the CSTR with +50 % D_a and β, −50 % B and γ under the MAADC, both
    // nonlinear, integrated as one ODE; the co-simulation converges to it as h halves.
    let s = load("cstr_9_4.toml");
    let fmus = s.import(&fmu_dir()).unwrap();
    let c = s.case("maadc_i").unwrap();
    let r = &reference_metrics(&s, c, &fmus).unwrap()["case_i"];
    let run = |k: f64| co_simulated(&s, &fmus, c, "case_i", k);
    let (h2, h4) = (run(2.0), run(4.0));
    for (kind, reference, half, quarter) in [
        ("iae", r.iae, h2.iae, h4.iae),
        ("ise", r.ise, h2.ise, h4.ise),
    ] {
        // The observed order here is 1.76, not 2 (the nonlinear FMUs' internal tolerances):
        // the extrapolation with p = 2 leaves a residue of a few 1e-5; 1e-4 still tells the
        // reference from any step's value (0.27076 at h, 0.27100 at h/2).
        let limit = richardson(half, quarter);
        assert!(
            (limit / reference - 1.0).abs() < 1e-4,
            "{kind}: reference {reference}, co-simulation limit {limit}"
        );
        assert!((half / reference - 1.0).abs() > 2.0 * (limit / reference - 1.0).abs());
    }
}

#[test]
fn a_reference_leaves_out_the_controller_a_case_does_not_connect_and_reads_its_driven_input() {
    // §4.4 'maadc': the AADC FMU is fed the measurement as an observer but drives nothing,
    // and the metric's reference is its setpoint input aadc.r, a driven signal. The reference
    // integrates the plant and the MAADC only and reads aadc.r from its signal; it is still
    // the co-simulation's limit as h halves (the Richardson value of h and h/2).
    let s = load("test_problem_b_4_4.toml");
    let fmus = s.import(&fmu_dir()).unwrap();
    let c = s.case("maadc").unwrap();
    let r = &reference_metrics(&s, c, &fmus).unwrap()["tracking"];
    let run = |k: f64| co_simulated(&s, &fmus, c, "tracking", k);
    let (h, h2) = (run(1.0), run(2.0));
    for (kind, reference, at_h, half) in
        [("iae", r.iae, h.iae, h2.iae), ("ise", r.ise, h.ise, h2.ise)]
    {
        let limit = richardson(at_h, half);
        assert!(
            (limit / reference - 1.0).abs() < 1e-6,
            "{kind}: reference {reference}, co-simulation limit {limit}"
        );
    }
}
