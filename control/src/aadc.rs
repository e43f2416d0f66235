//! IMC with the modified disturbance observer for dead-time plants: Dasgupta chapter 4.
//!
//! The plant model is G_n = g_n·e^{-θs} with g_n = K/(T s + 1). Three blocks:
//!
//! * the IMC controller c = g_n⁻¹·q, q = 1/(λ s + 1), in unity-feedback form
//!   C = c/(1 − c·G_n), realized with an explicit internal model G_n driven by C's own output
//!   u_c (§3.2.1, Fig. 3.2.2B);
//! * the modified DOB of Fig. 4.1.1B: D̂ = Q·g_n⁻¹·y − Q·e^{-θs}·u with Q = 1/(τ s + 1)^n
//!   and u the plant input; because the dead time multiplies Q, the inverse of the
//!   delay-free part g_n is realizable (§4.2);
//! * the composition u = u_c − D̂ (AADC, Fig. 4.2.2; with n = 6 the thesis calls the observer
//!   NR-MDOB and the whole MAADC, Fig. 4.2.3).
//!
//! **Reading of Fig. 4.2.3.** The figure is not reproduced in the text; what the text fixes
//! is the noise-reduction DOB of Fig. 4.2.1B, whose closed-loop relations (the thesis's
//! T_YR = G_n G_p C/((1 + G_n C)(G_n + Q(G_p − G_n))), T_Yn = G_p Q/(G_n + Q(G_p − G_n)))
//! hold only if C's feedback is the nominal model's output, not the measurement: then the
//! measurement noise reaches u only through Q·g_n⁻¹, which a sixth-order Q attenuates. That
//! is the default here (`feedback_from_model = true`). With `feedback_from_model = false`
//! C acts on r − y (the conventional AADC of Fig. 4.2.1A/4.2.2). With the DOB switched off
//! the controller is plain IMC on the measured error, whatever that flag says. In §4.3 the
//! thesis builds both its AADC (Q of order 1) and its MAADC (order 6) on Fig. 4.2.3, so the
//! two variants differ only in `q_order`.
//!
//! All blocks form one [`Network`] (built by the general SISO composition of [`crate::siso`],
//! which also runs it): inputs r, y (held) and the delayed u_c, u; outputs u_c, D̂ and u.

use crate::error::DesignError;
use crate::imc::{check_gain, check_positive};
use crate::network::Network;
use crate::siso::{SisoMaadc, SisoMaadcDesign};
use crate::tf::TransferFunction;
use serde::{Deserialize, Serialize};

/// Highest filter order accepted for Q (order 6 is the thesis's NR-MDOB).
pub const MAX_Q_ORDER: u32 = 12;

/// Design of the FOPDT IMC + MDOB controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FopdtMaadcDesign {
    /// Model gain K.
    pub gain: f64,
    /// Model time constant T in s.
    pub time_constant: f64,
    /// Model dead time θ in s.
    pub delay: f64,
    /// IMC filter time constant λ in s.
    pub lambda: f64,
    /// Whether the DOB estimate is subtracted from the plant input.
    pub dob: bool,
    /// DOB filter time constant τ in s.
    pub q_tau: f64,
    /// DOB filter order n.
    pub q_order: u32,
    /// With the DOB on: C's feedback is the nominal model's output (Fig. 4.2.1B/4.2.3)
    /// instead of the measurement (Fig. 4.2.1A/4.2.2).
    pub feedback_from_model: bool,
}

impl FopdtMaadcDesign {
    /// The thesis's §4.3 conical-tank design: model 12.6 e^{-2.05 s}/(53.6 s + 1),
    /// λ = 0.02, Q = 1/(0.02 s + 1) (AADC; set `q_order = 6` for the NR-MDOB MAADC).
    pub fn conical_tank() -> Self {
        Self {
            gain: 12.6,
            time_constant: 53.6,
            delay: 2.05,
            lambda: 0.02,
            dob: true,
            q_tau: 0.02,
            q_order: 1,
            feedback_from_model: true,
        }
    }

    /// Checks every parameter; the error names the first bad one.
    pub fn check(&self) -> Result<(), DesignError> {
        check_gain(self.gain)?;
        check_positive("time_constant", self.time_constant)?;
        check_positive("lambda", self.lambda)?;
        check_positive("q_tau", self.q_tau)?;
        if !(self.delay.is_finite() && self.delay >= 0.0) {
            return Err(DesignError::Parameter {
                name: "delay",
                value: self.delay,
                expected: "a finite dead time ≥ 0",
            });
        }
        if self.q_order == 0 || self.q_order > MAX_Q_ORDER {
            return Err(DesignError::Parameter {
                name: "q_order",
                value: self.q_order as f64,
                expected: "a filter order from 1 to 12 (Q·g_n⁻¹ must be proper)",
            });
        }
        Ok(())
    }

    /// The same design for the general SISO composition of [`crate::siso`].
    pub fn siso(&self) -> Result<SisoMaadcDesign, DesignError> {
        self.check()?;
        Ok(SisoMaadcDesign {
            model: TransferFunction::fopdt(self.gain, self.time_constant, self.delay)?,
            lambda: self.lambda,
            imc_order: None,
            dob: self.dob,
            q_tau: self.q_tau,
            q_order: self.q_order,
            feedback_from_model: self.feedback_from_model,
            invert_origin_zeros: false,
        })
    }

    /// The controller network: inputs [r, y, u_c(t−θ), u(t−θ)], outputs [u_c, D̂, u].
    pub fn network(&self) -> Result<Network, DesignError> {
        self.siso()?.network()
    }
}

/// Controller outputs at one instant (the SISO composition's).
pub type MaadcOutputs = crate::siso::Outputs;

/// The running controller: the FOPDT design on the general SISO composition.
#[derive(Debug, Clone)]
pub struct FopdtMaadc {
    design: FopdtMaadcDesign,
    controller: SisoMaadc,
}

impl FopdtMaadc {
    /// A controller at rest (all states and past inputs zero).
    pub fn new(design: FopdtMaadcDesign) -> Result<Self, DesignError> {
        let controller = SisoMaadc::new(design.siso()?)?;
        Ok(Self { design, controller })
    }

    /// The design in force.
    pub fn design(&self) -> &FopdtMaadcDesign {
        &self.design
    }

    /// Outputs at instant `t` for setpoint `r` and measurement `y`.
    pub fn outputs(&mut self, t: f64, r: f64, y: f64) -> MaadcOutputs {
        self.controller.outputs(t, r, y)
    }

    /// Advances from `t` to `t + h` with `r` and `y` held.
    pub fn step(&mut self, t: f64, h: f64, r: f64, y: f64) {
        self.controller.step(t, h, r, y);
    }

    /// The general SISO controller it runs.
    pub fn siso(&self) -> &SisoMaadc {
        &self.controller
    }

    /// The general SISO controller it runs, to modify.
    pub fn controller(&mut self) -> &mut SisoMaadc {
        &mut self.controller
    }

    /// Applies a retuned design of the same structure (λ, τ, DOB switch) without resetting
    /// the state. Order, model and loop structure changes need a new controller.
    pub fn retune(&mut self, design: FopdtMaadcDesign) -> Result<(), DesignError> {
        self.controller.retune(design.siso()?)?;
        self.design = design;
        Ok(())
    }
}

impl crate::persist::Persist for FopdtMaadc {
    fn save(&self, out: &mut Vec<f64>) {
        self.controller.save(out);
    }

    fn load(
        &mut self,
        input: &mut crate::persist::Reader,
    ) -> Result<(), crate::persist::PersistError> {
        self.controller.load(input)
    }
}
