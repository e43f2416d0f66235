//! System identification from a step test (or any test with a recorded input): first- and
//! second-order-plus-dead-time models fitted by least squares on the simulated response,
//! with the statistics of the fit; and the IMC tuning and robustness analysis of the
//! controller designed from the fitted model.
//!
//! * [`response`]: the exact response of the model to the recorded input held between
//!   samples;
//! * [`fit`]: the least-squares fit (a coarse grid with the gain and offset solved linearly,
//!   then Levenberg-Marquardt on every parameter) with R², residuals and 95 % confidence
//!   half-widths;
//! * [`tuning`]: the loop analysis (gain and phase margins, Ms, Mt, bandwidth) of any SISO
//!   IMC/AADC/MAADC design and the time constant that meets a target Ms.

pub mod fit;
pub mod response;
pub mod tuning;

pub use fit::{fit, Fit, FitOptions, Structure};

/// Why a record cannot be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentifyError {
    /// Too few samples for the model's parameters.
    #[error("{samples} samples; a fit of {parameters} parameters needs at least {needed}")]
    TooFewSamples {
        /// Samples given.
        samples: usize,
        /// Parameters of the model.
        parameters: usize,
        /// Samples needed.
        needed: usize,
    },
    /// The columns differ in length.
    #[error("the time, input and output columns have {time}, {input} and {output} samples")]
    Lengths {
        /// Time samples.
        time: usize,
        /// Input samples.
        input: usize,
        /// Output samples.
        output: usize,
    },
    /// A value is NaN or infinite.
    #[error("{column} at sample {index} (t = {time}) is {value}, not a finite number")]
    NonFinite {
        /// Which column.
        column: &'static str,
        /// Sample index (0-based, after the header).
        index: usize,
        /// Its time, when finite.
        time: f64,
        /// The value.
        value: f64,
    },
    /// Time does not increase.
    #[error("time does not increase at sample {index} ({previous} then {time})")]
    TimeNotIncreasing {
        /// Sample index.
        index: usize,
        /// Time before.
        previous: f64,
        /// Time at the sample.
        time: f64,
    },
    /// The input never changes, or the output does not respond.
    #[error("{0}")]
    NoExcitation(&'static str),
    /// The fit gave a model that cannot be used, for the reason given.
    #[error("the fit failed: {0}")]
    Failed(String),
}
