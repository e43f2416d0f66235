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
