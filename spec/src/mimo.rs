//! MIMO bodies: the decoupling IMC controllers of chapters 5-6 and the transfer-function
//! matrix plants.
//!
//! ```toml
//! kind = "decoupling-direct"          # decoupling-inverted, decoupling-v, imc-matrix, mimo-aadc
//! name = "FourTankDirect"
//! inputs = ["u1", "u2"]               # plant inputs (the controller's outputs)
//! outputs = ["y1", "y2"]              # plant outputs (the controller's measurements)
//! lambda = [53.0, 39.0]               # decoupling-*: filter time constant per loop
//! dob_lambda = [25.0, 25.0]           # optional MIMO DOB (required for mimo-aadc)
//! sample_period = 0.5                 # optional: a discrete-time controller (exact ZOH)
//! dob_structure = "improved"          # "full" (default, §6.2-6.3) or "improved" (§6.4.1)
//! [[model]]                           # G_m elements (or a [model] state space)
//! output = "y1"
//! input = "u1"
//! gain = 0.6
//! num = [1.0]
//! den = [256.0, 1.0]
//! delay = 60.0
//! [[controller]]                      # imc-matrix: C elements, u ← e of an output
//! output = "u1"
//! input = "y1"
//! [start]                             # optional steady start at an operating point
//! u = [0.5, 0.2]                      # plant inputs there
//! y = [1.0, 0.8]                      # measured outputs there (the setpoints start at them)
//! ```
//!
//! A plant spec has the same `inputs`, `outputs` and model, and `structure = "v"` reads the
//! elements as the g_ij of a V-structure plant (§5.6) whose couplings are held over internal
//! substeps of at most `max_substep` seconds (default 0.1).

use crate::error::{Result, SpecError};
use crate::model::{matrix_from_elements, ElementSpec, MimoModel};
use crate::{Family, SpecBody};
use quell_control::decoupling::{direct_2x2, inverted_2x2};
use quell_control::direct_nxn::direct_nxn;
use quell_control::mimo_imc::{MimoImc, Observer};
use quell_control::tf::TransferFunction;
use quell_control::tfm::TfMatrix;
use quell_control::vstructure::{v_design_2x2, VSimulation};
use serde::Deserialize;

/// The MIMO controller kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum MimoKind {
    /// The direct decoupling design of §5.5.1: for 2×2 models the thesis's design with Δ at
    /// s = 0; for larger models the exact inverse where it is realizable.
    DecouplingDirect,
    /// The inverted decoupling of §5.5.2 (2×2 FOPDT models).
    DecouplingInverted,
    /// A controller matrix given in the spec.
    ImcMatrix,
    /// The V-structure decoupling IMC of §5.6 (2×2).
    DecouplingV,
    /// The MIMO AADC of §6.2 (Fig. 6.2.2): the direct decoupling design with a MIMO DOB;
    /// `dob_lambda` is required.
    MimoAadc,
}

/// Which MIMO disturbance observer a spec with `dob_lambda` builds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DobStructure {
    /// D̂ = C_Q (y − G_m u), C_Q the direct-method inverse with the DOB filters (§6.2, §6.3).
    #[default]
    Full,
    /// The improved MIMO DOB of §6.4.1 (Zhou 2012).
    Improved,
}

/// A command modifier num(s)/den(s).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Prefilter {
    /// Numerator.
    pub num: Vec<f64>,
    /// Denominator.
    pub den: Vec<f64>,
}

impl Prefilter {
    /// The filter as a transfer function.
    pub fn transfer_function(&self) -> Result<TransferFunction> {
        TransferFunction::new("prefilter", &self.num, &self.den, 0.0)
            .map_err(|e| SpecError::new("prefilter", e.to_string()))
    }
}

/// The default longest internal substep of a V-structure model, in seconds.
pub const DEFAULT_MAX_SUBSTEP: f64 = 0.1;

/// A MIMO controller spec's body.
#[derive(Debug, Clone, PartialEq)]
pub struct MimoController {
    /// Kind.
    pub kind: MimoKind,
    /// The model G_m over the plant's inputs and outputs.
    pub model: MimoModel,
    /// Filter time constants per loop (decoupling kinds).
    pub lambda: Vec<f64>,
    /// Controller elements (imc-matrix).
    pub controller: Vec<ElementSpec>,
    /// Filter time constants of the MIMO DOB, one per loop; empty: no DOB.
    pub dob_lambda: Vec<f64>,
    /// The observer structure.
    pub dob_structure: DobStructure,
    /// decoupling-v: the longest internal substep of the V-form model, in seconds.
    pub max_substep: Option<f64>,
    /// Optional command modifier applied to every setpoint (§5.5.2 (B)).
    pub prefilter: Option<Prefilter>,
    /// Actuator limits per plant input.
    pub limits: crate::limits::MimoLimitsSpec,
    /// The operating point the controller starts at, in steady state.
    pub start: Option<MimoStart>,
    /// Sample period in s (0: continuous; exact zero-order hold).
    pub sample_period: f64,
}

/// A steady operating point of a MIMO controller: plant inputs `u` (one per input) and
/// measurements `y` (one per output); the setpoints are expected at `y`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MimoStart {
    /// Plant inputs at the operating point.
    pub u: Vec<f64>,
    /// Measured outputs at the operating point.
    pub y: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MimoControllerToml {
    kind: MimoKind,
    inputs: Vec<String>,
    outputs: Vec<String>,
    #[serde(default)]
    lambda: Vec<f64>,
    model: toml::Value,
    #[serde(default)]
    controller: Vec<ElementSpec>,
    #[serde(default)]
    dob_lambda: Vec<f64>,
    #[serde(default)]
    dob_structure: DobStructure,
    #[serde(default)]
    max_substep: Option<f64>,
    #[serde(default)]
    prefilter: Option<Prefilter>,
    #[serde(default)]
    limits: crate::limits::MimoLimitsSpec,
    #[serde(default)]
    start: Option<MimoStart>,
    #[serde(default)]
    sample_period: f64,
}

fn positive_list(item: &str, values: &[f64]) -> Result<()> {
    for (i, v) in values.iter().enumerate() {
        if !(v.is_finite() && *v > 0.0) {
            return Err(SpecError::new(
                format!("{item}[{i}]"),
                format!("{v}; expected a finite positive time constant"),
            ));
        }
    }
    Ok(())
}

impl MimoController {
    /// Number of loops.
    pub fn loops(&self) -> usize {
        self.model.outputs.len()
    }

    /// The model matrix.
    pub fn model_matrix(&self) -> Result<TfMatrix> {
        self.model.matrix(|_, _| None)
    }

    /// The controller matrix C and, for inverted decoupling, the feedback K (u = C e + K u)
    /// for filter time constants `lambda`.
    pub fn controller_matrix(&self, lambda: &[f64]) -> Result<(TfMatrix, Option<TfMatrix>)> {
        let design = |e: quell_control::DesignError| {
            SpecError::new("model", format!("the {} design fails: {e}", self.kind))
        };
        let two = || -> Result<[f64; 2]> {
            lambda.try_into().map_err(|_| {
                SpecError::new(
                    "lambda",
                    format!("{} needs two values, got {}", self.kind, lambda.len()),
                )
            })
        };
        let n = self.loops();
        match self.kind {
            MimoKind::DecouplingDirect | MimoKind::MimoAadc if n > 2 => {
                if lambda.len() != n {
                    return Err(SpecError::new(
                        "lambda",
                        format!("{n} values needed, got {}", lambda.len()),
                    ));
                }
                Ok((
                    direct_nxn(&self.model_matrix()?, lambda).map_err(design)?,
                    None,
                ))
            }
            MimoKind::DecouplingDirect | MimoKind::MimoAadc => Ok((
                direct_2x2(&self.model_matrix()?, two()?).map_err(design)?,
                None,
            )),
            MimoKind::DecouplingV => Ok((
                v_design_2x2(&self.model_matrix()?, two()?).map_err(design)?,
                None,
            )),
            MimoKind::DecouplingInverted => {
                let d = inverted_2x2(&self.model_matrix()?, two()?).map_err(design)?;
                let (c, k) = d.matrices().map_err(design)?;
                Ok((c, Some(k)))
            }
            MimoKind::ImcMatrix => Ok((
                matrix_from_elements(
                    "controller",
                    &self.model.inputs,
                    &self.model.outputs,
                    &self.controller,
                    |_, _| None,
                )?,
                None,
            )),
        }
    }

    /// The observer for filter time constants `lambda`, if the spec has a DOB.
    pub fn observer(&self, lambda: &[f64]) -> Result<Option<Observer>> {
        if self.dob_lambda.is_empty() {
            return Ok(None);
        }
        let model = self.model_matrix()?;
        let fail =
            |e: quell_control::DesignError| SpecError::new("dob_lambda", format!("DOB: {e}"));
        match self.dob_structure {
            DobStructure::Full if self.loops() > 2 => {
                let inverse = direct_nxn(&model, lambda).map_err(fail)?;
                Ok(Some(Observer::full(&inverse, &model)))
            }
            DobStructure::Full => {
                let l: [f64; 2] = lambda.try_into().map_err(|_| {
                    SpecError::new(
                        "dob_lambda",
                        format!("two values needed, got {}", lambda.len()),
                    )
                })?;
                let inverse = direct_2x2(&model, l).map_err(fail)?;
                Ok(Some(Observer::full(&inverse, &model)))
            }
            DobStructure::Improved => Observer::improved(&model, lambda).map(Some).map_err(fail),
        }
    }

    /// The running controller for designed matrices.
    pub fn build(
        &self,
        c: &TfMatrix,
        k: Option<&TfMatrix>,
        observer: Option<&Observer>,
    ) -> Result<MimoImc> {
        let model = self.model_matrix()?;
        let prefilter = self
            .prefilter
            .as_ref()
            .map(Prefilter::transfer_function)
            .transpose()?;
        match self.kind {
            MimoKind::DecouplingV => {
                MimoImc::v_structure(c, &model, self.max_substep.unwrap_or(DEFAULT_MAX_SUBSTEP))
            }
            _ => MimoImc::build_with_prefilter(c, k, &model, observer, prefilter.as_ref()),
        }
        .map_err(|e| SpecError::new("model", format!("the controller cannot be built: {e}")))
    }
}

impl SpecBody for MimoController {
    const FAMILY: Family = Family::MimoController;

    fn from_table(table: toml::Table) -> Result<Self> {
        let t: MimoControllerToml = crate::deserialize(table)?;
        Ok(Self {
            kind: t.kind,
            model: MimoModel::parse(t.model, t.inputs, t.outputs)?,
            lambda: t.lambda,
            controller: t.controller,
            dob_lambda: t.dob_lambda,
            dob_structure: t.dob_structure,
            max_substep: t.max_substep,
            prefilter: t.prefilter,
            limits: t.limits,
            start: t.start,
            sample_period: t.sample_period,
        })
    }

    fn check(&self) -> Result<()> {
        let n = self.loops();
        self.limits.check("limits", self.model.inputs.len())?;
        if !(self.sample_period.is_finite() && self.sample_period >= 0.0) {
            return Err(SpecError::new(
                "sample_period",
                format!(
                    "{}; expected a finite period ≥ 0 (0: continuous)",
                    self.sample_period
                ),
            ));
        }
        if let Some(start) = &self.start {
            for (item, values, count) in [
                ("start.u", &start.u, self.model.inputs.len()),
                ("start.y", &start.y, n),
            ] {
                if values.len() != count {
                    return Err(SpecError::new(
                        item,
                        format!("{} values; expected {count}, one per signal", values.len()),
                    ));
                }
                if let Some(bad) = values.iter().find(|v| !v.is_finite()) {
                    return Err(SpecError::new(
                        item,
                        format!("{bad}; expected finite values"),
                    ));
                }
            }
        }
        if self.model.inputs.len() != n {
            return Err(SpecError::new(
                "inputs",
                format!(
                    "{} inputs for {n} outputs; a decoupling controller needs a square model",
                    self.model.inputs.len()
                ),
            ));
        }
        positive_list("lambda", &self.lambda)?;
        positive_list("dob_lambda", &self.dob_lambda)?;
        if self.kind != MimoKind::ImcMatrix && self.lambda.len() != n {
            return Err(SpecError::new(
                "lambda",
                format!("{} values for {n} loops", self.lambda.len()),
            ));
        }
        if self.kind == MimoKind::ImcMatrix && self.controller.is_empty() {
            return Err(SpecError::new(
                "controller",
                "imc-matrix needs [[controller]] elements",
            ));
        }
        if self.kind != MimoKind::ImcMatrix && !self.controller.is_empty() {
            return Err(SpecError::new(
                "controller",
                "[[controller]] elements are for kind imc-matrix; the other kinds design C",
            ));
        }
        if self.kind == MimoKind::DecouplingV
            && (!self.dob_lambda.is_empty() || self.prefilter.is_some())
        {
            return Err(SpecError::new(
                "kind",
                "decoupling-v takes no dob_lambda or prefilter (the thesis defines neither for the V structure)",
            ));
        }
        match (self.kind, self.max_substep) {
            (MimoKind::DecouplingV, Some(s)) if !(s.is_finite() && s > 0.0) => {
                return Err(SpecError::new(
                    "max_substep",
                    format!("{s}; expected a positive time"),
                ))
            }
            (MimoKind::DecouplingV, _) | (_, None) => {}
            (_, Some(_)) => {
                return Err(SpecError::new(
                    "max_substep",
                    "applies to decoupling-v only",
                ))
            }
        }
        if self.kind == MimoKind::MimoAadc && self.dob_lambda.is_empty() {
            return Err(SpecError::new(
                "dob_lambda",
                "mimo-aadc needs dob_lambda (one DOB filter time constant per loop)",
            ));
        }
        if !self.dob_lambda.is_empty() && self.dob_lambda.len() != n {
            return Err(SpecError::new(
                "dob_lambda",
                format!("{} values for {n} loops", self.dob_lambda.len()),
            ));
        }
        let (c, k) = self.controller_matrix(&self.lambda)?;
        let q = self.observer(&self.dob_lambda)?;
        self.build(&c, k.as_ref(), q.as_ref())?;
        Ok(())
    }
}

/// How the elements of a MIMO plant couple.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Structure {
    /// P canonical form: y = G u.
    #[default]
    P,
    /// V canonical form: y_i = g_ii (u_i + Σ_{j≠i} g_ij y_j).
    V,
}

/// A MIMO plant spec's body.
#[derive(Debug, Clone, PartialEq)]
pub struct MimoPlant {
    /// The model.
    pub model: MimoModel,
    /// How the elements couple.
    pub structure: Structure,
    /// V structure: the longest internal substep in seconds.
    pub max_substep: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MimoPlantToml {
    inputs: Vec<String>,
    outputs: Vec<String>,
    model: toml::Value,
    #[serde(default)]
    structure: Structure,
    #[serde(default)]
    max_substep: Option<f64>,
}

impl SpecBody for MimoPlant {
    const FAMILY: Family = Family::MimoPlant;

    fn from_table(table: toml::Table) -> Result<Self> {
        let t: MimoPlantToml = crate::deserialize(table)?;
        Ok(Self {
            model: MimoModel::parse(t.model, t.inputs, t.outputs)?,
            structure: t.structure,
            max_substep: t.max_substep,
        })
    }

    fn check(&self) -> Result<()> {
        match (self.structure, self.max_substep) {
            (Structure::V, Some(s)) if !(s.is_finite() && s > 0.0) => Err(SpecError::new(
                "max_substep",
                format!("{s}; expected a positive time"),
            )),
            (Structure::V, _) => VSimulation::new(
                &self.model.matrix(|_, _| None)?,
                self.max_substep.unwrap_or(DEFAULT_MAX_SUBSTEP),
            )
            .map(|_| ())
            .map_err(|e| SpecError::new("model", e.to_string())),
            (Structure::P, Some(_)) => Err(SpecError::new(
                "max_substep",
                "applies to V-structure plants only (structure = \"v\")",
            )),
            (Structure::P, None) => Ok(()),
        }
    }
}

impl std::fmt::Display for MimoKind {
    /// The kind as written in a spec.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&crate::spelling(self))
    }
}
