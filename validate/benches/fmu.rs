//! `cargo bench -p quell-validate --bench fmu`: cost of the packaged FMUs per call, through the
//! C ABI (each binary dlopen'ed from its `.fmu`, as any importer does).
//!
//! For one FMU of every kind it prints ns per fmi2DoStep (inputs set once, a steady step),
//! ns per fmi2SetReal and fmi2GetReal of one Real, ns per exchange step (set every Real input,
//! get every Real output, step: what a master does), and for the nonlinear FMUs the internal
//! integrator steps per doStep (the `internal_steps` variable) and ns per internal step. Each
//! figure is the best of 5 runs (noise only adds time). Needs the packaged FMUs (scripts/package.sh);
//! `QUELL_BENCH_FILTER=MIMO` runs only the kinds whose label contains the text;
//! `QUELL_BENCH_FMUS=dir` takes the FMUs from `dir`; `QUELL_BENCH_STEP_ONLY=1` times the steps
//! alone, for an instruction count per doStep under a profiler (callgrind's inclusive
//! fmi2DoStep over 1.1 M linear or 27 500 nonlinear steps, one kind at a time), without the
//! 1.5 s of unmeasured steps that otherwise come before the first figure.

use quell_modeldescription::{Causality, Variability};
use quell_validate::import::{Fmu, Instance};
use std::path::PathBuf;
use std::time::Instant;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

struct Case {
    fmu: &'static str,
    label: &'static str,
    h: f64,
    settings: &'static [(&'static str, f64)],
}

const CASES: &[Case] = &[
    Case {
        fmu: "FopdtImcMdob.fmu",
        label: "SISO IMC (FOPDT)",
        h: 0.01,
        settings: &[("dob_enabled", 0.0)],
    },
    Case {
        fmu: "FopdtImcMdob.fmu",
        label: "SISO AADC (FOPDT, Q order 1)",
        h: 0.01,
        settings: &[("q_order", 1.0)],
    },
    Case {
        fmu: "FopdtImcMdob.fmu",
        label: "SISO MAADC (FOPDT, Q order 6)",
        h: 0.01,
        settings: &[("q_order", 6.0)],
    },
    Case {
        fmu: "TestProblemBMaadc.fmu",
        label: "SISO MAADC (spec, 3rd order)",
        h: 0.01,
        settings: &[],
    },
    Case {
        fmu: "FourTankDirect.fmu",
        label: "MIMO 2×2 direct decoupling IMC",
        h: 0.1,
        settings: &[],
    },
    Case {
        fmu: "WoodBerryInverted.fmu",
        label: "MIMO 2×2 inverted decoupling",
        h: 0.1,
        settings: &[],
    },
    Case {
        fmu: "ShellHeavyOilMaadc.fmu",
        label: "MIMO 3×3 IMC + DOB",
        h: 0.1,
        settings: &[],
    },
    Case {
        fmu: "FourTankVImc.fmu",
        label: "MIMO 2×2 V-structure IMC",
        h: 0.1,
        settings: &[],
    },
    Case {
        fmu: "FopdtPlant.fmu",
        label: "plant FOPDT",
        h: 0.01,
        settings: &[],
    },
    Case {
        fmu: "TestProblemA.fmu",
        label: "plant SISO spec",
        h: 0.01,
        settings: &[],
    },
    Case {
        fmu: "FourTank.fmu",
        label: "plant MIMO 2×2",
        h: 0.1,
        settings: &[],
    },
    Case {
        fmu: "ShellHeavyOilReal.fmu",
        label: "plant MIMO 3×3",
        h: 0.1,
        settings: &[],
    },
    Case {
        fmu: "Cstr.fmu",
        label: "plant nonlinear CSTR",
        h: 0.001,
        settings: &[],
    },
    Case {
        fmu: "CstrObserverDob.fmu",
        label: "nonlinear observer DOB (CSTR)",
        h: 0.001,
        settings: &[],
    },
    Case {
        fmu: "CstrMaadc.fmu",
        label: "nonlinear MAADC (CSTR)",
        h: 0.001,
        settings: &[],
    },
];

/// The best of the runs: timer noise and other load only ever add time.
fn best(v: Vec<f64>) -> f64 {
    v.into_iter().fold(f64::INFINITY, f64::min)
}

fn real_vrs(fmu: &Fmu, causality: Causality) -> Vec<u32> {
    fmu.description
        .model_variables
        .variables
        .iter()
        .filter(|v| {
            v.real.is_some()
                && v.causality() == causality
                && v.variability() == Variability::Continuous
        })
        .map(|v| v.value_reference)
        .collect()
}

fn ready(fmu: &Fmu, case: &Case) -> Instance {
    let inst = fmu.instantiate("bench").unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    for (name, value) in case.settings {
        let v = fmu
            .variable(name)
            .unwrap_or_else(|| panic!("{}: no {name}", case.fmu));
        let vr = [v.value_reference];
        if v.real.is_some() {
            inst.set_real(&vr, &[*value]).unwrap();
        } else if v.integer.is_some() {
            inst.set_integer(&vr, &[*value as i32]).unwrap();
        } else {
            inst.set_boolean(&vr, &[*value != 0.0]).unwrap();
        }
    }
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    inst
}

/// Steady inputs: small constant values (a loop near its operating point).
fn inputs(fmu: &Fmu) -> (Vec<u32>, Vec<f64>) {
    let vrs = real_vrs(fmu, Causality::Input);
    let values = fmu
        .description
        .model_variables
        .variables
        .iter()
        .filter(|v| vrs.contains(&v.value_reference) && v.real.is_some())
        .map(|v| v.real.as_ref().and_then(|r| r.start).unwrap_or(0.0) * 1.001 + 1e-3)
        .collect();
    (vrs, values)
}

fn time_per(iterations: usize, mut f: impl FnMut(usize)) -> f64 {
    let start = Instant::now();
    for i in 0..iterations {
        f(i);
    }
    start.elapsed().as_nanos() as f64 / iterations as f64
}

/// How long the first kind's steps run unmeasured before any figure is taken.
const WARM_UP: std::time::Duration = std::time::Duration::from_millis(1500);

/// Steps an instance of `case` for `time`, unmeasured.
fn warm_up(dir: &std::path::Path, case: &Case, time: std::time::Duration) {
    let fmu = Fmu::open(&dir.join(case.fmu)).expect("run scripts/package.sh first");
    let (in_vrs, in_values) = inputs(&fmu);
    let inst = ready(&fmu, case);
    inst.set_real(&in_vrs, &in_values).unwrap();
    let start = Instant::now();
    let mut n = 0u64;
    while start.elapsed() < time {
        for _ in 0..1000 {
            inst.do_step(n as f64 * case.h, case.h).unwrap();
            n += 1;
        }
    }
}

fn main() {
    // QUELL_BENCH_FMUS=dir benchmarks the FMUs of another build (one with line tables, for
    // a profiler).
    let dir = std::env::var_os("QUELL_BENCH_FMUS")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("target/fmus"));
    println!("| FMU kind | FMU | doStep ns | setReal ns | getReal ns | exchange step ns | internal steps per doStep | ns per internal step |");
    println!("|---|---|---:|---:|---:|---:|---:|---:|");
    // QUELL_BENCH_FILTER=text runs only the kinds whose label contains it.
    let filter = std::env::var("QUELL_BENCH_FILTER").unwrap_or_default();
    let step_only = std::env::var_os("QUELL_BENCH_STEP_ONLY").is_some();
    let selected: Vec<&Case> = CASES
        .iter()
        .filter(|c| c.label.contains(filter.as_str()))
        .collect();
    if let (Some(first), false) = (selected.first(), step_only) {
        // The core's clock and caches settle before the first figure (measured: the first
        // kind took twice its own time alone without this).
        warm_up(&dir, first, WARM_UP);
    }
    for case in selected {
        let fmu = Fmu::open(&dir.join(case.fmu)).expect("run scripts/package.sh first");
        let (in_vrs, in_values) = inputs(&fmu);
        let out_vrs = real_vrs(&fmu, Causality::Output);
        let internal = fmu.variable("internal_steps").map(|v| v.value_reference);
        let nonlinear = internal.is_some();
        let steps = if nonlinear { 5_000 } else { 200_000 };
        let mut step_ns = Vec::new();
        let mut set_ns = Vec::new();
        let mut get_ns = Vec::new();
        let mut exchange_ns = Vec::new();
        let mut per_step = Vec::new();
        for _ in 0..5 {
            let inst = ready(&fmu, case);
            inst.set_real(&in_vrs, &in_values).unwrap();
            // Warm up: fill dead-time buffers and the discretization cache.
            let warm = steps / 10;
            for n in 0..warm {
                inst.do_step(n as f64 * case.h, case.h).unwrap();
            }
            let t0 = warm as f64 * case.h;
            step_ns.push(time_per(steps, |n| {
                inst.do_step(t0 + n as f64 * case.h, case.h).unwrap();
            }));
            if let Some(vr) = internal {
                per_step.push(f64::from(inst.get_integer(&[vr]).unwrap()[0]));
            }
            if step_only {
                // For profiling the step alone.
                continue;
            }
            let first_in = in_vrs.first().copied();
            if let Some(vr) = first_in {
                let x = in_values[0];
                set_ns.push(time_per(1_000_000, |i| {
                    inst.set_real(&[vr], &[x + (i & 1) as f64 * 1e-9]).unwrap();
                }));
            }
            let mut out = vec![0.0; out_vrs.len()];
            get_ns.push(time_per(1_000_000, |_| {
                inst.get_real_into(&out_vrs[..1], &mut out[..1]).unwrap();
            }));
            let t1 = t0 + steps as f64 * case.h;
            let mut values = in_values.clone();
            exchange_ns.push(time_per(steps, |n| {
                values[0] = in_values[0] + (n & 1) as f64 * 1e-9;
                inst.set_real(&in_vrs, &values).unwrap();
                inst.get_real_into(&out_vrs, &mut out).unwrap();
                inst.do_step(t1 + n as f64 * case.h, case.h).unwrap();
            }));
        }
        let step = best(step_ns);
        let internal_text = if nonlinear {
            let n = best(per_step);
            (format!("{n:.0}"), format!("{:.0}", step / n.max(1.0)))
        } else {
            ("–".into(), "–".into())
        };
        println!(
            "| {} | {} | {:.0} | {} | {:.0} | {:.0} | {} | {} |",
            case.label,
            case.fmu,
            step,
            if set_ns.is_empty() {
                "–".to_string()
            } else {
                format!("{:.0}", best(set_ns))
            },
            best(get_ns.clone()),
            best(exchange_ns.clone()),
            internal_text.0,
            internal_text.1
        );
    }
}
