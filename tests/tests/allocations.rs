//! A steady FMU step allocates nothing: for every linear FMU kind (the two built-in models and
//! every shipped linear controller and plant spec), a counting global allocator sees zero heap
//! allocations over 1000 steady exchange steps (set every Real input, get every Real output,
//! fmi2DoStep; every other step also sets every input's derivative and gets every output's),
//! after a warm-up that fills the dead-time buffers. The instances are the
//! runtime's own (`quell_fmu::instance::Instance`, what the C boundary calls), built in this
//! process so that the allocator sees the model's code. The nonlinear kinds (their adaptive
//! integration included) are held to the same rule over 100 steps; the count per internal
//! integrator step is printed.

use quell_fmu::instance::Instance;
use quell_fmu::{Config, Model, Status};
use quell_modeldescription::{Causality, Variability};
use quell_tests::root;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;

struct Counting;

thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ON.with(Cell::get) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if ON.with(Cell::get) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Allocations made on this thread while `f` runs.
fn allocations(f: impl FnOnce()) -> usize {
    COUNT.with(|c| c.set(0));
    ON.with(|o| o.set(true));
    f();
    ON.with(|o| o.set(false));
    COUNT.with(Cell::get)
}

/// An instance of `M` for the spec `text` (None: a built-in model), stepping at t = 0.
fn instance<M: Model>(text: Option<&str>, dir: &Path) -> Instance<M> {
    let resources = dir.join("resources");
    std::fs::create_dir_all(&resources).unwrap();
    let config = match text {
        Some(text) => {
            std::fs::write(resources.join("spec.toml"), text).unwrap();
            <M::Config as Config>::parse(text).unwrap()
        }
        None => <M::Config as Config>::fixed().unwrap(),
    };
    let guid = quell_fmu::describe::guid::<M>(&config);
    let uri = format!("file://{}", resources.display());
    let mut inst = Instance::<M>::new("alloc", &guid, &uri, Box::new(|_, _, _| {}), false).unwrap();
    assert_eq!(inst.setup_experiment(None, 0.0, None), Status::Ok);
    assert_eq!(inst.enter_initialization_mode(), Status::Ok);
    assert_eq!(inst.exit_initialization_mode(), Status::Ok);
    inst
}

/// Real inputs (with their start values) and outputs of `M`'s description, by value
/// reference, and the `internal_steps` counter if there is one.
fn reals<M: Model>(config: &M::Config) -> (Vec<(u32, f64)>, Vec<u32>, Option<u32>) {
    let md = quell_fmu::describe::model_description::<M>(config, None);
    let vars = &md.model_variables.variables;
    let inputs = vars
        .iter()
        .filter(|v| v.real.is_some() && v.causality() == Causality::Input)
        .filter(|v| v.variability() == Variability::Continuous)
        .map(|v| {
            (
                v.value_reference,
                v.real.as_ref().and_then(|r| r.start).unwrap_or(0.0),
            )
        })
        .collect();
    let outputs = vars
        .iter()
        .filter(|v| v.real.is_some() && v.causality() == Causality::Output)
        .map(|v| v.value_reference)
        .collect();
    let internal = vars
        .iter()
        .find(|v| v.name == "internal_steps")
        .map(|v| v.value_reference);
    (inputs, outputs, internal)
}

/// Allocations over `steps` exchange steps of step `h` after `warm` warm-up steps, and the
/// internal integrator steps taken in them (0 for the linear kinds).
fn steady<M: Model>(text: Option<&str>, h: f64, warm: usize, steps: usize) -> (usize, usize) {
    let dir = tempfile::tempdir().unwrap();
    let mut inst = instance::<M>(text, dir.path());
    let config = match text {
        Some(t) => <M::Config as Config>::parse(t).unwrap(),
        None => <M::Config as Config>::fixed().unwrap(),
    };
    let (inputs, outputs, internal) = reals::<M>(&config);
    let vrs: Vec<u32> = inputs.iter().map(|(vr, _)| *vr).collect();
    let mut out = vec![0.0; outputs.len()];
    let mut rates = vec![0.0; outputs.len()];
    let (mut slopes, input_orders) = (vec![0.0; vrs.len()], vec![1; vrs.len()]);
    let output_orders = vec![1; outputs.len()];
    let mut count = [0i32];
    let mut t = 0.0;
    let mut internal_steps = 0;
    let mut step = |inst: &mut Instance<M>, n: usize, t: &mut f64, internal_steps: &mut usize| {
        // Inputs that change every step around their start values (a held value would let
        // caches hide work).
        let phase = n as f64 * 0.01;
        let set = inst.set_real(&vrs, |k| {
            let start = inputs[k].1;
            start + 1e-3 * start.abs().max(1.0) * (1.0 + (phase + k as f64).sin())
        });
        assert_eq!(set, Status::Ok);
        if n % 2 == 1 {
            // Every other step ramps its inputs, as a master with second-order coupling
            // does: input slopes in, output derivatives out.
            for (k, slope) in slopes.iter_mut().enumerate() {
                *slope = 1e-3 * inputs[k].1.abs().max(1.0) * (phase + k as f64).cos();
            }
            let set = inst.set_real_input_derivatives(&vrs, &input_orders, &slopes);
            assert_eq!(set, Status::Ok);
            let got = inst.get_real_output_derivatives(&outputs, &output_orders, &mut rates);
            assert_eq!(got, Status::Ok);
        }
        assert_eq!(inst.get_real(&outputs, &mut out), Status::Ok);
        let s = inst.do_step(*t, h);
        assert!(matches!(s, Status::Ok | Status::Warning), "{s:?}");
        if let Some(vr) = internal {
            assert_eq!(inst.get_integer(&[vr], &mut count), Status::Ok);
            *internal_steps += count[0] as usize;
        }
        *t += h;
    };
    for n in 0..warm {
        step(&mut inst, n, &mut t, &mut internal_steps);
    }
    internal_steps = 0;
    let n = allocations(|| {
        for n in warm..warm + steps {
            step(&mut inst, n, &mut t, &mut internal_steps);
        }
    });
    (n, internal_steps)
}

fn steady_allocations<M: Model>(text: Option<&str>, h: f64, warm: usize, steps: usize) -> usize {
    steady::<M>(text, h, warm, steps).0
}

fn specs(folder: &str) -> Vec<(String, String)> {
    let mut v: Vec<_> = std::fs::read_dir(root().join(folder))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read_to_string(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn a_steady_step_of_every_linear_fmu_kind_allocates_nothing() {
    use quell_spec::{family, Family, Role};
    let mut checked = Vec::new();
    let mut report = |name: String, n: usize| {
        checked.push(format!("{name}: {n}"));
        n
    };
    let mut failures = Vec::new();
    // Warm-up: 4000 steps of 0.1 s cover the longest shipped dead time (the four-tank's
    // 120 s and its controller's) so the ring buffers reach their steady size.
    let (h, warm) = (0.1, 4000);
    let n = steady_allocations::<quell_controllers::FopdtImcMdob>(None, 0.01, warm, 1000);
    if report("FopdtImcMdob".into(), n) > 0 {
        failures.push("FopdtImcMdob");
    }
    let n = steady_allocations::<quell_plants::FopdtPlantFmu>(None, 0.01, warm, 1000);
    if report("FopdtPlant".into(), n) > 0 {
        failures.push("FopdtPlant");
    }
    let mut names = Vec::new();
    for (role, folder) in [
        (Role::Controller, "fmu/specs"),
        (Role::Plant, "plants/specs"),
    ] {
        for (file, text) in specs(folder) {
            let n =
                match family(&text, role).unwrap() {
                    Family::SisoController => steady_allocations::<
                        quell_controllers::SisoSpecController,
                    >(Some(&text), h, warm, 1000),
                    Family::MimoController => steady_allocations::<
                        quell_controllers::MimoSpecController,
                    >(Some(&text), h, warm, 1000),
                    Family::SisoPlant => steady_allocations::<quell_plants::SisoSpecPlant>(
                        Some(&text),
                        h,
                        warm,
                        1000,
                    ),
                    Family::MimoPlant => steady_allocations::<quell_plants::MimoSpecPlant>(
                        Some(&text),
                        h,
                        warm,
                        1000,
                    ),
                    Family::NonlinearController | Family::NonlinearPlant => continue,
                };
            names.push(file.clone());
            if report(file.clone(), n) > 0 {
                failures.push("spec");
            }
        }
    }
    assert!(names.len() >= 20, "too few linear specs found: {names:?}");
    assert!(
        failures.is_empty(),
        "allocations in 1000 steady steps: {checked:#?}"
    );
}

#[test]
fn a_steady_step_of_every_nonlinear_fmu_kind_allocates_nothing() {
    let mut allocating = Vec::new();
    use quell_spec::{family, Family, Role};
    for (role, folder) in [
        (Role::Controller, "fmu/specs"),
        (Role::Plant, "plants/specs"),
    ] {
        for (file, text) in specs(folder) {
            let (n, internal) =
                match family(&text, role).unwrap() {
                    Family::NonlinearController => steady::<
                        quell_controllers::NonlinearSpecController,
                    >(
                        Some(&text), 0.001, 100, 100
                    ),
                    Family::NonlinearPlant => {
                        steady::<quell_plants::NonlinearPlant>(Some(&text), 0.001, 100, 100)
                    }
                    _ => continue,
                };
            let per_step = if internal > 0 {
                format!("{:.1} per internal step", n as f64 / internal as f64)
            } else {
                "no internal integrator".into()
            };
            println!(
                "{file}: {:.1} allocations per doStep, {per_step}",
                n as f64 / 100.0
            );
            if n > 0 {
                allocating.push(format!("{file}: {n} allocations in 100 steps ({per_step})"));
            }
        }
    }
    assert!(allocating.is_empty(), "{}", allocating.join("\n"));
}
