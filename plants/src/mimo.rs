//! MIMO plant FMUs from a MIMO plant spec ([`quell_spec::mimo::MimoPlant`]): a
//! transfer-function matrix with a dead time per element (the plants of thesis chapters 5-6:
//! four-tank, Wood-Berry, Shell heavy oil, grinding circuit). One generic binary reads
//! `resources/spec.toml`.
//!
//! Signals: per input j a process disturbance `d_<input>` added before the plant; per
//! output i an output (measurement) disturbance `d_<output>`, a noise `n_<output>`, and the
//! outputs `<output>` = process + d, `<output>_measured` = that + n, `<output>_process`.
//! Per element the parameters `time_scale_<output>_<input>` (G_ij(k s)),
//! `gain_scale_<output>_<input>` and `delay_<output>_<input>` give the one-at-a-time
//! robustness runs of the thesis. With `structure = "v"` the elements are the g_ij of a
//! V-structure plant, y_i = g_ii·(u_i + Σ_{j≠i} g_ij·y_j) (§5.6).

use quell_control::persist::{Persist, PersistError, Reader};
use quell_control::tfm::{MimoSimulation, TfMatrix};
use quell_control::vstructure::VSimulation;
use quell_fmu::{Model, ModelInfo, Setup, Step, Values, Variable};
use quell_spec::mimo::{MimoPlant, Structure, DEFAULT_MAX_SUBSTEP};
use quell_spec::Spec;

/// The spec of a MIMO plant FMU.
pub type MimoPlantSpec = Spec<MimoPlant>;

/// A running plant of either structure.
#[derive(Debug, Clone)]
enum Simulation {
    P(MimoSimulation),
    V(VSimulation),
}

impl Simulation {
    fn new(spec: &MimoPlantSpec, matrix: &TfMatrix) -> Result<Self, String> {
        match spec.body.structure {
            Structure::P => matrix.simulation().map(Self::P),
            Structure::V => {
                VSimulation::new(matrix, spec.body.max_substep.unwrap_or(DEFAULT_MAX_SUBSTEP))
                    .map(Self::V)
            }
        }
        .map_err(|e| e.to_string())
    }

    fn outputs(&mut self, t: f64, u: &[f64]) -> &[f64] {
        match self {
            Self::P(s) => s.outputs(t, u),
            Self::V(s) => s.outputs(t, u),
        }
    }

    fn rates(&mut self, t: f64, u: &[f64], du: &[f64]) -> &[f64] {
        match self {
            Self::P(s) => s.rates(t, u, du),
            Self::V(s) => s.rates(t, u, du),
        }
    }

    fn advance(&mut self, t: f64, h: f64, u: &[f64], du: &[f64]) {
        match self {
            Self::P(s) => s.advance(t, h, u, du),
            Self::V(s) => s.advance(t, h, u, du),
        }
    }

    fn is_finite(&self) -> bool {
        match self {
            Self::P(s) => s.is_finite(),
            Self::V(s) => s.is_finite(),
        }
    }
}

impl Persist for Simulation {
    fn save(&self, out: &mut Vec<f64>) {
        match self {
            Self::P(s) => s.save(out),
            Self::V(s) => s.save(out),
        }
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        match self {
            Self::P(s) => s.load(input),
            Self::V(s) => s.load(input),
        }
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
    base + (i * spec.body.model.inputs.len() + j) as u32
}

fn refs(names: &[String]) -> Vec<&str> {
    names.iter().map(String::as_str).collect()
}

fn variables(spec: &MimoPlantSpec) -> Vec<Variable> {
    let mut v = Vec::new();
    for (j, u) in spec.body.model.inputs.iter().enumerate() {
        v.push(Variable::real_input(
            u.clone(),
            vr::INPUT + j as u32,
            0.0,
            format!("Plant input {u}"),
        ));
    }
    for (j, u) in spec.body.model.inputs.iter().enumerate() {
        v.push(Variable::real_input(
            format!("d_{u}"),
            vr::PROCESS_DISTURBANCE + j as u32,
            0.0,
            format!("Process disturbance added to {u}"),
        ));
    }
    for (i, y) in spec.body.model.outputs.iter().enumerate() {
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
    let matrix = spec.body.model.matrix(|_, _| None).ok();
    for (i, y) in spec.body.model.outputs.iter().enumerate() {
        // Direct feedthrough: delay-free biproper elements.
        let direct: Vec<String> = spec
            .body
            .model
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
    for e in &spec.body.model.elements {
        let Some((i, j)) = spec.body.model.position(e) else {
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
#[derive(Debug, Clone)]
pub struct MimoSpecPlant {
    simulation: Simulation,
    inputs: usize,
    outputs: usize,
    /// Plant inputs u + d and their slopes (work buffers).
    u: Vec<f64>,
    du: Vec<f64>,
}

impl MimoSpecPlant {
    fn read(&mut self, values: &Values) -> bool {
        for j in 0..self.inputs {
            let j32 = j as u32;
            self.u[j] = values.real(vr::INPUT + j32) + values.real(vr::PROCESS_DISTURBANCE + j32);
            self.du[j] =
                values.slope(vr::INPUT + j32) + values.slope(vr::PROCESS_DISTURBANCE + j32);
        }
        values.interpolating()
    }
}

impl MimoSpecPlant {
    /// The plant in continuous time with its ports labelled by value reference: inputs
    /// [u; d_u; d_y; n], outputs [y_process; y; y_measured].
    pub fn continuous(&self) -> Result<quell_control::continuous::Labeled, String> {
        use nalgebra::DMatrix;
        let (m, p) = (self.inputs, self.outputs);
        let block = match &self.simulation {
            Simulation::P(s) => s.continuous(),
            Simulation::V(s) => s.continuous(),
        }
        .map_err(|e| e.to_string())?;
        let width = 2 * m + 2 * p;
        let mut p_in = DMatrix::zeros(m, width);
        for j in 0..m {
            p_in[(j, j)] = 1.0;
            p_in[(j, m + j)] = 1.0;
        }
        // Columns: [z (p); u, d_u, d_y, n].
        let mut p_out = DMatrix::zeros(3 * p, p + width);
        for i in 0..p {
            p_out[(i, i)] = 1.0;
            p_out[(p + i, i)] = 1.0;
            p_out[(p + i, p + 2 * m + i)] = 1.0;
            p_out[(2 * p + i, i)] = 1.0;
            p_out[(2 * p + i, p + 2 * m + i)] = 1.0;
            p_out[(2 * p + i, p + 2 * m + p + i)] = 1.0;
        }
        let inputs = (0..m as u32)
            .map(|j| vr::INPUT + j)
            .chain((0..m as u32).map(|j| vr::PROCESS_DISTURBANCE + j))
            .chain((0..p as u32).map(|i| vr::OUTPUT_DISTURBANCE + i))
            .chain((0..p as u32).map(|i| vr::NOISE + i))
            .collect();
        let outputs = (0..p as u32)
            .map(|i| vr::PROCESS + i)
            .chain((0..p as u32).map(|i| vr::OUTPUT + i))
            .chain((0..p as u32).map(|i| vr::MEASURED + i))
            .collect();
        Ok(quell_control::continuous::Labeled {
            block: block.remapped(p_in, p_out).map_err(|e| e.to_string())?,
            inputs,
            outputs,
        })
    }
}

impl Model for MimoSpecPlant {
    type Config = MimoPlantSpec;

    fn info(spec: &MimoPlantSpec) -> ModelInfo {
        let m = &spec.body.model;
        ModelInfo {
            name: spec.header.name.clone(),
            identifier: spec.header.identifier(),
            description: if spec.header.description.is_empty() {
                format!("{}x{} transfer-function matrix plant", m.outputs.len(), m.inputs.len())
            } else {
                spec.header.description.clone()
            },
            thesis_section: spec.header.thesis.clone(),
            documentation: format!(
                "<p>{}&times;{} transfer-function matrix with a dead time per element (inputs {:?}, outputs {:?}). \
                 Exact integration for inputs held (or ramped) over each step; every dead time exact for any step size. \
                 Per element, <code>time_scale_*</code>, <code>gain_scale_*</code> and <code>delay_*</code> \
                 perturb one element at a time.{}</p>",
                m.outputs.len(),
                m.inputs.len(),
                m.inputs,
                m.outputs,
                if spec.body.structure == Structure::V {
                    " V structure: y_i = g_ii (u_i + &Sigma; g_ij y_j), couplings recorded over internal substeps."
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

    fn new(spec: &MimoPlantSpec, values: &Values, _: &Setup) -> Result<Self, String> {
        let model = &spec.body.model;
        let matrix = model
            .matrix(|i, j| {
                let has = model
                    .elements
                    .iter()
                    .any(|e| model.position(e) == Some((i, j)));
                has.then(|| {
                    (
                        values.real(element_vr(vr::TIME_SCALE, spec, i, j)),
                        values.real(element_vr(vr::GAIN_SCALE, spec, i, j)),
                        values.real(element_vr(vr::DELAY, spec, i, j)),
                    )
                })
            })
            .map_err(|e| e.to_string())?;
        let inputs = model.inputs.len();
        Ok(Self {
            simulation: Simulation::new(spec, &matrix)?,
            inputs,
            outputs: model.outputs.len(),
            u: vec![0.0; inputs],
            du: vec![0.0; inputs],
        })
    }

    fn calculate_outputs(&mut self, t: f64, values: &mut Values) {
        self.read(values);
        let process = self.simulation.outputs(t, &self.u);
        for (i, p) in process.iter().enumerate().take(self.outputs) {
            let i = i as u32;
            let y = p + values.real(vr::OUTPUT_DISTURBANCE + i);
            values.set_real(vr::PROCESS + i, *p);
            values.set_real(vr::OUTPUT + i, y);
            values.set_real(vr::MEASURED + i, y + values.real(vr::NOISE + i));
        }
    }

    fn calculate_output_rates(&mut self, t: f64, values: &mut Values) {
        self.read(values);
        let rates = self.simulation.rates(t, &self.u, &self.du);
        for (i, p) in rates.iter().enumerate().take(self.outputs) {
            let i = i as u32;
            let y = p + values.slope(vr::OUTPUT_DISTURBANCE + i);
            values.set_rate(vr::PROCESS + i, *p);
            values.set_rate(vr::OUTPUT + i, y);
            values.set_rate(vr::MEASURED + i, y + values.slope(vr::NOISE + i));
        }
    }

    fn do_step(&mut self, t: f64, h: f64, values: &Values) -> Result<Step, String> {
        let ramp = self.read(values);
        let du: &[f64] = if ramp { &self.du } else { &[] };
        self.simulation.advance(t, h, &self.u, du);
        if self.simulation.is_finite() {
            Ok(Step::Complete)
        } else {
            Err(format!(
                "the plant state became non-finite (u = {:?})",
                self.u
            ))
        }
    }

    quell_fmu::persist_via!(simulation);
}
