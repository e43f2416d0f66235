//! Transfer-function matrices with a dead time per element, and their exact held
//! simulation (the MIMO plants of thesis chapters 5-6).

use crate::error::DesignError;
use crate::held::HeldSystem;
use crate::history::DelayLine;
use crate::network::{NetworkBuilder, Signal};
use crate::persist::{Persist, PersistError, Reader};
use crate::tf::TransferFunction;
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
        // Each dead time carries only the inputs that pass through it.
        let sources: Vec<Vec<usize>> = delays
            .iter()
            .map(|d| {
                (0..m)
                    .filter(|&j| {
                        self.elements
                            .iter()
                            .any(|row| row[j].as_ref().is_some_and(|g| g.delay == *d))
                    })
                    .collect()
            })
            .collect();
        let mut first = Vec::with_capacity(delays.len());
        let mut next = m;
        for s in &sources {
            first.push(next);
            next += s.len();
        }
        let mut net = NetworkBuilder::new(next);
        let mut outputs = Vec::with_capacity(self.outputs());
        for row in &self.elements {
            let mut y = Signal::zero();
            for (j, g) in row.iter().enumerate() {
                let Some(g) = g else { continue };
                let channel = match delays.iter().position(|d| *d == g.delay) {
                    Some(k) => first[k] + sources[k].iter().position(|&s| s == j).unwrap_or(0),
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
        let lines = delays
            .iter()
            .zip(sources)
            .map(|(d, s)| DelayLine::selecting(*d, m, s))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(MimoSimulation {
            system: HeldSystem::with_lines(net.build(&outputs), m, lines),
            groups: delays.len(),
        })
    }
}

/// A running [`TfMatrix`]: inputs held (or ramped) over each step, outputs exact at every
/// instant.
#[derive(Debug, Clone)]
pub struct MimoSimulation {
    system: HeldSystem,
    groups: usize,
}

impl MimoSimulation {
    /// Outputs at `t` for the inputs `u` (which act at once on delay-free elements).
    pub fn outputs(&mut self, t: f64, u: &[f64]) -> &[f64] {
        self.system.outputs(t, u)
    }

    /// Time derivatives of the outputs at `t` with `u` rising at `du`.
    pub fn rates(&mut self, t: f64, u: &[f64], du: &[f64]) -> &[f64] {
        self.system.output_rates(t, u, du)
    }

    /// Advances from `t` to `t + h` with `u` starting at its value and rising at `du`
    /// (empty: held).
    pub fn advance(&mut self, t: f64, h: f64, u: &[f64], du: &[f64]) {
        for k in 0..self.groups {
            self.system.record(k, t, u, du);
        }
        self.system.advance(t, h, u, du);
    }

    /// Advances from `t` to `t + h` with `u` held.
    pub fn step(&mut self, t: f64, h: f64, u: &[f64]) {
        self.advance(t, h, u, &[]);
    }

    /// Puts the system at the steady state of `u` held forever; false if it has none.
    pub fn settle(&mut self, u: &[f64]) -> bool {
        let delayed: Vec<f64> = (0..self.groups).flat_map(|_| u.iter().copied()).collect();
        self.system.settle_with(u, &delayed)
    }

    /// Whether every state is finite.
    pub fn is_finite(&self) -> bool {
        self.system.is_finite()
    }

    /// The matrix in continuous time, from its current state: inputs u, outputs y; each
    /// dead time carries the inputs that pass through it.
    pub fn continuous(&self) -> Result<crate::continuous::LtiBlock, DesignError> {
        use crate::continuous::{LtiBlock, Source};
        let sources = self
            .system
            .line_layout()
            .into_iter()
            .map(|(_, kept)| kept.into_iter().map(Source::Input).collect())
            .collect();
        let (system, x0, lines) = self.system.continuous(0, sources);
        LtiBlock::plain(system, x0, lines)
    }
}

impl Persist for MimoSimulation {
    fn save(&self, out: &mut Vec<f64>) {
        self.system.save(out);
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        self.system.load(input)
    }
}
