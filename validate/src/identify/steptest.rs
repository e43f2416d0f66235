//! A step test on a plant FMU, run by Quell's master: the input held at u₀ until the output
//! settles, then stepped to u₀ + Δu and held until it settles again.
//!
//! Choices, where the caller gives none:
//!
//! * u₀: the input's start value in the model description (0 without one); Δu: 10 % of
//!   |u₀| (1 when u₀ = 0). A nonlinear plant is linearized by the test, so its Δu should be
//!   small enough for the response to stay linear (the second-order error in the gain is
//!   about Δu/u₀ times the curvature: a 1 % step on a square-root tank, 0.5 %);
//! * the communication step: the DefaultExperiment's stepSize, else (stop − start)/500;
//! * the settling time before the step: the shortest of 20, 40, 80, … steps after which the
//!   output moves less than 10⁻⁹·(1 + |y|) over the second half of the run;
//! * the duration after the step: the shortest of 100, 200, 400, … steps after which the
//!   output has changed and moves less than 10⁻⁴ of its change over the last fifth.
//!
//! Every run starts the FMU afresh (the search reruns from t = 0), so the record is one
//! uninterrupted test.

use super::record::Record;
use crate::import::Fmu;
use crate::master::{Coupling, Experiment, Master, Recording, Value};
use crate::signal::Signal;
use quell_modeldescription::{Causality, ScalarType};

/// What the step test does (None: the choice of the module documentation).
#[derive(Debug, Clone, Default)]
pub struct Plan {
    /// The plant input stepped.
    pub input: String,
    /// The plant output recorded.
    pub output: String,
    /// Operating-point input.
    pub u0: Option<f64>,
    /// Size of the step.
    pub du: Option<f64>,
    /// Communication step.
    pub step: Option<f64>,
    /// Time at u₀ before the step.
    pub settle: Option<f64>,
    /// Time after the step.
    pub duration: Option<f64>,
    /// Parameters set on the plant (name, value).
    pub parameters: Vec<(String, Value)>,
    /// Most communication steps of one run.
    pub max_steps: u64,
}

/// A completed step test.
#[derive(Debug, Clone)]
pub struct StepTest {
    /// The record (input reconstructed from the step it was given, output as recorded).
    pub record: Record,
    /// Operating-point input.
    pub u0: f64,
    /// Step size.
    pub du: f64,
    /// When the input stepped.
    pub step_time: f64,
    /// Time recorded after the step.
    pub duration: f64,
    /// Communication step.
    pub h: f64,
}

const LABEL: &str = "plant";

fn run(
    fmu: &Fmu,
    plan: &Plan,
    u0: f64,
    du: f64,
    h: f64,
    step_at: u64,
    steps: u64,
) -> Result<(Vec<f64>, Vec<f64>), String> {
    let mut master = Master::new(vec![(LABEL.to_string(), fmu)]);
    for (name, value) in &plan.parameters {
        master
            .parameter(&format!("{LABEL}.{name}"), value.clone())
            .map_err(|e| format!("plant parameter {name}: {e}"))?;
    }
    let input = format!("{LABEL}.{}", plan.input);
    master
        .drive(
            &input,
            Signal::Step {
                time: step_at as f64 * h,
                before: u0,
                after: u0 + du,
            },
        )
        .map_err(|e| format!("input {}: {e}", plan.input))?;
    let output = format!("{LABEL}.{}", plan.output);
    master
        .record(&output)
        .map_err(|e| format!("output {}: {e}", plan.output))?;
    let experiment = Experiment {
        coupling: Coupling::Hold,
        recording: Recording::AfterStep,
        max_steps: plan.max_steps,
        ..Experiment::new(0.0, steps as f64 * h, h)
    };
    let trace = master.trace(&experiment).map_err(|e| e.to_string())?;
    let (t, y) = (trace.time(), trace.column(&output).unwrap_or_default());
    if let Some(k) = y.iter().position(|v| !v.is_finite()) {
        return Err(format!(
            "the output {} is {} at t = {}",
            plan.output, y[k], t[k]
        ));
    }
    Ok((t, y))
}

fn range(values: &[f64]) -> f64 {
    let (lo, hi) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(*v), b.max(*v))
        });
    hi - lo
}

/// Runs the step test `plan` on `fmu`.
pub fn step_test(fmu: &Fmu, plan: &Plan) -> Result<StepTest, String> {
    let input = fmu
        .variable(&plan.input)
        .ok_or_else(|| format!("the plant has no variable \"{}\"", plan.input))?;
    if input.causality() != Causality::Input || input.scalar_type() != Some(ScalarType::Real) {
        return Err(format!(
            "\"{}\" is not a Real input of the plant",
            plan.input
        ));
    }
    if fmu.variable(&plan.output).is_none() {
        return Err(format!("the plant has no variable \"{}\"", plan.output));
    }
    let u0 = plan
        .u0
        .or_else(|| input.real.as_ref().and_then(|r| r.start))
        .unwrap_or(0.0);
    let du = plan
        .du
        .unwrap_or(if u0 == 0.0 { 1.0 } else { 0.1 * u0.abs() });
    if !(u0.is_finite() && du.is_finite() && du != 0.0) {
        return Err(format!(
            "u0 = {u0}, du = {du}: the step needs a finite u0 and a finite non-zero du"
        ));
    }
    let de = fmu.description.default_experiment.as_ref();
    let h = plan
        .step
        .or(de.and_then(|e| e.step_size))
        .or_else(|| {
            let e = de?;
            Some((e.stop_time? - e.start_time.unwrap_or(0.0)) / 500.0)
        })
        .ok_or("the plant's description gives no step size: pass --step")?;
    if !(h.is_finite() && h > 0.0) {
        return Err(format!(
            "step {h}: expected a finite positive communication step"
        ));
    }
    let budget = plan.max_steps;
    let to_steps = |t: f64| (t / h).round().max(1.0) as u64;
    let too_long = |what: &str| {
        format!(
            "the plant's output does not settle {what} within {budget} steps of {h} s; pass --settle and --duration (or a larger --step)"
        )
    };
    // Settle at u₀ (the step is placed after the run).
    let settle_steps = match plan.settle {
        Some(t) => to_steps(t),
        None => {
            let mut n = 20u64;
            loop {
                let (_, y) = run(fmu, plan, u0, du, h, n + 1, n)?;
                let tail = &y[y.len() / 2..];
                let scale = 1.0 + tail.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                if range(tail) <= 1e-9 * scale {
                    break n;
                }
                n *= 2;
                if n > budget {
                    return Err(too_long("at u0"));
                }
            }
        }
    };
    let step_time = settle_steps as f64 * h;
    let mut after = match plan.duration {
        Some(t) => to_steps(t),
        None => 100,
    };
    let (time, y) = loop {
        let total = settle_steps + after;
        if total > budget {
            return Err(too_long("after the step"));
        }
        let (t, y) = run(fmu, plan, u0, du, h, settle_steps, total)?;
        if plan.duration.is_some() {
            break (t, y);
        }
        let at_step = t
            .iter()
            .position(|t| *t >= step_time - 0.5 * h)
            .unwrap_or(0);
        let change = y[y.len() - 1] - y[at_step];
        let tail = &y[y.len() - (after as usize / 5).max(2)..];
        let scale = 1e-12 * (1.0 + y[at_step].abs());
        if change.abs() > scale && range(tail) <= 1e-4 * change.abs() {
            break (t, y);
        }
        after *= 2;
    };
    // Thin the record to about RECORD_SAMPLES samples, with the step on a kept sample: the
    // kept samples are exact samples of the response, and the input is still held between
    // them, so the fit loses nothing but time.
    let stride = (y.len() / RECORD_SAMPLES).max(1);
    if settle_steps % stride as u64 == 0 {
        return Ok(finish(
            plan,
            fmu,
            u0,
            du,
            h,
            settle_steps,
            after,
            stride,
            time,
            y,
        ));
    }
    let settle = (settle_steps / stride as u64 + 1) * stride as u64;
    let (time, y) = run(fmu, plan, u0, du, h, settle, settle + after)?;
    Ok(finish(plan, fmu, u0, du, h, settle, after, stride, time, y))
}

/// Samples kept in a step test's record.
pub const RECORD_SAMPLES: usize = 4000;

#[allow(clippy::too_many_arguments)]
fn finish(
    plan: &Plan,
    fmu: &Fmu,
    u0: f64,
    du: f64,
    h: f64,
    settle_steps: u64,
    after: u64,
    stride: usize,
    time: Vec<f64>,
    y: Vec<f64>,
) -> StepTest {
    let time: Vec<f64> = time.into_iter().step_by(stride).collect();
    let y: Vec<f64> = y.into_iter().step_by(stride).collect();
    let step_time = settle_steps as f64 * h;
    let input_values = time
        .iter()
        .map(|t| {
            if *t >= step_time - 0.5 * h {
                u0 + du
            } else {
                u0
            }
        })
        .collect();
    StepTest {
        record: Record {
            source: fmu.source.display().to_string(),
            input_name: plan.input.clone(),
            output_name: plan.output.clone(),
            time,
            input: input_values,
            output: y,
        },
        u0,
        du,
        step_time,
        duration: after as f64 * h,
        h,
    }
}
