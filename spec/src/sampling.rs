//! The `[sampling]` section of a SISO controller spec: a discrete-time controller.
//!
//! ```toml
//! [sampling]
//! period = 0.5         # sample period in s (default 0: the continuous controller)
//! method = "zoh"       # zoh (exact zero-order hold, default) | tustin
//! ```

use crate::error::{Result, SpecError};
use quell_control::sampled::Discretization;
use serde::Deserialize;

/// How the controller is discretized.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Exact zero-order hold.
    #[default]
    Zoh,
    /// Bilinear transform (dead times must be whole numbers of periods).
    Tustin,
}

/// A controller's sampling.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SamplingSpec {
    /// Sample period in s (0: continuous).
    pub period: f64,
    /// Discretization.
    pub method: Method,
}

impl SamplingSpec {
    /// The discretization of the control layer.
    pub fn discretization(&self) -> Discretization {
        match self.method {
            Method::Zoh => Discretization::Zoh,
            Method::Tustin => Discretization::Tustin,
        }
    }

    /// Checks the period; `item` names the section.
    pub fn check(&self, item: &str) -> Result<()> {
        if !(self.period.is_finite() && self.period >= 0.0) {
            return Err(SpecError::new(
                format!("{item}.period"),
                format!(
                    "{}; expected a finite period ≥ 0 (0: continuous)",
                    self.period
                ),
            ));
        }
        Ok(())
    }
}
