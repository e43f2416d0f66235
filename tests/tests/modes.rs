//! Operating modes of the SISO controller FMUs through the C ABI: in manual the plant input
//! is u_manual exactly and the controller tracks it; switching to automatic, and switching
//! the DOB on or off while running, leave the plant input continuous (jump ≤ 10⁻⁹ at an
//! unchanged error) for every SISO kind (IMC, AADC, MAADC; the FOPDT FMU and the spec-driven
//! ones, the integrating inverse of the mass-spring included) and for the nonlinear IMC and
//! MAADC, continuous and sampled.

use quell_tests::{open, vr};
use quell_validate::import::{Fmu, Instance};

const H: f64 = 0.01;

/// An instance in the stepping state with Boolean parameters `settings` and Real variables
/// `reals` set during initialization.
fn start(fmu: &Fmu, settings: &[(&str, bool)], reals: &[(&str, f64)]) -> Instance {
    let inst = fmu.instantiate("modes").unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    for (name, value) in settings {
        inst.set_boolean(&[vr(fmu, name)], &[*value]).unwrap();
    }
    for (name, value) in reals {
        inst.set_real(&[vr(fmu, name)], &[*value]).unwrap();
    }
    inst.exit_initialization_mode().unwrap();
    inst
}

struct Loop<'a> {
    fmu: &'a Fmu,
    inst: Instance,
    t: f64,
}

impl Loop<'_> {
    fn u(&self) -> f64 {
        self.inst.get_real(&[vr(self.fmu, "u")]).unwrap()[0]
    }

    fn steps(&mut self, n: usize, each: impl Fn(&Self)) {
        for _ in 0..n {
            self.inst.do_step(self.t, H).unwrap();
            self.t += H;
            each(self);
        }
    }

    fn set_auto(&self, auto: bool) {
        self.inst
            .set_boolean(&[vr(self.fmu, "auto")], &[auto])
            .unwrap();
    }
}

/// Runs automatic → manual → automatic → DOB switched → switched back, at a constant error,
/// and returns the largest jump of the plant input at the switches.
fn largest_jump(file: &str, settings: &[(&str, bool)], r: f64, y: f64, u_manual: f64) -> f64 {
    largest_jump_with(file, settings, &[], (r, y, u_manual))
}

/// [`largest_jump`] with Real parameters `reals` too; the setpoint is `r` or, for the
/// nonlinear FMUs, `r_y`.
fn largest_jump_with(
    file: &str,
    settings: &[(&str, bool)],
    reals: &[(&str, f64)],
    (r, y, u_manual): (f64, f64, f64),
) -> f64 {
    let fmu = open(file);
    let inst = start(&fmu, settings, reals);
    let mut lp = Loop {
        fmu: &fmu,
        inst,
        t: 0.0,
    };
    let setpoint = if suffixes(&fmu, "r_").is_empty() {
        "r"
    } else {
        "r_y"
    };
    lp.inst
        .set_real(&[vr(&fmu, setpoint), vr(&fmu, "y")], &[r, y])
        .unwrap();
    lp.steps(200, |_| {});
    let automatic = lp.u();
    // Manual: the plant input is u_manual exactly, whatever the controller would do.
    lp.set_auto(false);
    lp.inst
        .set_real(&[vr(&fmu, "u_manual")], &[u_manual])
        .unwrap();
    assert!(
        (automatic - u_manual).abs() > 1e-3 * (1.0 + u_manual.abs()),
        "{file}: the switch must be a real one ({automatic} in automatic)"
    );
    lp.steps(300, |l| {
        assert_eq!(l.u(), u_manual, "{file} in manual at t = {}", l.t)
    });
    let mut worst = 0.0f64;
    let mut jump = |lp: &Loop, change: &dyn Fn(&Loop)| {
        let before = lp.u();
        change(lp);
        let after = lp.u();
        worst = worst.max((after - before).abs() / (1.0 + before.abs()));
    };
    jump(&lp, &|l| l.set_auto(true));
    lp.steps(100, |_| {});
    let dob = vr(&fmu, "dob_enabled");
    let on = lp.inst.get_boolean(&[dob]).unwrap()[0];
    jump(&lp, &|l| {
        l.inst.set_boolean(&[dob], &[!on]).unwrap();
    });
    lp.steps(100, |_| {});
    jump(&lp, &|l| {
        l.inst.set_boolean(&[dob], &[on]).unwrap();
    });
    lp.steps(10, |_| {});
    worst
}

#[test]
fn every_siso_kind_switches_modes_and_the_dob_without_a_bump() {
    // (FMU, Boolean parameters): IMC, AADC, MAADC of the FOPDT FMU and the spec-driven ones.
    let cases: &[(&str, &[(&str, bool)])] = &[
        ("FopdtImcMdob.fmu", &[("dob_enabled", false)]),
        ("FopdtImcMdob.fmu", &[("feedback_from_model", false)]),
        ("FopdtImcMdob.fmu", &[]),
        ("ConicalTankMaadc.fmu", &[]),
        ("TestProblemBAadc.fmu", &[]),
        ("TestProblemBMaadc.fmu", &[("dob_enabled", false)]),
        ("TestProblemAAadc.fmu", &[]),
        ("MassSpringAadc.fmu", &[]),
    ];
    for (file, settings) in cases {
        let jump = largest_jump(file, settings, 0.5, 0.2, 0.37);
        println!("{file} {settings:?}: largest relative jump {jump:e}");
        assert!(jump <= 1e-9, "{file} {settings:?}: jump {jump}");
    }
}

#[test]
fn the_nonlinear_imc_and_maadc_switch_modes_and_the_dob_without_a_bump() {
    // The §9.4 CSTR controller as MAADC and as IMC alone, continuous and sampled (T = 0.05 s,
    // five communication steps; the switches fall on sample instants, where a sampled
    // controller takes them).
    type Settings<'a> = (&'a [(&'a str, bool)], &'a [(&'a str, f64)]);
    let cases: &[Settings] = &[
        (&[], &[]),
        (&[("dob_enabled", false)], &[]),
        (&[], &[("sample_period", 0.05)]),
        (&[("dob_enabled", false)], &[("sample_period", 0.05)]),
    ];
    for (settings, reals) in cases {
        let jump = largest_jump_with("CstrMaadc.fmu", settings, reals, (0.5, 0.47, 0.6));
        println!("CstrMaadc {settings:?} {reals:?}: largest relative jump {jump:e}");
        assert!(
            jump <= 1e-9,
            "CstrMaadc {settings:?} {reals:?}: jump {jump}"
        );
    }
}

#[test]
fn the_nonlinear_maadc_started_at_an_operating_point_stays_there() {
    // The CSTR at rest under u = 0.35 (x2 = y_s); the controller started there with r = y = y_s
    // keeps u = 0.35, continuous and sampled. The steady output is found by integrating the
    // plant model here.
    use quell_control::nonlinear::builtin::Builtin;
    use quell_control::nonlinear::integrate::{integrate, Tolerance};
    use quell_control::nonlinear::ControlAffine;
    let model = Builtin::named("cstr").unwrap();
    let mut x = model.initial_state();
    integrate(
        |x| model.derivative(x, &[0.35]),
        &mut x,
        300.0,
        0.0,
        &Tolerance::default(),
    )
    .unwrap();
    let y_s = model.h(&x)[0];
    for period in [0.0, 0.05] {
        let fmu = open("CstrMaadc.fmu");
        let reals = [
            ("u_start", 0.35),
            ("y_start", y_s),
            ("sample_period", period),
            ("r_y", y_s),
            ("y", y_s),
        ];
        let inst = start(&fmu, &[("steady_start", true)], &reals);
        let mut t = 0.0;
        for k in 0..1000 {
            let u = inst.get_real(&[vr(&fmu, "u")]).unwrap()[0];
            assert!(
                (u - 0.35).abs() <= 1e-9,
                "period {period}: u = {u} at step {k}"
            );
            inst.do_step(t, 0.01).unwrap();
            t += 0.01;
        }
    }
}

#[test]
fn in_manual_the_dob_sees_the_applied_input() {
    // The FOPDT controller in manual with y at the model's steady response to u_manual: the
    // estimate goes to 0 (no disturbance), as the DOB compares y with the applied input.
    let fmu = open("FopdtImcMdob.fmu");
    let inst = start(&fmu, &[], &[]);
    let mut lp = Loop {
        fmu: &fmu,
        inst,
        t: 0.0,
    };
    lp.set_auto(false);
    let u_manual = 0.05;
    lp.inst
        .set_real(
            &[vr(&fmu, "u_manual"), vr(&fmu, "y"), vr(&fmu, "r")],
            &[u_manual, 12.6 * u_manual, 0.3],
        )
        .unwrap();
    // Start the estimate's history at the same input: the dead time and filters settle.
    lp.steps(20000, |_| {});
    let d_hat = lp.inst.get_real(&[vr(&fmu, "d_hat")]).unwrap()[0];
    assert!(d_hat.abs() < 1e-6, "d_hat = {d_hat}");
}

/// The names of `fmu`'s variables that start with `prefix`, without it.
fn suffixes(fmu: &Fmu, prefix: &str) -> Vec<String> {
    fmu.description
        .model_variables
        .variables
        .iter()
        .filter_map(|v| v.name.strip_prefix(prefix).map(str::to_string))
        .collect()
}

#[test]
fn mimo_controllers_started_at_an_operating_point_stay_there() {
    // Every MIMO kind: direct (IMC), inverted (C and K), V structure, with the MIMO DOB and
    // with the improved DOB. Inputs r = y = y_start; the plant inputs stay at u_start.
    // The DOB kinds also with the DOB switched off (the observer still estimating).
    for (file, dob) in [
        ("FourTankDirect.fmu", true),
        ("WoodBerryInverted.fmu", true),
        ("FourTankVImc.fmu", true),
        ("ShellHeavyOilMaadc.fmu", true),
        ("GrindingCircuitMaadc.fmu", true),
        ("ShellHeavyOilMaadc.fmu", false),
        ("GrindingCircuitMaadc.fmu", false),
    ] {
        let fmu = open(file);
        let (inputs, outputs) = (suffixes(&fmu, "u_start_"), suffixes(&fmu, "y_start_"));
        let u0: Vec<f64> = (0..inputs.len()).map(|j| 0.3 - 0.25 * j as f64).collect();
        let y0: Vec<f64> = (0..outputs.len()).map(|i| 1.0 + 0.5 * i as f64).collect();
        let inst = fmu.instantiate("start").unwrap();
        inst.setup_experiment(None, 0.0, None).unwrap();
        inst.enter_initialization_mode().unwrap();
        for (j, u) in inputs.iter().enumerate() {
            inst.set_real(&[vr(&fmu, &format!("u_start_{u}"))], &[u0[j]])
                .unwrap();
        }
        for (i, y) in outputs.iter().enumerate() {
            inst.set_real(&[vr(&fmu, &format!("y_start_{y}"))], &[y0[i]])
                .unwrap();
            inst.set_real(&[vr(&fmu, &format!("r_{y}")), vr(&fmu, y)], &[y0[i], y0[i]])
                .unwrap();
        }
        inst.set_boolean(&[vr(&fmu, "steady_start")], &[true])
            .unwrap();
        if !dob {
            inst.set_boolean(&[vr(&fmu, "dob_enabled")], &[false])
                .unwrap();
        }
        inst.exit_initialization_mode().unwrap();
        let u_vrs: Vec<u32> = inputs.iter().map(|u| vr(&fmu, u)).collect();
        let mut t = 0.0;
        for k in 0..2000 {
            let u = inst.get_real(&u_vrs).unwrap();
            for (j, (got, want)) in u.iter().zip(&u0).enumerate() {
                assert!(
                    (got - want).abs() <= 1e-9,
                    "{file}: {} = {got} at step {k}, started at {want}",
                    inputs[j]
                );
            }
            inst.do_step(t, 0.05).unwrap();
            t += 0.05;
        }
    }
}

#[test]
fn mimo_controllers_switch_from_manual_to_automatic_without_a_bump() {
    let mut with_dob = 0;
    for file in [
        "FourTankDirect.fmu",
        "WoodBerryInverted.fmu",
        "FourTankVImc.fmu",
        "ShellHeavyOilMaadc.fmu",
        "GrindingCircuitMaadc.fmu",
        "WoodBerryQibing.fmu",
    ] {
        let fmu = open(file);
        let (inputs, outputs) = (suffixes(&fmu, "u_manual_"), suffixes(&fmu, "y_start_"));
        let inst = start(&fmu, &[], &[]);
        for (i, y) in outputs.iter().enumerate() {
            let value = 0.4 + 0.1 * i as f64;
            inst.set_real(
                &[vr(&fmu, &format!("r_{y}")), vr(&fmu, y)],
                &[value + 0.2, value],
            )
            .unwrap();
        }
        let u_vrs: Vec<u32> = inputs.iter().map(|u| vr(&fmu, u)).collect();
        let mut t = 0.0;
        let run = |n: usize, t: &mut f64| {
            for _ in 0..n {
                inst.do_step(*t, 0.05).unwrap();
                *t += 0.05;
            }
        };
        run(100, &mut t);
        let automatic = inst.get_real(&u_vrs).unwrap();
        let manual: Vec<f64> = (0..inputs.len()).map(|j| 0.1 + 0.2 * j as f64).collect();
        inst.set_boolean(&[vr(&fmu, "auto")], &[false]).unwrap();
        for (j, u) in inputs.iter().enumerate() {
            inst.set_real(&[vr(&fmu, &format!("u_manual_{u}"))], &[manual[j]])
                .unwrap();
        }
        assert!(
            automatic
                .iter()
                .zip(&manual)
                .any(|(a, m)| (a - m).abs() > 1e-3),
            "{file}: a real switch"
        );
        for _ in 0..200 {
            assert_eq!(inst.get_real(&u_vrs).unwrap(), manual, "{file} in manual");
            run(1, &mut t);
        }
        let before = inst.get_real(&u_vrs).unwrap();
        inst.set_boolean(&[vr(&fmu, "auto")], &[true]).unwrap();
        let after = inst.get_real(&u_vrs).unwrap();
        let jump = |before: &[f64], after: &[f64]| {
            before
                .iter()
                .zip(after)
                .map(|(b, a)| (a - b).abs() / (1.0 + b.abs()))
                .fold(0.0f64, f64::max)
        };
        println!(
            "{file} to automatic: largest relative jump {:e}",
            jump(&before, &after)
        );
        assert!(
            jump(&before, &after) <= 1e-9,
            "{file}: {before:?} -> {after:?}"
        );
        run(50, &mut t);
        assert!(inst.get_real(&u_vrs).unwrap().iter().all(|u| u.is_finite()));
        // The DOB switched off and on again while running (the kinds that have one).
        if !suffixes(&fmu, "d_hat_").is_empty() {
            with_dob += 1;
            let dob = vr(&fmu, "dob_enabled");
            let d_vrs: Vec<u32> = inputs
                .iter()
                .map(|u| vr(&fmu, &format!("d_hat_{u}")))
                .collect();
            for on in [false, true] {
                let before = inst.get_real(&u_vrs).unwrap();
                let d_hat = inst.get_real(&d_vrs).unwrap();
                assert!(
                    d_hat.iter().any(|d| d.abs() > 1e-4),
                    "{file}: the switch must be a real one (D̂ = {d_hat:?})"
                );
                inst.set_boolean(&[dob], &[on]).unwrap();
                let after = inst.get_real(&u_vrs).unwrap();
                println!(
                    "{file} DOB {on}: largest relative jump {:e}",
                    jump(&before, &after)
                );
                assert!(
                    jump(&before, &after) <= 1e-9,
                    "{file}, DOB {on}: {before:?} -> {after:?}"
                );
                run(50, &mut t);
            }
        }
    }
    assert_eq!(
        with_dob, 2,
        "the MIMO DOB kinds: full (Shell) and improved (grinding)"
    );
}

#[test]
fn the_fopdt_controller_started_at_an_operating_point_stays_there_continuous_and_sampled_zoh_and_tustin(
) {
    // The §4.3 default design (K = 12.6): u0 = 0.03 with y0 = 0.5 (not K·u0: the DOB takes
    // the difference as a disturbance), inputs r = y = y0.
    for (period, tustin) in [(0.0, false), (0.05, false), (0.05, true)] {
        let fmu = open("FopdtImcMdob.fmu");
        let reals = [
            ("u_start", 0.03),
            ("y_start", 0.5),
            ("sample_period", period),
            ("r", 0.5),
            ("y", 0.5),
        ];
        let inst = start(&fmu, &[("steady_start", true), ("tustin", tustin)], &reals);
        let mut t = 0.0;
        for k in 0..2000 {
            let u = inst.get_real(&[vr(&fmu, "u")]).unwrap()[0];
            assert!(
                (u - 0.03).abs() <= 1e-9,
                "period {period}, Tustin {tustin}: u = {u} at step {k}"
            );
            inst.do_step(t, 0.01).unwrap();
            t += 0.01;
        }
    }
}
