//! `quell simulate`: one FMU alone, inputs from a table, results to CSV, with FMPy's and
//! fmusim's defaults (record after each step; every output unless told otherwise).

use super::Failure;
use quell_modeldescription::{ScalarType, Variability};
use quell_validate::csv::CsvWriter;
use quell_validate::import::Fmu;
use quell_validate::master::{
    Coupling, Ending, Experiment, Master, Recording, Sample, Sink, DEFAULT_MAX_STEPS,
};
use quell_validate::signal::Signal;
use std::path::PathBuf;

/// Simulate one FMU alone from an input table.
#[derive(Debug, clap::Args)]
#[command(after_help = "Examples:
  quell simulate target/fmus/ConicalTankMaadc.fmu --stop 100 --step 0.01
  quell simulate Plant.fmu --input step_test.csv --record y,y_measured --out response.csv
  quell simulate Controller.fmu --set lambda=0.5 --set dob_enabled=false --input signals.csv

The input table has FMPy's format: a header of names (first time), one row per instant;
continuous Real inputs are interpolated linearly, discrete ones (Integer, Boolean,
variability=\"discrete\") are held from each row to the next. Start, stop, step and
tolerance default to the FMU's DefaultExperiment. A run that fails keeps its rows in
<out>.partial.csv.")]
pub struct Args {
    /// The FMU.
    fmu: PathBuf,
    /// Input table (CSV).
    #[arg(long, value_name = "CSV")]
    input: Option<PathBuf>,
    /// Start time (default: DefaultExperiment, else 0).
    #[arg(long)]
    start: Option<f64>,
    /// Stop time (default: DefaultExperiment, else 1).
    #[arg(long)]
    stop: Option<f64>,
    /// Communication step (default: DefaultExperiment, else (stop − start)/500).
    #[arg(long)]
    step: Option<f64>,
    /// Relative tolerance for fmi2SetupExperiment (default: DefaultExperiment).
    #[arg(long)]
    tolerance: Option<f64>,
    /// Variables to record, comma-separated (default: every output).
    #[arg(long, value_delimiter = ',')]
    record: Vec<String>,
    /// Set a parameter or input start value, name=value (repeatable).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<String>,
    /// When rows are recorded.
    #[arg(long, value_enum, default_value = "after-step")]
    recording: RecordingArg,
    /// Send input slopes from the table (ramp) or hold inputs over each step.
    #[arg(long, value_enum, default_value = "hold")]
    coupling: CouplingArg,
    /// Output CSV (default: <modelName>_out.csv).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Simulate even if the description breaks FMI 2.0 rules (warns).
    #[arg(long)]
    ignore_description_errors: bool,
    /// Most steps allowed.
    #[arg(long, default_value_t = DEFAULT_MAX_STEPS)]
    max_steps: u64,
}

/// When rows are recorded.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum RecordingArg {
    /// After each step, before the next exchange (FMPy, libcosim).
    AfterStep,
    /// After each exchange, before the step.
    AfterExchange,
}

impl From<RecordingArg> for Recording {
    fn from(r: RecordingArg) -> Self {
        match r {
            RecordingArg::AfterStep => Recording::AfterStep,
            RecordingArg::AfterExchange => Recording::AfterExchange,
        }
    }
}

/// Held or ramped inputs.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum CouplingArg {
    /// Inputs held over each step.
    Hold,
    /// Inputs ramp at their slopes (input derivatives).
    Ramp,
}

impl From<CouplingArg> for Coupling {
    fn from(c: CouplingArg) -> Self {
        match c {
            CouplingArg::Hold => Coupling::Hold,
            CouplingArg::Ramp => Coupling::Ramp,
        }
    }
}

/// Checks the description and fails (or warns) on FMI 2.0 problems.
pub(crate) fn check_description(fmu: &Fmu, ignore: bool, quiet: bool) -> Result<(), Failure> {
    if fmu.problems.is_empty() {
        return Ok(());
    }
    let list: Vec<String> = fmu.problems.iter().map(|p| format!("  {p}")).collect();
    let text = format!(
        "{}: the model description breaks FMI 2.0 rules:\n{}",
        fmu.source.display(),
        list.join("\n")
    );
    if ignore {
        if !quiet {
            eprintln!("quell: warning: {text}\n(simulating anyway: --ignore-description-errors)");
        }
        Ok(())
    } else {
        Err(Failure::error(format!(
            "{text}\nrefusing to simulate; pass --ignore-description-errors to proceed anyway"
        )))
    }
}

/// Renames the master's "<name>.x" columns to "x".
struct Unprefixed<S>(S, String);

impl<S: Sink> Sink for Unprefixed<S> {
    fn columns(&mut self, names: &[String]) -> Result<(), String> {
        let names: Vec<String> = names
            .iter()
            .map(|n| {
                n.strip_prefix(self.1.as_str())
                    .and_then(|rest| rest.strip_prefix('.'))
                    .unwrap_or(n)
                    .to_string()
            })
            .collect();
        self.0.columns(&names)
    }

    fn row(&mut self, time: f64, values: &[Sample]) -> Result<(), String> {
        self.0.row(time, values)
    }
}

pub fn run(args: Args, quiet: bool) -> Result<(), Failure> {
    let fmu = Fmu::open(&args.fmu)?;
    check_description(&fmu, args.ignore_description_errors, quiet)?;
    let d = &fmu.description;
    let de = d.default_experiment.as_ref();
    let start = args.start.or(de.and_then(|e| e.start_time)).unwrap_or(0.0);
    let stop = args.stop.or(de.and_then(|e| e.stop_time)).unwrap_or(1.0);
    let step = args
        .step
        .or(de.and_then(|e| e.step_size))
        .unwrap_or((stop - start) / 500.0);
    let file = args.fmu.display().to_string();
    // The model's name labels messages ("FMU \"Stair\" at t = 1") when it can be a name.
    let label = if d.model_name.is_empty() || d.model_name.contains(['.', '"']) {
        "fmu".to_string()
    } else {
        d.model_name.clone()
    };
    let mut master = Master::new(vec![(label.clone(), &fmu)]);
    for setting in &args.set {
        let (name, value) = super::parse_setting(setting)?;
        master
            .parameter(&format!("{label}.{name}"), value)
            .map_err(|e| Failure::error(format!("{file}: --set {setting}: {e}")))?;
    }
    if let Some(input) = &args.input {
        let table = quell_validate::csv::read_table(input)?;
        let time = table.time();
        for column in table.columns.iter().skip(1) {
            let (_, v) = master.resolve(&format!("{label}.{column}")).map_err(|e| {
                Failure::error(format!("{}: column \"{column}\": {e}", input.display()))
            })?;
            let held = v.variability() == Variability::Discrete
                || v.scalar_type() != Some(ScalarType::Real);
            let values = table.column(column).unwrap_or_default();
            let points = time.iter().zip(values).map(|(t, v)| [*t, v]).collect();
            let signal = if held {
                Signal::PiecewiseConstant { points }
            } else {
                Signal::PiecewiseLinear { points }
            };
            master
                .drive(&format!("{label}.{column}"), signal)
                .map_err(|e| {
                    Failure::error(format!("{}: column \"{column}\": {e}", input.display()))
                })?;
        }
    }
    if args.record.is_empty() {
        master.record_outputs(&label)?;
    } else {
        for name in args.record.iter().filter(|s| !s.is_empty()) {
            master
                .record(&format!("{label}.{name}"))
                .map_err(|e| Failure::error(format!("{file}: --record {name}: {e}")))?;
        }
    }
    let experiment = Experiment {
        recording: args.recording.into(),
        coupling: args.coupling.into(),
        tolerance: args.tolerance,
        max_steps: args.max_steps,
        ..Experiment::new(start, stop, step)
    };
    let out = args
        .out
        .unwrap_or_else(|| PathBuf::from(format!("{}_out.csv", d.model_name)));
    let steps = experiment
        .steps()
        .map_err(|e| Failure::error(format!("{file}: {e}")))?;
    let progress = super::bar(quiet, steps + 1, "steps");
    let mut sink = super::Counted::new(Unprefixed(CsvWriter::create(&out)?, label), &progress);
    let outcome = master.run(&experiment, &mut sink);
    progress.finish_and_clear();
    let written = sink.inner.0.finish(outcome.is_ok());
    match (outcome, written) {
        (Ok(outcome), Ok(_)) => {
            if !quiet {
                for w in &outcome.warnings {
                    eprintln!("quell: warning: {w}");
                }
                if let Ending::Terminated { fmu: _, at } = outcome.ending {
                    eprintln!(
                        "quell: the FMU ended the simulation at t = {at} (fmi2Terminated); {} rows in {}",
                        outcome.rows,
                        out.display()
                    );
                }
            }
            Ok(())
        }
        (Ok(_), Err(e)) => Err(Failure::error(e)),
        (Err(e), written) => {
            let kept = match written {
                Ok(path) => format!("; the rows simulated so far are in {}", path.display()),
                Err(w) => format!("; the partial results could not be kept: {w}"),
            };
            Err(Failure::error(format!("{file}: {e}{kept}")))
        }
    }
}
