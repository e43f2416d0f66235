//! What a model declares once: its variables and its physics.
//!
//! The same declaration produces the `modelDescription.xml` ([`crate::describe`]) and the
//! binary's get/set dispatch ([`crate::values`]), so the two can never disagree. A model may
//! take a configuration ([`Config`]) from the FMU's `resources/` folder, so that one binary
//! serves many FMUs (the spec-driven controllers); its declaration is then a function of it.

use crate::values::Values;
use quell_modeldescription::{Causality, Initial, Variability};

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

/// A spec (`resources/spec.toml`) is the configuration of every spec-driven FMU: parsed and
/// checked by the one spec layer, `quell-spec`.
impl<B: quell_spec::SpecBody> Config for quell_spec::Spec<B> {
    const FILE: Option<&'static str> = Some("spec.toml");

    fn parse(text: &str) -> Result<Self, String> {
        quell_spec::parse::<B>(text).map_err(|e| e.to_string())
    }

    fn fixed() -> Option<Self> {
        None
    }
}

/// A signal source's spec (`resources/spec.toml`), from the same spec layer.
impl Config for quell_spec::source::SignalSourceSpec {
    const FILE: Option<&'static str> = Some("spec.toml");

    fn parse(text: &str) -> Result<Self, String> {
        quell_spec::source::SignalSourceSpec::parse(text).map_err(|e| e.to_string())
    }

    fn fixed() -> Option<Self> {
        None
    }
}

/// The first name that occurs twice in `names`, if any.
pub fn first_duplicate(names: impl IntoIterator<Item = String>) -> Option<String> {
    let mut seen = std::collections::BTreeSet::new();
    names.into_iter().find(|name| !seen.insert(name.clone()))
}

/// Checks that the variables a configuration gives `M` have distinct names (signal names of
/// a spec may otherwise collide with generated ones, e.g. an output called `lambda`).
pub fn check_variable_names<M: Model>(config: &M::Config) -> Result<(), String> {
    match first_duplicate(M::variables(config).into_iter().map(|v| v.name)) {
        Some(name) => Err(format!(
            "the variable name \"{name}\" is used twice; rename the spec's input, output or signal that produces it"
        )),
        None => Ok(()),
    }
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

    /// An input of any type (`kind` gives the type and its start value).
    pub fn input(
        name: impl Into<String>,
        vr: u32,
        kind: Kind,
        description: impl Into<String>,
    ) -> Self {
        let mut v = Self::new(name, vr, description, kind);
        v.causality = Causality::Input;
        if !matches!(v.kind, Kind::Real { .. }) {
            v.variability = Variability::Discrete;
        }
        v
    }

    /// An output of any type (`kind` gives the type; its start value is ignored).
    pub fn output(
        name: impl Into<String>,
        vr: u32,
        kind: Kind,
        description: impl Into<String>,
    ) -> Self {
        let mut v = Self::new(name, vr, description, kind);
        v.causality = Causality::Output;
        if !matches!(v.kind, Kind::Real { .. }) {
            v.variability = Variability::Discrete;
        }
        match &mut v.kind {
            Kind::Real { start, .. } => *start = None,
            Kind::Integer { start, .. } => *start = None,
            Kind::Boolean { start } => *start = None,
            Kind::String { start } => *start = None,
        }
        v
    }

    /// A calculated Integer that changes only at communication points (a diagnostic such as a
    /// count).
    pub fn integer_local(name: impl Into<String>, vr: u32, description: impl Into<String>) -> Self {
        let mut v = Self::new(
            name,
            vr,
            description,
            Kind::Integer {
                start: None,
                min: None,
                max: None,
            },
        );
        v.variability = Variability::Discrete;
        v
    }

    /// A Real variable that changes only at communication points (variability="discrete").
    pub fn discrete(mut self) -> Self {
        self.variability = Variability::Discrete;
        self
    }

    /// A fixed String parameter.
    pub fn string_parameter(
        name: impl Into<String>,
        vr: u32,
        start: &str,
        description: impl Into<String>,
    ) -> Self {
        let mut v = Self::new(
            name,
            vr,
            description,
            Kind::String {
                start: Some(start.to_string()),
            },
        );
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

    /// Sets the upper bound of a Real.
    pub fn max(mut self, hi: f64) -> Self {
        if let Kind::Real { max, .. } = &mut self.kind {
            *max = Some(hi);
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

/// What fmi2SetupExperiment told the FMU.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Setup {
    /// startTime.
    pub start: f64,
    /// stopTime, if defined.
    pub stop: Option<f64>,
    /// The relative tolerance, if defined (models that integrate adaptively use it instead of
    /// their own default).
    pub tolerance: Option<f64>,
}

/// How a step ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// The step reached t + h.
    Complete,
    /// The step reached t + h, but something is not quite right (fmi2Warning with the text).
    Warning(String),
    /// The step could not be carried out with this step size (the effort budget ran out);
    /// the model is unchanged, so the master may retry from t with a smaller step.
    Discard(String),
    /// The model ends the simulation: it reached `at` (≤ t + h) and asks the master to stop
    /// (fmi2Discard with fmi2Terminated = true).
    Terminate {
        /// The time reached.
        at: f64,
        /// Why.
        reason: String,
    },
}

/// A model exported as an FMI 2.0 Co-Simulation FMU. Implement this once; the runtime does
/// the rest (state machine, checks, logging, FMU state, description, documentation).
///
/// The runtime owns every variable's value in a [`Values`] store: the model reads inputs
/// (and their slopes, when the master sends input derivatives) and parameters from it and
/// writes its outputs (and their rates) into it. Its own state lives in `Self`; only the
/// dynamic part of it is saved for FMU-state serialization ([`Model::save_state`]), the
/// structure being rebuilt from the configuration and the parameters.
pub trait Model: Sized + Clone + Send + 'static {
    /// The configuration from `resources/` (`()` for models fixed in Rust).
    type Config: Config;

    /// Static facts about the model.
    fn info(config: &Self::Config) -> ModelInfo;

    /// Every variable, in the order of the model description.
    fn variables(config: &Self::Config) -> Vec<Variable>;

    /// The relative tolerance the DefaultExperiment recommends (None: none stated).
    fn default_tolerance(_config: &Self::Config) -> Option<f64> {
        None
    }

    /// Builds the model at rest from the parameters in `values` (at the end of
    /// initialization). An error names the parameter and says why.
    fn new(config: &Self::Config, values: &Values, setup: &Setup) -> Result<Self, String>;

    /// Writes the outputs at time `t` for the current state and inputs. The runtime calls
    /// it once per change of the inputs outputs depend on, and always before
    /// [`Model::do_step`] at the same time (inputs without direct feedthrough may have been
    /// set since), so a model may keep what it computed here for the step.
    fn calculate_outputs(&mut self, t: f64, values: &mut Values);

    /// Writes the first time derivative of every Real output at `t` ([`Values::set_rate`]),
    /// given the inputs and their slopes. The default is zero (piecewise-constant outputs).
    fn calculate_output_rates(&mut self, _t: f64, _values: &mut Values) {}

    /// Advances from `t` to `t + h` with the inputs held (or ramping at their slopes). `t` is
    /// the instance's time, the one the outputs were last computed at: the master's
    /// communication point to within the runtime's tolerance, bit for bit the time of
    /// [`Model::calculate_outputs`]. An error is a numerical failure.
    fn do_step(&mut self, t: f64, h: f64, values: &Values) -> Result<Step, String>;

    /// Applies changed tunable parameters while stepping; an error rejects the change.
    fn tune(&mut self, _config: &Self::Config, _values: &Values) -> Result<(), String> {
        Ok(())
    }

    /// Appends the dynamic state (states, dead-time records, flags) to `out`.
    fn save_state(&self, out: &mut Vec<f64>);

    /// Replaces the dynamic state with `state` (from [`Model::save_state`] of a model built
    /// from the same configuration and parameters); every count and value is checked, and
    /// on error nothing changed.
    fn load_state(&mut self, state: &[f64]) -> Result<(), String>;
}

/// Implements [`Model::save_state`] and [`Model::load_state`] through
/// `quell_control::persist::Persist` on a field: `persist_via!(field);` inside the impl.
#[macro_export]
macro_rules! persist_via {
    ($field:ident) => {
        fn save_state(&self, out: &mut Vec<f64>) {
            quell_control::persist::Persist::save(&self.$field, out);
        }

        fn load_state(&mut self, state: &[f64]) -> Result<(), String> {
            let mut reader = quell_control::persist::Reader::new(state);
            let mut copy = self.$field.clone();
            quell_control::persist::Persist::load(&mut copy, &mut reader)
                .and_then(|()| reader.finish())
                .map_err(|e| e.to_string())?;
            self.$field = copy;
            Ok(())
        }
    };
}
