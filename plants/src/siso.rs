//! Plant FMUs from a SISO plant spec ([`quell_spec::siso::SisoPlant`]): a rational transfer
//! function with dead time, and its disturbance and noise inputs. One generic binary reads
//! `resources/spec.toml`.
//!
//! Signals as for [`crate::fopdt`]: y_process = G·(u + d1), y = y_process + F·d2,
//! y_measured = y + n, where F is 1 or the optional `[output_disturbance]` filter (num, den),
//! for plants whose measurement disturbance reaches the output through dynamics (§3.3's G_D).
//! Off-nominal runs use the parameters `time_scale` (every time constant of the rational
//! part scaled: G(k·s)) and `gain_scale`.

use quell_control::held::HeldSystem;
use quell_control::history::DelayLine;
use quell_control::network::NetworkBuilder;
use quell_control::tf::TransferFunction;
use quell_fmu::{Model, ModelInfo, Setup, Step, Values, Variable};
use quell_spec::siso::SisoPlant;
use quell_spec::Spec;

/// The spec of a SISO plant FMU.
pub type SisoPlantSpec = Spec<SisoPlant>;

/// Value references (all Real).
pub mod vr {
    /// Plant input.
    pub const U: u32 = 0;
    /// Process disturbance.
    pub const D1: u32 = 1;
    /// Output disturbance.
    pub const D2: u32 = 2;
    /// Measurement noise.
    pub const N: u32 = 3;
    /// Output y.
    pub const Y: u32 = 4;
    /// Sensor reading.
    pub const Y_MEASURED: u32 = 5;
    /// Process output.
    pub const Y_PROCESS: u32 = 6;
    /// Time-constant scale.
    pub const TIME_SCALE: u32 = 10;
    /// Gain scale.
    pub const GAIN_SCALE: u32 = 11;
}

/// The spec-driven SISO plant.
#[derive(Debug, Clone)]
pub struct SisoSpecPlant {
    system: HeldSystem,
    /// Without dead time the input is an external input of the network, so that a biproper
    /// plant's feedthrough acts at once; otherwise it enters through the dead-time line.
    direct: bool,
}

impl SisoSpecPlant {
    /// The plant in continuous time with its ports labelled by value reference: inputs
    /// [u, d1, d2, n], outputs [y, y_measured, y_process].
    pub fn continuous(&self) -> Result<quell_control::continuous::Labeled, String> {
        use nalgebra::DMatrix;
        use quell_control::continuous::{LtiBlock, Source};
        let (system, x0, lines, p_in) = if self.direct {
            let (s, x, l) = self.system.continuous(0, vec![]);
            (
                s,
                x,
                l,
                DMatrix::from_row_slice(2, 4, &[1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]),
            )
        } else {
            let (s, x, l) = self.system.continuous(1, vec![vec![Source::Input(1)]]);
            (
                s,
                x,
                l,
                DMatrix::from_row_slice(2, 4, &[0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0]),
            )
        };
        // Columns: [process, disturbance; u, d1, d2, n].
        let p_out = DMatrix::from_row_slice(
            3,
            6,
            &[
                1.0, 1.0, 0.0, 0.0, 0.0, 0.0, //
                1.0, 1.0, 0.0, 0.0, 0.0, 1.0, //
                1.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            ],
        );
        Ok(quell_control::continuous::Labeled {
            block: LtiBlock::new(system, x0, p_in, p_out, lines).map_err(|e| e.to_string())?,
            inputs: vec![vr::U, vr::D1, vr::D2, vr::N],
            outputs: vec![vr::Y, vr::Y_MEASURED, vr::Y_PROCESS],
        })
    }
}

impl Model for SisoSpecPlant {
    type Config = SisoPlantSpec;

    fn info(spec: &SisoPlantSpec) -> ModelInfo {
        let g = spec.body.model.transfer_function("model").ok();
        let (num, den) = g.map(|g| (g.num, g.den)).unwrap_or_default();
        let delay = spec.body.model.delay;
        ModelInfo {
            name: spec.header.name.clone(),
            identifier: spec.header.identifier(),
            description: if spec.header.description.is_empty() {
                format!("Plant {num:?}/{den:?} e^(-{delay} s)")
            } else {
                spec.header.description.clone()
            },
            thesis_section: spec.header.thesis.clone(),
            documentation: format!(
                "<p>Plant G(s) = num/den &middot; e<sup>-{delay} s</sup>, num = {num:?}, den = {den:?}; \
                 y_process = G(u + d1), y = y_process + F d2 (F = 1 unless given), y_measured = y + n. Exact integration for \
                 inputs held (or ramped, with input derivatives) over each step; <code>time_scale</code> k gives G(k s), \
                 <code>gain_scale</code> scales the gain.</p>"
            ),
            default_experiment: (0.0, 100.0, 0.001),
        }
    }

    fn variables(spec: &SisoPlantSpec) -> Vec<Variable> {
        let through: &[&str] = if spec.body.feedthrough() {
            &["u", "d1", "d2"]
        } else {
            &["d2"]
        };
        let mut measured: Vec<&str> = through.to_vec();
        measured.push("n");
        let process: &[&str] = if spec.body.feedthrough() {
            &["u", "d1"]
        } else {
            &[]
        };
        vec![
            Variable::real_input("u", vr::U, 0.0, "Plant input"),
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
                "Output (measurement) disturbance, through F if given",
            ),
            Variable::real_input("n", vr::N, 0.0, "Measurement noise, sensor only"),
            Variable::real_output("y", vr::Y, "Plant output y_process + F d2").depends_on(through),
            Variable::real_output("y_measured", vr::Y_MEASURED, "Sensor reading y + n")
                .depends_on(&measured),
            Variable::real_output("y_process", vr::Y_PROCESS, "Process output G(u + d1)")
                .depends_on(process),
            Variable::real_parameter(
                "time_scale",
                vr::TIME_SCALE,
                1.0,
                "Scale of every time constant: G(k s)",
            )
            .min(1e-6),
            Variable::real_parameter("gain_scale", vr::GAIN_SCALE, 1.0, "Scale of the gain"),
        ]
    }

    fn new(spec: &SisoPlantSpec, values: &Values, _: &Setup) -> Result<Self, String> {
        let g = spec
            .body
            .transfer_function(values.real(vr::TIME_SCALE), values.real(vr::GAIN_SCALE))
            .map_err(|e| e.to_string())?;
        let direct = g.delay == 0.0;
        // Inputs: [v, d2] without dead time, else [d2] and the delayed v.
        let mut net = NetworkBuilder::new(2);
        let (v, d2) = if direct {
            (net.input(0), net.input(1))
        } else {
            (net.input(1), net.input(0))
        };
        let rational = TransferFunction {
            delay: 0.0,
            ..g.clone()
        };
        let y = net.chain(&rational.cascade(), v);
        let disturbance = match spec.body.disturbance_filter().map_err(|e| e.to_string())? {
            Some(f) => net.chain(&f.cascade(), d2),
            None => d2,
        };
        let line = DelayLine::new(g.delay, if direct { vec![] } else { vec![0.0] })
            .map_err(|e| e.to_string())?;
        Ok(Self {
            system: HeldSystem::new(
                net.build(&[y, disturbance]),
                if direct { 2 } else { 1 },
                line,
            ),
            direct,
        })
    }

    fn calculate_outputs(&mut self, t: f64, values: &mut Values) {
        let v = values.real(vr::U) + values.real(vr::D1);
        let d2 = values.real(vr::D2);
        let z = if self.direct {
            self.system.outputs(t, &[v, d2])
        } else {
            self.system.outputs(t, &[d2])
        };
        let (process, disturbance) = (z[0], z[1]);
        let y = process + disturbance;
        values.set_real(vr::Y_PROCESS, process);
        values.set_real(vr::Y, y);
        values.set_real(vr::Y_MEASURED, y + values.real(vr::N));
    }

    fn calculate_output_rates(&mut self, t: f64, values: &mut Values) {
        let v = values.real(vr::U) + values.real(vr::D1);
        let dv = values.slope(vr::U) + values.slope(vr::D1);
        let (d2, dd2) = (values.real(vr::D2), values.slope(vr::D2));
        let z = if self.direct {
            self.system.output_rates(t, &[v, d2], &[dv, dd2])
        } else {
            self.system.output_rates(t, &[d2], &[dd2])
        };
        let (process, disturbance) = (z[0], z[1]);
        values.set_rate(vr::Y_PROCESS, process);
        values.set_rate(vr::Y, process + disturbance);
        values.set_rate(vr::Y_MEASURED, process + disturbance + values.slope(vr::N));
    }

    fn do_step(&mut self, t: f64, h: f64, values: &Values) -> Result<Step, String> {
        let v = values.real(vr::U) + values.real(vr::D1);
        let dv = values.slope(vr::U) + values.slope(vr::D1);
        let (d2, dd2) = (values.real(vr::D2), values.slope(vr::D2));
        let ramp = values.interpolating();
        if self.direct {
            let slopes = [dv, dd2];
            self.system
                .advance(t, h, &[v, d2], if ramp { &slopes } else { &[] });
        } else {
            let (sv, sd) = ([dv], [dd2]);
            self.system.record(0, t, &[v], if ramp { &sv } else { &[] });
            self.system
                .advance(t, h, &[d2], if ramp { &sd } else { &[] });
        }
        if self.system.is_finite() {
            Ok(Step::Complete)
        } else {
            Err(format!("the plant state became non-finite (u + d1 = {v})"))
        }
    }

    quell_fmu::persist_via!(system);
}
