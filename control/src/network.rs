//! Interconnections of linear blocks as one state-space system.
//!
//! A controller diagram (IMC, DOB, their compositions) is written as code: each block takes a
//! linear combination of external inputs and other blocks' outputs ([`Signal`]) and yields its
//! own output as a new [`Signal`]. [`NetworkBuilder::build`] collects every block into one
//! system ẋ = A x + B w, z = C x + D w whose inputs w are the external (held) signals. Dead
//! times are not blocks: a delayed signal is an external input fed from a
//! [`crate::history::HeldHistory`], which is what keeps the diagram free of algebraic loops.

use crate::statespace::StateSpace;
use nalgebra::DMatrix;
use std::collections::BTreeMap;
use std::ops::{Add, Mul, Neg, Sub};

/// A linear combination of network states and external inputs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Signal {
    x: BTreeMap<usize, f64>,
    w: BTreeMap<usize, f64>,
}

impl Signal {
    /// The zero signal.
    pub fn zero() -> Self {
        Self::default()
    }

    fn add_scaled(mut self, other: &Signal, k: f64) -> Self {
        for (i, v) in &other.x {
            *self.x.entry(*i).or_insert(0.0) += k * v;
        }
        for (i, v) in &other.w {
            *self.w.entry(*i).or_insert(0.0) += k * v;
        }
        self
    }
}

impl Add for Signal {
    type Output = Signal;
    fn add(self, rhs: Signal) -> Signal {
        self.add_scaled(&rhs, 1.0)
    }
}

impl Sub for Signal {
    type Output = Signal;
    fn sub(self, rhs: Signal) -> Signal {
        self.add_scaled(&rhs, -1.0)
    }
}

impl Neg for Signal {
    type Output = Signal;
    fn neg(self) -> Signal {
        Signal::zero().add_scaled(&self, -1.0)
    }
}

impl Mul<Signal> for f64 {
    type Output = Signal;
    fn mul(self, rhs: Signal) -> Signal {
        Signal::zero().add_scaled(&rhs, self)
    }
}

/// Collects blocks; see the module documentation.
#[derive(Debug)]
pub struct NetworkBuilder {
    inputs: usize,
    states: usize,
    rows: Vec<(usize, StateSpace, Signal)>,
}

impl NetworkBuilder {
    /// A network with `inputs` external inputs.
    pub fn new(inputs: usize) -> Self {
        Self {
            inputs,
            states: 0,
            rows: Vec::new(),
        }
    }

    /// The number of states added so far (where the next block's states start).
    pub fn states(&self) -> usize {
        self.states
    }

    /// External input `i` as a signal.
    pub fn input(&self, i: usize) -> Signal {
        assert!(
            i < self.inputs,
            "input {i} of a network with {} inputs",
            self.inputs
        );
        let mut s = Signal::zero();
        s.w.insert(i, 1.0);
        s
    }

    /// Adds a single-input single-output block driven by `input`; returns its output.
    pub fn block(&mut self, sys: &StateSpace, input: Signal) -> Signal {
        assert!(sys.inputs() == 1 && sys.outputs() == 1, "blocks are SISO");
        let offset = self.states;
        self.states += sys.states();
        let mut out = sys.d[(0, 0)] * input.clone();
        for j in 0..sys.states() {
            if sys.c[(0, j)] != 0.0 {
                *out.x.entry(offset + j).or_insert(0.0) += sys.c[(0, j)];
            }
        }
        self.rows.push((offset, sys.clone(), input));
        out
    }

    /// Adds a chain of blocks, each driving the next; returns the last output.
    pub fn chain<'a>(
        &mut self,
        blocks: impl IntoIterator<Item = &'a StateSpace>,
        input: Signal,
    ) -> Signal {
        blocks
            .into_iter()
            .fold(input, |signal, sys| self.block(sys, signal))
    }

    /// Builds the combined system whose outputs are `outputs`.
    pub fn build(self, outputs: &[Signal]) -> Network {
        let (n, m) = (self.states, self.inputs);
        let mut a = DMatrix::zeros(n, n);
        let mut b = DMatrix::zeros(n, m);
        for (offset, sys, input) in &self.rows {
            let k = sys.states();
            a.view_mut((*offset, *offset), (k, k)).copy_from(&sys.a);
            for r in 0..k {
                let gain = sys.b[(r, 0)];
                for (j, v) in &input.x {
                    a[(offset + r, *j)] += gain * v;
                }
                for (j, v) in &input.w {
                    b[(offset + r, *j)] += gain * v;
                }
            }
        }
        let mut c = DMatrix::zeros(outputs.len(), n);
        let mut d = DMatrix::zeros(outputs.len(), m);
        for (row, signal) in outputs.iter().enumerate() {
            for (j, v) in &signal.x {
                c[(row, *j)] += v;
            }
            for (j, v) in &signal.w {
                d[(row, *j)] += v;
            }
        }
        Network {
            system: StateSpace { a, b, c, d },
        }
    }
}

/// A built network: one state-space system over the external inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    /// The combined system.
    pub system: StateSpace,
}

/// The states of a cascade at the steady state of a unit input, section by section (None
/// when a section has a pole at s = 0): the direction in which a bumpless transfer moves a
/// controller block.
pub fn unit_steady_state(cascade: &[StateSpace]) -> Option<Vec<f64>> {
    let mut out: Vec<f64> = Vec::new();
    let mut input = 1.0;
    for section in cascade {
        let x = section.a.clone().lu().solve(&(-&section.b * input))?;
        input = (&section.c * &x)[(0, 0)] + section.d[(0, 0)] * input;
        out.extend(x.iter());
    }
    out.iter().all(|v| v.is_finite()).then_some(out)
}
