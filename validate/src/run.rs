//! The main job: run every scenario in a folder and write CSVs, plots and the report.

use crate::report;
use crate::scenario::{CaseResult, Scenario, ScenarioError};
use std::path::{Path, PathBuf};

/// Outcome of the whole suite.
#[derive(Debug, Default)]
pub struct Summary {
    /// Scenarios run.
    pub scenarios: usize,
    /// Cases run.
    pub cases: usize,
    /// Claims that hold.
    pub claims_hold: usize,
    /// Claims expected to hold that fail, with their text.
    pub claims_failed: Vec<String>,
    /// Thesis claims that Quell's numbers contradict, as documented in the scenarios.
    pub claims_not_reproduced: Vec<String>,
    /// The report file.
    pub report: PathBuf,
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

/// Runs every scenario of `scenario_dir` with the FMUs of `fmu_dir`; writes results to `out`.
pub fn run_all(scenario_dir: &Path, fmu_dir: &Path, out: &Path) -> Result<Summary, ScenarioError> {
    let io = |p: &Path| {
        let label = p.display().to_string();
        move |e| ScenarioError::Io(label, e)
    };
    std::fs::create_dir_all(out).map_err(io(out))?;
    let mut summary = Summary::default();
    let mut text = String::from("# Quell validation report\n\nEvery thesis case study co-simulated by the Quell harness with the packaged FMUs. Tables give the metrics of each case; claims are the thesis's statements checked on our numbers.\n\n");
    for file in scenario_files(scenario_dir)? {
        let scenario = Scenario::load(&file)?;
        let fmus = scenario.import(fmu_dir)?;
        let results = scenario.run(&fmus)?;
        let dir = out.join(&scenario.name);
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let stride = scenario
            .output_interval
            .map(|dt| ((dt / scenario.step).round() as usize).max(1))
            .unwrap_or(1);
        for r in &results {
            let path = dir.join(format!("{}.csv", r.name));
            let thinned = crate::master::Trace {
                columns: r.trace.columns.clone(),
                rows: r.trace.rows.iter().step_by(stride).cloned().collect(),
            };
            crate::csv::write_csv(&thinned, &path).map_err(io(&path))?;
        }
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
                    return Err(ScenarioError::Invalid(
                        scenario.name.clone(),
                        format!("plot {}: error = true needs a reference", spec.name),
                    ))
                }
                (false, reference) => (spec.signal.clone(), reference),
            };
            report::plot(&out.join(&file), &spec.title, &signal, reference, &chosen)
                .map_err(|e| ScenarioError::Invalid(scenario.name.clone(), format!("plot: {e}")))?;
            plots.push((spec.title, file));
        }
        let claims = scenario.judge(&results);
        for c in &claims {
            let line = format!("{}: {}", scenario.name, c.claim.text);
            match (c.holds, c.claim.holds) {
                (true, true) => summary.claims_hold += 1,
                (false, false) => summary.claims_not_reproduced.push(line),
                _ => summary.claims_failed.push(line),
            }
        }
        text.push_str(&report::section(&scenario, &results, &claims, &plots));
        for sweep in &scenario.sweeps {
            let result = scenario.run_sweep(sweep, &fmus)?;
            let file = format!("{}/{}.svg", scenario.name, sweep.name);
            report::plot_sweep(&out.join(&file), &result)
                .map_err(|e| ScenarioError::Invalid(scenario.name.clone(), format!("plot: {e}")))?;
            text.push_str(&report::sweep_table(&result));
            text.push_str(&format!("![{}]({file})\n\n", sweep.title));
        }
        for spec in &scenario.gershgorin {
            let invalid = |e: String| ScenarioError::Invalid(scenario.name.clone(), e);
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
                .map_err(|e| invalid(format!("plot: {e}")))?;
            text.push_str(&report::gershgorin_table(&result));
            text.push_str(&format!("![{}]({file})\n\n", spec.title));
            let line = format!("{}: {}", scenario.name, spec.text);
            match (result.holds, spec.holds) {
                (true, true) => summary.claims_hold += 1,
                (false, false) => summary.claims_not_reproduced.push(line),
                _ => summary.claims_failed.push(line),
            }
        }
        summary.scenarios += 1;
        summary.cases += results.len();
    }
    summary.report = out.join("report.md");
    std::fs::write(&summary.report, text).map_err(io(&summary.report))?;
    Ok(summary)
}
