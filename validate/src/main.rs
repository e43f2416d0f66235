//! `quell-validate`: the harness's command line.
//!
//! * `run-all [--scenarios DIR] [--fmus DIR] [--out DIR]`: every thesis scenario; CSVs, plots
//!   and `report.md` into the results folder (the main job).
//! * `case --scenario FILE --case NAME --out FILE [--fmus DIR] [--step H] [--order O]
//!   [--recording R]`: one case's full trace as CSV.
//! * `simulate --fmu FILE --stop T --step H --out FILE [--input FILE] [--record a,b]
//!   [--set name=value]... [--recording R]`: one FMU alone, inputs from a CSV table
//!   (FMPy's input format), interpolated linearly.
//! * `inspect --fmu FILE`: reads and loads an FMU and lists the problems of its description.

use quell_validate::import::{Fmu, Package};
use quell_validate::master::{Experiment, Master, Order, Recording, Value};
use quell_validate::scenario::Scenario;
use quell_validate::signal::Signal;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

const USAGE: &str = "usage: quell-validate run-all [--scenarios DIR] [--fmus DIR] [--out DIR]
       quell-validate case --scenario FILE --case NAME --out FILE [--fmus DIR] [--step H] [--order gauss-seidel|jacobi] [--recording after-exchange|after-step]
       quell-validate simulate --fmu FILE --stop T --step H --out FILE [--start T0] [--input FILE] [--record a,b] [--set name=value]... [--recording R]
       quell-validate inspect --fmu FILE";

struct Args {
    options: BTreeMap<String, Vec<String>>,
}

impl Args {
    fn parse(args: impl Iterator<Item = String>) -> Result<Self, String> {
        let mut options: BTreeMap<String, Vec<String>> = BTreeMap::new();
        let mut args = args.peekable();
        while let Some(flag) = args.next() {
            let Some(name) = flag.strip_prefix("--") else {
                return Err(format!("unexpected argument \"{flag}\""));
            };
            let value = args
                .next()
                .ok_or_else(|| format!("--{name} needs a value"))?;
            options.entry(name.to_string()).or_default().push(value);
        }
        Ok(Self { options })
    }

    fn get(&self, name: &str) -> Option<&str> {
        self.options
            .get(name)
            .and_then(|v| v.last())
            .map(String::as_str)
    }

    fn path(&self, name: &str, default: &str) -> PathBuf {
        PathBuf::from(self.get(name).unwrap_or(default))
    }

    fn required(&self, name: &str) -> Result<&str, String> {
        self.get(name)
            .ok_or_else(|| format!("--{name} is required"))
    }

    fn number(&self, name: &str) -> Result<Option<f64>, String> {
        self.get(name)
            .map(|v| {
                v.parse::<f64>()
                    .map_err(|_| format!("--{name} {v}: not a number"))
            })
            .transpose()
    }

    fn order(&self) -> Result<Option<Order>, String> {
        match self.get("order") {
            None => Ok(None),
            Some("gauss-seidel") => Ok(Some(Order::GaussSeidel)),
            Some("jacobi") => Ok(Some(Order::Jacobi)),
            Some(other) => Err(format!("--order {other}: expected gauss-seidel or jacobi")),
        }
    }

    fn recording(&self) -> Result<Option<Recording>, String> {
        match self.get("recording") {
            None => Ok(None),
            Some("after-exchange") => Ok(Some(Recording::AfterExchange)),
            Some("after-step") => Ok(Some(Recording::AfterStep)),
            Some(other) => Err(format!(
                "--recording {other}: expected after-exchange or after-step"
            )),
        }
    }
}

fn run_all(args: &Args) -> Result<(), String> {
    let summary = quell_validate::run::run_all(
        &args.path("scenarios", "validate/scenarios"),
        &args.path("fmus", "target/fmus"),
        &args.path("out", "results"),
    )
    .map_err(|e| e.to_string())?;
    println!(
        "{} scenarios, {} cases; thesis claims: {} hold, {} documented as not reproduced, {} fail unexpectedly; report: {}",
        summary.scenarios,
        summary.cases,
        summary.claims_hold,
        summary.claims_not_reproduced.len(),
        summary.claims_failed.len(),
        summary.report.display()
    );
    for f in &summary.claims_failed {
        println!("claim does not hold: {f}");
    }
    Ok(())
}

fn case(args: &Args) -> Result<(), String> {
    let scenario =
        Scenario::load(Path::new(args.required("scenario")?)).map_err(|e| e.to_string())?;
    let name = args.required("case")?;
    let case = scenario
        .case(name)
        .ok_or_else(|| format!("scenario {} has no case \"{name}\"", scenario.name))?;
    let fmus = scenario
        .import(&args.path("fmus", "target/fmus"))
        .map_err(|e| e.to_string())?;
    let master = scenario
        .master(Some(case), &fmus)
        .map_err(|e| e.to_string())?;
    let mut experiment = scenario.experiment(Some(case), args.number("step")?);
    if let Some(order) = args.order()? {
        experiment.order = order;
    }
    if let Some(recording) = args.recording()? {
        experiment.recording = recording;
    }
    let trace = master.run(&experiment).map_err(|e| e.to_string())?;
    quell_validate::csv::write_csv(&trace, Path::new(args.required("out")?))
        .map_err(|e| e.to_string())
}

fn parse_value(text: &str) -> Value {
    match text {
        "true" => Value::Boolean(true),
        "false" => Value::Boolean(false),
        _ => text
            .parse::<i64>()
            .map(Value::Integer)
            .or_else(|_| text.parse::<f64>().map(Value::Real))
            .unwrap_or_else(|_| Value::String(text.to_string())),
    }
}

fn simulate(args: &Args) -> Result<(), String> {
    let fmu = Fmu::open(Path::new(args.required("fmu")?)).map_err(|e| e.to_string())?;
    let mut master = Master::new(vec![("fmu".into(), &fmu)]);
    for assignment in args.options.get("set").into_iter().flatten() {
        let (name, value) = assignment
            .split_once('=')
            .ok_or_else(|| format!("--set {assignment}: expected name=value"))?;
        master
            .parameter(&format!("fmu.{name}"), parse_value(value))
            .map_err(|e| e.to_string())?;
    }
    if let Some(input) = args.get("input") {
        let text = std::fs::read_to_string(input).map_err(|e| format!("{input}: {e}"))?;
        let table = quell_validate::csv::parse_csv(&text).map_err(|e| format!("{input}: {e}"))?;
        let time = table.time();
        for column in table.columns.iter().skip(1) {
            let values = table.column(column).unwrap_or_default();
            let points = time.iter().zip(values).map(|(t, v)| [*t, v]).collect();
            master
                .drive(&format!("fmu.{column}"), Signal::PiecewiseLinear { points })
                .map_err(|e| e.to_string())?;
        }
    }
    if let Some(list) = args.get("record") {
        for name in list.split(',').filter(|s| !s.is_empty()) {
            master
                .record(&format!("fmu.{name}"))
                .map_err(|e| e.to_string())?;
        }
    }
    let experiment = Experiment {
        start: args.number("start")?.unwrap_or(0.0),
        stop: args.number("stop")?.ok_or("--stop is required")?,
        step: args.number("step")?.ok_or("--step is required")?,
        order: Order::GaussSeidel,
        recording: args.recording()?.unwrap_or_default(),
    };
    let mut trace = master.run(&experiment).map_err(|e| e.to_string())?;
    for c in trace.columns.iter_mut().skip(1) {
        if let Some(stripped) = c.strip_prefix("fmu.") {
            *c = stripped.to_string();
        }
    }
    quell_validate::csv::write_csv(&trace, Path::new(args.required("out")?))
        .map_err(|e| e.to_string())
}

fn inspect(args: &Args) -> Result<(), String> {
    let path = Path::new(args.required("fmu")?);
    let package = Package::open(path).map_err(|e| e.to_string())?;
    let d = &package.description;
    println!("modelName: {}", d.model_name);
    println!("guid: {}", d.guid);
    println!("variables: {}", d.model_variables.variables.len());
    println!("problems: {}", package.problems.len());
    for p in &package.problems {
        println!("problem: {p}");
    }
    match Fmu::open(path) {
        Ok(fmu) => {
            println!(
                "binary: loaded, fmi2GetVersion = {}",
                fmu.binary().version().unwrap_or_default()
            );
            println!("missing functions: {:?}", fmu.binary().missing_functions());
        }
        Err(e) => println!("binary: not loaded: {e}"),
    }
    Ok(())
}

fn main() -> ExitCode {
    let mut argv = std::env::args().skip(1);
    let command = argv.next().unwrap_or_default();
    let result = Args::parse(argv).and_then(|args| match command.as_str() {
        "run-all" => run_all(&args),
        "case" => case(&args),
        "simulate" => simulate(&args),
        "inspect" => inspect(&args),
        _ => Err(format!("unknown command \"{command}\"")),
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("quell-validate: {e}\n{USAGE}");
            ExitCode::FAILURE
        }
    }
}
