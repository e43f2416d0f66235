//! First-order plus dead time plant, K e^{-θs}/(T s + 1): the §4.3 conical tank
//! (K = 12.6, T = 53.6 s, θ = 2.05 s, the linearization of [Venkatesan2012]).
//!
//! Signals, as in the thesis's Fig. 4.2.1: the process disturbance d1 adds to the plant input
//! before the dead time; the output disturbance d2 (the thesis's "measurement disturbance",
//! which its T_YD2 counts as part of the output Y) adds to the process output; the
//! measurement noise n adds to what the sensor reports only:
//!
//! * y_process = G·(u + d1)
//! * y = y_process + d2 (the thesis's Y, what the metrics judge)
//! * y_measured = y + n (what the controller sees)
//!
//! Integration is exact for inputs held over each communication step (zero-order-hold
//! solution of the lag; the dead time shifts the held input history exactly), so results do
//! not depend on any internal step size.

use quell_control::held::HeldSystem;
use quell_control::history::DelayLine;
use quell_control::network::NetworkBuilder;
use quell_control::persist::{Persist, PersistError, Reader};
use quell_control::tf::FirstOrder;
use quell_control::DesignError;
use quell_fmu::{Model, ModelInfo, Setup, Step, Values, Variable};

/// The plant's outputs at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FopdtOutputs {
    /// G·(u + d1).
    pub y_process: f64,
    /// y_process + d2.
    pub y: f64,
    /// y + n.
    pub y_measured: f64,
}

/// The FOPDT plant as a Rust model.
#[derive(Debug, Clone)]
pub struct Fopdt {
    system: HeldSystem,
}

impl Fopdt {
    /// A plant at rest (zero state, zero input history) with gain, time constant, dead time.
    pub fn new(gain: f64, time_constant: f64, delay: f64) -> Result<Self, DesignError> {
        if !gain.is_finite() {
            return Err(DesignError::Parameter {
                name: "K",
                value: gain,
                expected: "a finite gain",
            });
        }
        if !(time_constant.is_finite() && time_constant > 0.0) {
            return Err(DesignError::Parameter {
                name: "T",
                value: time_constant,
                expected: "a finite positive time constant",
            });
        }
        let mut net = NetworkBuilder::new(1);
        let input = net.input(0);
        let y = net.block(&FirstOrder::lag(gain, time_constant).realize(), input);
        let history = DelayLine::new(delay, vec![0.0])?;
        Ok(Self {
            system: HeldSystem::new(net.build(&[y]), 0, history),
        })
    }

    /// Outputs at `t` for the output disturbance `d2` and noise `n`.
    pub fn outputs(&mut self, t: f64, d2: f64, n: f64) -> FopdtOutputs {
        let y_process = self.system.outputs(t, &[])[0];
        FopdtOutputs {
            y_process,
            y: y_process + d2,
            y_measured: y_process + d2 + n,
        }
    }

    /// The rate of the process output at `t` (its input acts through the dead time, so the
    /// rate depends only on the state and the delayed input).
    pub fn process_rate(&mut self, t: f64) -> f64 {
        self.system.output_rates(t, &[], &[])[0]
    }

    /// Advances from `t` to `t + h` with u + d1 starting at `v` and rising at `dv`.
    pub fn advance(&mut self, t: f64, h: f64, v: f64, dv: f64) {
        let slope = [dv];
        self.system
            .record(0, t, &[v], if dv == 0.0 { &[] } else { &slope });
        self.system.advance(t, h, &[], &[]);
    }

    /// Advances from `t` to `t + h` with u and d1 held.
    pub fn step(&mut self, t: f64, h: f64, u: f64, d1: f64) {
        self.advance(t, h, u + d1, 0.0);
    }

    /// Whether the state is finite.
    pub fn is_finite(&self) -> bool {
        self.system.is_finite()
    }

    /// The plant in continuous time, from its current state: inputs [u, d1, d2, n], outputs
    /// [y, y_measured, y_process]; the dead time carries u + d1.
    pub fn continuous(&self) -> Result<quell_control::continuous::LtiBlock, DesignError> {
        use nalgebra::DMatrix;
        use quell_control::continuous::{LtiBlock, Source};
        let (system, x0, lines) = self.system.continuous(1, vec![vec![Source::Input(0)]]);
        let p_in = DMatrix::from_row_slice(1, 4, &[1.0, 1.0, 0.0, 0.0]);
        let p_out = DMatrix::from_row_slice(
            3,
            5,
            &[
                1.0, 0.0, 0.0, 1.0, 0.0, //
                1.0, 0.0, 0.0, 1.0, 1.0, //
                1.0, 0.0, 0.0, 0.0, 0.0,
            ],
        );
        LtiBlock::new(system, x0, p_in, p_out, lines)
    }
}

impl Persist for Fopdt {
    fn save(&self, out: &mut Vec<f64>) {
        self.system.save(out);
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        self.system.load(input)
    }
}

/// Value references of the plant FMU (all Real).
pub mod vr {
    /// Plant input u.
    pub const U: u32 = 0;
    /// Process disturbance d1 (plant input).
    pub const D1: u32 = 1;
    /// Output (measurement) disturbance d2.
    pub const D2: u32 = 2;
    /// Measurement noise n.
    pub const N: u32 = 3;
    /// Output y = y_process + d2.
    pub const Y: u32 = 4;
    /// Sensor reading y + n.
    pub const Y_MEASURED: u32 = 5;
    /// Process output G (u + d1).
    pub const Y_PROCESS: u32 = 6;
    /// Gain K.
    pub const K: u32 = 10;
    /// Time constant T.
    pub const T: u32 = 11;
    /// Dead time θ.
    pub const THETA: u32 = 12;
}

/// The FOPDT plant as an FMU model.
#[derive(Debug, Clone)]
pub struct FopdtPlantFmu {
    plant: Fopdt,
}

impl FopdtPlantFmu {
    /// The plant in continuous time with its ports labelled by value reference.
    pub fn continuous(&self) -> Result<quell_control::continuous::Labeled, String> {
        Ok(quell_control::continuous::Labeled {
            block: self.plant.continuous().map_err(|e| e.to_string())?,
            inputs: vec![vr::U, vr::D1, vr::D2, vr::N],
            outputs: vec![vr::Y, vr::Y_MEASURED, vr::Y_PROCESS],
        })
    }
}

impl Model for FopdtPlantFmu {
    type Config = ();

    fn info(_: &()) -> ModelInfo {
        ModelInfo {
            name: "FopdtPlant".into(),
            identifier: "quell_fopdt_plant".into(),
            description: "First-order plus dead time plant K e^(-theta s)/(T s + 1) with disturbance and noise inputs".into(),
            thesis_section: "Dasgupta §4.3 (conical tank, G(s) = 12.6 e^(-2.05 s)/(53.6 s + 1))".into(),
            documentation: "<p>y_process = G(u + d1); y = y_process + d2; y_measured = y + n. \
                Exact integration for inputs held over each communication step; the dead time is \
                exact for any (variable) step size. Off-nominal runs set <code>T</code> (e.g. \
                &plusmn;10% for the thesis's Fig. 4.3.3).</p>".into(),
            default_experiment: (0.0, 450.0, 0.001),
        }
    }

    fn variables(_: &()) -> Vec<Variable> {
        vec![
            Variable::real_input("u", vr::U, 0.0, "Plant input (manipulated variable)"),
            Variable::real_input(
                "d1",
                vr::D1,
                0.0,
                "Process disturbance, added to the plant input",
            ),
            Variable::real_input(
                "d2",
                vr::D2,
                0.0,
                "Output (measurement) disturbance, added to the output",
            ),
            Variable::real_input(
                "n",
                vr::N,
                0.0,
                "Measurement noise, added to the sensor reading only",
            ),
            Variable::real_output("y", vr::Y, "Plant output y = y_process + d2")
                .depends_on(&["d2"]),
            Variable::real_output("y_measured", vr::Y_MEASURED, "Sensor reading y + n")
                .depends_on(&["d2", "n"]),
            Variable::real_output("y_process", vr::Y_PROCESS, "Process output G(u + d1)")
                .depends_on(&[]),
            Variable::real_parameter("K", vr::K, 12.6, "Plant gain K"),
            Variable::real_parameter("T", vr::T, 53.6, "Plant time constant T")
                .unit("s")
                .min(1e-9),
            Variable::real_parameter("theta", vr::THETA, 2.05, "Plant dead time theta")
                .unit("s")
                .min(0.0),
        ]
    }

    fn new(_: &(), values: &Values, _: &Setup) -> Result<Self, String> {
        Fopdt::new(
            values.real(vr::K),
            values.real(vr::T),
            values.real(vr::THETA),
        )
        .map(|plant| Self { plant })
        .map_err(|e| e.to_string())
    }

    fn calculate_outputs(&mut self, t: f64, values: &mut Values) {
        let out = self
            .plant
            .outputs(t, values.real(vr::D2), values.real(vr::N));
        values.set_real(vr::Y, out.y);
        values.set_real(vr::Y_MEASURED, out.y_measured);
        values.set_real(vr::Y_PROCESS, out.y_process);
    }

    fn calculate_output_rates(&mut self, t: f64, values: &mut Values) {
        let process = self.plant.process_rate(t);
        let y = process + values.slope(vr::D2);
        values.set_rate(vr::Y_PROCESS, process);
        values.set_rate(vr::Y, y);
        values.set_rate(vr::Y_MEASURED, y + values.slope(vr::N));
    }

    fn do_step(&mut self, t: f64, h: f64, values: &Values) -> Result<Step, String> {
        let v = values.real(vr::U) + values.real(vr::D1);
        let dv = values.slope(vr::U) + values.slope(vr::D1);
        self.plant.advance(t, h, v, dv);
        if self.plant.is_finite() {
            Ok(Step::Complete)
        } else {
            Err(format!("the plant state became non-finite (u + d1 = {v})"))
        }
    }

    quell_fmu::persist_via!(plant);
}
