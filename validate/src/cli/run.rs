//! `quell run`: every scenario of a set, in parallel, with progress; exit 1 when a claim
//! fails.

use super::Failure;
use indicatif::{ProgressBar, ProgressStyle};
use quell_validate::run::{run_all, scenario_files, Progress, RunConfig};
use std::io::IsTerminal;
use std::path::PathBuf;

/// Run scenarios: CSVs, plots, the report (Markdown and self-contained HTML), optionally a
/// JUnit file of the claims and assertions.
#[derive(Debug, clap::Args)]
#[command(after_help = "Examples:
  quell run                                   every thesis scenario (validate/scenarios)
  quell run my_loop.toml --out ci-results
  quell run validate/scenarios/conical_tank_4_3.toml --jobs 1
  quell run my_loop.toml --junit ci-results/junit.xml --no-accuracy

The output folder belongs to the run: one an earlier run wrote is emptied first, any other
non-empty folder is refused unless --force. Progress goes to stderr: a bar on a terminal, a
line per finished scenario otherwise.")]
pub struct Args {
    /// Scenario files or folders of them (default: validate/scenarios).
    paths: Vec<PathBuf>,
    /// Folder the scenarios' FMU paths are relative to.
    #[arg(long, default_value = "target/fmus")]
    fmus: PathBuf,
    /// Output folder.
    #[arg(long, default_value = "results")]
    out: PathBuf,
    /// Worker threads (default: one per core).
    #[arg(long)]
    jobs: Option<usize>,
    /// Empty a non-empty output folder that no earlier run wrote.
    #[arg(long)]
    force: bool,
    /// Skip the accuracy tables (half- and quarter-step reruns, the continuous-time
    /// references of the cases claims are checked on, and the sweeps' step checks).
    #[arg(long)]
    no_accuracy: bool,
    /// Also write the verdict of every claim and assertion as a JUnit XML report.
    #[arg(long, value_name = "FILE")]
    junit: Option<PathBuf>,
}

struct Bar(ProgressBar);

impl Progress for Bar {
    fn start(&self, tasks: usize) {
        self.0.set_length(tasks as u64);
    }
    fn task_done(&self, scenario: &str) {
        self.0.set_message(scenario.to_string());
        self.0.inc(1);
    }
    fn scenario_done(&self, scenario: &str, cases: usize, seconds: f64) {
        self.0
            .println(format!("{scenario}: {cases} cases, {seconds:.1} CPU s"));
    }
}

struct Lines;

impl Progress for Lines {
    fn start(&self, _: usize) {}
    fn task_done(&self, _: &str) {}
    fn scenario_done(&self, scenario: &str, cases: usize, seconds: f64) {
        eprintln!("{scenario}: {cases} cases, {seconds:.1} CPU s");
    }
}

pub fn run(args: Args, quiet: bool) -> Result<(), Failure> {
    let paths = if args.paths.is_empty() {
        vec![PathBuf::from("validate/scenarios")]
    } else {
        args.paths.clone()
    };
    let mut scenarios = Vec::new();
    for p in paths {
        if p.is_dir() {
            scenarios.extend(scenario_files(&p)?);
        } else {
            scenarios.push(p);
        }
    }
    let config = RunConfig {
        scenarios,
        fmu_dir: args.fmus,
        out: args.out,
        jobs: args.jobs,
        force: args.force,
        accuracy: !args.no_accuracy,
    };
    let started = std::time::Instant::now();
    let summary = if quiet {
        run_all(&config, &quell_validate::run::Silent)?
    } else if std::io::stderr().is_terminal() {
        let bar = ProgressBar::new(0).with_style(
            ProgressStyle::with_template(
                "{bar:40} {pos}/{len} cases, {elapsed} elapsed, ETA {eta} {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        let progress = Bar(bar);
        let summary = run_all(&config, &progress);
        progress.0.finish_and_clear();
        summary?
    } else {
        run_all(&config, &Lines)?
    };
    if let Some(path) = &args.junit {
        let seconds: Vec<(String, f64)> = summary
            .timings
            .iter()
            .map(|(name, _, t)| (name.clone(), *t))
            .collect();
        let xml = quell_validate::junit::document(&summary.verdicts, &seconds);
        std::fs::write(path, xml).map_err(|e| {
            Failure::error(format!(
                "{}: cannot write the JUnit report: {e}",
                path.display()
            ))
        })?;
    }
    if !quiet {
        eprintln!(
            "{} scenarios, {} cases in {:.1} s; claims: {} hold, {} documented as not reproduced, {} fail; report: {}",
            summary.scenarios,
            summary.cases,
            started.elapsed().as_secs_f64(),
            summary.claims_hold,
            summary.claims_not_reproduced.len(),
            summary.claims_failed.len(),
            summary.report.display()
        );
        for line in &summary.claims_unexpected {
            eprintln!("documented as not holding, but holds: {line}");
        }
    }
    if summary.claims_failed.is_empty() {
        Ok(())
    } else {
        Err(Failure::check(format!(
            "{} {} not hold:\n  {}",
            summary.claims_failed.len(),
            if summary.claims_failed.len() == 1 {
                "claim or assertion does"
            } else {
                "claims or assertions do"
            },
            summary.claims_failed.join("\n  ")
        )))
    }
}
