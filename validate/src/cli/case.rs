//! `quell case`: one case of a scenario, its full trace to CSV.

use super::simulate::{CouplingArg, RecordingArg};
use super::Failure;
use quell_validate::master::Order;
use quell_validate::scenario::{RunOptions, Scenario};
use std::path::PathBuf;

/// Run one case of a scenario and write its full trace.
#[derive(Debug, clap::Args)]
#[command(after_help = "Examples:
  quell case validate/scenarios/conical_tank_4_3.toml maadc --out maadc.csv
  quell case my_loop.toml windup --step 0.005 --coupling hold --order jacobi

Every communication point is written (the scenario's output_interval thins only the CSVs of
quell run). A case that fails keeps its rows in <out>.partial.csv.")]
pub struct Args {
    /// The scenario file.
    scenario: PathBuf,
    /// The case's name.
    case: String,
    /// Folder the scenario's FMU paths are relative to.
    #[arg(long, default_value = "target/fmus")]
    fmus: PathBuf,
    /// Output CSV (default: <case>.csv).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Another communication step.
    #[arg(long)]
    step: Option<f64>,
    /// Another exchange order.
    #[arg(long, value_enum)]
    order: Option<OrderArg>,
    /// Another recording instant.
    #[arg(long, value_enum)]
    recording: Option<RecordingArg>,
    /// Another coupling.
    #[arg(long, value_enum)]
    coupling: Option<CouplingArg>,
    /// Another relative tolerance for fmi2SetupExperiment.
    #[arg(long)]
    tolerance: Option<f64>,
    /// Another step limit.
    #[arg(long)]
    max_steps: Option<u64>,
}

/// Exchange order.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum OrderArg {
    /// Gauss-Seidel (feedthrough-ordered).
    GaussSeidel,
    /// Jacobi (libcosim's fixed-step algorithm).
    Jacobi,
}

impl From<OrderArg> for Order {
    fn from(o: OrderArg) -> Self {
        match o {
            OrderArg::GaussSeidel => Order::GaussSeidel,
            OrderArg::Jacobi => Order::Jacobi,
        }
    }
}

pub fn run(args: Args, quiet: bool) -> Result<(), Failure> {
    let scenario = Scenario::load(&args.scenario)?;
    let case = scenario.case_named(&args.case)?;
    let fmus = scenario.import(&args.fmus)?;
    for fmu in fmus.values() {
        super::simulate::check_description(fmu, false, quiet)?;
    }
    let out = args
        .out
        .unwrap_or_else(|| PathBuf::from(format!("{}.csv", case.name)));
    let options = RunOptions {
        step: args.step,
        order: args.order.map(Into::into),
        recording: args.recording.map(Into::into),
        coupling: args.coupling.map(Into::into),
        tolerance: args.tolerance,
        max_steps: args.max_steps,
        csv: Some(&out),
        thin: false,
        // The rows go to the CSV as they come; none is kept in memory.
        metrics_only: true,
        kept_rows: None,
        progress: None,
    };
    let steps = scenario
        .experiment(Some(case), &options)
        .steps()
        .unwrap_or(0);
    let bar = super::bar(quiet, steps + 1, "steps");
    let report = |rows: u64| bar.set_position(rows);
    let options = RunOptions {
        progress: Some(quell_validate::scenario::RowProgress(&report)),
        ..options
    };
    let result = scenario.run_case(case, &fmus, &options);
    bar.finish_and_clear();
    match result {
        Ok(result) => {
            if !quiet {
                for w in &result.warnings {
                    eprintln!("quell: warning: {w}");
                }
            }
            Ok(())
        }
        Err(e) => {
            let partial = quell_validate::csv::partial_path(&out);
            let kept = if partial.is_file() {
                format!("; the rows simulated so far are in {}", partial.display())
            } else {
                String::new()
            };
            Err(Failure::error(format!("{e}{kept}")))
        }
    }
}
