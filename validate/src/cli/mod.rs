//! The `quell` command line: one binary, one subcommand per job, built on clap.
//!
//! Exit codes: 0 success; 1 a claim, an assertion or a check failed (in `run`, also a case
//! whose FMU failed; in `sweep`, more samples failing an assertion than it allows; in `identify`, a controller
//! that misses the robustness target); 2 an error
//! (bad input, a failed simulation in `case`, `simulate` or `ssp run`, a usage error).

mod case;
mod identify;
mod inspect;
mod package;
mod run;
mod simulate;
mod ssp;
mod sweep;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

const EXIT_CODES: &str = "Exit codes: 0 success, 1 a claim, assertion or check failed (in `run`, also a case whose FMU failed: every case asserts it runs; in `sweep`, more samples failing an assertion than it allows; in `identify`, a controller that misses the robustness target), 2 error (bad input, a failed simulation in `case`, `simulate` or `ssp run`, usage).";

/// Disturbance-rejecting model-based controllers as FMI 2.0 Co-Simulation FMUs, and the
/// co-simulation harness that proves them.
#[derive(Debug, Parser)]
#[command(
    name = "quell",
    version,
    about,
    after_help = EXIT_CODES,
    propagate_version = true
)]
struct Cli {
    /// Print nothing but errors (no progress, no summaries).
    #[arg(short, long, global = true)]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Build FMUs from controller and plant specs (all shipped ones by default).
    Package(package::Args),
    /// Simulate one FMU alone from an input table, as fmpy does.
    Simulate(simulate::Args),
    /// Run one case of a scenario and write its full trace.
    Case(case::Args),
    /// Run scenarios: CSVs, plots and the report; exit 1 if a claim fails.
    Run(run::Args),
    /// Read an FMU's description, check it against FMI 2.0 and load its binary.
    Inspect(inspect::Args),
    /// Export a scenario case as an SSP 1.0 archive, or run an SSP archive.
    Ssp(ssp::Args),
    /// Run a parameter sweep (one at a time, grid, Monte-Carlo) locally or as cluster shards.
    Sweep(sweep::Args),
    /// Fit FOPDT/SOPDT models to a step test (a CSV or a plant FMU), tune and validate a controller.
    Identify(identify::Args),
}

/// A command's failure: the message, and whether it is a failed check (exit 1) rather than
/// an error (exit 2).
#[derive(Debug)]
pub(crate) struct Failure {
    message: String,
    check: bool,
}

impl Failure {
    /// An error (exit 2).
    pub(crate) fn error(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
            check: false,
        }
    }

    /// A failed check (exit 1).
    pub(crate) fn check(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
            check: true,
        }
    }
}

impl<E: std::fmt::Display> From<E> for Failure {
    fn from(e: E) -> Self {
        Failure::error(e.to_string())
    }
}

/// Removes unpacking folders left by quell processes that no longer run (a crash or a kill).
fn remove_stale_folders() {
    let Ok(entries) = std::fs::read_dir(std::env::temp_dir()) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(rest) = name.strip_prefix("quell-fmu-") else {
            continue;
        };
        let Some(pid) = rest.split('-').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        if pid != std::process::id() && !std::path::Path::new(&format!("/proc/{pid}")).exists() {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
}

/// Runs the command line and returns the exit code.
pub fn main() -> ExitCode {
    std::panic::set_hook(Box::new(|info| {
        let message = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown".into());
        eprintln!("quell: internal error: {message} (a bug in quell; please report it)");
    }));
    // With SIGXFSZ caught, a write beyond the file-size limit (ulimit -f) fails with EFBIG
    // and is reported with the file's name, instead of the signal ending the process.
    let _ = signal_hook::flag::register(
        signal_hook::consts::SIGXFSZ,
        std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false)),
    );
    let cli = Cli::parse();
    remove_stale_folders();
    let quiet = cli.quiet;
    let result = std::panic::catch_unwind(|| match cli.command {
        Command::Package(a) => package::run(a, quiet),
        Command::Simulate(a) => simulate::run(a, quiet),
        Command::Case(a) => case::run(a, quiet),
        Command::Run(a) => run::run(a, quiet),
        Command::Inspect(a) => inspect::run(a, quiet),
        Command::Ssp(a) => ssp::run(a, quiet),
        Command::Sweep(a) => sweep::run(a, quiet),
        Command::Identify(a) => identify::run(a, quiet),
    });
    match result {
        Ok(Ok(())) => ExitCode::SUCCESS,
        Ok(Err(f)) => {
            eprintln!("quell: {}", f.message);
            ExitCode::from(if f.check { 1 } else { 2 })
        }
        Err(_) => ExitCode::from(2),
    }
}

/// Parses `name=value` settings: true/false, integers, numbers, else strings.
pub(crate) fn parse_setting(text: &str) -> Result<(String, quell_validate::master::Value), String> {
    use quell_validate::master::Value;
    let (name, value) = text
        .split_once('=')
        .ok_or_else(|| format!("--set {text}: expected name=value"))?;
    let value = match value {
        "true" => Value::Boolean(true),
        "false" => Value::Boolean(false),
        _ => value
            .parse::<i64>()
            .map(Value::Integer)
            .or_else(|_| value.parse::<f64>().map(Value::Real))
            .unwrap_or_else(|_| Value::String(value.to_string())),
    };
    Ok((name.to_string(), value))
}

/// A progress bar of `length` steps of `unit` on stderr, drawn only on a terminal and when not
/// `quiet` (then hidden: scripts and CI logs get no control characters).
pub(crate) fn bar(quiet: bool, length: u64, unit: &str) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if quiet || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::with_draw_target(
            Some(length),
            indicatif::ProgressDrawTarget::hidden(),
        );
    }
    let template = format!("{{bar:40}} {{pos}}/{{len}} {unit}, {{elapsed}} elapsed, ETA {{eta}}");
    indicatif::ProgressBar::new(length).with_style(
        indicatif::ProgressStyle::with_template(&template)
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    )
}

/// A sink that moves a progress bar by one per row (in batches) and forwards everything.
pub(crate) struct Counted<'a, S> {
    /// The sink written to.
    pub(crate) inner: S,
    /// The bar moved.
    pub(crate) bar: &'a indicatif::ProgressBar,
    rows: u64,
}

impl<'a, S> Counted<'a, S> {
    /// Wraps `inner`.
    pub(crate) fn new(inner: S, bar: &'a indicatif::ProgressBar) -> Self {
        Self {
            inner,
            bar,
            rows: 0,
        }
    }
}

impl<S: quell_validate::master::Sink> quell_validate::master::Sink for Counted<'_, S> {
    fn columns(&mut self, names: &[String]) -> Result<(), String> {
        self.inner.columns(names)
    }

    fn row(&mut self, time: f64, values: &[quell_validate::master::Sample]) -> Result<(), String> {
        self.rows += 1;
        if self.rows.is_multiple_of(4096) {
            self.bar.inc(4096);
        }
        self.inner.row(time, values)
    }

    fn left_columns(&self) -> Vec<usize> {
        self.inner.left_columns()
    }

    fn left(&mut self, time: f64, values: &[quell_validate::master::Sample]) -> Result<(), String> {
        self.inner.left(time, values)
    }
}
