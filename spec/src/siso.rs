//! SISO bodies: the IMC / AADC / MAADC controller of chapters 3-4 and the transfer-function
//! plant.
//!
//! ```toml
//! kind = "maadc"                   # imc | aadc | maadc
//! name = "TestProblemB_MAADC"
//! [model]                          # K·num(s)/den(s)·e^{-delay·s}, or a, b, c, d
//! num = [2.0, 1.0]
//! den = [1.0, 2.0, 1.0]
//! delay = 1.0
//! [tuning]
//! lambda = 0.025                   # IMC filter time constant
//! q_tau = 0.02                     # DOB filter time constant
//! q_order = 6                      # DOB filter order (default 1 for aadc, 6 for maadc)
//! [io]                             # optional names and unit of the signals
//! setpoint = "r"
//! [limits]                         # optional actuator limits (crate::limits)
//! u_min = 0.0
//! u_max = 1.0
//! [sampling]                       # optional: a discrete-time controller (crate::sampling)
//! period = 0.5
//! [start]                          # optional steady start at an operating point
//! u = 0.3                          # plant input there
//! y = 1.2                          # measured output there (the setpoint starts at it too)
//! ```
//!
//! Kinds: `imc` (DOB off), `aadc` (DOB on, IMC on the measured error: Fig. 4.2.2), `maadc`
//! (DOB on, IMC around the nominal model: Fig. 4.2.3).
//!
//! A plant spec has the same `[model]` and an optional `[output_disturbance]` filter F
//! (num, den) through which the output disturbance reaches the output (§3.3's G_D).

use crate::bounds::MAX_FILTER_ORDER;
use crate::error::{Result, SpecError};
use crate::header::check_signal_names;
use crate::model::SisoModelSpec;
use crate::{Family, SpecBody};
use quell_control::siso::SisoMaadcDesign;
use quell_control::tf::TransferFunction;
use serde::Deserialize;

/// The SISO controller kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SisoKind {
    /// IMC alone.
    Imc,
    /// IMC on the measured error plus the (modified) DOB.
    Aadc,
    /// IMC around the nominal model plus the noise-reducing (modified) DOB.
    Maadc,
}

/// Tuning values (they become FMU parameters).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tuning {
    /// IMC filter time constant λ.
    pub lambda: f64,
    /// IMC filter order (default: the lowest that makes c proper).
    #[serde(default)]
    pub imc_order: Option<u32>,
    /// DOB filter time constant.
    #[serde(default = "default_q_tau")]
    pub q_tau: f64,
    /// DOB filter order (default 1 for aadc and imc, 6 for maadc).
    #[serde(default)]
    pub q_order: Option<u32>,
    /// Invert zeros of the model at s = 0, giving an integrating inverse (the §3.4
    /// mass-spring; only marginally stable internally, so it has to be asked for).
    #[serde(default)]
    pub invert_origin_zeros: bool,
}

fn default_q_tau() -> f64 {
    0.02
}

/// Names and unit of the controller's signals.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Io {
    /// Setpoint input.
    pub setpoint: String,
    /// Measurement input.
    pub measurement: String,
    /// Plant input (output of the controller).
    pub output: String,
    /// Disturbance estimate output.
    pub estimate: String,
    /// Unit of the signals.
    pub unit: Option<String>,
}

impl Default for Io {
    fn default() -> Self {
        Self {
            setpoint: "r".into(),
            measurement: "y".into(),
            output: "u".into(),
            estimate: "d_hat".into(),
            unit: None,
        }
    }
}

/// A SISO controller spec's body.
#[derive(Debug, Clone, PartialEq)]
pub struct SisoController {
    /// Controller kind.
    pub kind: SisoKind,
    /// The plant model.
    pub model: SisoModelSpec,
    /// Tuning.
    pub tuning: Tuning,
    /// Signal names.
    pub io: Io,
    /// Actuator limits.
    pub limits: crate::limits::LimitsSpec,
    /// The operating point the controller starts at, in steady state.
    pub start: Option<SteadyStart>,
    /// Sample period and discretization (period 0: continuous).
    pub sampling: crate::sampling::SamplingSpec,
}

/// A steady operating point: every internal state starts at the steady state of plant input
/// `u` and measurement `y` with the setpoint at `y`, so a loop started there stays there.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SteadyStart {
    /// Plant input at the operating point.
    pub u: f64,
    /// Measured output at the operating point.
    pub y: f64,
}

impl SteadyStart {
    /// Checks that both values are finite (items `start.u`, `start.y`).
    pub fn check(&self) -> Result<()> {
        for (item, value) in [("start.u", self.u), ("start.y", self.y)] {
            if !value.is_finite() {
                return Err(SpecError::new(
                    item,
                    format!("{value}; expected a finite value"),
                ));
            }
        }
        Ok(())
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SisoControllerToml {
    kind: SisoKind,
    model: toml::Value,
    tuning: Tuning,
    #[serde(default)]
    io: Io,
    #[serde(default)]
    limits: crate::limits::LimitsSpec,
    #[serde(default)]
    start: Option<SteadyStart>,
    #[serde(default)]
    sampling: crate::sampling::SamplingSpec,
}

/// Reads a `[model]` table as a SISO model.
pub(crate) fn siso_model(value: toml::Value, item: &str) -> Result<SisoModelSpec> {
    value
        .try_into()
        .map_err(|e: toml::de::Error| SpecError::new(item, e.message().to_string()))
}

fn positive(item: &str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SpecError::new(
            item,
            format!("{value}; expected a finite positive time constant"),
        ))
    }
}

impl SisoController {
    /// The design the spec asks for, with the defaults of its kind.
    pub fn design(&self) -> Result<SisoMaadcDesign> {
        Ok(SisoMaadcDesign {
            model: self
                .model
                .transfer_function("model")
                .map_err(|e| e.within("model"))?,
            lambda: self.tuning.lambda,
            imc_order: self.tuning.imc_order,
            dob: self.kind != SisoKind::Imc,
            q_tau: self.tuning.q_tau,
            q_order: self
                .tuning
                .q_order
                .unwrap_or(if self.kind == SisoKind::Maadc { 6 } else { 1 }),
            feedback_from_model: self.kind == SisoKind::Maadc,
            invert_origin_zeros: self.tuning.invert_origin_zeros,
        })
    }
}

impl SpecBody for SisoController {
    const FAMILY: Family = Family::SisoController;

    fn from_table(table: toml::Table) -> Result<Self> {
        let t: SisoControllerToml = crate::deserialize(table)?;
        Ok(Self {
            kind: t.kind,
            model: siso_model(t.model, "model")?,
            tuning: t.tuning,
            io: t.io,
            limits: t.limits,
            start: t.start,
            sampling: t.sampling,
        })
    }

    fn check(&self) -> Result<()> {
        self.limits.check("limits")?;
        self.sampling.check("sampling")?;
        if let Some(start) = self.start {
            start.check()?;
        }
        positive("tuning.lambda", self.tuning.lambda)?;
        positive("tuning.q_tau", self.tuning.q_tau)?;
        for (item, order) in [
            ("tuning.imc_order", self.tuning.imc_order),
            ("tuning.q_order", self.tuning.q_order),
        ] {
            if let Some(n) = order {
                if n == 0 || n > MAX_FILTER_ORDER {
                    return Err(SpecError::new(
                        item,
                        format!("{n}; expected a filter order from 1 to {MAX_FILTER_ORDER}"),
                    ));
                }
            }
        }
        let io = &self.io;
        let names = [
            io.setpoint.clone(),
            io.measurement.clone(),
            io.output.clone(),
            io.estimate.clone(),
        ];
        check_signal_names("io", &names)?;
        let design = self.design()?;
        design
            .network()
            .map_err(|e| SpecError::new("model", format!("the design fails: {e}")))?;
        if self.sampling.period > 0.0 {
            let mut controller = quell_control::siso::SisoMaadc::new(design)
                .map_err(|e| SpecError::new("model", format!("the design fails: {e}")))?;
            controller
                .set_sampling(self.sampling.period, self.sampling.discretization())
                .map_err(|e| SpecError::new("sampling.period", e.to_string()))?;
        }
        Ok(())
    }
}

/// A SISO plant spec's body.
#[derive(Debug, Clone, PartialEq)]
pub struct SisoPlant {
    /// The transfer function.
    pub model: SisoModelSpec,
    /// Optional filter F through which d2 reaches the output (no dead time).
    pub output_disturbance: Option<SisoModelSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SisoPlantToml {
    model: toml::Value,
    #[serde(default)]
    output_disturbance: Option<toml::Value>,
}

impl SisoPlant {
    /// G(k·s)·gain: the model with every time constant scaled by `time_scale` and the gain
    /// by `gain_scale`.
    pub fn transfer_function(&self, time_scale: f64, gain_scale: f64) -> Result<TransferFunction> {
        let scale = |p: &[f64]| -> Vec<f64> {
            let n = p.len();
            p.iter()
                .enumerate()
                .map(|(i, c)| c * time_scale.powi((n - 1 - i) as i32))
                .collect()
        };
        let g = self
            .model
            .transfer_function("model")
            .map_err(|e| e.within("model"))?;
        let num: Vec<f64> = scale(&g.num).iter().map(|c| c * gain_scale).collect();
        TransferFunction::new("model", &num, &scale(&g.den), g.delay)
            .map_err(|e| SpecError::new("model", e.to_string()))
    }

    /// F, if given.
    pub fn disturbance_filter(&self) -> Result<Option<TransferFunction>> {
        self.output_disturbance
            .as_ref()
            .map(|f| {
                f.transfer_function("output_disturbance")
                    .map_err(|e| e.within("output_disturbance"))
            })
            .transpose()
    }

    /// Whether u reaches y without delay or lag (biproper and no dead time).
    pub fn feedthrough(&self) -> bool {
        self.transfer_function(1.0, 1.0)
            .map(|g| g.relative_degree() == 0 && g.delay == 0.0)
            .unwrap_or(false)
    }
}

impl SpecBody for SisoPlant {
    const FAMILY: Family = Family::SisoPlant;

    fn from_table(table: toml::Table) -> Result<Self> {
        let t: SisoPlantToml = crate::deserialize(table)?;
        Ok(Self {
            model: siso_model(t.model, "model")?,
            output_disturbance: t
                .output_disturbance
                .map(|v| siso_model(v, "output_disturbance"))
                .transpose()?,
        })
    }

    fn check(&self) -> Result<()> {
        self.transfer_function(1.0, 1.0)?;
        if self.disturbance_filter()?.is_some_and(|f| f.delay != 0.0) {
            return Err(SpecError::new(
                "output_disturbance.delay",
                "the output-disturbance filter takes no dead time",
            ));
        }
        Ok(())
    }
}

impl std::fmt::Display for SisoKind {
    /// The kind as written in a spec.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&crate::spelling(self))
    }
}
