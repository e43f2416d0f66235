//! IMC, DOB and their AADC/MAADC composition for any stable SISO model with dead time
//! (Dasgupta chapters 3-4, generalizing [`crate::aadc`]'s FOPDT case).
//!
//! With the model G = G⁻·G⁺ ([`crate::imc::factor`]; G⁺ holds the dead time and an all-pass
//! factor for right-half-plane zeros):
//!
//! * IMC: c = (G⁻)⁻¹·q in unity-feedback form C = c/(1 − c·G), with an explicit internal
//!   model G driven by C's own output u_c;
//! * DOB: D̂ = Q·(G⁻)⁻¹·y − Q·G⁺·u, Q = 1/(τ s + 1)^n. For a delay-free minimum-phase model
//!   this is the conventional DOB of §3.2.2 (Q·G_n⁻¹·y − Q·u); for G = g·e^{-θs} it is the
//!   modified DOB of §4.1.1 (Q·g⁻¹·y − Q·e^{-θs}·u). Q·(G⁻)⁻¹ must be proper, so n is at
//!   least the relative degree of G⁻;
//! * u = u_c − D̂, with C's feedback taken from the measurement (Fig. 4.2.1A/4.2.2) or from
//!   the nominal model (the noise-reduction form of Fig. 4.2.1B/4.2.3; see [`crate::aadc`]
//!   for why that reading).
//!
//! Network inputs: [r, y, u_c(t−θ), u(t−θ)]; outputs [u_c, D̂, u]. The rational parts are
//! realized as cascades of first- and second-order sections.

use crate::error::DesignError;
use crate::held::HeldSystem;
use crate::history::DelayLine;
use crate::imc::{check_positive, design_with, ImcDesign};
use crate::network::{Network, NetworkBuilder};
use crate::persist::{Persist, PersistError, Reader};
use crate::sampled::Discretization;
use crate::tf::{cascade_from_roots, TransferFunction};
use num_complex::Complex64;
use serde::{Deserialize, Serialize};

/// Design of a SISO IMC + DOB controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SisoMaadcDesign {
    /// The plant model (rational part and dead time).
    pub model: TransferFunction,
    /// IMC filter time constant λ.
    pub lambda: f64,
    /// IMC filter order (default: the relative degree of G⁻).
    pub imc_order: Option<u32>,
    /// Whether D̂ is subtracted from the plant input.
    pub dob: bool,
    /// DOB filter time constant τ.
    pub q_tau: f64,
    /// DOB filter order n.
    pub q_order: u32,
    /// With the DOB on: C's feedback is the nominal model's output (Fig. 4.2.3).
    pub feedback_from_model: bool,
    /// Invert zeros at s = 0 (an integrating inverse, §3.4; see [`crate::imc::factor_with`]).
    #[serde(default)]
    pub invert_origin_zeros: bool,
}

impl SisoMaadcDesign {
    /// The IMC part of the design.
    pub fn imc(&self) -> Result<ImcDesign, DesignError> {
        design_with(
            &self.model,
            "model",
            self.lambda,
            self.imc_order,
            self.invert_origin_zeros,
        )
    }

    /// The controller network: inputs [r, y, u_c(t−θ), u(t−θ)], outputs [u_c, D̂, u].
    pub fn network(&self) -> Result<Network, DesignError> {
        check_positive("q_tau", self.q_tau)?;
        let imc = self.imc()?;
        let g_minus = &imc.invertible;
        if (self.q_order as usize) < g_minus.relative_degree()
            || self.q_order > crate::aadc::MAX_Q_ORDER
        {
            return Err(DesignError::FilterOrder {
                name: "q_order",
                order: self.q_order,
                needed: g_minus.relative_degree(),
                max: crate::aadc::MAX_Q_ORDER,
            });
        }
        let n = self.q_order as usize;
        let q_pole = Complex64::new(-1.0 / self.q_tau, 0.0);
        let mut net = NetworkBuilder::new(4);
        let (r, y, uc_delayed, u_delayed) =
            (net.input(0), net.input(1), net.input(2), net.input(3));
        let rational = TransferFunction {
            delay: 0.0,
            ..self.model.clone()
        };
        let y_model = net.chain(&rational.cascade(), uc_delayed);
        let feedback = if self.dob && self.feedback_from_model {
            y_model.clone()
        } else {
            y.clone()
        };
        let u_c = net.chain(&imc.controller_cascade(), r - feedback + y_model);
        // Q·(G⁻)⁻¹ with the filter poles placed exactly.
        let mut poles = g_minus.zeros();
        poles.extend(std::iter::repeat_n(q_pole, n));
        let gain = g_minus.den[0] / (g_minus.num[0] * self.q_tau.powi(n as i32));
        let q_inv_y = net.chain(&cascade_from_roots(gain, &g_minus.poles(), &poles), y);
        // Q·G⁺ (rational all-pass part; the dead time is in the delayed input).
        let g_plus = &imc.non_invertible;
        let mut poles = g_plus.poles();
        poles.extend(std::iter::repeat_n(q_pole, n));
        let gain = g_plus.num[0] / (g_plus.den[0] * self.q_tau.powi(n as i32));
        let q_u = net.chain(
            &cascade_from_roots(gain, &g_plus.zeros(), &poles),
            u_delayed,
        );
        let d_hat = q_inv_y - q_u;
        let u = if self.dob {
            u_c.clone() - d_hat.clone()
        } else {
            u_c.clone()
        };
        Ok(net.build(&[u_c, d_hat, u]))
    }
}

/// Controller outputs (or their time derivatives) at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Outputs {
    /// Plant input u = u_c − D̂ (u_c when the DOB is off).
    pub u: f64,
    /// IMC output.
    pub u_c: f64,
    /// Disturbance estimate.
    pub d_hat: f64,
}

/// What was applied to the plant over a step, for the internal model and the DOB: the value
/// at the step's start and its slope (0 for a held input).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Applied {
    /// The IMC output the internal model is driven with (u_c, or u_applied + D̂ when the
    /// plant input was limited, so that the model output stays the plant's).
    pub model_input: (f64, f64),
    /// The plant input the DOB compares the measurement with (u, or u_applied).
    pub plant_input: (f64, f64),
}

impl Applied {
    /// What the controller records when the plant input was limited to `plant` (value,
    /// slope): with `anti_windup` the internal model sees u_c + (u_applied − u), i.e.
    /// u_applied + D̂, and the DOB u_applied, so that the limit does not appear as a
    /// disturbance; without it (the naive clamp) the unlimited values. Where the limit does
    /// not bind, the unlimited values bit for bit.
    pub fn limited_to(self, plant: (f64, f64), anti_windup: bool) -> Applied {
        let same = plant.0.to_bits() == self.plant_input.0.to_bits()
            && plant.1.to_bits() == self.plant_input.1.to_bits();
        if same || !anti_windup {
            return self;
        }
        Applied {
            model_input: (
                self.model_input.0 + (plant.0 - self.plant_input.0),
                self.model_input.1 + (plant.1 - self.plant_input.1),
            ),
            plant_input: plant,
        }
    }
}

/// A running SISO IMC + DOB controller.
#[derive(Debug, Clone)]
pub struct SisoMaadc {
    design: SisoMaadcDesign,
    system: HeldSystem,
    /// Where the IMC controller c's states start in the network (after the internal model's).
    imc_offset: usize,
    /// c's steady state per unit constant input: the direction [`SisoMaadc::rebase`] moves it.
    imc_direction: Vec<f64>,
}

/// Where c's states start in `network` and the direction [`SisoMaadc::rebase`] moves them:
/// c's steady state per unit input, or, for an integrating c (no steady state), the
/// smallest move that changes the plant input (the plant-input row of C over c's states).
fn imc_block(
    design: &SisoMaadcDesign,
    network: &Network,
) -> Result<(usize, Vec<f64>), DesignError> {
    let rational = TransferFunction {
        delay: 0.0,
        ..design.model.clone()
    };
    let offset: usize = rational.cascade().iter().map(|s| s.states()).sum();
    let cascade = design.imc()?.controller_cascade();
    let states: usize = cascade.iter().map(|s| s.states()).sum();
    let row: Vec<f64> = (0..states)
        .map(|j| network.system.c[(2, offset + j)])
        .collect();
    let sensitivity = |d: &[f64]| d.iter().zip(&row).map(|(a, b)| a * b).sum::<f64>();
    let direction = match crate::network::unit_steady_state(&cascade) {
        Some(d) if sensitivity(&d).abs() > 1e-12 * d.iter().map(|v| v.abs()).sum::<f64>() => d,
        _ => row.clone(),
    };
    Ok((offset, direction))
}

impl SisoMaadc {
    /// A controller at rest (all states and past inputs zero).
    pub fn new(design: SisoMaadcDesign) -> Result<Self, DesignError> {
        let network = design.network()?;
        let line = DelayLine::new(design.model.delay, vec![0.0, 0.0])?;
        let (imc_offset, imc_direction) = imc_block(&design, &network)?;
        Ok(Self {
            design,
            system: HeldSystem::new(network, 2, line),
            imc_offset,
            imc_direction,
        })
    }

    /// The design in force.
    pub fn design(&self) -> &SisoMaadcDesign {
        &self.design
    }

    /// Outputs at instant `t` for setpoint `r` and measurement `y`.
    pub fn outputs(&mut self, t: f64, r: f64, y: f64) -> Outputs {
        let z = self.system.outputs(t, &[r, y]);
        Outputs {
            u_c: z[0],
            d_hat: z[1],
            u: z[2],
        }
    }

    /// Time derivatives of the outputs at `t` with `r` and `y` rising at `dr` and `dy`.
    pub fn rates(&mut self, t: f64, r: f64, y: f64, dr: f64, dy: f64) -> Outputs {
        let z = self.system.output_rates(t, &[r, y], &[dr, dy]);
        Outputs {
            u_c: z[0],
            d_hat: z[1],
            u: z[2],
        }
    }

    /// What the unlimited controller applies at `t`: its own u_c and u, with their slopes
    /// when the coupling `ramp`s (`r` and `y` rising at `dr`, `dy`; held signals otherwise).
    pub fn unlimited(&mut self, t: f64, r: f64, y: f64, dr: f64, dy: f64, ramp: bool) -> Applied {
        let out = self.outputs(t, r, y);
        let rate = if ramp {
            self.rates(t, r, y, dr, dy)
        } else {
            Outputs::default()
        };
        Applied {
            model_input: (out.u_c, rate.u_c),
            plant_input: (out.u, rate.u),
        }
    }

    /// Advances from `t` to `t + h` with `r` and `y` starting at their values and rising at
    /// `dr`, `dy`, the internal model and the DOB seeing `applied`.
    #[allow(clippy::too_many_arguments)]
    pub fn advance(&mut self, t: f64, h: f64, r: f64, y: f64, dr: f64, dy: f64, applied: Applied) {
        let values = [applied.model_input.0, applied.plant_input.0];
        let slopes = [applied.model_input.1, applied.plant_input.1];
        let held = slopes == [0.0, 0.0];
        self.system
            .record(0, t, &values, if held { &[] } else { &slopes });
        let ramp = [dr, dy];
        self.system.advance(
            t,
            h,
            &[r, y],
            if dr == 0.0 && dy == 0.0 { &[] } else { &ramp },
        );
    }

    /// Advances from `t` to `t + h` with `r` and `y` held and nothing limited.
    pub fn step(&mut self, t: f64, h: f64, r: f64, y: f64) {
        let applied = self.unlimited(t, r, y, 0.0, 0.0, false);
        self.advance(t, h, r, y, 0.0, 0.0, applied);
    }

    /// Puts every internal state at the steady state of measurement `y` with plant input
    /// `u` and the setpoint at `y` (a loop started at equilibrium stays there): the internal
    /// model at u_c = u + D̂, the DOB at D̂ = y/G(0) − u. Returns false when the design has
    /// no steady state (a zero steady-state gain).
    pub fn settle(&mut self, y: f64, u: f64) -> bool {
        let gain = self.design.model.dc_gain();
        if !(gain.is_finite() && gain != 0.0) {
            return false;
        }
        let d_hat = if self.design.dob { y / gain - u } else { 0.0 };
        let u_c = u + d_hat;
        self.system.settle_with(&[y, y], &[u_c, u])
    }

    /// Re-initializes the IMC controller c (and only it) so that the plant input the
    /// controller computes at `t` for `r` and `y` is `target`: c's state moves along its own
    /// steady state, so it continues from there with its own dynamics. This is the bumpless
    /// transfer of a switch to automatic, or of the DOB being switched on or off (the output
    /// before the switch is the target). An integrating c (the §3.4 inverse of a zero at
    /// s = 0) has no steady state and moves by the smallest state change instead. Returns
    /// false, changing nothing, when c is static (its output is its input times a gain, e.g.
    /// λ equal to a FOPDT model's time constant) and so cannot be re-initialized.
    pub fn rebase(&mut self, t: f64, r: f64, y: f64, target: f64) -> bool {
        let sensitivity = self
            .system
            .output_sensitivity(2, self.imc_offset, &self.imc_direction);
        let scale: f64 = self.imc_direction.iter().map(|d| d.abs()).sum();
        let usable = sensitivity.abs() > 1e-12 * scale.max(f64::MIN_POSITIVE);
        if !usable || !target.is_finite() {
            return false;
        }
        // The held outputs, or the Tustin realization's when the controller is so discretized.
        let now = self.sample_outputs(t, r, y).u;
        let step = (target - now) / sensitivity;
        self.system
            .shift_state(self.imc_offset, &self.imc_direction, step);
        true
    }

    /// Makes this (at rest) a sampled controller of `period` discretized by `method`;
    /// settle it afterwards for a steady start. Tustin needs a dead time that is a whole
    /// number of periods.
    pub fn set_sampling(&mut self, period: f64, method: Discretization) -> Result<(), DesignError> {
        check_positive("sample_period", period)?;
        let theta = self.design.model.delay;
        if method == Discretization::Tustin {
            let whole = (theta / period).round() * period;
            if (whole - theta).abs() > 1e-9 * period.max(theta) {
                return Err(DesignError::Parameter {
                    name: "sample_period",
                    value: period,
                    expected: "a period that divides the model's dead time (Tustin delays by whole samples)",
                });
            }
            if !self.system.set_tustin(Some(period)) {
                return Err(DesignError::Parameter {
                    name: "sample_period",
                    value: period,
                    expected:
                        "a period at which the Tustin transform exists (I − A T/2 is singular)",
                });
            }
        }
        Ok(())
    }

    /// The outputs at sample instant `t` for the sampled `r` and `y` (the continuous outputs
    /// for an exact zero-order hold, the Tustin realization's otherwise).
    pub fn sample_outputs(&mut self, t: f64, r: f64, y: f64) -> Outputs {
        let z = self.system.sample_outputs(t, &[r, y]);
        Outputs {
            u_c: z[0],
            d_hat: z[1],
            u: z[2],
        }
    }

    /// Advances one sample period from instant `t` with `r` and `y` sampled there, the
    /// internal model and the DOB seeing `applied` (held over the period).
    pub fn sample_advance(&mut self, t: f64, period: f64, r: f64, y: f64, applied: Applied) {
        self.system
            .record(0, t, &[applied.model_input.0, applied.plant_input.0], &[]);
        self.system.sample_advance(t, period, &[r, y]);
    }

    /// Whether every state is finite.
    pub fn is_finite(&self) -> bool {
        self.system.is_finite()
    }

    /// The controller in continuous time, from its current state: inputs [r, y], outputs
    /// [u_c, D̂, u]; the dead-time line carries u_c (to the internal model) and u (to the DOB)
    /// as the unlimited controller records them.
    pub fn continuous(&self) -> Result<crate::continuous::LtiBlock, DesignError> {
        use crate::continuous::{LtiBlock, Source};
        let (system, x0, lines) = self
            .system
            .continuous(0, vec![vec![Source::Output(0), Source::Output(2)]]);
        LtiBlock::plain(system, x0, lines)
    }

    /// Applies a retuned design of the same structure (λ, τ, the DOB switch) keeping the state.
    pub fn retune(&mut self, design: SisoMaadcDesign) -> Result<(), DesignError> {
        let same_structure = design.model == self.design.model
            && design.q_order == self.design.q_order
            && design.imc_order == self.design.imc_order
            && design.feedback_from_model == self.design.feedback_from_model;
        if !same_structure {
            return Err(DesignError::Parameter {
                name: "q_order",
                value: design.q_order as f64,
                expected: "only λ, q_tau and the DOB switch can change while running",
            });
        }
        let network = design.network()?;
        let (_, imc_direction) = imc_block(&design, &network)?;
        if !self.system.retune(network) {
            return Err(DesignError::Degenerate {
                element: "SISO MAADC".into(),
                why: "retuned network has another structure",
            });
        }
        self.design = design;
        self.imc_direction = imc_direction;
        Ok(())
    }
}

impl Persist for SisoMaadc {
    fn save(&self, out: &mut Vec<f64>) {
        self.system.save(out);
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        self.system.load(input)
    }
}
