//! `quell identify`: a step test (recorded, or run on a plant FMU) in, a tuned controller
//! spec and FMU, its margins and a validation co-simulation out.

use super::Failure;
use quell_spec::siso::SisoKind;
use quell_validate::identify::{self, design, steptest, ModelChoice};
use std::path::PathBuf;

/// Fit a model to a step test, design and validate a controller.
#[derive(Debug, clap::Args)]
#[command(after_help = "Examples:
  quell identify --data step_test.csv --input u --output y --out heater_id
  quell identify --plant-fmu target/fmus/FopdtPlant.fmu --input u --output y_measured --u-min 0 --u-max 1
  quell identify --data step_test.csv --input u --output y --plant-fmu Heater.fmu --kind imc --ms 1.6
  quell identify --plant-fmu Tank.fmu --input q --output h --u0 0.5 --du 0.005 --set area=2.0

With --data, the model is fitted to the recorded test (the input is read as held from
each sample to the next); with --plant-fmu alone, Quell runs a step test on the plant
(u0 held until the output settles, then a step of du; written to step_test.csv). Both
FOPDT and SOPDT models are fitted (--model), with 95 % intervals; the controller is
tuned for the target peak sensitivity Ms on the fitted model, packaged as an FMU with a
steady start at the operating point, and, given a plant FMU, co-simulated with it and
with the fitted model (setpoint step, load step, actuator limits). The output folder
holds the spec, the FMUs, the plots, validation.toml (rerun it with quell run) and
report.md.

Exit status: 0 the controller meets the robustness target (or, without a plant FMU,
was designed), 1 it does not, 2 an error.")]
pub struct Args {
    /// A recorded test (CSV: a time column first, then named columns).
    #[arg(long, value_name = "CSV")]
    data: Option<PathBuf>,
    /// The plant FMU: a step test on it when there is no --data; the validation in any case.
    #[arg(long, value_name = "FMU")]
    plant_fmu: Option<PathBuf>,
    /// The plant input (column of --data, input of --plant-fmu).
    #[arg(long)]
    input: String,
    /// The plant output (column of --data, variable of --plant-fmu).
    #[arg(long)]
    output: String,
    /// Model structure the controller is designed from.
    #[arg(long, value_enum, default_value = "auto")]
    model: ModelArg,
    /// Controller kind.
    #[arg(long, value_enum, default_value = "maadc")]
    kind: KindArg,
    /// Target peak sensitivity Ms on the fitted model.
    #[arg(long, default_value_t = design::DEFAULT_MS)]
    ms: f64,
    /// λ instead of the tuning rule's.
    #[arg(long)]
    lambda: Option<f64>,
    /// DOB filter time constant instead of the tuning rule's.
    #[arg(long)]
    q_tau: Option<f64>,
    /// Lowest plant input (actuator limit, written into the spec).
    #[arg(long, allow_hyphen_values = true)]
    u_min: Option<f64>,
    /// Highest plant input.
    #[arg(long, allow_hyphen_values = true)]
    u_max: Option<f64>,
    /// Largest rate of change of the plant input, per second.
    #[arg(long)]
    rate_max: Option<f64>,
    /// Name of the controller FMU.
    #[arg(long, default_value = "IdentifiedController")]
    name: String,
    /// Step test: operating-point input (default: the input's start value, else 0).
    #[arg(long, allow_hyphen_values = true)]
    u0: Option<f64>,
    /// Step test: step size (default 10 % of |u0|, 1 when u0 = 0).
    #[arg(long, allow_hyphen_values = true)]
    du: Option<f64>,
    /// Communication step (default: the plant's DefaultExperiment stepSize).
    #[arg(long)]
    step: Option<f64>,
    /// Step test: time at u0 before the step (default: until the output settles).
    #[arg(long)]
    settle: Option<f64>,
    /// Step test: time after the step (default: until the output settles).
    #[arg(long)]
    duration: Option<f64>,
    /// Set a plant parameter, name=value (repeatable; step test and validation).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<String>,
    /// Plant input that takes the validation's load step (default: d_<input> or d1).
    #[arg(long)]
    disturbance: Option<String>,
    /// Setpoint step of the validation (default: the test's output change K·du).
    #[arg(long, allow_hyphen_values = true)]
    setpoint_step: Option<f64>,
    /// Design only, even with a plant FMU.
    #[arg(long)]
    no_validation: bool,
    /// Most communication steps of one step-test run.
    #[arg(long, default_value_t = 2_000_000)]
    max_steps: u64,
    /// Output folder.
    #[arg(long, default_value = "identify")]
    out: PathBuf,
    /// Use a non-empty output folder that no quell run wrote (emptying it).
    #[arg(long)]
    force: bool,
}

/// Model structure.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum ModelArg {
    /// Fit both; SOPDT only when the record clearly supports it (AIC).
    Auto,
    /// First order plus dead time.
    Fopdt,
    /// Second order plus dead time.
    Sopdt,
}

/// Controller kind.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum KindArg {
    /// IMC alone.
    Imc,
    /// IMC on the measured error plus the DOB.
    Aadc,
    /// IMC around the nominal model plus the noise-reducing DOB (order 6).
    Maadc,
}

pub fn run(args: Args, quiet: bool) -> Result<(), Failure> {
    let binary_dir = std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(PathBuf::from))
        .ok_or_else(|| Failure::error("cannot locate the folder of this executable"))?;
    let parameters = args
        .set
        .iter()
        .map(|s| super::parse_setting(s))
        .collect::<Result<Vec<_>, _>>()?;
    let config = identify::Config {
        out: args.out,
        force: args.force,
        data: args.data,
        plant_fmu: args.plant_fmu,
        test: steptest::Plan {
            input: args.input,
            output: args.output,
            u0: args.u0,
            du: args.du,
            step: args.step,
            settle: args.settle,
            duration: args.duration,
            parameters,
            max_steps: args.max_steps,
        },
        model: match args.model {
            ModelArg::Auto => ModelChoice::Auto,
            ModelArg::Fopdt => ModelChoice::Fopdt,
            ModelArg::Sopdt => ModelChoice::Sopdt,
        },
        design: design::Options {
            kind: match args.kind {
                KindArg::Imc => SisoKind::Imc,
                KindArg::Aadc => SisoKind::Aadc,
                KindArg::Maadc => SisoKind::Maadc,
            },
            ms: args.ms,
            lambda: args.lambda,
            q_tau: args.q_tau,
            limits: (args.u_min, args.u_max, args.rate_max),
            name: args.name,
        },
        disturbance: args.disturbance,
        setpoint_step: args.setpoint_step,
        no_validation: args.no_validation,
        binary_dir,
        date: std::env::var("QUELL_GENERATION_DATE").ok(),
    };
    let outcome = identify::identify(&config).map_err(Failure::error)?;
    if !quiet {
        let f = &outcome.fit;
        let params: Vec<String> = f
            .parameters
            .iter()
            .map(|p| format!("{} = {} ± {:.2e}", p.name, p.value, p.half_width))
            .collect();
        println!(
            "{} fit (R² = {:.6}): {}",
            f.structure.label(),
            f.r_squared,
            params.join(", ")
        );
        let m = &outcome.designed.nominal;
        let d = &outcome.designed.design;
        println!(
            "controller: λ = {:.4}, q_tau = {:.4}; Ms = {:.3}, Mt = {:.3}, GM = {:.2}, PM = {:.1}°",
            d.lambda, d.q_tau, m.ms, m.mt, m.gain_margin, m.phase_margin
        );
        println!("{}", outcome.verdict.replace("**", ""));
        println!(
            "spec {}, FMU {}, report {}",
            outcome.spec.display(),
            outcome.fmu.display(),
            outcome.report.display()
        );
    }
    match outcome.meets_target {
        Some(false) => Err(Failure::check(
            "the controller does not meet the robustness target (see the report)",
        )),
        _ => Ok(()),
    }
}
