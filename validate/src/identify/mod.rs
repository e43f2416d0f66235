//! `quell identify`: from a step test (a CSV file, or a test Quell runs on a plant FMU) to
//! a fitted FOPDT/SOPDT model, a tuned IMC/AADC/MAADC controller spec, its robustness
//! analysis, and a co-simulation of the controller with the plant it came from.
//!
//! * [`record`]: the test record (time, input, output) from a table;
//! * [`steptest`]: the step test on a plant FMU through the importer;
//! * [`design`]: the fit, the tuning and the controller spec;
//! * [`validation`]: the validation scenario (the plant FMU and the identified model, each
//!   in a loop with the controller) and its verdict;
//! * [`report`]: the Markdown report and its plots.

pub mod design;
pub mod record;
pub mod report;
pub mod steptest;
pub mod validation;

use crate::import::Fmu;
use crate::master::Value;
use quell_control::identify::{fit, Fit, FitOptions, Structure};
use quell_modeldescription::Causality;
use std::path::{Path, PathBuf};

/// Which model structure the controller is designed from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelChoice {
    /// Fit both; take the SOPDT model only when the record supports it clearly: Akaike's
    /// criterion N·ln(SSR/N) + 2p lower by more than 10, and an SSR lower by more than 10⁻⁹
    /// of the output's variation (a record the FOPDT model already reproduces to rounding
    /// is not evidence for a second lag).
    Auto,
    /// FOPDT.
    Fopdt,
    /// SOPDT.
    Sopdt,
}

/// Everything `quell identify` is asked to do.
#[derive(Debug, Clone)]
pub struct Config {
    /// Output folder.
    pub out: PathBuf,
    /// Use a non-empty folder no run wrote.
    pub force: bool,
    /// A recorded test (CSV).
    pub data: Option<PathBuf>,
    /// The plant FMU (step test when there is no data; validation in any case).
    pub plant_fmu: Option<PathBuf>,
    /// The step test's settings (input and output names are used for the data too).
    pub test: steptest::Plan,
    /// Model structure.
    pub model: ModelChoice,
    /// Controller design.
    pub design: design::Options,
    /// The plant input that takes the validation's load step (None: d_<input> or d1 if the
    /// plant has one).
    pub disturbance: Option<String>,
    /// Setpoint step of the validation (None: the test's output change K·Δu).
    pub setpoint_step: Option<f64>,
    /// Skip the validation even with a plant FMU.
    pub no_validation: bool,
    /// Folder of the FMU binaries.
    pub binary_dir: PathBuf,
    /// Generation date written into the FMUs.
    pub date: Option<String>,
}

/// What `quell identify` produced.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The report.
    pub report: PathBuf,
    /// The controller spec.
    pub spec: PathBuf,
    /// The controller FMU.
    pub fmu: PathBuf,
    /// The chosen fit.
    pub fit: Fit,
    /// The design.
    pub designed: design::Designed,
    /// Whether the controller meets the robustness target (None: not validated).
    pub meets_target: Option<bool>,
    /// The verdict in words.
    pub verdict: String,
}

fn sse(f: &Fit) -> f64 {
    f.rms_residual * f.rms_residual * f.residuals.len() as f64
}

/// Picks the fit the controller is designed from, and says why.
pub fn choose(fits: &[Fit], record: &record::Record) -> (usize, String) {
    if fits.len() == 1 {
        return (0, "the structure asked for".into());
    }
    let n = record.output.len() as f64;
    let mean = record.output.iter().sum::<f64>() / n;
    let sst: f64 = record.output.iter().map(|y| (y - mean) * (y - mean)).sum();
    let aic = |f: &Fit| n * (sse(f).max(1e-300 * sst) / n).ln() + 2.0 * f.parameters.len() as f64;
    let (fo, so) = (&fits[0], &fits[1]);
    let gain = aic(fo) - aic(so);
    if gain > 10.0 && sse(fo) - sse(so) > 1e-9 * sst {
        (1, format!("AIC lower by {gain:.1} than the FOPDT fit's"))
    } else {
        (0, format!("the SOPDT fit does not improve on it enough (AIC difference {gain:.1}, SSR {:.3e} against {:.3e})", sse(so), sse(fo)))
    }
}

fn toml_value(v: &Value) -> toml::Value {
    match v {
        Value::Real(x) => toml::Value::Float(*x),
        Value::Integer(i) => toml::Value::Integer(*i),
        Value::Boolean(b) => toml::Value::Boolean(*b),
        Value::String(s) => toml::Value::String(s.clone()),
    }
}

/// The plant input the validation's load step goes to: the one asked for, else d_<input> or
/// d1 if the plant has a Real input of that name.
fn disturbance_input(
    fmu: &Fmu,
    asked: Option<&str>,
    input: &str,
) -> Result<Option<String>, String> {
    let is_input = |name: &str| {
        fmu.variable(name)
            .is_some_and(|v| v.causality() == Causality::Input)
    };
    match asked {
        Some(name) if is_input(name) => Ok(Some(name.to_string())),
        Some(name) => Err(format!(
            "--disturbance {name}: the plant has no input of that name"
        )),
        None => Ok([format!("d_{input}"), "d1".to_string()]
            .into_iter()
            .find(|n| is_input(n))),
    }
}

fn write(path: &Path, text: &str) -> Result<(), String> {
    crate::run::write_atomic(path, text).map_err(|e| format!("{}: {e}", path.display()))
}

/// Runs `quell identify` (see the module documentation).
pub fn identify(config: &Config) -> Result<Outcome, String> {
    crate::run::own_output_folder(&config.out, config.force).map_err(|e| e.to_string())?;
    let out = &config.out;
    let plan = &config.test;
    let plant = match &config.plant_fmu {
        Some(p) => Some(Fmu::open(p).map_err(|e| format!("{}: {e}", p.display()))?),
        None => None,
    };
    // The record: a file, or a step test on the plant.
    let (record, test, origin) = match (&config.data, &plant) {
        (Some(data), _) => {
            let table = crate::csv::read_table(data)?;
            let label = data.display().to_string();
            let record = record::Record::from_table(&table, &label, &plan.input, &plan.output)?;
            (record, None, format!("Recorded test {label}"))
        }
        (None, Some(fmu)) => {
            let test = steptest::step_test(fmu, plan)
                .map_err(|e| format!("{}: step test: {e}", fmu.source.display()))?;
            let origin = format!(
                "Step test on the plant FMU: u0 = {}, Δu = {} at t = {}, {} s after it, step {} s (written to step_test.csv)",
                report::short(test.u0), report::short(test.du), report::short(test.step_time), report::short(test.duration), test.h
            );
            crate::csv::write_csv(&test.record.table(), &out.join("step_test.csv"))?;
            (test.record.clone(), Some(test), origin)
        }
        (None, None) => {
            return Err("give --data (a recorded test) or --plant-fmu (a plant to test)".into())
        }
    };
    let structures: &[Structure] = match config.model {
        ModelChoice::Auto => &[Structure::Fopdt, Structure::Sopdt],
        ModelChoice::Fopdt => &[Structure::Fopdt],
        ModelChoice::Sopdt => &[Structure::Sopdt],
    };
    let fits = structures
        .iter()
        .map(|&structure| {
            fit(
                &record.time,
                &record.input,
                &record.output,
                FitOptions { structure },
            )
            .map_err(|e| format!("{}: {} fit: {e}", record.source, structure.label()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let (chosen, choice) = choose(&fits, &record);
    let chosen_fit = &fits[chosen];
    // A dead time below zero by less than a sample interval or its own 95 % half-width is
    // an estimate of 0; one further below means the output leads the input.
    let spacing = record
        .time
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(0.0, f64::max);
    let theta = chosen_fit
        .parameters
        .iter()
        .find(|p| p.name == "theta")
        .copied();
    if let Some(theta) = theta.filter(|p| p.value < -(spacing.max(p.half_width))) {
        return Err(format!(
            "{}: the fitted dead time is negative ({}): the output moves before the input; check --input and --output",
            record.source, theta.value
        ));
    }
    let mut chosen_fit = chosen_fit.clone();
    for p in chosen_fit
        .parameters
        .iter_mut()
        .filter(|p| p.name == "theta")
    {
        p.value = p.value.max(0.0);
    }
    let designed = design::design(&chosen_fit, &record.source, &config.design)?;
    report::plot_fit(out, &record, &fits.iter().collect::<Vec<_>>())?;
    let name = &config.design.name;
    let spec = out.join(format!("{name}.toml"));
    write(&spec, &designed.spec)?;
    let package = |kind, path: &Path| {
        quell_package::package_from_spec(kind, path, &config.binary_dir, out, config.date.clone())
            .map_err(|e| e.to_string())
    };
    let fmu = package(quell_package::SpecKind::Controller, &spec)?;
    let mut files = vec![format!("`{name}.toml`"), format!("`{name}.fmu`")];
    let validation = match (&plant, config.no_validation) {
        (Some(plant), false) => {
            let model_name = format!("{name}Model");
            let model_spec = out.join(format!("{model_name}.toml"));
            write(
                &model_spec,
                &design::model_plant_spec(&chosen_fit, &model_name),
            )?;
            package(quell_package::SpecKind::Plant, &model_spec)?;
            files.push(format!("`{model_name}.fmu` (the fitted model as a plant)"));
            Some(validate(
                config,
                plant,
                &chosen_fit,
                test.as_ref(),
                &record,
                &format!("{name}.fmu"),
                &format!("{model_name}.fmu"),
            )?)
        }
        _ => None,
    };
    let target_met =
        designed.nominal.ms <= config.design.ms * (1.0 + 1e-6) && designed.robust_margin > 1.0;
    let (meets_target, verdict) = match &validation {
        Some((_, holds)) => {
            let ok = target_met && *holds;
            (Some(ok), format!(
                "**Verdict: the controller {} the robustness target** (Ms ≤ {} on the fitted model: {:.3}; stable for every model in the fit's 95 % box, robust-stability margin {} > 1: {}; the co-simulation with the plant FMU settles after the setpoint and load steps: {}).",
                if ok { "meets" } else { "does not meet" },
                config.design.ms,
                designed.nominal.ms,
                report::short(designed.robust_margin),
                if designed.robust_margin > 1.0 { "yes" } else { "no" },
                if *holds { "yes" } else { "no" }
            ))
        }
        None => (None, format!(
            "**Not validated** (no plant FMU): Ms = {:.3} on the fitted model (target {}), robust-stability margin {}.",
            designed.nominal.ms, config.design.ms, report::short(designed.robust_margin)
        )),
    };
    let text = report::markdown(&report::Contents {
        record: &record,
        origin,
        fits: &fits,
        chosen: &fits[chosen],
        choice,
        designed: &designed,
        ms: config.design.ms,
        files,
        validation: validation.as_ref().map(|v| v.0.clone()),
        verdict: verdict.clone(),
    });
    let report_path = out.join("report.md");
    write(&report_path, &text)?;
    write(&out.join("report.html"), &crate::report::html(&text, out))?;
    Ok(Outcome {
        report: report_path,
        spec,
        fmu,
        fit: chosen_fit,
        designed,
        meets_target,
        verdict,
    })
}

/// Runs the validation scenario; returns its report section and whether its assertions
/// hold (and no FMU failed).
fn validate(
    config: &Config,
    plant: &Fmu,
    fit: &Fit,
    test: Option<&steptest::StepTest>,
    record: &record::Record,
    controller_fmu: &str,
    model_fmu: &str,
) -> Result<(String, bool), String> {
    let out = &config.out;
    let plan = &config.test;
    let du = test.map_or_else(
        || {
            let (lo, hi) = record
                .input
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(*v), b.max(*v))
                });
            if (hi - fit.u0).abs() >= (lo - fit.u0).abs() {
                hi - fit.u0
            } else {
                lo - fit.u0
            }
        },
        |t| t.du,
    );
    let taus: f64 = fit.time_constants().iter().sum();
    let window = test.map_or(8.0 * (taus + fit.delay()), |t| t.duration);
    let h = plan
        .step
        .or(test.map(|t| t.h))
        .or(plant
            .description
            .default_experiment
            .as_ref()
            .and_then(|e| e.step_size))
        .unwrap_or_else(|| {
            let mut d: Vec<f64> = record.time.windows(2).map(|w| w[1] - w[0]).collect();
            d.sort_by(f64::total_cmp);
            d[d.len() / 2]
        });
    let t_r = test
        .map_or(0.0, |t| t.step_time)
        .max(0.05 * window)
        .max(10.0 * h);
    let t_r = (t_r / h).round() * h;
    let window = (window / h).round() * h;
    let disturbance = disturbance_input(plant, config.disturbance.as_deref(), &plan.input)?;
    let limits = match config.design.limits {
        (None, None, _) => Some((fit.u0 - 3.0 * du.abs(), fit.u0 + 3.0 * du.abs())),
        _ => None,
    };
    let plan = validation::Plan {
        plant_fmu: std::path::absolute(&plant.source).map_err(|e| e.to_string())?,
        controller_fmu: controller_fmu.to_string(),
        model_fmu: model_fmu.to_string(),
        input: plan.input.clone(),
        output: plan.output.clone(),
        disturbance,
        plant_parameters: plan
            .parameters
            .iter()
            .map(|(n, v)| (n.clone(), toml_value(v)))
            .collect(),
        u0: fit.u0,
        y0: fit.y0(),
        dr: config.setpoint_step.unwrap_or(fit.gain() * du),
        d: -du,
        h,
        t_r,
        t_d: t_r + window,
        stop: t_r + 2.0 * window,
        limits,
    };
    let text = validation::scenario_text(&plan);
    let path = out.join("validation.toml");
    write(&path, &text)?;
    let scenario = crate::scenario::Scenario::parse(&text, &path.display().to_string())
        .map_err(|e| e.to_string())?;
    let fmus = scenario.import(out).map_err(|e| e.to_string())?;
    let results = scenario.run(&fmus).map_err(|e| e.to_string())?;
    let claims = scenario.judge(&results);
    let dir = out.join("validation");
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut plots = Vec::new();
    for p in scenario.plot_specs() {
        let file = format!("validation/{}.svg", p.name);
        crate::report::plot(
            &out.join(&file),
            &p.title,
            &p.signal,
            p.reference.as_deref(),
            &results,
        )?;
        plots.push((p.title.clone(), file));
    }
    for r in &results {
        crate::csv::write_csv(&r.trace, &dir.join(format!("{}.csv", r.name)))?;
    }
    let failed = results
        .iter()
        .any(|r| !matches!(r.ending, crate::master::Ending::Completed));
    let holds = !failed && claims.iter().all(|c| c.holds);
    let section = crate::report::section(&scenario, &results, &claims, &plots);
    Ok((section, holds))
}
