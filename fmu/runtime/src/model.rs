//! What a model declares once: its variables and its physics.
//!
//! The same declaration produces the `modelDescription.xml` ([`crate::describe`]) and the
//! binary's get/set dispatch ([`crate::values`]), so the two can never disagree. A model may
//! take a configuration ([`Config`]) from the FMU's `resources/` folder, so that one binary
//! serves many FMUs (the spec-driven controllers); its declaration is then a function of it.

use crate::values::Values;
use quell_modeldescription::{Causality, Initial, Variability};
use serde::de::DeserializeOwned;
use serde::Serialize;

/// A model's configuration, read from a file in the FMU's `resources/` folder.
pub trait Config: Sized + Clone + Send + 'static {
    /// The file under `resources/` (None: the model needs no configuration).
    const FILE: Option<&'static str>;

    /// Parses the file's text; the error says what is wrong and where.
    fn parse(text: &str) -> Result<Self, String>;

    /// The configuration of a model without a file.
    fn fixed() -> Option<Self>;
}

/// Models fixed in Rust have no configuration.
impl Config for () {
    const FILE: Option<&'static str> = None;

    fn parse(_: &str) -> Result<Self, String> {
        Ok(())
    }

    fn fixed() -> Option<Self> {
        Some(())
    }
}

/// A configuration that is a TOML spec in `resources/spec.toml` (the spec-driven FMUs):
/// implement the checks, and parsing and the [`Config`] glue come with it.
pub trait SpecFile: DeserializeOwned + Clone + Send + 'static {
    /// Checks what the types alone cannot (names, designs); the error says what is wrong.
    fn check(&self) -> Result<(), String>;
}

impl<T: SpecFile> Config for T {
    const FILE: Option<&'static str> = Some("spec.toml");

    fn parse(text: &str) -> Result<Self, String> {
        let spec: T = toml::from_str(text).map_err(|e| e.to_string())?;
        spec.check()?;
        Ok(spec)
    }

    fn fixed() -> Option<Self> {
        None
    }
}

/// The first name that occurs twice in `names`, if any (the spec checks' guard against two
/// variables of one FMU with the same name).
pub fn first_duplicate(names: impl IntoIterator<Item = String>) -> Option<String> {
    let mut seen: Vec<String> = Vec::new();
    for name in names {
        if seen.contains(&name) {
            return Some(name);
        }
        seen.push(name);
    }
    None
}

/// Static facts about a model.
#[derive(Debug, Clone)]
pub struct ModelInfo {
    /// Model name (also the `.fmu` file name).
    pub name: String,
    /// C identifier: the shared library's base name and the `modelIdentifier`.
    pub identifier: String,
    /// One-line description.
    pub description: String,
    /// Thesis section the model implements, for the documentation page.
    pub thesis_section: String,
    /// A paragraph (HTML allowed) for documentation/index.html.
    pub documentation: String,
    /// Default experiment: start, stop, step size.
    pub default_experiment: (f64, f64, f64),
}

/// Type-specific part of a variable declaration.
#[derive(Debug, Clone, PartialEq)]
pub enum Kind {
    /// fmi2Real.
    Real {
        /// Start value.
        start: Option<f64>,
        /// Unit name (defined in UnitDefinitions by the describer).
        unit: Option<String>,
        /// Minimum.
        min: Option<f64>,
        /// Maximum.
        max: Option<f64>,
        /// Nominal magnitude.
        nominal: Option<f64>,
    },
    /// fmi2Integer.
    Integer {
        /// Start value.
        start: Option<i32>,
        /// Minimum.
        min: Option<i32>,
        /// Maximum.
        max: Option<i32>,
    },
    /// fmi2Boolean.
    Boolean {
        /// Start value.
        start: Option<bool>,
    },
    /// fmi2String.
    String {
        /// Start value.
        start: Option<String>,
    },
}

/// One variable of a model.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    /// Unique name.
    pub name: String,
    /// Value reference, unique within its type.
    pub vr: u32,
    /// What the variable is.
    pub description: String,
    /// FMI causality.
    pub causality: Causality,
    /// FMI variability.
    pub variability: Variability,
    /// FMI initial, when not the default.
    pub initial: Option<Initial>,
    /// Type, start value and range.
    pub kind: Kind,
    /// For outputs: the inputs it depends on directly (feedthrough), by name.
    pub depends_on: Option<Vec<String>>,
}

impl Variable {
    fn new(name: impl Into<String>, vr: u32, description: impl Into<String>, kind: Kind) -> Self {
        Self {
            name: name.into(),
            vr,
            description: description.into(),
            causality: Causality::Local,
            variability: Variability::Continuous,
            initial: None,
            kind,
            depends_on: None,
        }
    }

    /// A continuous Real input with a start value.
    pub fn real_input(
        name: impl Into<String>,
        vr: u32,
        start: f64,
        description: impl Into<String>,
    ) -> Self {
        let mut v = Self::new(name, vr, description, real(Some(start)));
        v.causality = Causality::Input;
        v
    }

    /// A continuous Real output computed by the model.
    pub fn real_output(name: impl Into<String>, vr: u32, description: impl Into<String>) -> Self {
        let mut v = Self::new(name, vr, description, real(None));
        v.causality = Causality::Output;
        v
    }

    /// A fixed Real parameter.
    pub fn real_parameter(
        name: impl Into<String>,
        vr: u32,
        start: f64,
        description: impl Into<String>,
    ) -> Self {
        let mut v = Self::new(name, vr, description, real(Some(start)));
        v.causality = Causality::Parameter;
        v.variability = Variability::Fixed;
        v
    }

    /// A fixed Integer parameter.
    pub fn integer_parameter(
        name: impl Into<String>,
        vr: u32,
        start: i32,
        description: impl Into<String>,
    ) -> Self {
        let mut v = Self::new(
            name,
            vr,
            description,
            Kind::Integer {
                start: Some(start),
                min: None,
                max: None,
            },
        );
        v.causality = Causality::Parameter;
        v.variability = Variability::Fixed;
        v
    }

    /// A fixed Boolean parameter.
    pub fn boolean_parameter(
        name: impl Into<String>,
        vr: u32,
        start: bool,
        description: impl Into<String>,
    ) -> Self {
        let mut v = Self::new(name, vr, description, Kind::Boolean { start: Some(start) });
        v.causality = Causality::Parameter;
        v.variability = Variability::Fixed;
        v
    }

    /// Makes a parameter tunable (settable while stepping).
    pub fn tunable(mut self) -> Self {
        self.variability = Variability::Tunable;
        self
    }

    /// Sets the unit of a Real.
    pub fn unit(mut self, unit: impl Into<String>) -> Self {
        if let Kind::Real { unit: u, .. } = &mut self.kind {
            *u = Some(unit.into());
        }
        self
    }

    /// Sets the range of a Real or Integer (Integer bounds are truncated).
    pub fn range(mut self, lo: f64, hi: f64) -> Self {
        match &mut self.kind {
            Kind::Real { min, max, .. } => {
                *min = Some(lo);
                *max = Some(hi);
            }
            Kind::Integer { min, max, .. } => {
                *min = Some(lo as i32);
                *max = Some(hi as i32);
            }
            _ => {}
        }
        self
    }

    /// Sets the lower bound of a Real.
    pub fn min(mut self, lo: f64) -> Self {
        if let Kind::Real { min, .. } = &mut self.kind {
            *min = Some(lo);
        }
        self
    }

    /// Declares the inputs an output depends on directly.
    pub fn depends_on(mut self, inputs: &[&str]) -> Self {
        self.depends_on = Some(inputs.iter().map(|s| s.to_string()).collect());
        self
    }
}

fn real(start: Option<f64>) -> Kind {
    Kind::Real {
        start,
        unit: None,
        min: None,
        max: None,
        nominal: None,
    }
}

/// A model exported as an FMI 2.0 Co-Simulation FMU. Implement this once; the runtime does
/// the rest (state machine, checks, logging, FMU state, description, documentation).
///
/// The runtime owns every variable's value in a [`Values`] store: the model reads inputs
/// and parameters from it and writes its outputs into it. Its own state (filters, delay
/// lines) lives in `Self`, which must serialize losslessly for FMU-state support.
pub trait Model: Sized + Clone + Send + Serialize + DeserializeOwned + 'static {
    /// The configuration from `resources/` (`()` for models fixed in Rust).
    type Config: Config;

    /// Static facts about the model.
    fn info(config: &Self::Config) -> ModelInfo;

    /// Every variable, in the order of the model description.
    fn variables(config: &Self::Config) -> Vec<Variable>;

    /// Builds the model at rest from the parameters in `values` (at the end of
    /// initialization). An error names the parameter and says why.
    fn new(config: &Self::Config, values: &Values) -> Result<Self, String>;

    /// Writes the outputs at time `t` for the current state and inputs.
    fn calculate_outputs(&self, t: f64, values: &mut Values);

    /// Advances from `t` to `t + h` with the inputs held. An error is a numerical failure.
    fn do_step(&mut self, t: f64, h: f64, values: &Values) -> Result<(), String>;

    /// Applies changed tunable parameters while stepping; an error rejects the change.
    fn tune(&mut self, _values: &Values) -> Result<(), String> {
        Ok(())
    }
}
