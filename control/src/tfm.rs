//! Transfer-function matrices with a dead time per element, and their exact held
//! simulation (the MIMO plants of thesis chapters 5-6).

use crate::error::DesignError;
use crate::held::HeldSystem;
use crate::history::HeldHistory;
use crate::network::{NetworkBuilder, Signal};
use crate::statespace::StateSpace;
use crate::tf::{poly_mul, TransferFunction};
use nalgebra::DMatrix;
use num_complex::Complex64;
use serde::{Deserialize, Serialize};

/// An outputs × inputs matrix of transfer functions; `None` is a zero element.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TfMatrix {
    elements: Vec<Vec<Option<TransferFunction>>>,
    inputs: usize,
}

impl TfMatrix {
    /// A matrix from rows of elements; every row must have the same length.
    pub fn new(elements: Vec<Vec<Option<TransferFunction>>>) -> Result<Self, DesignError> {
        let inputs = elements.first().map_or(0, Vec::len);
        if elements.is_empty() || inputs == 0 || elements.iter().any(|r| r.len() != inputs) {
            return Err(DesignError::Degenerate {
                element: "transfer-function matrix".into(),
                why: "rows must be non-empty and of equal length",
            });
        }
        Ok(Self { elements, inputs })
    }

    /// Number of outputs (rows).
    pub fn outputs(&self) -> usize {
        self.elements.len()
    }

    /// Number of inputs (columns).
    pub fn inputs(&self) -> usize {
        self.inputs
    }

    /// Element (i, j), 0-based.
    pub fn element(&self, i: usize, j: usize) -> Option<&TransferFunction> {
        self.elements[i][j].as_ref()
    }

    /// Frequency response at s.
    pub fn eval(&self, s: Complex64) -> DMatrix<Complex64> {
        DMatrix::from_fn(self.outputs(), self.inputs, |i, j| {
            self.element(i, j)
                .map_or(Complex64::new(0.0, 0.0), |g| g.eval(s))
        })
    }

    /// The distinct non-zero dead times, ascending.
    fn delays(&self) -> Vec<f64> {
        let mut d: Vec<f64> = self
            .elements
            .iter()
            .flatten()
            .flatten()
            .map(|g| g.delay)
            .filter(|d| *d > 0.0)
            .collect();
        d.sort_by(f64::total_cmp);
        d.dedup();
        d
    }

    /// The matrix as an exact held simulation at rest.
    pub fn simulation(&self) -> Result<MimoSimulation, DesignError> {
        let m = self.inputs;
        let delays = self.delays();
        let mut net = NetworkBuilder::new(m * (1 + delays.len()));
        let mut outputs = Vec::with_capacity(self.outputs());
        for row in &self.elements {
            let mut y = Signal::zero();
            for (j, g) in row.iter().enumerate() {
                let Some(g) = g else { continue };
                let channel = match delays.iter().position(|d| *d == g.delay) {
                    Some(k) => m * (1 + k) + j,
                    None => j,
                };
                let rational = TransferFunction {
                    delay: 0.0,
                    ..g.clone()
                };
                y = y + net.chain(&rational.cascade(), net.input(channel));
            }
            outputs.push(y);
        }
        let histories = delays
            .iter()
            .map(|d| HeldHistory::new(*d, vec![0.0; m]))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(MimoSimulation {
            system: HeldSystem::with_histories(net.build(&outputs), m, histories),
            groups: delays.len(),
        })
    }
}

/// A running [`TfMatrix`]: inputs held over each step, outputs exact at every instant.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MimoSimulation {
    system: HeldSystem,
    groups: usize,
}

impl MimoSimulation {
    /// Outputs at `t` for the held inputs `u` (which act at once on delay-free elements).
    pub fn outputs(&self, t: f64, u: &[f64]) -> Vec<f64> {
        self.system.outputs(t, u).iter().copied().collect()
    }

    /// Advances from `t` to `t + h` with `u` held.
    pub fn step(&mut self, t: f64, h: f64, u: &[f64]) {
        let entering: Vec<&[f64]> = (0..self.groups).map(|_| u).collect();
        self.system.step_groups(t, h, u, &entering);
    }
}

/// A SISO model in a spec: a transfer function (`num`, `den`) or a state-space model (`a`,
/// `b`, `c`, optional `d`), each with an optional dead time. Exactly one form must be given.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SisoModelSpec {
    /// Numerator, highest power first.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num: Option<Vec<f64>>,
    /// Denominator, highest power first.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub den: Option<Vec<f64>>,
    /// State matrix A, row by row.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub a: Option<Vec<Vec<f64>>>,
    /// Input vector b.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b: Option<Vec<f64>>,
    /// Output vector c.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c: Option<Vec<f64>>,
    /// Feedthrough d (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d: Option<f64>,
    /// Dead time in s.
    #[serde(default)]
    pub delay: f64,
}

impl SisoModelSpec {
    /// The model's transfer function, named `element` in errors.
    pub fn transfer_function(&self, element: &str) -> Result<TransferFunction, String> {
        let err = |e: DesignError| format!("{element}: {e}");
        match (&self.num, &self.den, &self.a, &self.b, &self.c) {
            (Some(num), Some(den), None, None, None) if self.d.is_none() => {
                TransferFunction::new(element, num, den, self.delay).map_err(|e| e.to_string())
            }
            (None, None, Some(a), Some(b), Some(c)) => {
                let n = a.len();
                if n == 0 || a.iter().any(|r| r.len() != n) || b.len() != n || c.len() != n {
                    return Err(format!(
                        "{element}: a must be n×n and b, c of length n (got a with {n} rows, b of {}, c of {})",
                        b.len(),
                        c.len()
                    ));
                }
                let ss = StateSpace::new(
                    DMatrix::from_fn(n, n, |i, j| a[i][j]),
                    DMatrix::from_column_slice(n, 1, b),
                    DMatrix::from_row_slice(1, n, c),
                    DMatrix::from_element(1, 1, self.d.unwrap_or(0.0)),
                )
                .map_err(err)?;
                let (num, den) = ss.siso_polynomials().map_err(err)?;
                TransferFunction::new(element, &num, &den, self.delay).map_err(|e| e.to_string())
            }
            _ => Err(format!(
                "{element}: give either num and den, or a, b, c (and optionally d)"
            )),
        }
    }
}

/// A MIMO model in a spec as a state-space system ẋ = A x + B u, y = C x + D u, with an
/// optional dead time per element (outputs × inputs). It is turned into the transfer-function
/// elements of [`ElementSpec`] (zero elements dropped), so everything downstream (designs,
/// perturbation parameters, exact held simulation) is the same as for a matrix of elements.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateSpaceSpec {
    /// A, n × n, row by row.
    pub a: Vec<Vec<f64>>,
    /// B, n × inputs.
    pub b: Vec<Vec<f64>>,
    /// C, outputs × n.
    pub c: Vec<Vec<f64>>,
    /// D, outputs × inputs (default zero).
    #[serde(default)]
    pub d: Option<Vec<Vec<f64>>>,
    /// Dead times, outputs × inputs (default zero).
    #[serde(default)]
    pub delay: Option<Vec<Vec<f64>>>,
}

impl StateSpaceSpec {
    /// The non-zero elements G_ij = C_i (sI − A)⁻¹ B_j + D_ij with their dead times.
    pub fn elements(
        &self,
        outputs: &[String],
        inputs: &[String],
    ) -> Result<Vec<ElementSpec>, String> {
        let n = self.a.len();
        let (p, m) = (outputs.len(), inputs.len());
        let shape = |name: &str, rows: &[Vec<f64>], r: usize, c: usize| {
            if rows.len() != r || rows.iter().any(|row| row.len() != c) {
                Err(format!("state_space.{name} must be {r} × {c}"))
            } else {
                Ok(())
            }
        };
        shape("a", &self.a, n, n)?;
        shape("b", &self.b, n, m)?;
        shape("c", &self.c, p, n)?;
        let zeros = vec![vec![0.0; m]; p];
        let d = self.d.as_ref().unwrap_or(&zeros);
        shape("d", d, p, m)?;
        let delay = self.delay.as_ref().unwrap_or(&zeros);
        shape("delay", delay, p, m)?;
        let a = DMatrix::from_fn(n, n, |i, j| self.a[i][j]);
        let mut out = Vec::new();
        for i in 0..p {
            for j in 0..m {
                let ss = StateSpace::new(
                    a.clone(),
                    DMatrix::from_fn(n, 1, |r, _| self.b[r][j]),
                    DMatrix::from_fn(1, n, |_, c| self.c[i][c]),
                    DMatrix::from_element(1, 1, d[i][j]),
                )
                .map_err(|e| e.to_string())?;
                let (num, den) = ss.siso_polynomials().map_err(|e| e.to_string())?;
                let scale = num.iter().chain(&den).fold(0.0f64, |s, c| s.max(c.abs()));
                if num.iter().all(|c| c.abs() <= 1e-14 * scale) {
                    continue;
                }
                let first = num
                    .iter()
                    .position(|c| c.abs() > 1e-14 * scale)
                    .unwrap_or(0);
                out.push(ElementSpec {
                    output: outputs[i].clone(),
                    input: inputs[j].clone(),
                    gain: 1.0,
                    num: Polynomial::Coefficients(num[first..].to_vec()),
                    den: Polynomial::Coefficients(den),
                    delay: delay[i][j],
                });
            }
        }
        Ok(out)
    }
}

/// A polynomial, written out or as a product of factors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Polynomial {
    /// Coefficients, highest power first.
    Coefficients(Vec<f64>),
    /// Factors to multiply.
    Factors(Vec<Vec<f64>>),
}

impl Polynomial {
    /// The coefficients.
    pub fn expand(&self) -> Vec<f64> {
        match self {
            Polynomial::Coefficients(c) => c.clone(),
            Polynomial::Factors(f) => f.iter().fold(vec![1.0], |acc, x| poly_mul(&acc, x)),
        }
    }
}

/// One element of the matrix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ElementSpec {
    /// Output (row) name.
    pub output: String,
    /// Input (column) name.
    pub input: String,
    /// Gain multiplying num/den.
    #[serde(default = "one")]
    pub gain: f64,
    /// Numerator.
    pub num: Polynomial,
    /// Denominator.
    pub den: Polynomial,
    /// Dead time in s.
    #[serde(default)]
    pub delay: f64,
}

fn one() -> f64 {
    1.0
}

impl ElementSpec {
    /// (row, column) of the element among `outputs` × `inputs`.
    pub fn position(
        &self,
        outputs: &[String],
        inputs: &[String],
    ) -> Result<(usize, usize), String> {
        let i = outputs
            .iter()
            .position(|o| *o == self.output)
            .ok_or_else(|| format!("element output \"{}\" is not in outputs", self.output))?;
        let j = inputs
            .iter()
            .position(|o| *o == self.input)
            .ok_or_else(|| format!("element input \"{}\" is not in inputs", self.input))?;
        Ok((i, j))
    }
}

/// Per-element perturbation: time scale k (G(k s)), gain scale, dead time.
pub type Perturbation = (f64, f64, f64);

impl TfMatrix {
    /// The matrix over named `outputs` × `inputs` from element specs (missing elements are
    /// zero); `perturb(i, j)` may replace an element's time scale, gain scale and delay.
    pub fn from_elements(
        outputs: &[String],
        inputs: &[String],
        elements: &[ElementSpec],
        perturb: impl Fn(usize, usize) -> Option<Perturbation>,
    ) -> Result<TfMatrix, String> {
        let mut rows = vec![vec![None; inputs.len()]; outputs.len()];
        for e in elements {
            let (i, j) = e.position(outputs, inputs)?;
            if rows[i][j].is_some() {
                return Err(format!(
                    "element ({}, {}) is given twice",
                    e.output, e.input
                ));
            }
            let (k, g, delay) = perturb(i, j).unwrap_or((1.0, 1.0, e.delay));
            let scale = |p: &[f64]| -> Vec<f64> {
                let n = p.len();
                p.iter()
                    .enumerate()
                    .map(|(idx, c)| c * k.powi((n - 1 - idx) as i32))
                    .collect()
            };
            let num: Vec<f64> = scale(&e.num.expand())
                .iter()
                .map(|c| c * e.gain * g)
                .collect();
            let element = format!("G({}, {})", e.output, e.input);
            let tf = TransferFunction::new(&element, &num, &scale(&e.den.expand()), delay)
                .map_err(|x| x.to_string())?;
            rows[i][j] = Some(tf);
        }
        TfMatrix::new(rows).map_err(|e| e.to_string())
    }
}
