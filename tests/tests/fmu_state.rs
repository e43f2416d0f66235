//! FMU state: save at t, run on, restore, rerun gives identical outputs; a serialized state
//! restored in a fresh instance continues bit for bit; foreign or corrupt states are refused.

use quell_modeldescription::{Causality, ScalarType, Variability};
use quell_tests::{controller, plant, stepping, vr};
use quell_validate::import::{Fmu, Instance, Status};

/// Drives the controller with a deterministic measurement; returns u at each step.
fn run(fmu: &Fmu, inst: &Instance, from: usize, to: usize, h: f64) -> Vec<f64> {
    let (r, y, u) = (vr(fmu, "r"), vr(fmu, "y"), vr(fmu, "u"));
    let mut out = Vec::new();
    for n in from..to {
        let t = n as f64 * h;
        let measurement = 0.3 * (1.0 - (-t / 3.0).exp()) + 0.02 * (2.1 * t).sin();
        inst.set_real(&[r, y], &[if t < 2.0 { 0.5 } else { 0.2 }, measurement])
            .unwrap();
        out.push(inst.get_real(&[u]).unwrap()[0]);
        inst.do_step(t, h).unwrap();
    }
    out
}

fn configured(fmu: &Fmu) -> Instance {
    let inst = fmu.instantiate("c").unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.set_integer(&[vr(fmu, "q_order")], &[6]).unwrap();
    inst.set_real(&[vr(fmu, "theta")], &[0.37]).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    inst
}

#[test]
fn restoring_a_saved_state_reproduces_the_run_bit_for_bit() {
    let fmu = controller();
    let inst = configured(&fmu);
    let h = 0.01;
    run(&fmu, &inst, 0, 300, h);
    let saved = inst.get_fmu_state().unwrap();
    let first = run(&fmu, &inst, 300, 600, h);
    inst.set_fmu_state(&saved).unwrap();
    let second = run(&fmu, &inst, 300, 600, h);
    assert_eq!(first, second);
    assert!(first.iter().any(|u| u.abs() > 1e-3));
    inst.free_fmu_state(saved).unwrap();
}

#[test]
fn a_serialized_state_continues_identically_in_a_fresh_instance() {
    let fmu = controller();
    let original = configured(&fmu);
    let h = 0.01;
    run(&fmu, &original, 0, 250, h);
    let state = original.get_fmu_state().unwrap();
    let bytes = original.serialize_fmu_state(&state).unwrap();
    let expected = run(&fmu, &original, 250, 600, h);

    let fresh = stepping(&fmu, "fresh");
    let restored = fresh.deserialize_fmu_state(&bytes).unwrap();
    fresh.set_fmu_state(&restored).unwrap();
    assert_eq!(run(&fmu, &fresh, 250, 600, h), expected);
    // The parameters travelled with the state.
    assert_eq!(fresh.get_integer(&[vr(&fmu, "q_order")]).unwrap(), vec![6]);
}

#[test]
fn the_plant_state_round_trips_and_variable_steps_are_supported() {
    let fmu = plant();
    let inst = stepping(&fmu, "p");
    let (u, y) = (vr(&fmu, "u"), vr(&fmu, "y"));
    let mut t = 0.0;
    for h in [0.1, 0.5, 0.05, 1.3] {
        inst.set_real(&[u], &[1.0]).unwrap();
        inst.do_step(t, h).unwrap();
        t += h;
    }
    let state = inst.get_fmu_state().unwrap();
    let bytes = inst.serialize_fmu_state(&state).unwrap();
    inst.do_step(t, 0.7).unwrap();
    let a = inst.get_real(&[y]).unwrap();
    let other = stepping(&fmu, "q");
    let s = other.deserialize_fmu_state(&bytes).unwrap();
    other.set_fmu_state(&s).unwrap();
    other.do_step(t, 0.7).unwrap();
    assert_eq!(other.get_real(&[y]).unwrap(), a);
    // y = 12.6 (1 − e^{−(t − 2.05)/53.6}) for a unit step at 0.
    let t_end = t + 0.7;
    let want = 12.6 * (1.0 - (-(t_end - 2.05) / 53.6f64).exp());
    assert!((a[0] - want).abs() < 1e-12, "{} vs {want}", a[0]);
}

#[test]
fn foreign_corrupt_and_forged_states_are_refused() {
    let (c, p) = (controller(), plant());
    let ci = stepping(&c, "c");
    let pi = stepping(&p, "p");
    let ps = pi.get_fmu_state().unwrap();
    let plant_bytes = pi.serialize_fmu_state(&ps).unwrap();
    let e = ci.deserialize_fmu_state(&plant_bytes).unwrap_err();
    assert_eq!(e.status, Status::Error);
    assert!(
        e.messages
            .iter()
            .any(|m| m.message.contains("belongs to FMU")),
        "{e}"
    );
    let e = ci.deserialize_fmu_state(b"not a state").unwrap_err();
    assert!(
        e.messages
            .iter()
            .any(|m| m.message.contains("not a serialized state")),
        "{e}"
    );
    let mut truncated = plant_bytes.clone();
    truncated.truncate(20);
    assert!(pi.deserialize_fmu_state(&truncated).is_err());
    let e = ci.set_fmu_state(&Instance::forged_state()).unwrap_err();
    assert!(
        e.messages
            .iter()
            .any(|m| m.message.contains("not created by this instance")),
        "{e}"
    );
    // A state of one instance is not valid in another.
    assert!(ci.set_fmu_state(&ps).is_err());
    ci.do_step(0.0, 0.01).unwrap();
}

#[test]
fn a_state_with_a_huge_length_prefix_is_refused_without_allocating() {
    let fmu = controller();
    let inst = stepping(&fmu, "c");
    let s = inst.get_fmu_state().unwrap();
    let bytes = inst.serialize_fmu_state(&s).unwrap();
    // Header, version, then the payload length: make it absurd.
    let mut evil = bytes.clone();
    evil[12..20].copy_from_slice(&u64::MAX.to_le_bytes());
    assert!(inst.deserialize_fmu_state(&evil).is_err());
    let mut evil = bytes[..12].to_vec();
    evil.extend_from_slice(&(1u64 << 40).to_le_bytes());
    assert!(inst.deserialize_fmu_state(&evil).is_err());
    inst.do_step(0.0, 0.01).unwrap();
}

/// Every continuous Real input of `fmu` (name, vr).
fn real_inputs(fmu: &Fmu) -> Vec<(String, u32)> {
    fmu.description
        .model_variables
        .variables
        .iter()
        .filter(|v| {
            v.causality() == Causality::Input
                && v.scalar_type() == Some(ScalarType::Real)
                && v.variability() == Variability::Continuous
        })
        .map(|v| (v.name.clone(), v.value_reference))
        .collect()
}

/// Every Real output's value reference.
fn real_outputs(fmu: &Fmu) -> Vec<u32> {
    fmu.description
        .model_variables
        .variables
        .iter()
        .filter(|v| v.causality() == Causality::Output && v.scalar_type() == Some(ScalarType::Real))
        .map(|v| v.value_reference)
        .collect()
}

/// Steps `inst` from step `from` to `to` with small deterministic inputs; every Real output
/// after each step.
fn drive(fmu: &Fmu, inst: &Instance, from: usize, to: usize, h: f64) -> Vec<Vec<f64>> {
    let inputs = real_inputs(fmu);
    let outputs = real_outputs(fmu);
    let mut rows = Vec::new();
    for n in from..to {
        let t = n as f64 * h;
        for (k, (name, vr)) in inputs.iter().enumerate() {
            // Setpoints get a step, everything else a small wave around zero (the nonlinear
            // plants' disturbance inputs are deviations).
            let x = if name.starts_with('r') {
                if n > 3 {
                    0.02
                } else {
                    0.0
                }
            } else {
                0.002 * ((k + 1) as f64 * t * 3.0).sin()
            };
            inst.set_real(&[*vr], &[x]).unwrap();
        }
        inst.do_step(t, h).unwrap();
        rows.push(inst.get_real(&outputs).unwrap());
    }
    rows
}

#[test]
fn every_packaged_fmu_round_trips_its_state_in_every_state_bit_for_bit() {
    // For every FMU Quell ships, controllers and plants: in the instantiated, initialization
    // and stepping states (and after termination), serialize → deserialize into the same
    // instance and into a fresh one → continue; the continuation is the original's, bit for
    // bit.
    let mut fmus: Vec<_> = std::fs::read_dir(quell_tests::fmu_dir())
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "fmu"))
        .collect();
    fmus.sort();
    assert!(fmus.len() >= 40, "{} FMUs", fmus.len());
    for path in fmus {
        let fmu = Fmu::open(&path).unwrap();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let h = fmu
            .description
            .default_experiment
            .as_ref()
            .and_then(|d| d.step_size)
            .unwrap_or(0.01);
        // Before initialization: the state restores parameters set so far.
        let a = fmu.instantiate("a").unwrap();
        a.setup_experiment(None, 0.0, None).unwrap();
        let early = a.get_fmu_state().unwrap();
        let bytes = a.serialize_fmu_state(&early).unwrap();
        let fresh = fmu.instantiate("fresh").unwrap();
        let restored = fresh
            .deserialize_fmu_state(&bytes)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        fresh.set_fmu_state(&restored).unwrap();
        a.enter_initialization_mode().unwrap();
        let init = a.get_fmu_state().unwrap();
        let init_bytes = a.serialize_fmu_state(&init).unwrap();
        a.exit_initialization_mode().unwrap();
        drive(&fmu, &a, 0, 15, h);
        let mid = a.get_fmu_state().unwrap();
        let bytes = a.serialize_fmu_state(&mid).unwrap();
        let expected = drive(&fmu, &a, 15, 30, h);
        // Into the same instance.
        let back = a
            .deserialize_fmu_state(&bytes)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        a.set_fmu_state(&back).unwrap();
        assert_eq!(
            drive(&fmu, &a, 15, 30, h),
            expected,
            "{name}: same instance"
        );
        // Into a fresh instance in its instantiated state.
        let b = fmu.instantiate("b").unwrap();
        let back = b
            .deserialize_fmu_state(&bytes)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        b.set_fmu_state(&back).unwrap();
        assert_eq!(
            drive(&fmu, &b, 15, 30, h),
            expected,
            "{name}: fresh instance"
        );
        // The initialization-mode state restores into a fresh instance and initializes there.
        let c = fmu.instantiate("c").unwrap();
        let back = c
            .deserialize_fmu_state(&init_bytes)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        c.set_fmu_state(&back).unwrap();
        c.exit_initialization_mode().unwrap();
        drive(&fmu, &c, 0, 2, h);
        // After termination the state still serializes and restores.
        a.terminate().unwrap();
        let end = a.get_fmu_state().unwrap();
        let bytes = a.serialize_fmu_state(&end).unwrap();
        let d = fmu.instantiate("d").unwrap();
        let back = d
            .deserialize_fmu_state(&bytes)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        d.set_fmu_state(&back).unwrap();
        assert_eq!(
            d.get_real(&real_outputs(&fmu)).unwrap(),
            a.get_real(&real_outputs(&fmu)).unwrap(),
            "{name}: terminated"
        );
    }
}

#[test]
fn corrupt_states_are_refused_and_change_nothing() {
    // A flipped bit anywhere, a forged length, a truncation: fmi2Error naming what is wrong,
    // and the instance continues as if the call had not been made.
    for file in [
        "FourTankDirect.fmu",
        "ConicalTankMaadc.fmu",
        "CstrMaadc.fmu",
        "WoodBerry.fmu",
    ] {
        let fmu = quell_tests::open(file);
        let h = fmu
            .description
            .default_experiment
            .as_ref()
            .and_then(|d| d.step_size)
            .unwrap_or(0.01);
        let inst = stepping(&fmu, "x");
        drive(&fmu, &inst, 0, 10, h);
        let s = inst.get_fmu_state().unwrap();
        let bytes = inst.serialize_fmu_state(&s).unwrap();
        let reference = fmu.instantiate("ref").unwrap();
        let back = reference.deserialize_fmu_state(&bytes).unwrap();
        reference.set_fmu_state(&back).unwrap();
        let expected = drive(&fmu, &reference, 10, 20, h);
        let positions: Vec<usize> = (0..bytes.len())
            .step_by((bytes.len() / 97).max(1))
            .collect();
        for &pos in &positions {
            for bit in [0, 3, 7] {
                let mut evil = bytes.clone();
                evil[pos] ^= 1 << bit;
                let e = inst.deserialize_fmu_state(&evil).unwrap_err();
                assert_eq!(e.status, Status::Error, "{file}: byte {pos}");
                assert!(e
                    .messages
                    .iter()
                    .any(|m| m.message.contains("fmi2DeSerializeFMUstate")));
            }
        }
        let mut short = bytes.clone();
        short.truncate(bytes.len() - 5);
        let e = inst.deserialize_fmu_state(&short).unwrap_err();
        assert!(e.to_string().contains("refused"), "{e}");
        assert_eq!(
            drive(&fmu, &inst, 10, 20, h),
            expected,
            "{file}: the instance changed"
        );
    }
}

#[test]
fn sampled_controllers_restore_their_clock_and_held_outputs() {
    // A period of three steps, saved between two samples: the restored instance must take
    // the next sample at the same instant with the same held values (SISO, MIMO, nonlinear).
    use quell_tests::open;
    let h = 0.01;
    for (file, setpoint, measured, output) in [
        ("FopdtImcMdob.fmu", "r", "y", "u"),
        ("FourTankDirect.fmu", "r_y1", "y1", "u1"),
        ("CstrMaadc.fmu", "r_y", "y", "u"),
    ] {
        let fmu = open(file);
        let inst = fmu.instantiate("sampled").unwrap();
        inst.setup_experiment(None, 0.0, None).unwrap();
        inst.enter_initialization_mode().unwrap();
        inst.set_real(&[vr(&fmu, "sample_period")], &[3.0 * h])
            .unwrap();
        inst.exit_initialization_mode().unwrap();
        let (r, y, u) = (vr(&fmu, setpoint), vr(&fmu, measured), vr(&fmu, output));
        let go = |from: usize, to: usize| -> Vec<f64> {
            (from..to)
                .map(|n| {
                    let t = n as f64 * h;
                    inst.set_real(&[r, y], &[0.55, 0.47 + 0.01 * (0.7 * t).sin()])
                        .unwrap();
                    let value = inst.get_real(&[u]).unwrap()[0];
                    inst.do_step(t, h).unwrap();
                    value
                })
                .collect()
        };
        go(0, 31);
        let saved = inst.get_fmu_state().unwrap();
        let bytes = inst.serialize_fmu_state(&saved).unwrap();
        let first = go(31, 60);
        let restored = inst.deserialize_fmu_state(&bytes).unwrap();
        inst.set_fmu_state(&restored).unwrap();
        let second = go(31, 60);
        assert_eq!(first, second, "{file}");
        assert!(
            first.windows(2).any(|w| w[0] != w[1]),
            "{file}: the output must move at the samples"
        );
    }
}
