//! `quell ssp`: export a scenario case as an SSP 1.0 archive; run an SSP archive.

use super::case::OrderArg;
use super::simulate::{CouplingArg, RecordingArg};
use super::Failure;
use quell_validate::scenario::Scenario;
use quell_validate::ssp::run::{Overrides, System};
use std::path::PathBuf;

/// Export a scenario case as an SSP archive, or run an SSP archive.
#[derive(Debug, clap::Args)]
#[command(after_help = "Examples:
  quell ssp export validate/scenarios/conical_tank_4_3.toml --case maadc -o maadc.ssp
  quell ssp run maadc.ssp --out maadc.csv")]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// Write one case of a scenario as an SSP 1.0 archive that runs stand-alone.
    Export(ExportArgs),
    /// Run an SSP archive (or a folder with SystemStructure.ssd) and write its trace.
    Run(RunArgs),
}

/// Write one case of a scenario as an SSP 1.0 archive.
#[derive(Debug, clap::Args)]
#[command(after_help = "Examples:
  quell ssp export validate/scenarios/conical_tank_4_3.toml --case maadc -o maadc.ssp
  quell ssp export my_loop.toml --case windup -o windup.ssp --fmus my_fmus

The archive holds SystemStructure.ssd (components, connectors, connections, the case's
parameter values, the default experiment with the case's step as the Open Simulation
Platform's FixedStepAlgorithm annotation, which libcosim reads), the FMUs the case uses in
resources/, and a signal-source FMU of Quell's own that produces the case's signals, so the
system runs in any SSP tool. libcosim (fixed step, Jacobi, inputs held) reproduces
`quell case CASE --order jacobi --coupling hold --recording after-step`.")]
pub struct ExportArgs {
    /// The scenario file.
    scenario: PathBuf,
    /// The case to export.
    #[arg(long)]
    case: String,
    /// The archive to write.
    #[arg(short, long)]
    out: PathBuf,
    /// Folder the scenario's FMU paths are relative to.
    #[arg(long, default_value = "target/fmus")]
    fmus: PathBuf,
}

/// Run an SSP archive and write its trace.
#[derive(Debug, clap::Args)]
#[command(after_help = "Examples:
  quell ssp run maadc.ssp --out maadc.csv
  quell ssp run system_from_another_tool.ssp --stop 10 --step 0.01 --order jacobi --coupling hold

Supported: one system of FMU components (FMI 2.0 co-simulation), connections between
components, each component's first parameter set (inline or in an .ssv file), the default
experiment, the OSP step-size annotation. Anything else (nested systems, system connectors,
transformations on connections, parameter mappings, signal dictionaries) is refused by name.
Defaults where the archive is silent: start 0, Gauss-Seidel order, ramp coupling (archives
written by `quell ssp export` carry their case's order and coupling). Every output of every
component is recorded.")]
pub struct RunArgs {
    /// The archive (.ssp) or a folder holding SystemStructure.ssd.
    ssp: PathBuf,
    /// Output CSV.
    #[arg(long, default_value = "ssp.csv")]
    out: PathBuf,
    /// Another stop time.
    #[arg(long)]
    stop: Option<f64>,
    /// Another communication step.
    #[arg(long)]
    step: Option<f64>,
    /// Another exchange order.
    #[arg(long, value_enum)]
    order: Option<OrderArg>,
    /// Another coupling.
    #[arg(long, value_enum)]
    coupling: Option<CouplingArg>,
    /// Another recording instant.
    #[arg(long, value_enum)]
    recording: Option<RecordingArg>,
}

pub fn run(args: Args, quiet: bool) -> Result<(), Failure> {
    match args.command {
        Command::Export(a) => export(a, quiet),
        Command::Run(a) => run_ssp(a, quiet),
    }
}

fn export(args: ExportArgs, quiet: bool) -> Result<(), Failure> {
    let scenario = Scenario::load(&args.scenario)?;
    let case = scenario.case_named(&args.case)?;
    let binary_dir = std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(PathBuf::from))
        .ok_or_else(|| Failure::error("cannot locate the folder of this executable"))?;
    let exported =
        quell_validate::ssp::export::export(&scenario, case, &args.fmus, &binary_dir, &args.out)?;
    if !quiet {
        eprintln!(
            "{}: {} components, {} connections",
            exported.archive.display(),
            exported.ssd.components.len(),
            exported.ssd.connections.len()
        );
    }
    Ok(())
}

fn run_ssp(args: RunArgs, quiet: bool) -> Result<(), Failure> {
    let system = System::open(&args.ssp)?;
    for (_, fmu) in &system.fmus {
        super::simulate::check_description(fmu, false, quiet)?;
    }
    let overrides = Overrides {
        stop: args.stop,
        step: args.step,
        order: args.order.map(Into::into),
        coupling: args.coupling.map(Into::into),
        recording: args.recording.map(Into::into),
    };
    let steps = system
        .experiment(&overrides)?
        .steps()
        .map_err(|e| Failure::error(format!("{}: {e}", args.ssp.display())))?;
    let progress = super::bar(quiet, steps + 1, "steps");
    let mut sink = super::Counted::new(
        quell_validate::csv::CsvWriter::create(&args.out)?,
        &progress,
    );
    let outcome = system.run_into(&overrides, &mut sink);
    progress.finish_and_clear();
    let written = sink.inner.finish(outcome.is_ok());
    let outcome = match (outcome, written) {
        (Ok(o), Ok(_)) => Ok(o),
        (Ok(_), Err(e)) => return Err(Failure::error(e)),
        (Err(e), _) => Err(e),
    };
    match outcome {
        Ok(outcome) => {
            if !quiet {
                for w in &outcome.warnings {
                    eprintln!("quell: warning: {w}");
                }
            }
            Ok(())
        }
        Err(e) => {
            let partial = quell_validate::csv::partial_path(&args.out);
            let kept = if partial.is_file() {
                format!("; the rows simulated so far are in {}", partial.display())
            } else {
                String::new()
            };
            Err(Failure::error(format!("{e}{kept}")))
        }
    }
}
