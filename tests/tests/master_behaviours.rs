//! The master on the test FMUs (built by `package_test_fmus` into `target/test-fmus`): every
//! variable type through connections, signals reaching inputs at every change, FMU-requested
//! stops, Jacobi initialization at t0, what is kept when an FMU fails mid-run, and FMUs
//! that take no part when all that is recorded of them is fixed.

use quell_tests::root;
use quell_validate::import::Fmu;
use quell_validate::master::{
    Coupling, Ending, Experiment, Master, MasterError, Order, Recording, Sample, Sink, Trace, Value,
};
use quell_validate::signal::Signal;

fn test_fmu(name: &str) -> Fmu {
    let path = root().join("target/test-fmus").join(name);
    assert!(
        path.is_file(),
        "{} is missing: run target/release/package_test_fmus target/test-fmus",
        path.display()
    );
    Fmu::open(&path).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Keeps every sample as it came, Strings included.
#[derive(Default)]
struct Samples {
    columns: Vec<String>,
    rows: Vec<(f64, Vec<Sample>)>,
}

impl Sink for Samples {
    fn columns(&mut self, names: &[String]) -> Result<(), String> {
        self.columns = names.to_vec();
        Ok(())
    }
    fn row(&mut self, time: f64, values: &[Sample]) -> Result<(), String> {
        self.rows.push((time, values.to_vec()));
        Ok(())
    }
}

#[test]
fn connections_carry_every_variable_type() {
    let fmu = test_fmu("Feedthrough.fmu");
    let mut m = Master::new(vec![("a".into(), &fmu), ("b".into(), &fmu)]);
    m.parameter("a.int_in", Value::Integer(-42)).unwrap();
    m.parameter("a.bool_in", Value::Boolean(true)).unwrap();
    m.parameter("a.string_in", Value::String("päss ✓".into()))
        .unwrap();
    m.parameter("a.real_discrete_in", Value::Real(2.5)).unwrap();
    m.drive(
        "a.real_continuous_in",
        Signal::Sine {
            amplitude: 1.0,
            omega: 2.0,
            phase: 0.0,
            offset: 0.0,
            start: 0.0,
            stop: None,
        },
    )
    .unwrap();
    for kind in ["real_continuous", "real_discrete", "int", "bool", "string"] {
        m.connect(&format!("a.{kind}_out"), &format!("b.{kind}_in"))
            .unwrap();
        m.record(&format!("b.{kind}_out")).unwrap();
    }
    let e = Experiment {
        recording: Recording::AfterExchange,
        ..Experiment::new(0.0, 1.0, 0.1)
    };
    let mut s = Samples::default();
    let outcome = m.run(&e, &mut s).unwrap();
    assert_eq!(outcome.ending, Ending::Completed);
    assert_eq!(s.rows.len(), 11);
    for (t, row) in &s.rows {
        // Gauss-Seidel: b reads a's outputs of the same exchange.
        assert_eq!(row[0], Sample::Real((2.0 * t).sin()), "t = {t}");
        assert_eq!(row[1], Sample::Real(2.5));
        assert_eq!(row[2], Sample::Integer(-42));
        assert_eq!(row[3], Sample::Boolean(true));
        assert_eq!(row[4], Sample::String("päss ✓".into()));
    }
    let wrong = m.connect("a.string_out", "b.int_in").unwrap_err();
    assert!(
        wrong.to_string().contains("String") && wrong.to_string().contains("Integer"),
        "{wrong}"
    );
}

#[test]
fn signals_held_between_their_breakpoints_reach_the_inputs_at_every_change() {
    // Steps between exchanges (0.35, 0.25, 0.7) and on one (0.5), a Real input and an
    // Integer one; the master evaluates such signals once a span, so a span ending at the
    // wrong time would leave an input behind.
    let fmu = test_fmu("Feedthrough.fmu");
    let real = Signal::Sum {
        terms: vec![
            Signal::Constant { value: 1.0 },
            Signal::Step {
                time: 0.35,
                after: 2.0,
                before: 0.0,
            },
            Signal::Step {
                time: 0.5,
                after: -4.0,
                before: 0.0,
            },
        ],
    };
    let integer = Signal::PiecewiseConstant {
        points: vec![[0.0, 1.0], [0.25, 5.0], [0.7, -3.0]],
    };
    for coupling in [Coupling::Hold, Coupling::Ramp] {
        let mut m = Master::new(vec![("a".into(), &fmu)]);
        m.drive("a.real_continuous_in", real.clone()).unwrap();
        m.drive("a.int_in", integer.clone()).unwrap();
        m.record("a.real_continuous_out").unwrap();
        m.record("a.int_out").unwrap();
        let e = Experiment {
            recording: Recording::AfterExchange,
            coupling,
            ..Experiment::new(0.0, 1.0, 0.1)
        };
        let mut s = Samples::default();
        m.run(&e, &mut s).unwrap();
        assert_eq!(s.rows.len(), 11);
        for (t, row) in &s.rows {
            assert_eq!(
                row[0],
                Sample::Real(real.value(*t)),
                "t = {t}, {coupling:?}"
            );
            let want = integer.value(*t) as i32;
            assert_eq!(row[1], Sample::Integer(want), "t = {t}, {coupling:?}");
        }
    }
}

#[test]
fn jacobi_initializes_connected_inputs_from_the_outputs_at_t0() {
    let fmu = test_fmu("Feedthrough.fmu");
    for order in [Order::Jacobi, Order::GaussSeidel] {
        let mut m = Master::new(vec![("a".into(), &fmu), ("b".into(), &fmu)]);
        m.parameter("a.real_continuous_in", Value::Real(3.0))
            .unwrap();
        m.connect("a.real_continuous_out", "b.real_continuous_in")
            .unwrap();
        m.record("b.real_continuous_out").unwrap();
        let e = Experiment {
            order,
            recording: Recording::AfterStep,
            ..Experiment::new(0.0, 0.3, 0.1)
        };
        let trace = m.trace(&e).unwrap();
        // Every row, the first step's included, sees a's output: b's input was set from it
        // in initialization mode, as libcosim does.
        assert_eq!(
            trace.column("b.real_continuous_out").unwrap(),
            vec![3.0; 4],
            "{order:?}"
        );
    }
}

#[test]
fn an_fmu_that_ends_the_run_keeps_every_row_so_far() {
    let fmu = test_fmu("Stair.fmu");
    let mut m = Master::new(vec![("stair".into(), &fmu)]);
    m.record("stair.counter").unwrap();
    let e = Experiment {
        recording: Recording::AfterStep,
        ..Experiment::new(0.0, 20.0, 0.2)
    };
    let mut trace = Trace::default();
    let outcome = m.run(&e, &mut trace).unwrap();
    match outcome.ending {
        Ending::Terminated { fmu, at } => {
            assert_eq!(fmu, "stair");
            assert!((at - 10.0).abs() < 1e-9, "{at}");
        }
        other => panic!("expected a terminated run, got {other:?}"),
    }
    let time = trace.time();
    assert!((time.last().unwrap() - 10.0).abs() < 1e-9);
    // 0, 0.2, ..., 10 and the row of the discarded step at 10 (as FMPy records it).
    assert_eq!(time.len(), 52);
    let counter = trace.column("stair.counter").unwrap();
    assert_eq!(*counter.last().unwrap(), 10.0);
}

#[test]
fn a_failing_fmu_ends_the_run_with_its_message_and_the_rows_so_far() {
    let fmu = test_fmu("Stair.fmu");
    let mut m = Master::new(vec![("stair".into(), &fmu)]);
    m.parameter("stair.panic_at", Value::Real(1.0)).unwrap();
    m.record("stair.counter").unwrap();
    let e = Experiment::new(0.0, 5.0, 0.2);
    let mut trace = Trace::default();
    let err = m.run(&e, &mut trace).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, MasterError::Call { .. }), "{err:?}");
    assert!(
        text.contains("stair") && text.contains("t = 1") && text.contains("Fatal"),
        "{text}"
    );
    assert!(!text.contains("panicked at"), "{text}");
    let last = *trace.time().last().unwrap();
    assert!((last - 1.0).abs() < 1e-9, "rows up to the failure: {last}");
}

#[test]
fn the_step_count_is_bounded_before_anything_runs() {
    let fmu = test_fmu("Feedthrough.fmu");
    let mut m = Master::new(vec![("a".into(), &fmu)]);
    m.record("a.int_out").unwrap();
    for (stop, step) in [(1e12, 1.0), (1.0, 1e-300)] {
        let e = Experiment::new(0.0, stop, step);
        let err = m.trace(&e).unwrap_err().to_string();
        assert!(
            err.contains("limit") && err.contains("--max-steps"),
            "{err}"
        );
    }
    let e = Experiment {
        max_steps: 1_000_000_000_000,
        ..Experiment::new(0.0, 1e12, 1.0)
    };
    assert_eq!(e.steps().unwrap(), 1_000_000_000_000);
}

#[test]
fn an_fmu_whose_recorded_values_are_all_fixed_takes_no_part() {
    // The stair panics at its first step if it is stepped; what is recorded of it (a
    // parameter) and of the other FMU (inputs that nothing drives, one given a value) the
    // master knows without running either.
    let stair = test_fmu("Stair.fmu");
    let feed = test_fmu("Feedthrough.fmu");
    let mut m = Master::new(vec![("stair".into(), &stair), ("b".into(), &feed)]);
    m.parameter("stair.panic_at", Value::Real(0.0)).unwrap();
    m.parameter("stair.end", Value::Real(7.5)).unwrap();
    m.parameter("b.real_discrete_in", Value::Integer(3))
        .unwrap();
    for name in ["stair.end", "b.real_discrete_in", "b.real_continuous_in"] {
        m.record(name).unwrap();
    }
    let mut trace = Trace::default();
    let outcome = m.run(&Experiment::new(0.0, 1.0, 0.1), &mut trace).unwrap();
    assert!(matches!(outcome.ending, Ending::Completed), "{outcome:?}");
    assert_eq!(trace.time().len(), 11);
    for (name, value) in [
        ("stair.end", 7.5),
        ("b.real_discrete_in", 3.0),
        ("b.real_continuous_in", 0.0),
    ] {
        let column = trace.column(name).unwrap();
        assert!(column.iter().all(|v| *v == value), "{name}: {column:?}");
    }
    // Recording an output makes its FMU run; the input it was given reads the same from it.
    m.record("b.real_discrete_out").unwrap();
    let mut trace = Trace::default();
    m.run(&Experiment::new(0.0, 1.0, 0.1), &mut trace).unwrap();
    let out = trace.column("b.real_discrete_out").unwrap();
    let held = trace.column("b.real_discrete_in").unwrap();
    assert!(
        out.iter().chain(&held).all(|v| *v == 3.0),
        "{out:?} {held:?}"
    );
    // And a stepped stair panics at once.
    m.record("stair.counter").unwrap();
    let err = m
        .run(&Experiment::new(0.0, 1.0, 0.1), &mut Trace::default())
        .unwrap_err();
    assert!(err.to_string().contains("stair"), "{err}");
}
