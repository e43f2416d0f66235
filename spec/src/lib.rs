//! Quell's spec layer: one parser and checker for every controller and plant spec, used the
//! same way by the FMUs (reading `resources/spec.toml`), the packager and the command line.
//!
//! A spec is a TOML file. Its header (`name`, `identifier`, `description`, `thesis`;
//! [`header`]) and its model section ([`model`]) are written the same way for controllers
//! and plants; the form of the model picks the family:
//!
//! | model | controller (has `kind`) | plant |
//! |---|---|---|
//! | `[model]` transfer function or state space | [`siso::SisoController`] | [`siso::SisoPlant`] |
//! | `inputs`, `outputs` and `[[model]]` elements or a `[model]` state space | [`mimo::MimoController`] | [`mimo::MimoPlant`] |
//! | `model = "<built-in>"` or `"expression"` | [`nonlinear::NonlinearController`] | [`nonlinear::NonlinearPlant`] |
//!
//! Unknown keys are errors, every size is bounded ([`bounds`]), and every error names the
//! item ([`SpecError`]).
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod bounds;
pub mod error;
pub mod header;
pub mod limits;
pub mod mimo;
pub mod model;
pub mod nonlinear;
pub mod sampling;
pub mod signal;
pub mod siso;
pub mod source;

pub use error::SpecError;
pub use header::Header;

use error::Result;

/// Whether a spec describes a controller or a plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// A controller (its spec has `kind`).
    Controller,
    /// A plant.
    Plant,
}

/// The six families of specs, each served by one FMU binary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    /// SISO IMC / AADC / MAADC.
    SisoController,
    /// MIMO decoupling IMC, with or without DOB.
    MimoController,
    /// Nonlinear observers and controllers.
    NonlinearController,
    /// SISO transfer-function plant.
    SisoPlant,
    /// MIMO transfer-function-matrix plant.
    MimoPlant,
    /// Nonlinear control-affine plant.
    NonlinearPlant,
}

impl Family {
    /// The family's name in messages.
    pub fn describe(self) -> &'static str {
        match self {
            Family::SisoController => "a SISO controller",
            Family::MimoController => "a MIMO controller",
            Family::NonlinearController => "a nonlinear controller",
            Family::SisoPlant => "a SISO plant",
            Family::MimoPlant => "a MIMO plant",
            Family::NonlinearPlant => "a nonlinear plant",
        }
    }

    /// Whether it is a controller family.
    pub fn role(self) -> Role {
        match self {
            Family::SisoController | Family::MimoController | Family::NonlinearController => {
                Role::Controller
            }
            _ => Role::Plant,
        }
    }
}

/// The part of a spec after its header, for one family.
pub trait SpecBody: Sized + Clone + Send + 'static {
    /// The family it belongs to.
    const FAMILY: Family;

    /// Reads the body from the spec's table (header keys removed); unknown keys are errors.
    fn from_table(table: toml::Table) -> Result<Self>;

    /// Checks what the types alone cannot (sizes, designs).
    fn check(&self) -> Result<()>;
}

/// A parsed and checked spec.
#[derive(Debug, Clone, PartialEq)]
pub struct Spec<B> {
    /// Name, identifier, description, thesis section.
    pub header: Header,
    /// The family's part.
    pub body: B,
}

/// Deserializes a table into a body struct (deny_unknown_fields gives the unknown key).
pub(crate) fn deserialize<T: serde::de::DeserializeOwned>(table: toml::Table) -> Result<T> {
    toml::Value::Table(table)
        .try_into()
        .map_err(|e: toml::de::Error| SpecError::new("spec", e.message().to_string()))
}

fn table_of(text: &str) -> Result<toml::Table> {
    if text.len() > bounds::MAX_SPEC_BYTES {
        return Err(SpecError::new(
            "spec",
            format!(
                "{} bytes; a spec is at most {} bytes",
                text.len(),
                bounds::MAX_SPEC_BYTES
            ),
        ));
    }
    text.parse::<toml::Table>()
        .map_err(|e| SpecError::new("spec", format!("not valid TOML: {}", e.message())))
}

/// The family the spec text describes for `role`.
pub fn family(text: &str, role: Role) -> Result<Family> {
    family_of(&table_of(text)?, role)
}

fn family_of(table: &toml::Table, role: Role) -> Result<Family> {
    #[derive(PartialEq)]
    enum Form {
        Siso,
        Mimo,
        Nonlinear,
    }
    let form = match table.get("model") {
        Some(toml::Value::String(_)) => Form::Nonlinear,
        Some(toml::Value::Array(_)) => Form::Mimo,
        Some(toml::Value::Table(_)) => {
            if table.contains_key("inputs") || table.contains_key("outputs") {
                Form::Mimo
            } else {
                Form::Siso
            }
        }
        Some(other) => {
            return Err(SpecError::new(
                "model",
                format!(
                    "found {}; expected a [model] table, [[model]] elements (with inputs and outputs) or the name of a built-in model",
                    other.type_str()
                ),
            ))
        }
        None => {
            return Err(SpecError::new(
                "model",
                "missing: give [model] (num/den or a/b/c/d), inputs, outputs and [[model]] elements, or model = \"<built-in>\"",
            ))
        }
    };
    let has_kind = table.contains_key("kind");
    match (role, has_kind) {
        (Role::Controller, false) => {
            return Err(SpecError::new(
                "kind",
                "missing: a controller spec names its kind (e.g. kind = \"maadc\")",
            ))
        }
        (Role::Plant, true) => {
            return Err(SpecError::new(
                "kind",
                "a plant spec has no kind (kind is for controller specs)",
            ))
        }
        _ => {}
    }
    Ok(match (role, form) {
        (Role::Controller, Form::Siso) => Family::SisoController,
        (Role::Controller, Form::Mimo) => Family::MimoController,
        (Role::Controller, Form::Nonlinear) => Family::NonlinearController,
        (Role::Plant, Form::Siso) => Family::SisoPlant,
        (Role::Plant, Form::Mimo) => Family::MimoPlant,
        (Role::Plant, Form::Nonlinear) => Family::NonlinearPlant,
    })
}

/// Parses and checks a spec of body `B`.
pub fn parse<B: SpecBody>(text: &str) -> Result<Spec<B>> {
    let mut table = table_of(text)?;
    let found = family_of(&table, B::FAMILY.role())?;
    if found != B::FAMILY {
        return Err(SpecError::new(
            "model",
            format!(
                "the spec describes {}, not {}",
                found.describe(),
                B::FAMILY.describe()
            ),
        ));
    }
    let header = Header::take(&mut table)?;
    let body = B::from_table(table)?;
    body.check()?;
    Ok(Spec { header, body })
}

/// How a kind (or any unit enum) is spelled in a spec.
pub(crate) fn spelling<T: serde::Serialize>(value: &T) -> String {
    match toml::Value::try_from(value) {
        Ok(toml::Value::String(s)) => s,
        _ => String::from("?"),
    }
}
