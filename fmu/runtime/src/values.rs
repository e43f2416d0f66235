//! The value store behind get/set, laid out from the model's declaration.

use crate::model::{Kind, Variable};
use quell_modeldescription::{Causality, Initial, Variability};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// The four FMI 2.0 access types.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Access {
    /// fmi2GetReal/fmi2SetReal.
    Real,
    /// fmi2GetInteger/fmi2SetInteger.
    Integer,
    /// fmi2GetBoolean/fmi2SetBoolean.
    Boolean,
    /// fmi2GetString/fmi2SetString.
    String,
}

impl Access {
    /// The type name as it appears in function names.
    pub fn name(self) -> &'static str {
        match self {
            Access::Real => "Real",
            Access::Integer => "Integer",
            Access::Boolean => "Boolean",
            Access::String => "String",
        }
    }
}

/// Where each variable lives, looked up by (type, value reference).
#[derive(Debug, Clone)]
pub struct Layout {
    /// The declaration, in order.
    pub variables: Vec<Variable>,
    slots: HashMap<(Access, u32), (usize, usize)>,
}

/// Kind of the variable's type.
pub fn access_of(kind: &Kind) -> Access {
    match kind {
        Kind::Real { .. } => Access::Real,
        Kind::Integer { .. } => Access::Integer,
        Kind::Boolean { .. } => Access::Boolean,
        Kind::String { .. } => Access::String,
    }
}

impl Layout {
    /// Lays out `variables`; fails on a duplicate value reference within a type.
    pub fn new(variables: Vec<Variable>) -> Result<Self, String> {
        let mut slots = HashMap::new();
        let mut counts = HashMap::new();
        for (index, v) in variables.iter().enumerate() {
            let access = access_of(&v.kind);
            let slot = counts.entry(access).or_insert(0usize);
            if slots.insert((access, v.vr), (index, *slot)).is_some() {
                return Err(format!(
                    "{}: value reference {} is used twice for {} variables",
                    v.name,
                    v.vr,
                    access.name()
                ));
            }
            *slot += 1;
        }
        Ok(Self { variables, slots })
    }

    /// Index in the declaration and slot in the store of (type, vr).
    pub fn find(&self, access: Access, vr: u32) -> Option<(usize, usize)> {
        self.slots.get(&(access, vr)).copied()
    }

    /// The values every variable starts with (start values; 0, false, "" where none).
    pub fn start_values(&self) -> Values {
        let mut values = Values::default();
        for v in &self.variables {
            match &v.kind {
                Kind::Real { start, .. } => values.reals.push(start.unwrap_or(0.0)),
                Kind::Integer { start, .. } => values.integers.push(start.unwrap_or(0)),
                Kind::Boolean { start } => values.booleans.push(start.unwrap_or(false)),
                Kind::String { start } => values.strings.push(start.clone().unwrap_or_default()),
            }
        }
        values.slots = self
            .slots
            .iter()
            .map(|((a, vr), (_, slot))| ((*a as u8, *vr), *slot))
            .collect();
        values
    }
}

/// When a variable may be set, per FMI 2.0 section 2.2.7 (CS column of the table).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// After fmi2Instantiate.
    Instantiated,
    /// Between fmi2EnterInitializationMode and fmi2ExitInitializationMode.
    Initialization,
    /// While stepping.
    Stepping,
}

/// Why a variable may not be set now, or `None` if it may.
pub fn set_forbidden(v: &Variable, phase: Phase) -> Option<&'static str> {
    let initial = v
        .initial
        .or_else(|| quell_modeldescription::default_initial(v.causality, v.variability));
    let has_exact_or_approx = matches!(initial, Some(Initial::Exact | Initial::Approx));
    if v.variability == Variability::Constant {
        return Some("it is a constant");
    }
    match phase {
        Phase::Instantiated | Phase::Initialization => {
            if v.causality == Causality::Input || has_exact_or_approx {
                None
            } else {
                Some("only inputs and variables with initial=exact or approx can be set before stepping")
            }
        }
        Phase::Stepping => {
            if v.causality == Causality::Input
                || (v.causality == Causality::Parameter && v.variability == Variability::Tunable)
            {
                None
            } else {
                Some("only inputs and tunable parameters can be set while stepping")
            }
        }
    }
}

/// Current values of all variables. Models read inputs and parameters and write outputs.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Values {
    reals: Vec<f64>,
    integers: Vec<i32>,
    booleans: Vec<bool>,
    strings: Vec<String>,
    slots: HashMap<(u8, u32), usize>,
}

impl Values {
    fn slot(&self, access: Access, vr: u32) -> usize {
        *self
            .slots
            .get(&(access as u8, vr))
            .unwrap_or_else(|| panic!("model uses undeclared {} vr {vr}", access.name()))
    }

    /// Real value of `vr`.
    pub fn real(&self, vr: u32) -> f64 {
        self.reals[self.slot(Access::Real, vr)]
    }

    /// Sets Real `vr`.
    pub fn set_real(&mut self, vr: u32, value: f64) {
        let slot = self.slot(Access::Real, vr);
        self.reals[slot] = value;
    }

    /// Integer value of `vr`.
    pub fn integer(&self, vr: u32) -> i32 {
        self.integers[self.slot(Access::Integer, vr)]
    }

    /// Sets Integer `vr`.
    pub fn set_integer(&mut self, vr: u32, value: i32) {
        let slot = self.slot(Access::Integer, vr);
        self.integers[slot] = value;
    }

    /// Boolean value of `vr`.
    pub fn boolean(&self, vr: u32) -> bool {
        self.booleans[self.slot(Access::Boolean, vr)]
    }

    /// Sets Boolean `vr`.
    pub fn set_boolean(&mut self, vr: u32, value: bool) {
        let slot = self.slot(Access::Boolean, vr);
        self.booleans[slot] = value;
    }

    /// String value of `vr`.
    pub fn string(&self, vr: u32) -> &str {
        &self.strings[self.slot(Access::String, vr)]
    }

    /// Sets String `vr`.
    pub fn set_string(&mut self, vr: u32, value: String) {
        let slot = self.slot(Access::String, vr);
        self.strings[slot] = value;
    }
}
