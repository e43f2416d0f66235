//! The main job: run every scenario of a set and write CSVs, plots and the report.
//!
//! Every case (and every case × frequency of a sweep) is a task; tasks run in parallel on a
//! thread pool (rayon) and their results are gathered in the order of the scenario files, so
//! the output does not depend on the number of workers: it is the serial run's, bit for bit.
//! Each distinct `.fmu` is unpacked and loaded once for the whole run.
//!
//! **The output folder belongs to the run.** A folder that a previous run wrote (it holds the
//! marker file `.quell-results`) is emptied first; any other non-empty folder is refused
//! unless `force` is set. Results are written through temporary files and renamed into
//! place, so a file that exists is complete; a case that fails keeps its rows as
//! `<case>.partial.csv`.

use crate::import::Fmu;
use crate::master::MasterError;
use crate::report;
use crate::scenario::{CaseResult, RunOptions, Scenario, ScenarioError};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// The marker a run leaves in its output folder.
pub const MARKER: &str = ".quell-results";

/// Outcome of the whole suite.
#[derive(Debug, Default)]
pub struct Summary {
    /// Scenarios run.
    pub scenarios: usize,
    /// Cases run (sweep points included).
    pub cases: usize,
    /// Claims that hold.
    pub claims_hold: usize,
    /// Claims expected to hold that fail, with their text.
    pub claims_failed: Vec<String>,
    /// Thesis claims that Quell's numbers contradict, as documented in the scenarios.
    pub claims_not_reproduced: Vec<String>,
    /// Claims documented as not holding that hold.
    pub claims_unexpected: Vec<String>,
    /// Every claim or assertion with its verdict, in report order (for JUnit).
    pub verdicts: Vec<crate::junit::Verdict>,
    /// Per scenario: name, cases, CPU seconds of its tasks.
    pub timings: Vec<(String, usize, f64)>,
    /// Metric values compared with a reference, and how many of them agree to 0.1 %.
    pub accuracy: (usize, usize),
    /// The metrics that do not agree to 0.1 % at the default step ("scenario case metric.kind:
    /// difference").
    pub inaccurate: Vec<String>,
    /// The accuracy tables as CSV rows (results/accuracy.csv).
    pub accuracy_csv: Vec<String>,
    /// The report file.
    pub report: PathBuf,
}

/// Reports progress while the suite runs.
pub trait Progress: Sync {
    /// The number of tasks about to run.
    fn start(&self, tasks: usize);
    /// One task of `scenario` finished.
    fn task_done(&self, scenario: &str);
    /// Every task of `scenario` finished (`cases` tasks, `seconds` of CPU).
    fn scenario_done(&self, scenario: &str, cases: usize, seconds: f64);
}

/// No progress output.
pub struct Silent;

impl Progress for Silent {
    fn start(&self, _: usize) {}
    fn task_done(&self, _: &str) {}
    fn scenario_done(&self, _: &str, _: usize, _: f64) {}
}

/// What to run and where.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// Scenario files.
    pub scenarios: Vec<PathBuf>,
    /// The folder the scenarios' FMU paths are relative to.
    pub fmu_dir: PathBuf,
    /// The output folder.
    pub out: PathBuf,
    /// Worker threads (None: one per core).
    pub jobs: Option<usize>,
    /// Use a non-empty folder that no run wrote (emptying it).
    pub force: bool,
    /// Also run each case at h/2 (h/4 for one case per scenario) and compute the
    /// continuous-time references of the cases in claims (the accuracy tables).
    pub accuracy: bool,
}

/// Why the suite could not run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A scenario failed.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The output folder cannot be used.
    #[error("{0}")]
    Output(String),
}

/// Scenario files (`*.toml`) in `dir`, sorted by name.
pub fn scenario_files(dir: &Path) -> Result<Vec<PathBuf>, ScenarioError> {
    let entries =
        std::fs::read_dir(dir).map_err(|e| ScenarioError::Io(dir.display().to_string(), e))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    Ok(files)
}

/// Makes `out` an empty folder this run owns (see the module documentation).
pub fn own_output_folder(out: &Path, force: bool) -> Result<(), RunError> {
    let fail = |e: std::io::Error| RunError::Output(format!("{}: {e}", out.display()));
    if out.exists() {
        if !out.is_dir() {
            return Err(RunError::Output(format!(
                "{} exists and is not a folder",
                out.display()
            )));
        }
        let entries: Vec<PathBuf> = std::fs::read_dir(out)
            .map_err(fail)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect();
        if !entries.is_empty() && !out.join(MARKER).is_file() && !force {
            return Err(RunError::Output(format!(
                "{} is not empty and no earlier run wrote it; choose another folder or pass --force to empty it",
                out.display()
            )));
        }
        for entry in entries {
            let meta = std::fs::symlink_metadata(&entry).map_err(fail)?;
            if meta.is_dir() {
                std::fs::remove_dir_all(&entry).map_err(fail)?;
            } else {
                std::fs::remove_file(&entry).map_err(fail)?;
            }
        }
    } else {
        std::fs::create_dir_all(out).map_err(fail)?;
    }
    std::fs::write(out.join(MARKER), "written by quell run\n").map_err(fail)?;
    Ok(())
}

/// The temporary file beside `path` that a write goes to before it is renamed into place
/// (hidden, and named by this process).
pub fn temporary_beside(path: &Path) -> std::path::PathBuf {
    path.with_file_name(format!(
        ".{}.{}.tmp",
        path.file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        std::process::id()
    ))
}

/// Writes `text` to `path` through a temporary file renamed into place.
pub fn write_atomic(path: &Path, text: &str) -> Result<(), String> {
    let temp = temporary_beside(path);
    std::fs::write(&temp, text)
        .and_then(|()| std::fs::rename(&temp, path))
        .map_err(|e| {
            let _ = std::fs::remove_file(&temp);
            format!("{}: {e}", path.display())
        })
}

/// One unit of parallel work.
enum Task {
    /// Case `case` of scenario `scenario`.
    Case { scenario: usize, case: usize },
    /// Case `case` of sweep `sweep` at frequency index `omega`.
    Sweep {
        scenario: usize,
        sweep: usize,
        case: usize,
        omega: usize,
    },
    /// Case `case` at the step divided by `divisor` (2 or 4), for its step error and order.
    Refined {
        scenario: usize,
        case: usize,
        divisor: u32,
    },
    /// The continuous-time reference of case `case`.
    Reference { scenario: usize, case: usize },
}

impl Task {
    fn scenario(&self) -> usize {
        match self {
            Task::Case { scenario, .. }
            | Task::Sweep { scenario, .. }
            | Task::Refined { scenario, .. }
            | Task::Reference { scenario, .. } => *scenario,
        }
    }
}

/// What a task produced.
enum Produced {
    /// A case run.
    Run(CaseResult),
    /// A sweep point.
    Point(crate::scenario::SweepPoint),
    /// The metrics of a refined run.
    Metrics(crate::accuracy::CaseMetrics),
    /// A reference, or why there is none.
    Reference(Result<crate::accuracy::CaseMetrics, String>),
}

/// The cases whose values a claim compares.
fn claimed(s: &Scenario) -> Vec<usize> {
    (0..s.cases.len())
        .filter(|&ci| {
            let name = &s.cases[ci].name;
            s.claims
                .iter()
                .any(|c| &c.smaller == name || c.larger.as_ref() == Some(name))
        })
        .collect()
}

/// Imports every FMU the scenarios name, each distinct file once.
fn import_all(
    scenarios: &[Scenario],
    fmu_dir: &Path,
) -> Result<Vec<BTreeMap<String, Fmu>>, ScenarioError> {
    let mut cache: BTreeMap<PathBuf, Fmu> = BTreeMap::new();
    let mut out = Vec::new();
    for s in scenarios {
        let mut map = BTreeMap::new();
        for (name, file) in &s.fmus {
            let path = fmu_dir.join(file);
            let fmu = match cache.get(&path) {
                Some(f) => f.clone(),
                None => {
                    let f = Fmu::open(&path)
                        .map_err(|e| ScenarioError::Import(s.label(), name.clone(), Box::new(e)))?;
                    cache.insert(path, f.clone());
                    f
                }
            };
            s.check_description(name, &fmu)?;
            map.insert(name.clone(), fmu);
        }
        out.push(map);
    }
    Ok(out)
}

/// A reference run's cost relative to one co-simulation of the case at its step (for the
/// order tasks start in; adaptive integration to 1e-10 with every dead-time echo).
const REFERENCE_COST: f64 = 8.0;

/// Runs every scenario of `config`; writes results to `config.out`.
pub fn run_all(config: &RunConfig, progress: &dyn Progress) -> Result<Summary, RunError> {
    let scenarios: Vec<Scenario> = config
        .scenarios
        .iter()
        .map(|f| Scenario::load(f))
        .collect::<Result<_, _>>()?;
    let mut names = std::collections::BTreeSet::new();
    for s in &scenarios {
        if !names.insert(s.name.clone()) {
            return Err(RunError::Output(format!(
                "two scenarios are called \"{}\"; their results would share a folder",
                s.name
            )));
        }
    }
    own_output_folder(&config.out, config.force)?;
    let fmus = import_all(&scenarios, &config.fmu_dir)?;
    let out = &config.out;
    for s in &scenarios {
        let dir = out.join(&s.name);
        std::fs::create_dir_all(&dir)
            .map_err(|e| RunError::Output(format!("{}: {e}", dir.display())))?;
    }
    let mut tasks = Vec::new();
    for (si, s) in scenarios.iter().enumerate() {
        for ci in 0..s.cases.len() {
            tasks.push(Task::Case {
                scenario: si,
                case: ci,
            });
        }
        for (wi, w) in s.sweeps.iter().enumerate() {
            for ci in 0..w.cases.len() {
                for oi in 0..w.omegas.len() {
                    tasks.push(Task::Sweep {
                        scenario: si,
                        sweep: wi,
                        case: ci,
                        omega: oi,
                    });
                }
            }
        }
        if config.accuracy && !s.metrics.is_empty() {
            for ci in 0..s.cases.len() {
                tasks.push(Task::Refined {
                    scenario: si,
                    case: ci,
                    divisor: 2,
                });
            }
            let claims = claimed(s);
            if let Some(first) = claims
                .first()
                .copied()
                .or((!s.cases.is_empty()).then_some(0))
            {
                tasks.push(Task::Refined {
                    scenario: si,
                    case: first,
                    divisor: 4,
                });
            }
            for ci in claims {
                tasks.push(Task::Reference {
                    scenario: si,
                    case: ci,
                });
            }
        }
    }
    let per_scenario: Vec<usize> = (0..scenarios.len())
        .map(|si| tasks.iter().filter(|t| t.scenario() == si).count())
        .collect();
    let done: Vec<AtomicUsize> = (0..scenarios.len()).map(|_| AtomicUsize::new(0)).collect();
    let seconds: Vec<Mutex<f64>> = (0..scenarios.len()).map(|_| Mutex::new(0.0)).collect();
    progress.start(tasks.len());
    let run_task = |task: &Task| -> Result<Produced, ScenarioError> {
        let started = Instant::now();
        let si = task.scenario();
        let s = &scenarios[si];
        let result = match task {
            Task::Case { case, .. } => {
                let case = &s.cases[*case];
                let csv = out.join(&s.name).join(format!("{}.csv", case.name));
                s.run_case(
                    case,
                    &fmus[si],
                    &RunOptions {
                        csv: Some(&csv),
                        thin: true,
                        // The trace is kept for the report's plots only.
                        kept_rows: Some(crate::report::MAX_POINTS),
                        ..RunOptions::default()
                    },
                )
                .map(Produced::Run)
            }
            Task::Refined { case, divisor, .. } => s
                .run_case(
                    &s.cases[*case],
                    &fmus[si],
                    &RunOptions {
                        metrics_only: true,
                        ..RunOptions::at(s.case_step(Some(&s.cases[*case])) / f64::from(*divisor))
                    },
                )
                .map(|r| Produced::Metrics(r.metrics)),
            Task::Reference { case, .. } => Ok(Produced::Reference(
                crate::reference::reference_metrics(s, &s.cases[*case], &fmus[si])
                    .map_err(|e| e.to_string()),
            )),
            Task::Sweep {
                sweep, case, omega, ..
            } => {
                let w = &s.sweeps[*sweep];
                s.sweep_point(
                    w,
                    &w.cases[*case],
                    w.omegas[*omega],
                    &fmus[si],
                    config.accuracy,
                )
                .map(Produced::Point)
            }
        };
        *seconds[si].lock().expect("not poisoned") += started.elapsed().as_secs_f64();
        progress.task_done(&s.name);
        if done[si].fetch_add(1, Ordering::SeqCst) + 1 == per_scenario[si] {
            let cpu = *seconds[si].lock().expect("not poisoned");
            progress.scenario_done(&s.name, per_scenario[si], cpu);
        }
        result
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(config.jobs.unwrap_or(0))
        .build()
        .map_err(|e| RunError::Output(format!("cannot start the worker threads: {e}")))?;
    // The workers take the tasks from one queue, the costliest first (a reference or an h/4
    // run started last would keep one core busy alone); results go back to task order, so
    // the output does not depend on the order they finish in.
    let cost = |t: &Task| -> f64 {
        let s = &scenarios[t.scenario()];
        let steps = |case: usize| (s.stop - s.start) / s.case_step(Some(&s.cases[case]));
        match t {
            Task::Case { case, .. } => steps(*case),
            Task::Refined { case, divisor, .. } => f64::from(*divisor) * steps(*case),
            Task::Reference { case, .. } => REFERENCE_COST * steps(*case),
            Task::Sweep { sweep, omega, .. } => {
                // With the accuracy runs, the point's check run at twice its step too.
                let w = &s.sweeps[*sweep];
                let runs = if config.accuracy { 1.5 } else { 1.0 };
                runs * (s.stop - s.start) / s.sweep_step(w, w.omegas[*omega])
            }
        }
    };
    let mut queue: Vec<(usize, f64)> = tasks.iter().map(cost).enumerate().collect();
    queue.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let mut finished: Vec<(usize, Result<Produced, ScenarioError>)> = pool.install(|| {
        queue
            .iter()
            .par_bridge()
            .map(|(i, _)| (*i, run_task(&tasks[*i])))
            .collect()
    });
    finished.sort_by_key(|(i, _)| *i);
    let results: Vec<Result<Produced, ScenarioError>> =
        finished.into_iter().map(|(_, r)| r).collect();
    let mut results = results.into_iter();
    let mut summary = Summary::default();
    let mut text = String::from("# Quell validation report\n\nEvery thesis case study co-simulated by the Quell harness with the packaged FMUs. Tables give the metrics of each case; claims are the thesis's statements checked on our numbers.\n\n");
    for (si, s) in scenarios.iter().enumerate() {
        // Every run of a scenario must complete without an FMU error: the implicit
        // assertion of each case. A scenario with a failed run reports the failures (exit 1)
        // instead of tables and claims built on missing runs; the others go on.
        let mine: Vec<Result<Produced, ScenarioError>> = (0..per_scenario[si])
            .filter_map(|_| results.next())
            .collect();
        let mut failed = Vec::new();
        for (t, r) in tasks.iter().filter(|t| t.scenario() == si).zip(&mine) {
            let what = match t {
                Task::Case { case, .. } => s.cases[*case].name.clone(),
                Task::Sweep {
                    sweep, case, omega, ..
                } => format!(
                    "{} in sweep {} at ω = {} rad/s",
                    s.sweeps[*sweep].cases[*case],
                    s.sweeps[*sweep].name,
                    s.sweeps[*sweep].omegas[*omega]
                ),
                Task::Refined { case, divisor, .. } => {
                    format!("{} at h/{divisor}", s.cases[*case].name)
                }
                Task::Reference { .. } => continue,
            };
            let verdict = |holds: bool, comparison: String| crate::junit::Verdict {
                scenario: s.name.clone(),
                text: format!("{what} runs without FMU error"),
                comparison,
                holds,
                expected: true,
                note: None,
            };
            match r {
                Err(ScenarioError::Run(_, _, e)) if matches!(**e, MasterError::Call { .. }) => {
                    summary.verdicts.push(verdict(false, e.to_string()));
                    summary
                        .claims_failed
                        .push(format!("{}: {what} runs without FMU error: {e}", s.name));
                    failed.push(format!("- {what}: {e}"));
                }
                Err(_) => {}
                Ok(_) if matches!(t, Task::Case { .. }) => {
                    summary.verdicts.push(verdict(true, "completed".into()))
                }
                Ok(_) => {}
            }
        }
        // Bad input (settings, values, names) and unwritable results stay errors (exit 2).
        let fmu_failure = |e: &ScenarioError| matches!(e, ScenarioError::Run(_, _, m) if matches!(**m, MasterError::Call { .. }));
        if mine.iter().any(|r| matches!(r, Err(e) if !fmu_failure(e))) {
            let e = mine
                .into_iter()
                .find_map(|r| r.err().filter(|e| !fmu_failure(e)))
                .expect("found above");
            return Err(e.into());
        }
        if !failed.is_empty() {
            let _ = std::fmt::Write::write_fmt(
                &mut text,
                format_args!(
                    "## {}\n\nNot every run completed, so no tables or claims are reported:\n\n{}\n\n",
                    s.title,
                    failed.join("\n")
                ),
            );
            summary.scenarios += 1;
            summary.cases += per_scenario[si];
            continue;
        }
        let mut results = mine.into_iter();
        let run = |p: Produced| match p {
            Produced::Run(r) => r,
            _ => unreachable!("tasks and results are in the same order"),
        };
        let cases: Vec<CaseResult> = (0..s.cases.len())
            .map(|_| results.next().expect("one result per task").map(run))
            .collect::<Result<_, _>>()?;
        let mut sweeps = Vec::new();
        for w in &s.sweeps {
            let mut series = Vec::new();
            for name in &w.cases {
                let mut values = Vec::new();
                for _ in &w.omegas {
                    match results.next().expect("one result per task")? {
                        Produced::Point(p) => values.push(p),
                        _ => unreachable!("tasks and results are in the same order"),
                    }
                }
                let label = s.case(name).expect("checked").label.clone();
                series.push((name.clone(), label, values));
            }
            sweeps.push(crate::scenario::SweepResult {
                sweep: w.clone(),
                series,
            });
        }
        let mut accuracy: Vec<crate::accuracy::CaseAccuracy> = cases
            .iter()
            .zip(&s.cases)
            .map(|(r, c)| crate::accuracy::CaseAccuracy {
                case: r.name.clone(),
                label: r.label.clone(),
                step: s.case_step(Some(c)),
                at_h: r.metrics.clone(),
                ..Default::default()
            })
            .collect();
        for t in tasks.iter().filter(|t| {
            t.scenario() == si && matches!(t, Task::Refined { .. } | Task::Reference { .. })
        }) {
            let produced = results.next().expect("one result per task")?;
            match (t, produced) {
                (
                    Task::Refined {
                        case, divisor: 2, ..
                    },
                    Produced::Metrics(m),
                ) => accuracy[*case].half = Some(m),
                (Task::Refined { case, .. }, Produced::Metrics(m)) => {
                    accuracy[*case].quarter = Some(m)
                }
                (Task::Reference { case, .. }, Produced::Reference(r)) => {
                    accuracy[*case].reference = Some(r)
                }
                _ => unreachable!("tasks and results are in the same order"),
            }
        }
        text.push_str(&scenario_report(
            s,
            &fmus[si],
            &cases,
            &sweeps,
            config.accuracy.then_some(accuracy.as_slice()),
            out,
            &mut summary,
        )?);
        summary.scenarios += 1;
        summary.cases += per_scenario[si];
        summary.timings.push((
            s.name.clone(),
            per_scenario[si],
            *seconds[si].lock().expect("not poisoned"),
        ));
    }
    summary.report = out.join("report.md");
    write_atomic(&summary.report, &text).map_err(RunError::Output)?;
    write_atomic(&out.join("report.html"), &crate::report::html(&text, out))
        .map_err(RunError::Output)?;
    if config.accuracy {
        let csv = format!(
            "scenario,case,metric,kind,step,at_h,at_h_half,step_error,richardson,reference,relative_difference\n{}",
            summary.accuracy_csv.join("")
        );
        write_atomic(&out.join("accuracy.csv"), &csv).map_err(RunError::Output)?;
    }
    Ok(summary)
}

/// Plots, claims and the report section of one scenario.
fn scenario_report(
    scenario: &Scenario,
    fmus: &BTreeMap<String, Fmu>,
    results: &[CaseResult],
    sweeps: &[crate::scenario::SweepResult],
    accuracy: Option<&[crate::accuracy::CaseAccuracy]>,
    out: &Path,
    summary: &mut Summary,
) -> Result<String, RunError> {
    let invalid = |e: String| RunError::Scenario(ScenarioError::Invalid(scenario.label(), e));
    let mut plots = Vec::new();
    for spec in scenario.plot_specs() {
        let file = format!("{}/{}.svg", scenario.name, spec.name);
        let mut chosen: Vec<CaseResult> = results
            .iter()
            .filter(|r| spec.cases.is_empty() || spec.cases.contains(&r.name))
            .cloned()
            .collect();
        let (signal, reference) = match (spec.error, spec.reference.as_deref()) {
            (true, Some(reference)) => {
                let name = format!("{} − {reference}", spec.signal);
                for r in &mut chosen {
                    r.trace = r.trace.with_difference(&name, &spec.signal, reference);
                }
                (name, None)
            }
            (true, None) => {
                return Err(invalid(format!(
                    "plot {}: error = true needs a reference",
                    spec.name
                )))
            }
            (false, reference) => (spec.signal.clone(), reference),
        };
        report::plot(&out.join(&file), &spec.title, &signal, reference, &chosen)
            .map_err(|e| invalid(format!("plot {}: {e}", spec.name)))?;
        plots.push((spec.title, file));
    }
    let claims = scenario.judge(results);
    for c in &claims {
        summary
            .verdicts
            .push(crate::junit::Verdict::of(&scenario.name, c));
        let line = format!("{}: {}", scenario.name, c.claim.text);
        match (c.holds, c.claim.holds) {
            (true, true) => summary.claims_hold += 1,
            (false, false) => summary.claims_not_reproduced.push(line),
            (true, false) => summary.claims_unexpected.push(line),
            (false, true) => summary.claims_failed.push(line),
        }
    }
    let mut text = report::section(scenario, results, &claims, &plots);
    if let Some(accuracy) = accuracy {
        let table = crate::accuracy::rows(scenario, accuracy);
        let flips = crate::accuracy::could_flip(&claims, &table);
        for r in &table {
            if let Some(d) = r.relative {
                summary.accuracy.0 += 1;
                if d <= crate::accuracy::TARGET {
                    summary.accuracy.1 += 1;
                } else {
                    summary.inaccurate.push(format!(
                        "{} {} {}.{}: {:.3} %",
                        scenario.name,
                        r.case,
                        r.metric,
                        r.kind,
                        100.0 * d
                    ));
                }
            }
        }
        summary
            .accuracy_csv
            .push(crate::accuracy::csv_rows(scenario, &table));
        text.push_str(&crate::accuracy::section(
            scenario, accuracy, &table, &flips,
        ));
    }
    for result in sweeps {
        let file = format!("{}/{}.svg", scenario.name, result.sweep.name);
        report::plot_sweep(&out.join(&file), result)
            .map_err(|e| invalid(format!("plot {}: {e}", result.sweep.name)))?;
        text.push_str(&report::sweep_table(result));
        text.push_str(&format!("![{}]({file})\n\n", result.sweep.title));
    }
    for spec in &scenario.gershgorin {
        let fmu = fmus.get(&spec.controller).ok_or_else(|| {
            invalid(format!(
                "gershgorin {}: no FMU \"{}\"",
                spec.name, spec.controller
            ))
        })?;
        let result = crate::gershgorin::analyse(spec, fmu)
            .map_err(|e| invalid(format!("gershgorin {}: {e}", spec.name)))?;
        let file = format!("{}/{}.svg", scenario.name, spec.name);
        report::plot_gershgorin(&out.join(&file), &result)
            .map_err(|e| invalid(format!("plot {}: {e}", spec.name)))?;
        text.push_str(&report::gershgorin_table(&result));
        text.push_str(&format!("![{}]({file})\n\n", spec.title));
        let line = format!("{}: {}", scenario.name, spec.text);
        match (result.holds, spec.holds) {
            (true, true) => summary.claims_hold += 1,
            (false, false) => summary.claims_not_reproduced.push(line),
            (true, false) => summary.claims_unexpected.push(line),
            (false, true) => summary.claims_failed.push(line),
        }
    }
    Ok(text)
}
