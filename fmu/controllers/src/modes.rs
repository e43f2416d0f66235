//! Operating modes of the SISO controller FMUs (linear and nonlinear): automatic or manual (Boolean input `auto`,
//! Real input `u_manual`), and bumpless transfer between them and across a DOB switch.
//!
//! In manual the FMU outputs u_manual (within the actuator limits) and the controller tracks
//! it: the internal model and the DOB see the applied input (as with anti-windup, whatever
//! the `anti_windup` switch says), so the model output stays the plant's and the estimate the
//! disturbance's, and the IMC controller c runs on from there. Switching to automatic, or
//! switching the DOB on or off while running, re-initializes c once
//! ([`SisoMaadc::rebase`]) so that the output continues from the value it had before the
//! switch: the jump is rounding (asserted ≤ 10⁻⁹ at an unchanged error). c is not held at
//! the manual value at every point: for a c with fast, lightly damped zeros (Test Problem A)
//! that repeated projection diverges, one re-initialization does not. A static c (a FOPDT
//! model with λ equal to its time constant) cannot be re-initialized; its output then jumps
//! by what the error asks for.

use quell_control::siso::SisoMaadc;
use quell_fmu::{Kind, Values, Variable};

/// A controller whose plant input can be re-initialized to a given value: the bumpless
/// transfer.
pub(crate) trait Rebase {
    /// Re-initializes the controller so that its plant input at `t` for setpoint `r` and
    /// measurement `y` is `u` (where it can; see the controller's own `rebase`).
    fn rebase_to(&mut self, t: f64, r: f64, y: f64, u: f64);
}

impl Rebase for SisoMaadc {
    fn rebase_to(&mut self, t: f64, r: f64, y: f64, u: f64) {
        self.rebase(t, r, y, u);
    }
}

/// The mode inputs and what the last communication point was in.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Modes {
    /// Value references: Boolean `auto`, Real `u_manual`, Real output (the plant input).
    pub refs: (u32, u32, u32),
    /// Whether the last communication point was in manual.
    manual: bool,
    /// Whether a retune changed the structure since (the next output continues the last).
    rebase: bool,
}

impl Modes {
    /// Modes for inputs `auto` (Boolean) and `u_manual` (Real) and the plant-input output.
    pub fn new(auto: u32, u_manual: u32, output: u32) -> Self {
        Self {
            refs: (auto, u_manual, output),
            manual: false,
            rebase: false,
        }
    }

    /// The two inputs.
    pub fn variables(&self, unit: impl Fn(Variable) -> Variable) -> Vec<Variable> {
        vec![
            Variable::input(
                "auto",
                self.refs.0,
                Kind::Boolean { start: Some(true) },
                "Automatic (true) or manual (false): in manual the plant input is u_manual and the controller tracks it; switching is bumpless",
            ),
            unit(Variable::real_input(
                "u_manual",
                self.refs.1,
                0.0,
                "Plant input in manual (within the actuator limits)",
            )),
        ]
    }

    /// The names of the inputs the plant input depends on directly besides r and y.
    pub const INPUTS: [&'static str; 2] = ["auto", "u_manual"];

    /// Whether the FMU is in manual now.
    pub fn manual(&self, values: &Values) -> bool {
        !values.boolean(self.refs.0)
    }

    /// The manual plant input and its slope.
    pub fn manual_input(&self, values: &Values) -> (f64, f64) {
        (values.real(self.refs.1), values.slope(self.refs.1))
    }

    /// The plant input asked for: u_manual in manual, else the controller's own `u`.
    pub fn wanted(&self, values: &Values, u: f64) -> f64 {
        if self.manual(values) {
            values.real(self.refs.1)
        } else {
            u
        }
    }

    /// A retune switched the DOB: the next output continues the last one.
    pub fn structure_changed(&mut self) {
        self.rebase = true;
    }

    /// Brings the controller in line with the mode at `t` (`r`, `y` its inputs): on the first
    /// point in automatic after manual or after a DOB switch, c is re-initialized so that the
    /// plant input is the output before it.
    pub fn sync(&mut self, controller: &mut impl Rebase, t: f64, r: f64, y: f64, values: &Values) {
        if self.manual(values) {
            self.manual = true;
        } else if self.manual || self.rebase {
            controller.rebase_to(t, r, y, values.real(self.refs.2));
            self.manual = false;
            self.rebase = false;
        }
    }

    /// Saves the mode memory.
    pub fn save(&self, out: &mut Vec<f64>) {
        out.push(f64::from(u8::from(self.manual)));
        out.push(f64::from(u8::from(self.rebase)));
    }

    /// Loads what [`Modes::save`] saved.
    pub fn load(
        &mut self,
        input: &mut quell_control::persist::Reader,
    ) -> Result<(), quell_control::persist::PersistError> {
        let flags = input.finite(2, "operating mode")?;
        let (manual, rebase) = (flags[0] != 0.0, flags[1] != 0.0);
        self.manual = manual;
        self.rebase = rebase;
        Ok(())
    }
}
