//! Nonlinear bodies (chapters 7-10): the observers and controllers built from a control-affine
//! model, and the nonlinear plants.
//!
//! ```toml
//! kind = "dob-states"            # dob-observer, chen-dob, maadc
//! model = "cstr"                 # test-problem-c, cstr, fermenter, quadruple-tank, or "expression"
//! name = "CstrStateDob"
//! tau = 0.02                     # filter time constant
//! [parameters]                   # optional: the model's nominal parameters
//! [region]                       # the operating region (a box of states)
//! lower = [0.3, 0.0]
//! upper = [0.9, 2.0]
//! ```
//!
//! The maadc kind (nonlinear IMC + DOB) also takes `[limits]` (`u_min`, `u_max`, `anti_windup`;
//! `rate_max` with a sample period), `[start]` (`u`, `y`: a steady start at that operating
//! point) and `[sampling]` (`period`; the method is the exact zero-order hold).
//!
//! With `model = "expression"` an `[expression]` table gives the model as text: `states`,
//! `inputs`, `outputs`, `parameters = [["name", value], …]`, `f` (one per state), `g` (per
//! input, one per state), `h` (one per output) and `initial`. A plant spec names its model
//! the same way and may give its `initial` state.

use crate::error::{Result, SpecError};
use crate::model::NonlinearModel;
use crate::{Family, SpecBody};
use quell_control::nonlinear::builtin::Builtin;
use quell_control::nonlinear::chen::lyapunov_gain;
use quell_control::nonlinear::expression::ExpressionSpec;
use quell_control::nonlinear::lie::{
    check_characteristic_matrix, check_minimum_phase, relative_degrees, zero_dynamics_eigenvalues,
    Region,
};
use quell_control::nonlinear::ControlAffine;
use serde::Deserialize;
use std::collections::BTreeMap;

/// The nonlinear controller kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum NonlinearKind {
    /// The DOB with measured states (§7.3; MIMO §10.2).
    DobStates,
    /// The DOB with an embedded state observer (§8.2). SISO.
    DobObserver,
    /// The comparison observer of [Chen2004]. SISO.
    ChenDob,
    /// Nonlinear IMC with the observer DOB of §8.2 (MAADC, Fig. 9.2.1). SISO.
    Maadc,
}

/// The operating region of a spec.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegionSpec {
    /// Lower corner.
    pub lower: Vec<f64>,
    /// Upper corner.
    pub upper: Vec<f64>,
}

/// A nonlinear controller spec's body.
#[derive(Debug, Clone, PartialEq)]
pub struct NonlinearController {
    /// Kind.
    pub kind: NonlinearKind,
    /// The model.
    pub model: NonlinearModel,
    /// DOB filter time constant (every kind but chen-dob).
    pub tau: f64,
    /// chen-dob: the tuned frequency ω of the harmonic disturbance model (rad/s).
    pub omega: Option<f64>,
    /// chen-dob: the Lyapunov matrix P of [Chen2004]'s condition.
    pub lyapunov: Option<[[f64; 2]; 2]>,
    /// IMC filter time constant (maadc only).
    pub lambda: Option<f64>,
    /// The operating point (default: the model's initial state).
    pub operating_point: Option<Vec<f64>>,
    /// The operating region.
    pub region: RegionSpec,
    /// Build even if the zero dynamics are unstable at the operating point.
    pub allow_unstable_zero_dynamics: bool,
    /// Plant-input range of the maadc kind (a rate limit only when sampled: in continuous
    /// time the input is computed inside the controller's ODE, which has no rate state).
    pub limits: crate::limits::LimitsSpec,
    /// maadc: the steady operating point the controller starts at.
    pub start: Option<crate::siso::SteadyStart>,
    /// maadc: sample period (0: continuous); zero-order hold only.
    pub sampling: crate::sampling::SamplingSpec,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NonlinearControllerToml {
    kind: NonlinearKind,
    model: String,
    #[serde(default)]
    tau: f64,
    #[serde(default)]
    omega: Option<f64>,
    #[serde(default)]
    lyapunov: Option<[[f64; 2]; 2]>,
    #[serde(default)]
    lambda: Option<f64>,
    #[serde(default)]
    parameters: BTreeMap<String, f64>,
    #[serde(default)]
    expression: Option<ExpressionSpec>,
    #[serde(default)]
    operating_point: Option<Vec<f64>>,
    region: RegionSpec,
    #[serde(default)]
    allow_unstable_zero_dynamics: bool,
    #[serde(default)]
    limits: crate::limits::LimitsSpec,
    #[serde(default)]
    start: Option<crate::siso::SteadyStart>,
    #[serde(default)]
    sampling: crate::sampling::SamplingSpec,
}

impl NonlinearController {
    /// The model with the spec's parameters.
    pub fn builtin(&self) -> &Builtin {
        self.model.builtin()
    }

    /// The operating point.
    pub fn operating_point(&self) -> Vec<f64> {
        self.operating_point
            .clone()
            .unwrap_or_else(|| self.builtin().initial_state())
    }

    /// The region with its operating point.
    pub fn region(&self) -> Region {
        Region {
            lower: self.region.lower.clone(),
            upper: self.region.upper.clone(),
            point: self.operating_point(),
        }
    }

    /// Relative degrees, checked over the region, with the characteristic matrix and the zero
    /// dynamics checked too.
    pub fn relative_degrees(&self) -> Result<Vec<usize>> {
        let model = self.builtin();
        let region = self.region();
        let geometry = |e: quell_control::nonlinear::lie::GeometryError| {
            SpecError::new("model", e.to_string())
        };
        let r = relative_degrees(model, &region).map_err(geometry)?;
        check_characteristic_matrix(model, &region, &r).map_err(geometry)?;
        if r.iter().sum::<usize>() < model.states().len() {
            let z = zero_dynamics_eigenvalues(model, &region.point, &r).map_err(geometry)?;
            if !self.allow_unstable_zero_dynamics {
                check_minimum_phase(&z).map_err(geometry)?;
            }
        }
        Ok(r)
    }
}

impl SpecBody for NonlinearController {
    const FAMILY: Family = Family::NonlinearController;

    fn from_table(table: toml::Table) -> Result<Self> {
        let t: NonlinearControllerToml = crate::deserialize(table)?;
        Ok(Self {
            kind: t.kind,
            model: NonlinearModel::new(t.model, t.expression, t.parameters)?,
            tau: t.tau,
            omega: t.omega,
            lyapunov: t.lyapunov,
            lambda: t.lambda,
            operating_point: t.operating_point,
            region: t.region,
            allow_unstable_zero_dynamics: t.allow_unstable_zero_dynamics,
            limits: t.limits,
            start: t.start,
            sampling: t.sampling,
        })
    }

    fn check(&self) -> Result<()> {
        if self.kind == NonlinearKind::ChenDob {
            let (Some(omega), Some(p)) = (self.omega, self.lyapunov) else {
                return Err(SpecError::new(
                    "kind",
                    "chen-dob needs omega (the tuned frequency) and lyapunov (the 2×2 P matrix)",
                ));
            };
            lyapunov_gain(p, omega).map_err(|e| SpecError::new("lyapunov", e.to_string()))?;
        } else if !(self.tau.is_finite() && self.tau > 0.0) {
            return Err(SpecError::new(
                "tau",
                format!("{}; expected a finite positive time constant", self.tau),
            ));
        }
        self.limits.check("limits")?;
        let limited = self.limits.u_min.is_some() || self.limits.u_max.is_some();
        self.sampling.check("sampling")?;
        let sampled = self.sampling.period > 0.0;
        if self.limits.rate_max.is_some() && !sampled {
            return Err(SpecError::new(
                "limits.rate_max",
                "needs [sampling] period > 0 for a nonlinear controller: in continuous time its plant input is computed inside the controller's ODE, which has no rate state (sampled, each sample moves at most rate_max·period)",
            ));
        }
        if self.sampling.method == crate::sampling::Method::Tustin {
            return Err(SpecError::new(
                "sampling.method",
                "tustin is a transform of linear controllers; a nonlinear controller is sampled by integrating its ODE over each period with the held inputs (method = \"zoh\")",
            ));
        }
        if self.kind != NonlinearKind::Maadc {
            let drives = [
                (
                    "limits",
                    limited || !self.limits.anti_windup || self.limits.rate_max.is_some(),
                ),
                ("start", self.start.is_some()),
                ("sampling", sampled),
            ];
            if let Some((item, _)) = drives.iter().find(|(_, given)| *given) {
                return Err(SpecError::new(
                    *item,
                    "applies to kind maadc only (the other kinds estimate, they do not drive the plant)",
                ));
            }
        }
        if let Some(start) = self.start {
            start.check()?;
        }
        match (self.kind, self.lambda) {
            (NonlinearKind::Maadc, Some(l)) if l.is_finite() && l > 0.0 => {}
            (NonlinearKind::Maadc, other) => {
                return Err(SpecError::new(
                    "lambda",
                    format!(
                        "maadc needs lambda, a finite positive IMC filter time constant (got {})",
                        other.map_or("none".to_string(), |l| l.to_string())
                    ),
                ))
            }
            (_, Some(_)) => return Err(SpecError::new("lambda", "applies to kind maadc only")),
            (_, None) => {}
        }
        let model = self.builtin();
        if matches!(
            self.kind,
            NonlinearKind::Maadc | NonlinearKind::DobObserver | NonlinearKind::ChenDob
        ) && (model.inputs().len() != 1 || model.outputs().len() != 1)
        {
            return Err(SpecError::new(
                "kind",
                format!(
                    "{} is for SISO models; {} has {} inputs",
                    self.kind,
                    self.model.name,
                    model.inputs().len()
                ),
            ));
        }
        if let Some(p) = &self.operating_point {
            if p.len() != model.states().len() || p.iter().any(|v| !v.is_finite()) {
                return Err(SpecError::new(
                    "operating_point",
                    format!(
                        "{} finite values expected (states {})",
                        model.states().len(),
                        model.states().join(", ")
                    ),
                ));
            }
        }
        self.relative_degrees()?;
        Ok(())
    }
}

/// A nonlinear plant spec's body.
#[derive(Debug, Clone, PartialEq)]
pub struct NonlinearPlant {
    /// The model.
    pub model: NonlinearModel,
    /// Initial state (default: the model's).
    pub initial: Option<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NonlinearPlantToml {
    model: String,
    #[serde(default)]
    initial: Option<Vec<f64>>,
    #[serde(default)]
    parameters: BTreeMap<String, f64>,
    #[serde(default)]
    expression: Option<ExpressionSpec>,
}

impl NonlinearPlant {
    /// The model with the spec's nominal parameters.
    pub fn builtin(&self) -> &Builtin {
        self.model.builtin()
    }

    /// The initial state.
    pub fn initial_state(&self) -> Vec<f64> {
        self.initial
            .clone()
            .unwrap_or_else(|| self.builtin().initial_state())
    }
}

impl SpecBody for NonlinearPlant {
    const FAMILY: Family = Family::NonlinearPlant;

    fn from_table(table: toml::Table) -> Result<Self> {
        let t: NonlinearPlantToml = crate::deserialize(table)?;
        Ok(Self {
            model: NonlinearModel::new(t.model, t.expression, t.parameters)?,
            initial: t.initial,
        })
    }

    fn check(&self) -> Result<()> {
        let model = self.builtin();
        let x0 = self.initial_state();
        if x0.len() != model.states().len() || x0.iter().any(|v| !v.is_finite()) {
            return Err(SpecError::new(
                "initial",
                format!(
                    "{} finite values expected (states {})",
                    model.states().len(),
                    model.states().join(", ")
                ),
            ));
        }
        Ok(())
    }
}

impl std::fmt::Display for NonlinearKind {
    /// The kind as written in a spec.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&crate::spelling(self))
    }
}
