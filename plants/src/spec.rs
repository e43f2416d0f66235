//! Plant FMUs from a declarative spec: a rational transfer function with dead time, and its
//! disturbance and noise inputs. One generic binary reads `resources/spec.toml`.
//!
//! ```toml
//! name = "TestProblemB"
//! description = "…"
//! thesis = "§4.4"
//! [model]
//! num = [2.0, 1.0]
//! den = [1.0, 2.0, 1.0]              # or a state-space model: a = [[…], …], b, c, d
//! delay = 1.0
//! ```
//!
//! Signals as for [`crate::fopdt`]: y_process = G·(u + d1), y = y_process + F·d2,
//! y_measured = y + n, where F is 1 or the optional `[output_disturbance]` filter (num, den),
//! for plants whose measurement disturbance reaches the output through dynamics (§3.3's G_D).
//! Off-nominal runs use the parameters `time_scale` (every time constant of the rational
//! part scaled: G(k·s)) and `gain_scale`.

use quell_control::held::HeldSystem;
use quell_control::history::HeldHistory;
use quell_control::network::NetworkBuilder;
use quell_control::tf::TransferFunction;
use quell_fmu::{Model, ModelInfo, SpecFile, Values, Variable};
use serde::{Deserialize, Serialize};

/// The model of a plant spec: `num`/`den` or `a`/`b`/`c`/`d`, with `delay`.
pub use quell_control::tfm::SisoModelSpec as ModelSpec;

/// A plant spec.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSpec {
    /// FMU name.
    pub name: String,
    /// `modelIdentifier` (default: "quell_" and the lower-case name).
    #[serde(default)]
    pub identifier: Option<String>,
    /// One-line description.
    #[serde(default)]
    pub description: String,
    /// Thesis section.
    #[serde(default)]
    pub thesis: String,
    /// The transfer function.
    pub model: ModelSpec,
    /// Optional filter F through which d2 reaches the output (no dead time).
    #[serde(default)]
    pub output_disturbance: Option<ModelSpec>,
}

impl PlantSpec {
    /// F, if given, checked.
    pub fn disturbance_filter(&self) -> Result<Option<TransferFunction>, String> {
        self.output_disturbance
            .as_ref()
            .map(|f| f.transfer_function("output_disturbance"))
            .transpose()
    }

    /// The `modelIdentifier`.
    pub fn identifier(&self) -> String {
        self.identifier
            .clone()
            .unwrap_or_else(|| quell_fmu::describe::identifier_for(&self.name))
    }

    /// G(k·s)·gain, checked.
    pub fn transfer_function(
        &self,
        time_scale: f64,
        gain_scale: f64,
    ) -> Result<TransferFunction, String> {
        let scale = |p: &[f64]| -> Vec<f64> {
            let n = p.len();
            p.iter()
                .enumerate()
                .map(|(i, c)| c * time_scale.powi((n - 1 - i) as i32))
                .collect()
        };
        let g = self.model.transfer_function("model")?;
        let num: Vec<f64> = scale(&g.num).iter().map(|c| c * gain_scale).collect();
        TransferFunction::new("model", &num, &scale(&g.den), g.delay).map_err(|e| e.to_string())
    }

    /// Whether u reaches y without delay or lag (biproper and no dead time).
    fn feedthrough(&self) -> bool {
        self.transfer_function(1.0, 1.0)
            .map(|g| g.relative_degree() == 0 && g.delay == 0.0)
            .unwrap_or(false)
    }
}

impl SpecFile for PlantSpec {
    fn check(&self) -> Result<(), String> {
        if self.name.trim().is_empty() {
            return Err("name is empty".into());
        }
        self.transfer_function(1.0, 1.0)?;
        if self.disturbance_filter()?.is_some_and(|f| f.delay != 0.0) {
            return Err("output_disturbance: the filter takes no dead time".into());
        }
        Ok(())
    }
}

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
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SisoSpecPlant {
    system: HeldSystem,
    /// Without dead time the input is an external input of the network, so that a biproper
    /// plant's feedthrough acts at once; otherwise it enters through the dead-time history.
    direct: bool,
}

impl Model for SisoSpecPlant {
    type Config = PlantSpec;

    fn info(spec: &PlantSpec) -> ModelInfo {
        let g = spec.model.transfer_function("model").ok();
        let (num, den) = g.map(|g| (g.num, g.den)).unwrap_or_default();
        ModelInfo {
            name: spec.name.clone(),
            identifier: spec.identifier(),
            description: if spec.description.is_empty() {
                format!("Plant {num:?}/{den:?} e^(-{} s)", spec.model.delay)
            } else {
                spec.description.clone()
            },
            thesis_section: spec.thesis.clone(),
            documentation: format!(
                "<p>Plant G(s) = num/den &middot; e<sup>-{} s</sup>, num = {:?}, den = {:?}; \
                 y_process = G(u + d1), y = y_process + F d2 (F = 1 unless given), y_measured = y + n. Exact integration for \
                 inputs held over each step; <code>time_scale</code> k gives G(k s), \
                 <code>gain_scale</code> scales the gain.</p>",
                spec.model.delay, num, den
            ),
            default_experiment: (0.0, 100.0, 0.001),
        }
    }

    fn variables(spec: &PlantSpec) -> Vec<Variable> {
        let through: &[&str] = if spec.feedthrough() {
            &["u", "d1", "d2"]
        } else {
            &["d2"]
        };
        let mut measured: Vec<&str> = through.to_vec();
        measured.push("n");
        let process: &[&str] = if spec.feedthrough() {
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

    fn new(spec: &PlantSpec, values: &Values) -> Result<Self, String> {
        let g = spec.transfer_function(values.real(vr::TIME_SCALE), values.real(vr::GAIN_SCALE))?;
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
        let disturbance = match spec.disturbance_filter()? {
            Some(f) => net.chain(&f.cascade(), d2),
            None => d2,
        };
        let history = HeldHistory::new(g.delay, if direct { vec![] } else { vec![0.0] })
            .map_err(|e| e.to_string())?;
        Ok(Self {
            system: HeldSystem::new(
                net.build(&[y, disturbance]),
                if direct { 2 } else { 1 },
                history,
            ),
            direct,
        })
    }

    fn calculate_outputs(&self, t: f64, values: &mut Values) {
        let v = values.real(vr::U) + values.real(vr::D1);
        let d2 = values.real(vr::D2);
        let z = if self.direct {
            self.system.outputs(t, &[v, d2])
        } else {
            self.system.outputs(t, &[d2])
        };
        let y = z[0] + z[1];
        values.set_real(vr::Y_PROCESS, z[0]);
        values.set_real(vr::Y, y);
        values.set_real(vr::Y_MEASURED, y + values.real(vr::N));
    }

    fn do_step(&mut self, t: f64, h: f64, values: &Values) -> Result<(), String> {
        let v = values.real(vr::U) + values.real(vr::D1);
        let d2 = values.real(vr::D2);
        if self.direct {
            self.system.step(t, h, &[v, d2], &[]);
        } else {
            self.system.step(t, h, &[d2], &[v]);
        }
        Ok(())
    }
}
