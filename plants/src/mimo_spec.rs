//! MIMO plant FMUs from a declarative spec: a transfer-function matrix with a dead time per
//! element (the plants of thesis chapters 5-6: four-tank, Wood-Berry, Shell heavy oil,
//! grinding circuit). One generic binary reads `resources/spec.toml`.
//!
//! ```toml
//! name = "WoodBerry"
//! inputs = ["R", "S"]
//! outputs = ["XD", "XB"]
//! [[elements]]                 # missing elements are zero
//! output = "XD"
//! input = "R"
//! gain = 12.8                  # default 1
//! num = [1.0]                  # a polynomial, or a list of factors [[-1.8, 1.0], …]
//! den = [16.7, 1.0]            # idem: [[0.9, 1.0], [17.0, 1.0]]
//! delay = 1.0
//! ```
//!
//! Signals: per input j a process disturbance `d_<input>` added before the plant; per
//! output i an output (measurement) disturbance `d_<output>`, a noise `n_<output>`, and the
//! outputs `<output>` = process + d, `<output>_measured` = that + n, `<output>_process`.
//! Per element the parameters `time_scale_<output>_<input>` (G_ij(k s)),
//! `gain_scale_<output>_<input>` and `delay_<output>_<input>` give the one-at-a-time
//! robustness runs of the thesis.
//!
//! Instead of `[[elements]]`, `[state_space]` gives `a`, `b`, `c` (and optionally `d` and a
//! `delay` matrix, outputs × inputs); its transfer-function elements are derived from it.
//!
//! `structure = "v"` reads the elements as the g_ij of a V-structure (V canonical) plant,
//! y_i = g_ii·(u_i + Σ_{j≠i} g_ij·y_j) (§5.6; [`quell_control::vstructure`]); its couplings are
//! held over internal substeps of at most `max_substep` seconds (default 0.1).

use quell_control::tfm::{ElementSpec, MimoSimulation, Perturbation, StateSpaceSpec, TfMatrix};
use quell_control::vstructure::VSimulation;
use quell_fmu::{Model, ModelInfo, SpecFile, Values, Variable};
use serde::{Deserialize, Serialize};

/// A MIMO plant spec.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MimoPlantSpec {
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
    /// Input names.
    pub inputs: Vec<String>,
    /// Output names.
    pub outputs: Vec<String>,
    /// The non-zero elements (or give `state_space`).
    #[serde(default)]
    pub elements: Vec<ElementSpec>,
    /// The model as A, B, C, D (and dead times), instead of `elements`.
    #[serde(default)]
    pub state_space: Option<StateSpaceSpec>,
    /// How the elements couple: `p` (y = G u, the default) or `v` (V canonical form).
    #[serde(default)]
    pub structure: Structure,
    /// V structure: the longest internal substep in seconds (default 0.1).
    #[serde(default)]
    pub max_substep: Option<f64>,
}

/// How the elements of a MIMO plant spec couple.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Structure {
    /// P canonical form: y = G u.
    #[default]
    P,
    /// V canonical form: y_i = g_ii (u_i + Σ_{j≠i} g_ij y_j).
    V,
}

/// The default longest substep of a V-structure plant, in seconds.
pub const DEFAULT_MAX_SUBSTEP: f64 = 0.1;

/// A running plant of either structure.
#[derive(Debug, Clone, Serialize, Deserialize)]
enum Simulation {
    P(MimoSimulation),
    V(VSimulation),
}

impl Simulation {
    fn new(spec: &MimoPlantSpec, matrix: &TfMatrix) -> Result<Self, String> {
        match spec.structure {
            Structure::P => matrix.simulation().map(Self::P),
            Structure::V => {
                VSimulation::new(matrix, spec.max_substep.unwrap_or(DEFAULT_MAX_SUBSTEP))
                    .map(Self::V)
            }
        }
        .map_err(|e| e.to_string())
    }

    fn outputs(&self, t: f64, u: &[f64]) -> Vec<f64> {
        match self {
            Self::P(s) => s.outputs(t, u),
            Self::V(s) => s.outputs(t, u),
        }
    }

    fn step(&mut self, t: f64, h: f64, u: &[f64]) {
        match self {
            Self::P(s) => s.step(t, h, u),
            Self::V(s) => s.step(t, h, u),
        }
    }
}

impl MimoPlantSpec {
    /// The `modelIdentifier`.
    pub fn identifier(&self) -> String {
        self.identifier
            .clone()
            .unwrap_or_else(|| quell_fmu::describe::identifier_for(&self.name))
    }

    /// The elements, from `elements` or from `state_space` (exactly one must be given).
    pub fn resolved(&self) -> Result<Vec<ElementSpec>, String> {
        match (&self.state_space, self.elements.is_empty()) {
            (Some(ss), true) => ss.elements(&self.outputs, &self.inputs),
            (None, false) => Ok(self.elements.clone()),
            (Some(_), false) => Err("give either [[elements]] or [state_space], not both".into()),
            (None, true) => Err("the plant needs [[elements]] or a [state_space]".into()),
        }
    }

    fn position(&self, e: &ElementSpec) -> Result<(usize, usize), String> {
        e.position(&self.outputs, &self.inputs)
    }

    /// The matrix with per-element perturbations `perturb(i, j)`.
    pub fn matrix(
        &self,
        perturb: impl Fn(usize, usize) -> Option<Perturbation>,
    ) -> Result<TfMatrix, String> {
        TfMatrix::from_elements(&self.outputs, &self.inputs, &self.resolved()?, perturb)
    }
}

fn variable_names(spec: &MimoPlantSpec) -> Vec<String> {
    variables(spec).into_iter().map(|v| v.name).collect()
}

impl SpecFile for MimoPlantSpec {
    fn check(&self) -> Result<(), String> {
        if self.name.trim().is_empty() {
            return Err("name is empty".into());
        }
        if self.inputs.is_empty() || self.outputs.is_empty() {
            return Err("inputs and outputs must not be empty".into());
        }
        if self.structure == Structure::P && self.max_substep.is_some() {
            return Err(
                "max_substep applies to V-structure plants only (structure = \"v\")".into(),
            );
        }
        Simulation::new(self, &self.matrix(|_, _| None)?)?;
        if let Some(v) = quell_fmu::first_duplicate(variable_names(self)) {
            return Err(format!(
                "the name \"{v}\" is used twice; rename an input or output"
            ));
        }
        Ok(())
    }
}

/// Value-reference blocks (all Real).
mod vr {
    pub const INPUT: u32 = 0;
    pub const PROCESS_DISTURBANCE: u32 = 100;
    pub const OUTPUT: u32 = 200;
    pub const OUTPUT_DISTURBANCE: u32 = 300;
    pub const NOISE: u32 = 400;
    pub const MEASURED: u32 = 500;
    pub const PROCESS: u32 = 600;
    pub const TIME_SCALE: u32 = 1000;
    pub const GAIN_SCALE: u32 = 2000;
    pub const DELAY: u32 = 3000;
}

fn element_vr(base: u32, spec: &MimoPlantSpec, i: usize, j: usize) -> u32 {
    base + (i * spec.inputs.len() + j) as u32
}

fn refs(names: &[String]) -> Vec<&str> {
    names.iter().map(String::as_str).collect()
}

fn variables(spec: &MimoPlantSpec) -> Vec<Variable> {
    let mut v = Vec::new();
    for (j, u) in spec.inputs.iter().enumerate() {
        v.push(Variable::real_input(
            u.clone(),
            vr::INPUT + j as u32,
            0.0,
            format!("Plant input {u}"),
        ));
    }
    for (j, u) in spec.inputs.iter().enumerate() {
        v.push(Variable::real_input(
            format!("d_{u}"),
            vr::PROCESS_DISTURBANCE + j as u32,
            0.0,
            format!("Process disturbance added to {u}"),
        ));
    }
    for (i, y) in spec.outputs.iter().enumerate() {
        v.push(Variable::real_input(
            format!("d_{y}"),
            vr::OUTPUT_DISTURBANCE + i as u32,
            0.0,
            format!("Output (measurement) disturbance on {y}"),
        ));
        v.push(Variable::real_input(
            format!("n_{y}"),
            vr::NOISE + i as u32,
            0.0,
            format!("Measurement noise on {y} (sensor only)"),
        ));
    }
    let matrix = spec.matrix(|_, _| None).ok();
    for (i, y) in spec.outputs.iter().enumerate() {
        // Direct feedthrough: delay-free biproper elements.
        let direct: Vec<String> = spec
            .inputs
            .iter()
            .enumerate()
            .filter(|(j, _)| {
                matrix
                    .as_ref()
                    .and_then(|m| m.element(i, *j))
                    .is_some_and(|g| g.delay == 0.0 && g.relative_degree() == 0)
            })
            .flat_map(|(_, u)| [u.clone(), format!("d_{u}")])
            .collect();
        let mut out_deps: Vec<String> = direct.clone();
        out_deps.push(format!("d_{y}"));
        let mut measured_deps = out_deps.clone();
        measured_deps.push(format!("n_{y}"));
        v.push(
            Variable::real_output(
                y.clone(),
                vr::OUTPUT + i as u32,
                format!("Output {y} = process + d_{y}"),
            )
            .depends_on(&refs(&out_deps)),
        );
        v.push(
            Variable::real_output(
                format!("{y}_measured"),
                vr::MEASURED + i as u32,
                format!("Sensor reading of {y} (+ n_{y})"),
            )
            .depends_on(&refs(&measured_deps)),
        );
        v.push(
            Variable::real_output(
                format!("{y}_process"),
                vr::PROCESS + i as u32,
                format!("Process part of {y}"),
            )
            .depends_on(&refs(&direct)),
        );
    }
    for e in &spec.resolved().unwrap_or_default() {
        let Ok((i, j)) = spec.position(e) else {
            continue;
        };
        let tag = format!("{}_{}", e.output, e.input);
        v.push(
            Variable::real_parameter(
                format!("time_scale_{tag}"),
                element_vr(vr::TIME_SCALE, spec, i, j),
                1.0,
                format!("Time-constant scale of G({}, {})", e.output, e.input),
            )
            .min(1e-6),
        );
        v.push(Variable::real_parameter(
            format!("gain_scale_{tag}"),
            element_vr(vr::GAIN_SCALE, spec, i, j),
            1.0,
            format!("Gain scale of G({}, {})", e.output, e.input),
        ));
        v.push(
            Variable::real_parameter(
                format!("delay_{tag}"),
                element_vr(vr::DELAY, spec, i, j),
                e.delay,
                format!("Dead time of G({}, {})", e.output, e.input),
            )
            .unit("s")
            .min(0.0),
        );
    }
    v
}

/// The spec-driven MIMO plant.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MimoSpecPlant {
    simulation: Simulation,
    inputs: usize,
    outputs: usize,
}

impl MimoSpecPlant {
    fn plant_inputs(&self, values: &Values) -> Vec<f64> {
        (0..self.inputs as u32)
            .map(|j| values.real(vr::INPUT + j) + values.real(vr::PROCESS_DISTURBANCE + j))
            .collect()
    }
}

impl Model for MimoSpecPlant {
    type Config = MimoPlantSpec;

    fn info(spec: &MimoPlantSpec) -> ModelInfo {
        ModelInfo {
            name: spec.name.clone(),
            identifier: spec.identifier(),
            description: if spec.description.is_empty() {
                format!("{}x{} transfer-function matrix plant", spec.outputs.len(), spec.inputs.len())
            } else {
                spec.description.clone()
            },
            thesis_section: spec.thesis.clone(),
            documentation: format!(
                "<p>{}&times;{} transfer-function matrix with a dead time per element (inputs {:?}, outputs {:?}). \
                 Exact integration for inputs held over each step; every dead time exact for any step size. \
                 Per element, <code>time_scale_*</code>, <code>gain_scale_*</code> and <code>delay_*</code> \
                 perturb one element at a time.{}</p>",
                spec.outputs.len(),
                spec.inputs.len(),
                spec.inputs,
                spec.outputs,
                if spec.structure == Structure::V {
                    " V structure: y_i = g_ii (u_i + &Sigma; g_ij y_j), couplings held over internal substeps."
                } else {
                    ""
                }
            ),
            default_experiment: (0.0, 1000.0, 0.1),
        }
    }

    fn variables(spec: &MimoPlantSpec) -> Vec<Variable> {
        variables(spec)
    }

    fn new(spec: &MimoPlantSpec, values: &Values) -> Result<Self, String> {
        let elements = spec.resolved()?;
        let matrix = spec.matrix(|i, j| {
            let has = elements
                .iter()
                .any(|e| spec.position(e).ok() == Some((i, j)));
            has.then(|| {
                (
                    values.real(element_vr(vr::TIME_SCALE, spec, i, j)),
                    values.real(element_vr(vr::GAIN_SCALE, spec, i, j)),
                    values.real(element_vr(vr::DELAY, spec, i, j)),
                )
            })
        })?;
        Ok(Self {
            simulation: Simulation::new(spec, &matrix)?,
            inputs: spec.inputs.len(),
            outputs: spec.outputs.len(),
        })
    }

    fn calculate_outputs(&self, t: f64, values: &mut Values) {
        let process = self.simulation.outputs(t, &self.plant_inputs(values));
        for (i, p) in process.iter().enumerate().take(self.outputs) {
            let i = i as u32;
            let y = p + values.real(vr::OUTPUT_DISTURBANCE + i);
            values.set_real(vr::PROCESS + i, *p);
            values.set_real(vr::OUTPUT + i, y);
            values.set_real(vr::MEASURED + i, y + values.real(vr::NOISE + i));
        }
    }

    fn do_step(&mut self, t: f64, h: f64, values: &Values) -> Result<(), String> {
        let u = self.plant_inputs(values);
        self.simulation.step(t, h, &u);
        Ok(())
    }
}
