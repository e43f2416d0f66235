//! The export boundary under misuse: every fmi2 function with a NULL instance, in the wrong
//! state, with unknown value references, NULL arrays and NaN inputs returns the documented
//! status and logs a message naming the function and the value; the process stays alive and
//! the instance keeps working where the call was only rejected.

use quell_tests::{assert_logged, controller, plant, stepping, vr};
use quell_validate::import::{Instance, Status};

fn status<T: std::fmt::Debug>(
    r: Result<T, quell_validate::import::CallError>,
) -> (Status, Vec<String>) {
    match r {
        Ok(_) => (Status::Ok, vec![]),
        Err(e) => (
            e.status,
            e.messages.into_iter().map(|m| m.message).collect(),
        ),
    }
}

fn expect_error<T: std::fmt::Debug>(
    r: Result<T, quell_validate::import::CallError>,
    needles: &[&str],
) {
    let (s, log) = status(r);
    assert_eq!(s, Status::Error, "expected fmi2Error");
    assert!(
        log.iter().any(|m| needles.iter().all(|n| m.contains(n))),
        "no log line contains {needles:?}: {log:#?}"
    );
}

#[test]
fn every_function_with_a_null_instance_returns_error() {
    for fmu in [controller(), plant()] {
        let results = fmu.binary().call_all_with_null_instance();
        assert_eq!(results.len(), 30, "all instance functions were called");
        for (function, s) in results {
            assert_eq!(s, Status::Error, "{function}(NULL)");
        }
        assert_eq!(fmu.binary().version().as_deref(), Some("2.0"));
        assert_eq!(fmu.binary().types_platform().as_deref(), Some("default"));
        assert!(fmu.binary().missing_functions().is_empty());
    }
}

#[test]
fn instantiate_checks_type_guid_and_callbacks() {
    let fmu = controller();
    let mut args = fmu.instantiate_args("c");
    args.guid = "{00000000-0000-0000-0000-000000000000}".into();
    let e = Instance::instantiate(fmu.binary(), &args).unwrap_err();
    assert!(
        e.messages
            .iter()
            .any(|m| m.message.contains("fmi2Instantiate") && m.message.contains("GUID")),
        "{e}"
    );
    let mut args = fmu.instantiate_args("c");
    args.fmu_type = 0;
    let e = Instance::instantiate(fmu.binary(), &args).unwrap_err();
    assert!(
        e.messages.iter().any(|m| m.message.contains("fmuType = 0")),
        "{e}"
    );
    let mut args = fmu.instantiate_args("c");
    args.null_callbacks = true;
    assert!(Instance::instantiate(fmu.binary(), &args).is_err());
    // A correct call still works afterwards.
    assert!(fmu.instantiate("c").is_ok());
}

#[test]
fn calls_in_the_wrong_state_are_rejected_and_logged() {
    let fmu = controller();
    let u = vr(&fmu, "u");
    let inst = fmu.instantiate("c").unwrap();
    expect_error(inst.get_real(&[u]), &["fmi2GetReal", "Instantiated"]);
    expect_error(inst.do_step(0.0, 0.1), &["fmi2DoStep", "Instantiated"]);
    expect_error(
        inst.exit_initialization_mode(),
        &["fmi2ExitInitializationMode", "Instantiated"],
    );
    expect_error(inst.terminate(), &["fmi2Terminate"]);
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    expect_error(
        inst.setup_experiment(None, 0.0, None),
        &["fmi2SetupExperiment", "InitializationMode"],
    );
    expect_error(
        inst.enter_initialization_mode(),
        &["fmi2EnterInitializationMode"],
    );
    expect_error(inst.do_step(0.0, 0.1), &["fmi2DoStep"]);
    inst.exit_initialization_mode().unwrap();
    inst.do_step(0.0, 0.1).unwrap();
    inst.terminate().unwrap();
    expect_error(inst.do_step(0.1, 0.1), &["fmi2DoStep", "Terminated"]);
    expect_error(
        inst.set_real(&[vr(&fmu, "r")], &[1.0]),
        &["fmi2SetReal", "Terminated"],
    );
    // Getters stay allowed after terminate, and reset leads back to a fresh instance.
    assert!(inst.get_real(&[u]).is_ok());
    inst.reset().unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    inst.do_step(0.0, 0.1).unwrap();
}

#[test]
fn unknown_value_references_are_named() {
    let fmu = controller();
    let inst = stepping(&fmu, "c");
    expect_error(inst.get_real(&[0, 999]), &["fmi2GetReal", "999"]);
    expect_error(inst.set_real(&[999], &[1.0]), &["fmi2SetReal", "999"]);
    expect_error(inst.get_integer(&[77]), &["fmi2GetInteger", "77"]);
    expect_error(inst.get_boolean(&[55]), &["fmi2GetBoolean", "55"]);
    expect_error(inst.get_string(&[0]), &["fmi2GetString", "0"]);
    expect_error(inst.set_string(&[0], &["x"]), &["fmi2SetString", "0"]);
    inst.do_step(0.0, 0.1).unwrap();
}

#[test]
fn nan_inf_and_out_of_range_inputs_are_rejected_and_nothing_is_lost() {
    let fmu = controller();
    let (r, y, u) = (vr(&fmu, "r"), vr(&fmu, "y"), vr(&fmu, "u"));
    let inst = stepping(&fmu, "c");
    inst.set_real(&[r, y], &[0.5, 0.1]).unwrap();
    let before = inst.get_real(&[r, y, u]).unwrap();
    expect_error(
        inst.set_real(&[r, y], &[0.7, f64::NAN]),
        &["fmi2SetReal", "\"y\"", "NaN"],
    );
    expect_error(
        inst.set_real(&[y], &[f64::INFINITY]),
        &["fmi2SetReal", "inf"],
    );
    assert_eq!(
        inst.get_real(&[r, y, u]).unwrap(),
        before,
        "a rejected call changes nothing"
    );
    // Parameters: below the declared minimum, or a forbidden set while stepping.
    let fresh = fmu.instantiate("c2").unwrap();
    let q_order = vr(&fmu, "q_order");
    expect_error(
        fresh.set_integer(&[q_order], &[0]),
        &["fmi2SetInteger", "q_order", "outside"],
    );
    expect_error(
        fresh.set_real(&[vr(&fmu, "lambda")], &[-1.0]),
        &["lambda", "outside"],
    );
    expect_error(
        inst.set_real(&[vr(&fmu, "K")], &[2.0]),
        &["fmi2SetReal", "\"K\"", "tunable"],
    );
    expect_error(inst.set_real(&[u], &[2.0]), &["fmi2SetReal", "\"u\""]);
    expect_error(inst.set_integer(&[q_order], &[3]), &["q_order"]);
    // The instance continues as if nothing happened.
    inst.do_step(0.0, 0.01).unwrap();
}

#[test]
fn tunable_parameters_retune_while_stepping() {
    let fmu = controller();
    let (r, y, u) = (vr(&fmu, "r"), vr(&fmu, "y"), vr(&fmu, "u"));
    let inst = stepping(&fmu, "c");
    inst.set_real(&[r, y], &[0.5, 0.0]).unwrap();
    let u0 = inst.get_real(&[u]).unwrap()[0];
    // u(0) = c(∞)·r = T/(K λ)·r: retuning λ changes the feedthrough at once.
    assert!((u0 - 0.5 * 53.6 / (12.6 * 0.02)).abs() < 1e-9, "{u0}");
    inst.set_real(&[vr(&fmu, "lambda")], &[0.04]).unwrap();
    let u1 = inst.get_real(&[u]).unwrap()[0];
    assert!((u1 - 0.5 * 53.6 / (12.6 * 0.04)).abs() < 1e-9, "{u1}");
    inst.set_boolean(&[vr(&fmu, "dob_enabled")], &[false])
        .unwrap();
    inst.do_step(0.0, 0.01).unwrap();
}

#[test]
fn bad_steps_are_rejected_and_the_instance_goes_on() {
    let fmu = plant();
    let inst = stepping(&fmu, "p");
    expect_error(
        inst.do_step(0.0, 0.0),
        &["fmi2DoStep", "communicationStepSize = 0"],
    );
    expect_error(inst.do_step(0.0, -1.0), &["fmi2DoStep", "-1"]);
    expect_error(inst.do_step(0.0, f64::NAN), &["fmi2DoStep", "NaN"]);
    expect_error(
        inst.do_step(0.5, 0.1),
        &[
            "fmi2DoStep",
            "currentCommunicationPoint = 0.5",
            "current time 0",
        ],
    );
    inst.do_step(0.0, 0.1).unwrap();
    inst.do_step(0.1, 0.25).unwrap();
    expect_error(inst.do_step(0.35, 2000.0), &["stopTime"]);
    let t = inst.get_real_status(2).unwrap();
    assert!((t - 0.35).abs() < 1e-15, "last successful time {t}");
    assert_eq!(status(inst.get_status(0)).0, Status::Discard);
    assert!(!inst.get_boolean_status(3).unwrap());
}

#[test]
fn unsupported_calls_fail_loudly() {
    let fmu = controller();
    let inst = stepping(&fmu, "c");
    expect_error(
        inst.get_directional_derivative(2, 0, 1.0),
        &[
            "fmi2GetDirectionalDerivative",
            "providesDirectionalDerivative=false",
        ],
    );
    expect_error(inst.cancel_step(), &["fmi2CancelStep", "synchronously"]);
    // Input and output derivatives are supported to order 1; other orders, outputs given as
    // inputs and inputs asked for as outputs are refused by name.
    expect_error(
        inst.set_real_input_derivative(0, 2, 1.0),
        &["fmi2SetRealInputDerivatives", "order 2", "order 1 only"],
    );
    expect_error(
        inst.set_real_input_derivative(2, 1, 1.0),
        &["fmi2SetRealInputDerivatives", "\"u\"", "not an input"],
    );
    expect_error(
        inst.get_real_output_derivative(2, 2),
        &[
            "fmi2GetRealOutputDerivatives",
            "order 2",
            "maxOutputDerivativeOrder is 1",
        ],
    );
    expect_error(
        inst.get_real_output_derivative(0, 1),
        &["fmi2GetRealOutputDerivatives", "\"r\"", "not an output"],
    );
    expect_error(
        inst.set_real_input_derivative(0, 1, f64::NAN),
        &[
            "fmi2SetRealInputDerivatives",
            "\"r\"",
            "not a finite number",
        ],
    );
    expect_error(
        inst.set_real_input_derivative(999, 1, 1.0),
        &["fmi2SetRealInputDerivatives", "999"],
    );
    expect_error(
        inst.get_real_output_derivative(999, 1),
        &["fmi2GetRealOutputDerivatives", "999"],
    );
    inst.set_real_input_derivative(0, 1, 1.0).unwrap();
    inst.get_real_output_derivative(2, 1).unwrap();
    inst.do_step(0.0, 0.01).unwrap();
}

#[test]
fn null_arrays_with_a_length_are_rejected() {
    let fmu = controller();
    let inst = stepping(&fmu, "c");
    for (call, s) in inst.call_with_null_arrays() {
        assert_eq!(s, Status::Error, "{call}");
    }
    let log = inst.take_log();
    assert_logged(&log, &["fmi2GetReal", "NULL"]);
    assert_logged(&log, &["fmi2SetString", "NULL"]);
    inst.do_step(0.0, 0.01).unwrap();
}

#[test]
fn debug_logging_honours_categories() {
    let fmu = controller();
    let inst = stepping(&fmu, "c");
    expect_error(
        inst.set_debug_logging(true, &["logNonsense"]),
        &["fmi2SetDebugLogging", "logNonsense", "logCalls"],
    );
    inst.do_step(0.0, 0.01).unwrap();
    assert!(inst.take_log().is_empty(), "no debug messages unless asked");
    inst.set_debug_logging(true, &["logCalls"]).unwrap();
    inst.do_step(0.01, 0.01).unwrap();
    assert_logged(
        &inst.take_log(),
        &["fmi2DoStep", "currentCommunicationPoint=0.01"],
    );
    inst.set_debug_logging(false, &[]).unwrap();
    inst.do_step(0.02, 0.01).unwrap();
    assert!(inst.take_log().is_empty());
    // Switching the error category off silences error messages, not the status.
    inst.set_debug_logging(false, &["logStatusError"]).unwrap();
    let e = inst.do_step(0.0, 0.01).unwrap_err();
    assert_eq!(e.status, Status::Error);
    assert!(e.messages.is_empty());
}

#[test]
fn a_parameter_the_model_rejects_keeps_initialization_mode() {
    let fmu = controller();
    let inst = fmu.instantiate("c").unwrap();
    inst.set_real(&[vr(&fmu, "K")], &[0.0]).unwrap();
    inst.enter_initialization_mode().unwrap();
    expect_error(
        inst.exit_initialization_mode(),
        &["fmi2ExitInitializationMode", "gain", "initialization mode"],
    );
    inst.set_real(&[vr(&fmu, "K")], &[12.6]).unwrap();
    inst.exit_initialization_mode().unwrap();
    inst.do_step(0.0, 0.01).unwrap();
}

#[test]
fn strings_and_integer_getters_work() {
    let fmu = controller();
    let inst = stepping(&fmu, "c");
    assert_eq!(inst.get_integer(&[vr(&fmu, "q_order")]).unwrap(), vec![1]);
    assert_eq!(inst.get_boolean(&[0, 1]).unwrap(), vec![true, true]);
    assert_eq!(inst.get_real(&[]).unwrap(), Vec::<f64>::new());
}

#[test]
fn every_function_checks_the_state_it_is_called_in() {
    let fmu = controller();
    let (r, q, b) = (vr(&fmu, "r"), vr(&fmu, "q_order"), vr(&fmu, "dob_enabled"));
    // Instantiated: no getters, no stepping, no exit, no terminate, no status.
    let inst = fmu.instantiate("c").unwrap();
    expect_error(inst.get_real(&[r]), &["fmi2GetReal", "Instantiated"]);
    expect_error(inst.get_integer(&[q]), &["fmi2GetInteger", "Instantiated"]);
    expect_error(inst.get_boolean(&[b]), &["fmi2GetBoolean", "Instantiated"]);
    expect_error(inst.get_string(&[0]), &["fmi2GetString", "Instantiated"]);
    expect_error(
        inst.get_real_status(2),
        &["fmi2GetRealStatus", "Instantiated"],
    );
    expect_error(
        inst.get_boolean_status(3),
        &["fmi2GetBooleanStatus", "Instantiated"],
    );
    expect_error(inst.do_step(0.0, 0.1), &["fmi2DoStep", "Instantiated"]);
    expect_error(
        inst.exit_initialization_mode(),
        &["fmi2ExitInitializationMode", "Instantiated"],
    );
    expect_error(inst.terminate(), &["fmi2Terminate", "Instantiated"]);
    // Stepping: no setup, no enter/exit, no fixed parameters.
    let inst = stepping(&fmu, "c");
    expect_error(
        inst.setup_experiment(None, 0.0, None),
        &["fmi2SetupExperiment", "StepComplete"],
    );
    expect_error(
        inst.enter_initialization_mode(),
        &["fmi2EnterInitializationMode", "StepComplete"],
    );
    expect_error(
        inst.exit_initialization_mode(),
        &["fmi2ExitInitializationMode", "StepComplete"],
    );
    expect_error(
        inst.set_integer(&[q], &[2]),
        &["fmi2SetInteger", "q_order", "StepComplete"],
    );
    expect_error(
        inst.set_boolean(&[vr(&fmu, "feedback_from_model")], &[false]),
        &["fmi2SetBoolean", "feedback_from_model"],
    );
    // Terminated: no setters, no stepping, no second terminate; getters and state saving work.
    inst.terminate().unwrap();
    expect_error(inst.set_real(&[r], &[1.0]), &["fmi2SetReal", "Terminated"]);
    expect_error(
        inst.set_integer(&[q], &[1]),
        &["fmi2SetInteger", "Terminated"],
    );
    expect_error(
        inst.set_boolean(&[b], &[true]),
        &["fmi2SetBoolean", "Terminated"],
    );
    expect_error(inst.do_step(0.0, 0.1), &["fmi2DoStep", "Terminated"]);
    expect_error(inst.terminate(), &["fmi2Terminate", "Terminated"]);
    assert!(inst.get_real(&[r]).is_ok() && inst.get_fmu_state().is_ok());
}

/// `output` after two held steps of an instance that was first asked for output derivatives
/// under a slope of input `sloped` (then set back to 0), and of one never asked; `inputs` are
/// set in both.
fn held_after_asking(
    fmu: &quell_validate::import::Fmu,
    inputs: &[(&str, f64)],
    sloped: &str,
    output: &str,
) -> (f64, f64) {
    let (s, out) = (vr(fmu, sloped), vr(fmu, output));
    let asked = stepping(fmu, "asked");
    let plain = stepping(fmu, "plain");
    for inst in [&asked, &plain] {
        for (name, value) in inputs {
            inst.set_real(&[vr(fmu, name)], &[*value]).unwrap();
        }
    }
    asked
        .set_real_input_derivatives(&[s], &[1], &[3.0])
        .unwrap();
    let mut rate = [0.0];
    asked
        .get_real_output_derivatives(&[out], &[1], &mut rate)
        .unwrap();
    asked
        .set_real_input_derivatives(&[s], &[1], &[0.0])
        .unwrap();
    for inst in [&asked, &plain] {
        inst.do_step(0.0, 0.05).unwrap();
        inst.do_step(0.05, 0.05).unwrap();
    }
    let value = |inst: &Instance| inst.get_real(&[out]).unwrap()[0];
    (value(&asked), value(&plain))
}

#[test]
fn a_step_after_output_derivatives_under_a_slope_is_the_held_step() {
    // A master may ask for output derivatives under an input slope, then set the slope back
    // to 0 and step: the step must be the held one, as if the derivatives were never asked.
    let (a, p) = held_after_asking(&controller(), &[("r", 0.5), ("y", 0.1)], "y", "u");
    assert_eq!(a.to_bits(), p.to_bits(), "controller u: {a} vs {p}");
    let (a, p) = held_after_asking(&plant(), &[("u", 0.5), ("d1", 0.1)], "d1", "y");
    assert_eq!(a.to_bits(), p.to_bits(), "plant y: {a} vs {p}");
}
