//! The `[limits]` section of a controller spec: actuator range, rate limit and anti-windup.
//!
//! ```toml
//! [limits]
//! u_min = 0.0          # lowest plant input (default: none)
//! u_max = 100.0        # highest plant input (default: none)
//! rate_max = 5.0       # largest |du/dt| per second (default: none)
//! anti_windup = true   # internal model and DOB see the applied input (default true)
//! ```

use crate::error::{Result, SpecError};
use quell_control::limits::Limits;
use serde::Deserialize;

/// Actuator limits of a controller output.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimitsSpec {
    /// Lowest value.
    pub u_min: Option<f64>,
    /// Highest value.
    pub u_max: Option<f64>,
    /// Largest rate of change.
    pub rate_max: Option<f64>,
    /// Whether the internal model and the DOB see the applied (limited) input; false is the
    /// naive clamp after the controller.
    pub anti_windup: bool,
}

impl Default for LimitsSpec {
    fn default() -> Self {
        Self {
            u_min: None,
            u_max: None,
            rate_max: None,
            anti_windup: true,
        }
    }
}

impl LimitsSpec {
    /// The limits (absent ones: none).
    pub fn limits(&self) -> Limits {
        Limits {
            u_min: self.u_min.unwrap_or(Limits::NONE.u_min),
            u_max: self.u_max.unwrap_or(Limits::NONE.u_max),
            rate_max: self.rate_max.unwrap_or(Limits::NONE.rate_max),
        }
    }

    /// Checks the values; `item` names the section.
    pub fn check(&self, item: &str) -> Result<()> {
        for (key, v) in [
            ("u_min", self.u_min),
            ("u_max", self.u_max),
            ("rate_max", self.rate_max),
        ] {
            if let Some(x) = v {
                if !x.is_finite() {
                    return Err(SpecError::new(
                        format!("{item}.{key}"),
                        format!("{x}; expected a finite number"),
                    ));
                }
            }
        }
        match self.limits().problem() {
            Some(why) => Err(SpecError::new(item, why)),
            None => Ok(()),
        }
    }
}

/// One number for every input, or one per input.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum PerInput {
    /// The same for every input.
    All(f64),
    /// One per input, in the spec's input order.
    Each(Vec<f64>),
}

impl PerInput {
    fn get(&self, j: usize) -> Option<f64> {
        match self {
            PerInput::All(x) => Some(*x),
            PerInput::Each(v) => v.get(j).copied(),
        }
    }

    fn len_ok(&self, n: usize) -> bool {
        match self {
            PerInput::All(_) => true,
            PerInput::Each(v) => v.len() == n,
        }
    }
}

/// Actuator limits of a MIMO controller: each of `u_min`, `u_max`, `rate_max` one number for
/// every plant input or a list with one per input.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MimoLimitsSpec {
    /// Lowest values.
    pub u_min: Option<PerInput>,
    /// Highest values.
    pub u_max: Option<PerInput>,
    /// Largest rates of change.
    pub rate_max: Option<PerInput>,
    /// Whether the internal model and the DOB see the applied (limited) inputs.
    pub anti_windup: bool,
    /// With anti-windup: whether the applied vector keeps the direction of the move (scaled
    /// as a whole) instead of each input being clamped on its own.
    pub keep_direction: bool,
}

impl Default for MimoLimitsSpec {
    fn default() -> Self {
        Self {
            u_min: None,
            u_max: None,
            rate_max: None,
            anti_windup: true,
            keep_direction: false,
        }
    }
}

impl MimoLimitsSpec {
    /// The limits of input `j`.
    pub fn limits(&self, j: usize) -> Limits {
        let get =
            |v: &Option<PerInput>, none: f64| v.as_ref().and_then(|p| p.get(j)).unwrap_or(none);
        Limits {
            u_min: get(&self.u_min, Limits::NONE.u_min),
            u_max: get(&self.u_max, Limits::NONE.u_max),
            rate_max: get(&self.rate_max, Limits::NONE.rate_max),
        }
    }

    /// Checks the values for `n` inputs; `item` names the section.
    pub fn check(&self, item: &str, n: usize) -> Result<()> {
        for (key, v) in [
            ("u_min", &self.u_min),
            ("u_max", &self.u_max),
            ("rate_max", &self.rate_max),
        ] {
            if let Some(p) = v {
                if !p.len_ok(n) {
                    return Err(SpecError::new(
                        format!("{item}.{key}"),
                        format!("expected one number or a list of {n}, one per input"),
                    ));
                }
                if let Some(x) = (0..n).filter_map(|j| p.get(j)).find(|x| !x.is_finite()) {
                    return Err(SpecError::new(
                        format!("{item}.{key}"),
                        format!("{x}; expected finite numbers"),
                    ));
                }
            }
        }
        for j in 0..n {
            if let Some(why) = self.limits(j).problem() {
                return Err(SpecError::new(format!("{item}[{j}]"), why));
            }
        }
        Ok(())
    }
}
