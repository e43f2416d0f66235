//! The value store behind get/set, laid out from the model's declaration.
//!
//! Each FMI type has its own dense array; a value reference maps to its slot through a
//! table indexed by the reference itself (or, for sparse references, a sorted list), so a
//! lookup is an index, never a hash or a string comparison. Real inputs carry a slope (the
//! first derivative set by fmi2SetRealInputDerivatives) and Real outputs a rate (the first
//! derivative fmi2GetRealOutputDerivatives returns).

use crate::model::{Kind, Variable};
use quell_modeldescription::{Causality, Initial, Variability};
use std::sync::Arc;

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

    fn index(self) -> usize {
        self as usize
    }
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

/// Largest value reference served by a direct table (larger ones use a sorted list).
const DENSE_LIMIT: u32 = 1 << 16;

/// Value reference → slot for one type.
#[derive(Debug, Clone, Default)]
struct Lookup {
    /// `dense[vr]` is slot + 1 (0: none).
    dense: Vec<u32>,
    /// (vr, slot) for references at or above [`DENSE_LIMIT`], sorted by vr.
    sparse: Vec<(u32, u32)>,
    /// Declaration index of each slot.
    declaration: Vec<usize>,
}

impl Lookup {
    fn insert(&mut self, vr: u32, declaration: usize) -> Result<(), ()> {
        let slot = self.declaration.len() as u32;
        if vr < DENSE_LIMIT {
            let i = vr as usize;
            if self.dense.len() <= i {
                self.dense.resize(i + 1, 0);
            }
            if self.dense[i] != 0 {
                return Err(());
            }
            self.dense[i] = slot + 1;
        } else {
            match self.sparse.binary_search_by_key(&vr, |(v, _)| *v) {
                Ok(_) => return Err(()),
                Err(pos) => self.sparse.insert(pos, (vr, slot)),
            }
        }
        self.declaration.push(declaration);
        Ok(())
    }

    /// The slot of `vr`, or `usize::MAX` when none (so that one bounds check of the value
    /// vector covers both the lookup and the access). The dense table is never longer than
    /// [`DENSE_LIMIT`], so a reference past its end is either sparse or undeclared.
    #[inline]
    fn raw_slot(&self, vr: u32) -> usize {
        match self.dense.get(vr as usize) {
            Some(&s) => (s as usize).wrapping_sub(1),
            None => self.sparse_slot(vr),
        }
    }

    #[cold]
    fn sparse_slot(&self, vr: u32) -> usize {
        self.sparse
            .binary_search_by_key(&vr, |(v, _)| *v)
            .map_or(usize::MAX, |i| self.sparse[i].1 as usize)
    }

    #[inline]
    fn slot(&self, vr: u32) -> Option<usize> {
        match self.dense.get(vr as usize) {
            Some(&s) => (s as usize).checked_sub(1),
            None => Some(self.sparse_slot(vr)).filter(|s| *s != usize::MAX),
        }
    }

    fn len(&self) -> usize {
        self.declaration.len()
    }
}

/// The lookups of the four types.
#[derive(Debug, Clone, Default)]
pub struct Index {
    lookups: [Lookup; 4],
}

impl Index {
    /// The slot of (type, vr).
    #[inline]
    pub fn slot(&self, access: Access, vr: u32) -> Option<usize> {
        self.lookups[access.index()].slot(vr)
    }

    /// As [`Index::slot`], `usize::MAX` for none.
    #[inline]
    fn raw_slot(&self, access: Access, vr: u32) -> usize {
        self.lookups[access.index()].raw_slot(vr)
    }

    /// The declaration index of `slot` of `access`.
    pub fn declaration(&self, access: Access, slot: usize) -> usize {
        self.lookups[access.index()].declaration[slot]
    }

    /// Number of variables of `access`.
    pub fn count(&self, access: Access) -> usize {
        self.lookups[access.index()].len()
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

/// Where each variable lives: the declaration and its index.
#[derive(Debug, Clone)]
pub struct Layout {
    /// The declaration, in order.
    pub variables: Vec<Variable>,
    index: Arc<Index>,
    /// For every Real input slot: whether some output depends on it directly.
    feeds_through: Vec<bool>,
    /// Per phase and declaration index: why a set is forbidden.
    forbidden: [Vec<Option<&'static str>>; 3],
    /// Slots of the Real outputs.
    real_outputs: Vec<usize>,
    /// Per Real slot: the [min, max] of an input while stepping; NaN bounds for any other
    /// variable (whose sets take the full checks).
    stepping_inputs: Vec<(f64, f64)>,
    /// Per Real slot: what its first derivative may be (the rest are refused with a reason).
    derivatives: Vec<Derivative>,
}

/// Which first derivative (order 1) a Real variable has in the FMI calls.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Derivative {
    /// A continuous input: fmi2SetRealInputDerivatives.
    Input,
    /// An output: fmi2GetRealOutputDerivatives.
    Output,
    /// Neither.
    None,
}

impl Layout {
    /// Lays out `variables`; fails on a duplicate value reference within a type.
    pub fn new(variables: Vec<Variable>) -> Result<Self, String> {
        let mut index = Index::default();
        for (i, v) in variables.iter().enumerate() {
            let access = access_of(&v.kind);
            if index.lookups[access.index()].insert(v.vr, i).is_err() {
                return Err(format!(
                    "{}: value reference {} is used twice for {} variables",
                    v.name,
                    v.vr,
                    access.name()
                ));
            }
        }
        let mut feeds_through = Vec::new();
        for slot in 0..index.count(Access::Real) {
            let v = &variables[index.declaration(Access::Real, slot)];
            let used = v.causality != Causality::Input
                || variables.iter().any(|o| {
                    o.causality == Causality::Output
                        && o.depends_on
                            .as_ref()
                            .is_none_or(|deps| deps.contains(&v.name))
                });
            feeds_through.push(used);
        }
        let forbidden = [Phase::Instantiated, Phase::Initialization, Phase::Stepping]
            .map(|p| variables.iter().map(|v| set_forbidden(v, p)).collect());
        let real_outputs = (0..index.count(Access::Real))
            .filter(|&slot| {
                variables[index.declaration(Access::Real, slot)].causality == Causality::Output
            })
            .collect();
        let stepping_inputs = (0..index.count(Access::Real))
            .map(|slot| {
                let v = &variables[index.declaration(Access::Real, slot)];
                match v.kind {
                    Kind::Real { min, max, .. }
                        if v.causality == Causality::Input
                            && set_forbidden(v, Phase::Stepping).is_none() =>
                    {
                        (
                            min.unwrap_or(f64::NEG_INFINITY),
                            max.unwrap_or(f64::INFINITY),
                        )
                    }
                    _ => (f64::NAN, f64::NAN),
                }
            })
            .collect();
        let derivatives = (0..index.count(Access::Real))
            .map(|slot| {
                let v = &variables[index.declaration(Access::Real, slot)];
                match v.causality {
                    Causality::Input if v.variability == Variability::Continuous => {
                        Derivative::Input
                    }
                    Causality::Output => Derivative::Output,
                    _ => Derivative::None,
                }
            })
            .collect();
        Ok(Self {
            variables,
            index: Arc::new(index),
            feeds_through,
            forbidden,
            real_outputs,
            stepping_inputs,
            derivatives,
        })
    }

    /// The index (shared with every value store of this layout).
    pub fn index(&self) -> &Index {
        &self.index
    }

    /// Slot of (type, vr) and the variable's declaration index.
    #[inline]
    pub fn find(&self, access: Access, vr: u32) -> Option<(usize, usize)> {
        let slot = self.index.slot(access, vr)?;
        Some((self.index.declaration(access, slot), slot))
    }

    /// Whether `x` may be set to the Real in `slot` while stepping with no further checks:
    /// the slot is an input and `x` a finite value inside its [min, max]. False for
    /// anything else, which the full checks then accept or refuse with a reason.
    #[inline]
    pub fn stepping_input_accepts(&self, slot: usize, x: f64) -> bool {
        let (lo, hi) = self.stepping_inputs[slot];
        x.is_finite() && x >= lo && x <= hi
    }

    /// Which first derivative the Real in `slot` has.
    #[inline]
    pub fn derivative(&self, slot: usize) -> Derivative {
        self.derivatives[slot]
    }

    /// Whether setting Real `slot` can change an output at once (direct feedthrough, or not
    /// an input at all).
    pub fn real_feeds_through(&self, slot: usize) -> bool {
        self.feeds_through[slot]
    }

    /// The slots of the Real outputs.
    pub fn real_outputs(&self) -> &[usize] {
        &self.real_outputs
    }

    /// Why declaration `index` may not be set in `phase`.
    pub fn forbidden(&self, index: usize, phase: Phase) -> Option<&'static str> {
        let p = match phase {
            Phase::Instantiated => 0,
            Phase::Initialization => 1,
            Phase::Stepping => 2,
        };
        self.forbidden[p][index]
    }

    /// The values every variable starts with (start values; 0, false, "" where none).
    pub fn start_values(&self) -> Values {
        let count = |a| self.index.count(a);
        let mut values = Values {
            reals: Vec::with_capacity(count(Access::Real)),
            slopes: vec![0.0; count(Access::Real)],
            rates: vec![0.0; count(Access::Real)],
            integers: Vec::with_capacity(count(Access::Integer)),
            booleans: Vec::with_capacity(count(Access::Boolean)),
            strings: Vec::with_capacity(count(Access::String)),
            sloped: false,
            interpolating: false,
            index: self.index.clone(),
        };
        for v in &self.variables {
            match &v.kind {
                Kind::Real { start, .. } => values.reals.push(start.unwrap_or(0.0)),
                Kind::Integer { start, .. } => values.integers.push(start.unwrap_or(0)),
                Kind::Boolean { start } => values.booleans.push(start.unwrap_or(false)),
                Kind::String { start } => values.strings.push(start.clone().unwrap_or_default()),
            }
        }
        values
    }
}

/// A model read or wrote a variable it does not declare: a defect of the model, caught at the
/// FMI boundary like any panic.
#[cold]
#[inline(never)]
fn undeclared(access: Access, vr: u32) -> ! {
    panic!("model uses undeclared {} vr {vr}", access.name())
}

/// Current values of all variables. Models read inputs and parameters and write outputs.
#[derive(Debug, Clone)]
pub struct Values {
    pub(crate) reals: Vec<f64>,
    pub(crate) slopes: Vec<f64>,
    pub(crate) rates: Vec<f64>,
    pub(crate) integers: Vec<i32>,
    pub(crate) booleans: Vec<bool>,
    pub(crate) strings: Vec<String>,
    /// Whether some input slope is non-zero.
    pub(crate) sloped: bool,
    /// Whether the master has sent input derivatives (it couples by ramps from then on).
    pub(crate) interpolating: bool,
    index: Arc<Index>,
}

impl PartialEq for Values {
    fn eq(&self, other: &Self) -> bool {
        self.reals == other.reals
            && self.slopes == other.slopes
            && self.integers == other.integers
            && self.booleans == other.booleans
            && self.strings == other.strings
    }
}

impl Values {
    #[inline]
    fn slot(&self, access: Access, vr: u32) -> usize {
        match self.index.raw_slot(access, vr) {
            usize::MAX => undeclared(access, vr),
            s => s,
        }
    }

    /// Real value of `vr`.
    #[inline]
    pub fn real(&self, vr: u32) -> f64 {
        match self.reals.get(self.index.raw_slot(Access::Real, vr)) {
            Some(x) => *x,
            None => undeclared(Access::Real, vr),
        }
    }

    /// Sets Real `vr`.
    #[inline]
    pub fn set_real(&mut self, vr: u32, value: f64) {
        match self.reals.get_mut(self.index.raw_slot(Access::Real, vr)) {
            Some(x) => *x = value,
            None => undeclared(Access::Real, vr),
        }
    }

    /// The slope of Real input `vr` over the coming step (0 unless the master set one).
    #[inline]
    pub fn slope(&self, vr: u32) -> f64 {
        if self.sloped {
            self.slopes[self.slot(Access::Real, vr)]
        } else {
            0.0
        }
    }

    /// Whether some input slope is non-zero (else every input is held).
    pub fn any_slope(&self) -> bool {
        self.sloped
    }

    /// Whether the master couples by ramps: it has sent input derivatives (possibly zero) at
    /// least once. A model then records its internal signals with their slopes too; a master
    /// that never sends them gets the held behaviour bit for bit.
    pub fn interpolating(&self) -> bool {
        self.interpolating
    }

    /// Sets the rate (first time derivative) of Real output `vr`.
    #[inline]
    pub fn set_rate(&mut self, vr: u32, value: f64) {
        let slot = self.slot(Access::Real, vr);
        self.rates[slot] = value;
    }

    /// The rate of Real output `vr` as last computed.
    #[inline]
    pub fn rate(&self, vr: u32) -> f64 {
        self.rates[self.slot(Access::Real, vr)]
    }

    /// Integer value of `vr`.
    #[inline]
    pub fn integer(&self, vr: u32) -> i32 {
        self.integers[self.slot(Access::Integer, vr)]
    }

    /// Sets Integer `vr`.
    pub fn set_integer(&mut self, vr: u32, value: i32) {
        let slot = self.slot(Access::Integer, vr);
        self.integers[slot] = value;
    }

    /// Boolean value of `vr`.
    #[inline]
    pub fn boolean(&self, vr: u32) -> bool {
        match self.booleans.get(self.index.raw_slot(Access::Boolean, vr)) {
            Some(b) => *b,
            None => undeclared(Access::Boolean, vr),
        }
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
    pub fn set_string(&mut self, vr: u32, value: &str) {
        let slot = self.slot(Access::String, vr);
        self.strings[slot].clear();
        self.strings[slot].push_str(value);
    }

    /// Ends a step of length `h`: every ramped input moves to its value at the step's end
    /// (value + slope·h, so that outputs reported after the step see the inputs of that
    /// instant) and forgets its slope (a slope is valid for one step only).
    pub(crate) fn end_ramps(&mut self, h: f64) {
        if self.sloped {
            for (x, s) in self.reals.iter_mut().zip(&mut self.slopes) {
                if *s != 0.0 {
                    *x += *s * h;
                    *s = 0.0;
                }
            }
            self.sloped = false;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{Access, Layout};
    use crate::model::Variable;

    #[test]
    fn only_in_range_finite_inputs_skip_the_full_set_checks() {
        let layout = Layout::new(vec![
            Variable::real_input("u", 0, 0.0, "bounded input")
                .min(-1.0)
                .max(2.0),
            Variable::real_input("y", 1, 0.0, "free input"),
            Variable::real_output("z", 2, "output"),
            Variable::real_parameter("k", 3, 1.0, "tunable").tunable(),
        ])
        .unwrap();
        let slot = |vr| layout.index().slot(Access::Real, vr).unwrap();
        let accepts = |vr, x| layout.stepping_input_accepts(slot(vr), x);
        assert!(accepts(0, -1.0) && accepts(0, 2.0) && accepts(0, 0.5));
        assert!(!accepts(0, -1.000001) && !accepts(0, 2.5));
        assert!(accepts(1, 1e300) && !accepts(1, f64::NAN) && !accepts(1, f64::INFINITY));
        assert!(
            !accepts(2, 0.0),
            "an output takes the full checks (and is refused)"
        );
        assert!(
            !accepts(3, 1.0),
            "a parameter takes the full checks (and retunes)"
        );
    }
}
