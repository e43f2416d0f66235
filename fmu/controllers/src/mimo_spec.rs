//! MIMO IMC controller FMUs from a declarative spec (thesis chapters 5-6): the model matrix
//! G_m and either a decoupling design Quell computes (`decoupling-direct`, §5.5.1, 2×2 as the
//! thesis designs it and n×n where the inverse is realizable; `decoupling-inverted`, §5.5.2;
//! `decoupling-v`, §5.6; `mimo-aadc`, §6.2-6.4: the direct design with a MIMO DOB) or a given
//! controller matrix (`imc-matrix`, e.g. a predecessor's printed controller).
//!
//! ```toml
//! kind = "decoupling-direct"          # or "decoupling-inverted", "decoupling-v", "imc-matrix", "mimo-aadc"
//! name = "FourTankDirect"
//! inputs = ["u1", "u2"]               # plant inputs (the controller's outputs)
//! outputs = ["y1", "y2"]              # plant outputs (the controller's measurements)
//! lambda = [53.0, 39.0]               # decoupling-*: filter time constant per loop
//! dob_lambda = [25.0, 25.0]           # optional MIMO DOB (required for mimo-aadc)
//! dob_structure = "improved"          # "full" (default, §6.2-6.3) or "improved" (§6.4.1)
//! [[model]]                           # G_m elements, as in plant specs
//! output = "y1"
//! input = "u1"
//! gain = 0.6
//! num = [1.0]
//! den = [256.0, 1.0]
//! delay = 60.0
//! # or, instead of [[model]]: [model_state_space] with a, b, c, optional d and delay matrices
//! [[controller]]                      # imc-matrix: C elements, u ← e of an output
//! output = "u1"                       # the plant input the element drives
//! input = "y1"                        # the output whose IMC error it takes
//! …
//! ```
//!
//! The FMU's inputs are `r_<output>` and `<output>`; its outputs `<input>` (u) and
//! `e_<output>` (the IMC errors r − y + G_m u). The filter time constants of the
//! decoupling kinds are the parameters `lambda_<output>`; with a DOB, `dob_lambda_<output>`
//! and `dob_enabled` (false: the same FMU runs as IMC alone) are parameters too, and the
//! estimates are outputs `d_hat_<input>`.

use quell_control::decoupling::{direct_2x2, inverted_2x2};
use quell_control::direct_nxn::direct_nxn;
use quell_control::mimo_imc::{MimoImc, Observer};
use quell_control::tf::TransferFunction;
use quell_control::tfm::{ElementSpec, StateSpaceSpec, TfMatrix};
use quell_control::vstructure::v_design_2x2;
use quell_fmu::{Model, ModelInfo, SpecFile, Values, Variable};
use serde::{Deserialize, Serialize};

/// The MIMO controller kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MimoKind {
    /// The direct decoupling design of §5.5.1: for 2×2 models the thesis's design with Δ at
    /// s = 0 ([`direct_2x2`]); for larger models the exact inverse where it is realizable
    /// ([`direct_nxn`]).
    DecouplingDirect,
    /// The inverted decoupling of §5.5.2 (2×2 FOPDT models).
    DecouplingInverted,
    /// A controller matrix given in the spec.
    ImcMatrix,
    /// The V-structure decoupling IMC of §5.6 (2×2): the model elements are the g_ij of a
    /// V canonical model, and the IMC's internal model runs in V form.
    DecouplingV,
    /// The MIMO AADC of §6.2 (Fig. 6.2.2): the direct decoupling design with a MIMO DOB;
    /// `dob_lambda` is required.
    MimoAadc,
}

/// Which MIMO disturbance observer a spec with `dob_lambda` builds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DobStructure {
    /// D̂ = C_Q (y − G_m u), C_Q the direct-method inverse with the DOB filters (§6.2, §6.3).
    #[default]
    Full,
    /// The improved MIMO DOB of §6.4.1 (Zhou 2012): diagonal Q with the all-pass and dead time
    /// of each diagonal element, K = Q diag(G_ii)⁻¹.
    Improved,
}

/// A MIMO controller spec (see the module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MimoControllerSpec {
    /// Kind.
    pub kind: MimoKind,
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
    /// Plant input names.
    pub inputs: Vec<String>,
    /// Plant output names.
    pub outputs: Vec<String>,
    /// Filter time constants per loop (decoupling-direct).
    #[serde(default)]
    pub lambda: Vec<f64>,
    /// Model elements (or give `model_state_space`).
    #[serde(default)]
    pub model: Vec<ElementSpec>,
    /// The model as A, B, C, D (and dead times), instead of `[[model]]` elements.
    #[serde(default)]
    pub model_state_space: Option<StateSpaceSpec>,
    /// Controller elements (imc-matrix).
    #[serde(default)]
    pub controller: Vec<ElementSpec>,
    /// Filter time constants of the MIMO DOB (§6.2), one per loop; empty: no DOB. The
    /// observer's inverse is the direct-method inverse of the model with these filters.
    #[serde(default)]
    pub dob_lambda: Vec<f64>,
    /// The observer structure (`full`, the default, or `improved`).
    #[serde(default)]
    pub dob_structure: DobStructure,
    /// decoupling-v: the longest internal substep of the V-form model, in seconds (default
    /// 0.1).
    #[serde(default)]
    pub max_substep: Option<f64>,
    /// Optional command modifier applied to every setpoint (§5.5.2 (B)): num and den,
    /// highest power first, no dead time.
    #[serde(default)]
    pub prefilter: Option<Prefilter>,
}

/// A command modifier num(s)/den(s).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Prefilter {
    /// Numerator.
    pub num: Vec<f64>,
    /// Denominator.
    pub den: Vec<f64>,
}

impl Prefilter {
    fn transfer_function(&self) -> Result<TransferFunction, String> {
        TransferFunction::new("prefilter", &self.num, &self.den, 0.0).map_err(|e| e.to_string())
    }
}

impl MimoControllerSpec {
    /// The `modelIdentifier`.
    pub fn identifier(&self) -> String {
        self.identifier
            .clone()
            .unwrap_or_else(|| quell_fmu::describe::identifier_for(&self.name))
    }

    /// The model matrix.
    pub fn model_matrix(&self) -> Result<TfMatrix, String> {
        let elements = match (&self.model_state_space, self.model.is_empty()) {
            (Some(ss), true) => ss.elements(&self.outputs, &self.inputs)?,
            (None, false) => self.model.clone(),
            (Some(_), false) => {
                return Err("give either [[model]] or [model_state_space], not both".into())
            }
            (None, true) => {
                return Err("the controller needs [[model]] or [model_state_space]".into())
            }
        };
        TfMatrix::from_elements(&self.outputs, &self.inputs, &elements, |_, _| None)
    }

    /// The controller matrix C and, for inverted decoupling, the feedback K (u = C e + K u)
    /// for filter time constants `lambda`.
    pub fn controller_matrix(
        &self,
        lambda: &[f64],
    ) -> Result<(TfMatrix, Option<TfMatrix>), String> {
        let two = || -> Result<[f64; 2], String> {
            lambda.try_into().map_err(|_| {
                format!(
                    "{:?} needs two lambda values, got {}",
                    self.kind,
                    lambda.len()
                )
            })
        };
        match self.kind {
            MimoKind::DecouplingDirect | MimoKind::MimoAadc if self.outputs.len() > 2 => {
                if lambda.len() != self.outputs.len() {
                    return Err(format!(
                        "{:?} needs {} lambda values, got {}",
                        self.kind,
                        self.outputs.len(),
                        lambda.len()
                    ));
                }
                Ok((
                    direct_nxn(&self.model_matrix()?, lambda).map_err(|e| e.to_string())?,
                    None,
                ))
            }
            MimoKind::DecouplingDirect | MimoKind::MimoAadc => Ok((
                direct_2x2(&self.model_matrix()?, two()?).map_err(|e| e.to_string())?,
                None,
            )),
            MimoKind::DecouplingV => Ok((
                v_design_2x2(&self.model_matrix()?, two()?).map_err(|e| e.to_string())?,
                None,
            )),
            MimoKind::DecouplingInverted => {
                let d = inverted_2x2(&self.model_matrix()?, two()?).map_err(|e| e.to_string())?;
                let (c, k) = d.matrices().map_err(|e| e.to_string())?;
                Ok((c, Some(k)))
            }
            MimoKind::ImcMatrix => Ok((
                TfMatrix::from_elements(&self.inputs, &self.outputs, &self.controller, |_, _| {
                    None
                })?,
                None,
            )),
        }
    }

    /// The observer for filter time constants `lambda`, if the spec has a DOB.
    pub fn observer(&self, lambda: &[f64]) -> Result<Option<Observer>, String> {
        if self.dob_lambda.is_empty() {
            return Ok(None);
        }
        let model = self.model_matrix()?;
        match self.dob_structure {
            DobStructure::Full if self.outputs.len() > 2 => {
                let inverse = direct_nxn(&model, lambda).map_err(|e| format!("DOB: {e}"))?;
                Ok(Some(Observer::full(&inverse, &model)))
            }
            DobStructure::Full => {
                let l: [f64; 2] = lambda
                    .try_into()
                    .map_err(|_| format!("dob_lambda needs two values, got {}", lambda.len()))?;
                let inverse = direct_2x2(&model, l).map_err(|e| format!("DOB: {e}"))?;
                Ok(Some(Observer::full(&inverse, &model)))
            }
            DobStructure::Improved => Observer::improved(&model, lambda)
                .map(Some)
                .map_err(|e| format!("DOB: {e}")),
        }
    }
}

impl MimoControllerSpec {
    /// The running controller for designed matrices.
    fn build(
        &self,
        c: &TfMatrix,
        k: Option<&TfMatrix>,
        observer: Option<&Observer>,
        prefilter: Option<&TransferFunction>,
    ) -> Result<MimoImc, String> {
        let model = self.model_matrix()?;
        match self.kind {
            MimoKind::DecouplingV => {
                MimoImc::v_structure(c, &model, self.max_substep.unwrap_or(DEFAULT_MAX_SUBSTEP))
            }
            _ => MimoImc::build_with_prefilter(c, k, &model, observer, prefilter),
        }
        .map_err(|e| e.to_string())
    }
}

/// The default longest internal substep of a V-structure controller's model, in seconds.
pub const DEFAULT_MAX_SUBSTEP: f64 = 0.1;

impl SpecFile for MimoControllerSpec {
    fn check(&self) -> Result<(), String> {
        if self.name.trim().is_empty() {
            return Err("name is empty".into());
        }
        if self.inputs.len() != self.outputs.len() || self.inputs.is_empty() {
            return Err(
                "inputs and outputs must be non-empty and of equal number (square systems)".into(),
            );
        }
        if self.kind == MimoKind::ImcMatrix && self.controller.is_empty() {
            return Err("imc-matrix needs [[controller]] elements".into());
        }
        if self.kind == MimoKind::DecouplingV
            && (!self.dob_lambda.is_empty() || self.prefilter.is_some())
        {
            return Err("decoupling-v takes no dob_lambda or prefilter (the thesis defines neither for the V structure)".into());
        }
        if self.kind != MimoKind::DecouplingV && self.max_substep.is_some() {
            return Err("max_substep applies to decoupling-v only".into());
        }
        if self.kind == MimoKind::MimoAadc && self.dob_lambda.is_empty() {
            return Err(
                "mimo-aadc needs dob_lambda (one DOB filter time constant per loop)".into(),
            );
        }
        if !self.dob_lambda.is_empty() && self.dob_lambda.len() != self.outputs.len() {
            return Err(format!(
                "dob_lambda has {} values for {} loops",
                self.dob_lambda.len(),
                self.outputs.len()
            ));
        }
        if let Some(name) = quell_fmu::first_duplicate(variables(self).into_iter().map(|v| v.name))
        {
            return Err(format!("the name \"{name}\" is used twice"));
        }
        let (c, k) = self.controller_matrix(&self.lambda)?;
        let q = self.observer(&self.dob_lambda)?;
        let p = self
            .prefilter
            .as_ref()
            .map(Prefilter::transfer_function)
            .transpose()?;
        self.build(&c, k.as_ref(), q.as_ref(), p.as_ref())?;
        Ok(())
    }
}

mod vr {
    pub const SETPOINT: u32 = 0;
    pub const MEASUREMENT: u32 = 100;
    pub const OUTPUT: u32 = 200;
    pub const ERROR: u32 = 300;
    pub const LAMBDA: u32 = 400;
    pub const ESTIMATE: u32 = 500;
    pub const DOB_LAMBDA: u32 = 600;
    pub const DOB_ENABLED: u32 = 0;
}

fn variables(spec: &MimoControllerSpec) -> Vec<Variable> {
    let mut v = Vec::new();
    let mut all_inputs: Vec<String> = Vec::new();
    for (i, y) in spec.outputs.iter().enumerate() {
        v.push(Variable::real_input(
            format!("r_{y}"),
            vr::SETPOINT + i as u32,
            0.0,
            format!("Setpoint of {y}"),
        ));
        all_inputs.push(format!("r_{y}"));
    }
    for (i, y) in spec.outputs.iter().enumerate() {
        v.push(Variable::real_input(
            y.clone(),
            vr::MEASUREMENT + i as u32,
            0.0,
            format!("Measured {y}"),
        ));
        all_inputs.push(y.clone());
    }
    let deps: Vec<&str> = all_inputs.iter().map(String::as_str).collect();
    for (j, u) in spec.inputs.iter().enumerate() {
        v.push(
            Variable::real_output(u.clone(), vr::OUTPUT + j as u32, format!("Plant input {u}"))
                .depends_on(&deps),
        );
    }
    for (i, y) in spec.outputs.iter().enumerate() {
        v.push(
            Variable::real_output(
                format!("e_{y}"),
                vr::ERROR + i as u32,
                format!("IMC error r_{y} - {y} + (G_m u)_{y}"),
            )
            .depends_on(&deps),
        );
    }
    if !spec.dob_lambda.is_empty() {
        for (j, u) in spec.inputs.iter().enumerate() {
            v.push(
                Variable::real_output(
                    format!("d_hat_{u}"),
                    vr::ESTIMATE + j as u32,
                    format!("Disturbance estimate at {u}"),
                )
                .depends_on(&deps),
            );
        }
        for (i, (y, l)) in spec.outputs.iter().zip(&spec.dob_lambda).enumerate() {
            v.push(
                Variable::real_parameter(
                    format!("dob_lambda_{y}"),
                    vr::DOB_LAMBDA + i as u32,
                    *l,
                    format!("DOB filter time constant of loop {y}"),
                )
                .unit("s")
                .min(1e-9)
                .tunable(),
            );
        }
        v.push(Variable::boolean_parameter(
            "dob_enabled",
            vr::DOB_ENABLED,
            true,
            "Use the MIMO DOB (false = IMC alone)",
        ));
    }
    if spec.kind != MimoKind::ImcMatrix {
        for (i, (y, l)) in spec.outputs.iter().zip(&spec.lambda).enumerate() {
            v.push(
                Variable::real_parameter(
                    format!("lambda_{y}"),
                    vr::LAMBDA + i as u32,
                    *l,
                    format!("Filter time constant of loop {y}"),
                )
                .unit("s")
                .min(1e-9)
                .tunable(),
            );
        }
    }
    v
}

/// The spec-driven MIMO IMC controller.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MimoSpecController {
    imc: MimoImc,
    n: usize,
    /// Whether the FMU declares the estimate outputs.
    dob: bool,
    /// The spec, for retuning.
    spec: MimoControllerSpec,
}

impl MimoSpecController {
    fn signals(&self, values: &Values) -> (Vec<f64>, Vec<f64>) {
        let r = (0..self.n as u32)
            .map(|i| values.real(vr::SETPOINT + i))
            .collect();
        let y = (0..self.n as u32)
            .map(|i| values.real(vr::MEASUREMENT + i))
            .collect();
        (r, y)
    }
}

impl Model for MimoSpecController {
    type Config = MimoControllerSpec;

    fn info(spec: &MimoControllerSpec) -> ModelInfo {
        ModelInfo {
            name: spec.name.clone(),
            identifier: spec.identifier(),
            description: if spec.description.is_empty() {
                format!("{}x{} IMC ({:?})", spec.outputs.len(), spec.inputs.len(), spec.kind)
            } else {
                spec.description.clone()
            },
            thesis_section: spec.thesis.clone(),
            documentation: format!(
                "<p>MIMO IMC in unity-feedback form, u = C (r &minus; y + G<sub>m</sub> u), kind {:?}. \
                 Inputs r_&lt;output&gt; and &lt;output&gt; for outputs {:?}; outputs the plant inputs {:?} \
                 and the IMC errors e_&lt;output&gt;. Model dead times act exactly on the held u; \
                 controller dead times hold the error at each communication point.</p>",
                spec.kind, spec.outputs, spec.inputs
            ),
            default_experiment: (0.0, 1000.0, 0.1),
        }
    }

    fn variables(spec: &MimoControllerSpec) -> Vec<Variable> {
        variables(spec)
    }

    fn tune(&mut self, values: &Values) -> Result<(), String> {
        let tuned = Self::new(&self.spec, values)?;
        self.imc.retune(&tuned.imc).map_err(|e| e.to_string())
    }

    fn new(spec: &MimoControllerSpec, values: &Values) -> Result<Self, String> {
        let lambda: Vec<f64> = match spec.kind {
            MimoKind::ImcMatrix => Vec::new(),
            _ => (0..spec.lambda.len() as u32)
                .map(|i| values.real(vr::LAMBDA + i))
                .collect(),
        };
        let (c, k) = spec.controller_matrix(&lambda)?;
        let q = if !spec.dob_lambda.is_empty() && values.boolean(vr::DOB_ENABLED) {
            let l: Vec<f64> = (0..spec.dob_lambda.len() as u32)
                .map(|i| values.real(vr::DOB_LAMBDA + i))
                .collect();
            spec.observer(&l)?
        } else {
            None
        };
        let p = spec
            .prefilter
            .as_ref()
            .map(Prefilter::transfer_function)
            .transpose()?;
        let imc = spec.build(&c, k.as_ref(), q.as_ref(), p.as_ref())?;
        Ok(Self {
            imc,
            n: spec.outputs.len(),
            dob: !spec.dob_lambda.is_empty(),
            spec: spec.clone(),
        })
    }

    fn calculate_outputs(&self, t: f64, values: &mut Values) {
        let (r, y) = self.signals(values);
        let out = self.imc.outputs(t, &r, &y);
        for (j, u) in out.u.iter().enumerate() {
            values.set_real(vr::OUTPUT + j as u32, *u);
        }
        for (i, e) in out.e.iter().enumerate() {
            values.set_real(vr::ERROR + i as u32, *e);
        }
        if self.dob {
            for (j, d) in out.d_hat.iter().enumerate() {
                values.set_real(vr::ESTIMATE + j as u32, *d);
            }
        }
    }

    fn do_step(&mut self, t: f64, h: f64, values: &Values) -> Result<(), String> {
        let (r, y) = self.signals(values);
        self.imc.step(t, h, &r, &y);
        Ok(())
    }
}
