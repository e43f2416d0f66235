//! Continuous-time reference solutions of whole loops, independent of any co-simulation.
//!
//! A loop is a set of [`Block`]s (each a network with dead-time lines, in continuous time)
//! whose inputs come from other blocks' outputs, from signals or from constants. [`simulate`]
//! integrates all the blocks' states as one system with the adaptive Dormand-Prince 8(5,3)
//! integrator ([`Dop853`]) at a tight tolerance; dead times are exact by the method of steps: the
//! integration advances in intervals no longer than the shortest dead time, so every delayed
//! value it needs lies in the already computed past, kept as a dense history (degree-9
//! Lagrange interpolation on samples 0.4 of the fastest time constant, and 1/20 of the
//! shortest period of the signals, apart). Integration intervals end at every discontinuity
//! of the signals and at its echoes through the dead times, where the history keeps both
//! one-sided values; within an interval everything is smooth. Nothing here knows about communication steps: the result is the loop's
//! continuous-time solution to the integrator's tolerance.

use crate::error::DesignError;
use crate::nonlinear::dop853::Dop853;
use crate::nonlinear::integrate::{IntegrationError, Stats, Tolerance};
use crate::rows::Rows;
use crate::statespace::StateSpace;
use nalgebra::DMatrix;

/// What enters a dead-time line: one of the block's network inputs or outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// Network input `i` (after the block's input map).
    Input(usize),
    /// Network output `k`.
    Output(usize),
}

/// A dead-time line of a block: its delay, the signals it delays, and their values for all
/// time before the start.
#[derive(Debug, Clone, PartialEq)]
pub struct Line {
    /// Dead time, ≥ 0.
    pub delay: f64,
    /// The delayed signals, one per channel.
    pub sources: Vec<Source>,
    /// Channel values before the start.
    pub initial: Vec<f64>,
}

/// A linear block in continuous time: block inputs u map to network inputs w_e = P_in u; the
/// network ẋ = A x + B [w_e; c], z = C x + D [w_e; c] takes the delayed channels c of its
/// lines; block outputs are y = P_out [z; u].
#[derive(Debug, Clone)]
pub struct LtiBlock {
    system: StateSpace,
    x0: Vec<f64>,
    p_in: DMatrix<f64>,
    p_out: DMatrix<f64>,
    lines: Vec<Line>,
}

impl LtiBlock {
    /// A block from a network whose first `P_in.nrows()` inputs are external and whose other
    /// inputs are the channels of `lines` in order; the state starts at `x0`.
    pub fn new(
        system: StateSpace,
        x0: Vec<f64>,
        p_in: DMatrix<f64>,
        p_out: DMatrix<f64>,
        lines: Vec<Line>,
    ) -> Result<Self, DesignError> {
        let channels: usize = lines.iter().map(|l| l.sources.len()).sum();
        let external = p_in.nrows();
        let ok = system.inputs() == external + channels
            && x0.len() == system.states()
            && p_out.ncols() == system.outputs() + p_in.ncols()
            && lines.iter().all(|l| {
                l.delay.is_finite()
                    && l.delay >= 0.0
                    && l.initial.len() == l.sources.len()
                    && l.sources.iter().all(|s| match s {
                        Source::Input(i) => *i < external,
                        Source::Output(k) => *k < system.outputs(),
                    })
            });
        if !ok {
            return Err(DesignError::Degenerate {
                element: "continuous block".into(),
                why: "the maps, lines and network do not fit together",
            });
        }
        Ok(Self {
            system,
            x0,
            p_in,
            p_out,
            lines,
        })
    }

    /// A block whose inputs are the network's external inputs and whose outputs are the
    /// network's outputs.
    pub fn plain(system: StateSpace, x0: Vec<f64>, lines: Vec<Line>) -> Result<Self, DesignError> {
        let channels: usize = lines.iter().map(|l| l.sources.len()).sum();
        let external = system.inputs() - channels.min(system.inputs());
        let p = system.outputs();
        let mut p_out = DMatrix::zeros(p, p + external);
        for k in 0..p {
            p_out[(k, k)] = 1.0;
        }
        Self::new(
            system,
            x0,
            DMatrix::identity(external, external),
            p_out,
            lines,
        )
    }

    /// The same network with other input and output maps (a plant FMU's disturbances and
    /// noise around its model, say).
    pub fn remapped(self, p_in: DMatrix<f64>, p_out: DMatrix<f64>) -> Result<Self, DesignError> {
        Self::new(self.system, self.x0, p_in, p_out, self.lines)
    }

    /// Number of block inputs.
    pub fn inputs(&self) -> usize {
        self.p_in.ncols()
    }

    /// Number of block outputs.
    pub fn outputs(&self) -> usize {
        self.p_out.nrows()
    }

    /// Number of states.
    pub fn states(&self) -> usize {
        self.system.states()
    }

    /// The dead-time lines.
    pub fn lines(&self) -> &[Line] {
        &self.lines
    }

    /// Whether output `k` depends on input `i` at the same instant.
    pub fn feedthrough(&self, k: usize, i: usize) -> bool {
        let e = self.p_in.nrows();
        let p = self.system.outputs();
        let direct = self.p_out[(k, p + i)] != 0.0;
        let through = (0..p).any(|z| {
            self.p_out[(k, z)] != 0.0
                && (0..e).any(|w| self.system.d[(z, w)] != 0.0 && self.p_in[(w, i)] != 0.0)
        });
        direct || through
    }

    /// The fastest time constant of the network, 1/ρ(A) (infinite without states).
    pub fn fastest_time_constant(&self) -> f64 {
        let rho = crate::roots::eigenvalues(&self.system.a)
            .unwrap_or_default()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max);
        if rho > 0.0 {
            1.0 / rho
        } else {
            f64::INFINITY
        }
    }

    fn network_inputs(&self, u: &[f64], channels: &[f64], w: &mut [f64]) {
        let e = self.p_in.nrows();
        for (r, slot) in w[..e].iter_mut().enumerate() {
            *slot = (0..u.len()).map(|c| self.p_in[(r, c)] * u[c]).sum();
        }
        w[e..].copy_from_slice(channels);
    }

    /// Outputs y, and the network's outputs z and inputs w (for the lines' sources).
    fn evaluate(
        &self,
        x: &[f64],
        u: &[f64],
        channels: &[f64],
        w: &mut [f64],
        z: &mut [f64],
        y: &mut [f64],
    ) {
        self.network_inputs(u, channels, w);
        let s = &self.system;
        for (k, zk) in z.iter_mut().enumerate() {
            *zk = (0..x.len()).map(|j| s.c[(k, j)] * x[j]).sum::<f64>()
                + (0..w.len()).map(|j| s.d[(k, j)] * w[j]).sum::<f64>();
        }
        let p = z.len();
        for (k, yk) in y.iter_mut().enumerate() {
            *yk = (0..p).map(|j| self.p_out[(k, j)] * z[j]).sum::<f64>()
                + (0..u.len())
                    .map(|j| self.p_out[(k, p + j)] * u[j])
                    .sum::<f64>();
        }
    }

    fn derivative(&self, x: &[f64], w: &[f64], dx: &mut [f64]) {
        let s = &self.system;
        for (i, d) in dx.iter_mut().enumerate() {
            *d = (0..x.len()).map(|j| s.a[(i, j)] * x[j]).sum::<f64>()
                + (0..w.len()).map(|j| s.b[(i, j)] * w[j]).sum::<f64>();
        }
    }
}

/// A block with its caller's labels of its inputs and outputs (an FMU's value references).
#[derive(Debug, Clone)]
pub struct Labeled {
    /// The block.
    pub block: LtiBlock,
    /// Label of each block input.
    pub inputs: Vec<u32>,
    /// Label of each block output.
    pub outputs: Vec<u32>,
}

/// The identity rows of `keep` followed by zero columns: a selection of `of` entries.
pub fn selection(keep: &[Option<usize>], of: usize) -> DMatrix<f64> {
    let mut m = DMatrix::zeros(keep.len(), of);
    for (r, k) in keep.iter().enumerate() {
        if let Some(k) = k {
            m[(r, *k)] = 1.0;
        }
    }
    m
}

/// Where a block input comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Feed {
    /// Output `output` of block `block`.
    Block {
        /// The block.
        block: usize,
        /// Its output.
        output: usize,
    },
    /// Signal number `signal` (evaluated by the caller's function).
    Signal(usize),
    /// A constant.
    Constant(f64),
}

/// A value to record: a block output, a block input (what feeds it), or a signal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Probe {
    /// Output `output` of block `block`.
    Output {
        /// The block.
        block: usize,
        /// Its output.
        output: usize,
    },
    /// Input `input` of block `block`.
    Input {
        /// The block.
        block: usize,
        /// Its input.
        input: usize,
    },
    /// Signal `k` itself (the same numbering as [`Feed::Signal`]), whether or not a block
    /// input is fed by it.
    Signal(usize),
}

impl Probe {
    /// The number of signals a run with `feeds` and `probes` evaluates: one past the
    /// highest signal index either names.
    pub fn signal_count(feeds: &[Vec<Feed>], probes: &[Probe]) -> usize {
        let fed = feeds.iter().flatten().filter_map(|f| match f {
            Feed::Signal(k) => Some(k + 1),
            _ => None,
        });
        let probed = probes.iter().filter_map(|p| match p {
            Probe::Signal(k) => Some(k + 1),
            _ => None,
        });
        fed.chain(probed).max().unwrap_or(0)
    }
}

/// A loop of blocks and what feeds each block input.
#[derive(Debug, Clone)]
pub struct Loop {
    /// The blocks.
    pub blocks: Vec<LtiBlock>,
    /// For each block, the feed of each of its inputs.
    pub feeds: Vec<Vec<Feed>>,
}

/// Settings of a reference run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Start time.
    pub start: f64,
    /// Stop time.
    pub stop: f64,
    /// Integrator tolerance (relative and absolute) and the most internal steps per
    /// interval.
    pub tolerance: Tolerance,
    /// Largest spacing of the recorded history and of the reported samples, for signals
    /// faster than the loop itself (it is at most a tenth of the loop's fastest time
    /// constant, 1/2000 of the span and the shortest dead time in any case).
    pub spacing: Option<f64>,
}

/// Why a reference run failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReferenceError {
    /// The loop is inconsistent (sizes, an algebraic loop).
    #[error("{0}")]
    Invalid(String),
    /// The integration failed.
    #[error("at t = {t}: {error}")]
    Integration {
        /// Where.
        t: f64,
        /// Why.
        error: IntegrationError,
    },
}

/// One recorded instant: its time and the probes' values; `left` marks the left limit at a
/// discontinuity (the next sample has the same time and the value after it).
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Time.
    pub t: f64,
    /// Whether this is the left limit at a discontinuity.
    pub left: bool,
    /// Probe values.
    pub values: Vec<f64>,
}

/// An error integral computed along with the run: e = probe `reference` − probe `signal`
/// over [from, to], its ∫|e| dt and ∫e² dt integrated as extra states (exact to the
/// tolerance, unlike a quadrature over the samples). ∫e² is under the states' error control;
/// ∫|e| is split at every zero crossing of e (located on the step's interpolant), so that
/// within each piece |e| is as smooth as the state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quadrature {
    /// Probe index of the signal.
    pub signal: usize,
    /// Probe index of the reference.
    pub reference: usize,
    /// Window start.
    pub from: f64,
    /// Window end.
    pub to: f64,
}

/// A run's result: the probes' samples and, per [`Quadrature`], [∫|e| dt, ∫e² dt].
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    /// Samples at every history point and both sides of every discontinuity.
    pub samples: Vec<Sample>,
    /// The error integrals, in the order asked.
    pub integrals: Vec<[f64; 2]>,
}

/// Where the lookups of one group of lines last landed (lookups move forward with time, a
/// little back within a step) and the interpolation window of the last one: lookups within a
/// step mostly fall between the same two samples, and recorded samples never change.
#[derive(Debug, Clone, Default)]
struct Cursor {
    sample: usize,
    window: Option<Window>,
}

/// The samples a lookup between samples `j` and `j + 1` interpolates, while the history has
/// `len` samples: `count` of them from `first`, with the Lagrange denominators
/// 1/Π_{b≠a}(t_a − t_b).
#[derive(Debug, Clone, Copy)]
struct Window {
    j: usize,
    len: usize,
    first: usize,
    count: usize,
    inverse: [f64; HISTORY_POINTS],
}

/// The history of every line's channels, recorded together: samples in time order, a
/// repeated time marking a jump (left value, then right value); each sample holds all
/// channels, `width` of them, in line order.
#[derive(Debug, Clone, Default)]
struct History {
    times: Vec<f64>,
    values: Vec<f64>,
    width: usize,
    initial: Vec<f64>,
}

impl History {
    fn push(&mut self, t: f64, v: &[f64]) {
        self.times.push(t);
        self.values.extend_from_slice(v);
    }

    /// The last sample with time ≤ s (the right value at a jump), given times[0] ≤ s.
    fn index(&self, s: f64, cursor: &mut Cursor) -> usize {
        let n = self.times.len();
        let mut j = cursor.sample.min(n - 1);
        if self.times[j] > s {
            let back = j.saturating_sub(8);
            if self.times[back] <= s {
                while self.times[j] > s {
                    j -= 1;
                }
            } else {
                j = self.times.partition_point(|t| *t <= s) - 1;
            }
        } else {
            let ahead = (j + 8).min(n - 1);
            if self.times[ahead] > s {
                while j + 1 < n && self.times[j + 1] <= s {
                    j += 1;
                }
            } else {
                j = self.times.partition_point(|t| *t <= s) - 1;
            }
        }
        cursor.sample = j;
        j
    }

    /// The channels `channels` at time `s` (right-continuous at jumps), by Lagrange
    /// interpolation of degree up to [`HISTORY_POINTS`] − 1 on the samples of the smooth
    /// piece that holds `s`.
    fn at(&self, s: f64, channels: std::ops::Range<usize>, cursor: &mut Cursor, out: &mut [f64]) {
        let n = self.times.len();
        if n == 0 || s < self.times[0] {
            out.copy_from_slice(&self.initial[channels]);
            return;
        }
        let j = self.index(s, cursor);
        let c = self.width;
        if j + 1 == n || self.times[j] == s {
            out.copy_from_slice(&self.values[j * c + channels.start..j * c + channels.end]);
            return;
        }
        let window: &Window = match &mut cursor.window {
            Some(w) if (w.j, w.len) == (j, n) => w,
            slot => slot.insert(self.window(j)),
        };
        let (lo, m) = (window.first, window.count);
        let times = &self.times[lo..lo + m];
        let values = &self.values[lo * c + channels.start..];
        let inverse = &window.inverse[..m];
        match <&[f64; HISTORY_POINTS]>::try_from(times) {
            // The full window, in loops of a length known here.
            Ok(full) => interpolate(s, full, inverse, values, c, out),
            Err(_) => interpolate(s, times, inverse, values, c, out),
        }
    }

    /// The window of a lookup between samples `j` and `j + 1` (`j + 1` recorded): the smooth
    /// piece around them (samples with strictly increasing times; a repeated time is a
    /// jump), up to [`HISTORY_POINTS`] of its samples, centred on the interval.
    fn window(&self, j: usize) -> Window {
        let n = self.times.len();
        const HALF: usize = HISTORY_POINTS / 2;
        let mut p0 = j;
        while p0 > 0 && self.times[p0 - 1] < self.times[p0] && j - p0 < HISTORY_POINTS - 1 {
            p0 -= 1;
        }
        let mut p1 = j + 1;
        while p1 + 1 < n && self.times[p1 + 1] > self.times[p1] && p1 - j < HISTORY_POINTS - 1 {
            p1 += 1;
        }
        let lo = (j + 1).saturating_sub(HALF).max(p0);
        let hi = (lo + HISTORY_POINTS - 1).min(p1);
        let lo = (hi + 1).saturating_sub(HISTORY_POINTS).max(p0);
        let times = &self.times[lo..=hi];
        let mut inverse = [0.0; HISTORY_POINTS];
        for (a, inv) in inverse.iter_mut().enumerate().take(times.len()) {
            let mut denominator = 1.0;
            for (b, tb) in times.iter().enumerate() {
                if b != a {
                    denominator *= times[a] - tb;
                }
            }
            *inv = 1.0 / denominator;
        }
        Window {
            j,
            len: n,
            first: lo,
            count: times.len(),
            inverse,
        }
    }
}

/// out_k = Σ_a weight_a · values[a·stride + k] over the window `times` (at most
/// [`HISTORY_POINTS`]) with denominators `inverse`, where weight_a = inverse_a ·
/// Π_{b≠a}(s − t_b) comes from prefix and suffix products.
#[inline(always)]
fn interpolate(
    s: f64,
    times: &[f64],
    inverse: &[f64],
    values: &[f64],
    stride: usize,
    out: &mut [f64],
) {
    let m = times.len();
    let (inverse, values) = (&inverse[..m], &values[..(m - 1) * stride + out.len()]);
    let mut weights = [0.0; HISTORY_POINTS];
    let weights = &mut weights[..m];
    let mut prefix = 1.0;
    for a in 0..m {
        weights[a] = inverse[a] * prefix;
        prefix *= s - times[a];
    }
    let mut suffix = 1.0;
    for a in (0..m).rev() {
        weights[a] *= suffix;
        suffix *= s - times[a];
    }
    // Each sample's channels as one slice of the channels' count, so that the sums below
    // index within known lengths.
    let c = out.len();
    let mut rows: [&[f64]; HISTORY_POINTS] = [&[]; HISTORY_POINTS];
    for (a, row) in rows.iter_mut().enumerate().take(m) {
        *row = &values[a * stride..a * stride + c];
    }
    let rows = &rows[..m];
    for (k, o) in out.iter_mut().enumerate() {
        let mut sum = 0.0;
        for (w, row) in weights.iter().zip(rows) {
            sum += w * row[k];
        }
        *o = sum;
    }
}

/// Most samples a history lookup interpolates (degree 9): with 20 samples per period of a
/// sinusoid the interpolation error is about 2e-9 of its amplitude (2.4e-4·(ωΔ)¹⁰; about
/// 1e-7 in the intervals next to a jump, where the window is one-sided), against 5e-6 for
/// degree 5 on the same samples.
const HISTORY_POINTS: usize = 10;

/// Evaluation scratch for every block (and the signals of the last evaluation).
struct Scratch {
    signals: Vec<f64>,
    u: Vec<Vec<f64>>,
    channels: Vec<Vec<f64>>,
    w: Vec<Vec<f64>>,
    z: Vec<Vec<f64>>,
    y: Vec<Vec<f64>>,
}

struct Machine<'a> {
    lp: &'a Loop,
    order: Vec<usize>,
    offsets: Vec<usize>,
    scratch: Scratch,
}

impl<'a> Machine<'a> {
    fn new(lp: &'a Loop) -> Result<Self, ReferenceError> {
        if lp.feeds.len() != lp.blocks.len() {
            return Err(ReferenceError::Invalid(
                "one feed list per block is needed".into(),
            ));
        }
        for (b, (block, feeds)) in lp.blocks.iter().zip(&lp.feeds).enumerate() {
            if feeds.len() != block.inputs() {
                return Err(ReferenceError::Invalid(format!(
                    "block {b} has {} inputs and {} feeds",
                    block.inputs(),
                    feeds.len()
                )));
            }
            for f in feeds {
                if let Feed::Block { block: s, output } = f {
                    if *s >= lp.blocks.len() || *output >= lp.blocks[*s].outputs() {
                        return Err(ReferenceError::Invalid(format!(
                            "block {b} is fed by output {output} of block {s}, which does not exist"
                        )));
                    }
                }
            }
        }
        let order = evaluation_order(lp)?;
        let mut offsets = vec![0];
        for b in &lp.blocks {
            offsets.push(offsets.last().unwrap() + b.states());
        }
        let scratch = Scratch {
            signals: Vec::new(),
            u: lp.blocks.iter().map(|b| vec![0.0; b.inputs()]).collect(),
            channels: lp
                .blocks
                .iter()
                .map(|b| vec![0.0; b.lines().iter().map(|l| l.sources.len()).sum()])
                .collect(),
            w: lp
                .blocks
                .iter()
                .map(|b| vec![0.0; b.system.inputs()])
                .collect(),
            z: lp
                .blocks
                .iter()
                .map(|b| vec![0.0; b.system.outputs()])
                .collect(),
            y: lp.blocks.iter().map(|b| vec![0.0; b.outputs()]).collect(),
        };
        Ok(Self {
            lp,
            order,
            offsets,
            scratch,
        })
    }

    /// Every block's inputs and outputs for state `x`, signal values `signals`, every line's
    /// delayed channels `channels` (blocks and lines in order) and constant feeds scaled by
    /// `constants` (1 for the loop itself, 0 for its linear part alone).
    fn evaluate_given(&mut self, x: &[f64], signals: &[f64], channels: &[f64], constants: f64) {
        self.scratch.signals.clear();
        self.scratch.signals.extend_from_slice(signals);
        let mut at = 0;
        for mine in &mut self.scratch.channels {
            let c = mine.len();
            mine.copy_from_slice(&channels[at..at + c]);
            at += c;
        }
        for &b in &self.order {
            let block = &self.lp.blocks[b];
            for (i, f) in self.lp.feeds[b].iter().enumerate() {
                self.scratch.u[b][i] = match *f {
                    Feed::Block { block: s, output } => self.scratch.y[s][output],
                    Feed::Signal(k) => signals[k],
                    Feed::Constant(v) => v * constants,
                };
            }
            let xs = &x[self.offsets[b]..self.offsets[b + 1]];
            let Scratch {
                u,
                channels,
                w,
                z,
                y,
                ..
            } = &mut self.scratch;
            block.evaluate(xs, &u[b], &channels[b], &mut w[b], &mut z[b], &mut y[b]);
        }
        // Inputs fed by blocks evaluated later (no feedthrough: their outputs did not need
        // them) are read again now that every output is current.
        for (b, block) in self.lp.blocks.iter().enumerate() {
            for (i, f) in self.lp.feeds[b].iter().enumerate() {
                if let Feed::Block { block: s, output } = *f {
                    self.scratch.u[b][i] = self.scratch.y[s][output];
                }
            }
            let Scratch { u, channels, w, .. } = &mut self.scratch;
            block.network_inputs(&u[b], &channels[b], &mut w[b]);
        }
    }

    fn derivative(&self, x: &[f64], dx: &mut [f64]) {
        for (b, block) in self.lp.blocks.iter().enumerate() {
            let (from, to) = (self.offsets[b], self.offsets[b + 1]);
            block.derivative(&x[from..to], &self.scratch.w[b], &mut dx[from..to]);
        }
    }

    /// What enters every line (blocks and lines in order), after an evaluation.
    fn entering(&self, out: &mut Vec<f64>) {
        out.clear();
        for (b, block) in self.lp.blocks.iter().enumerate() {
            for line in block.lines() {
                out.extend(line.sources.iter().map(|s| match s {
                    Source::Input(i) => self.scratch.w[b][*i],
                    Source::Output(k) => self.scratch.z[b][*k],
                }));
            }
        }
    }

    /// The loop as one linear map of v = [x; signals; channels; 1]: the state derivative,
    /// what enters the lines and the probes (every block is linear, so the map's columns are
    /// its values on the unit vectors).
    fn linearize(&mut self, signals: usize, probes: &[Probe]) -> Linear {
        let n = self.offsets.last().copied().unwrap_or(0);
        let c: usize = self.scratch.channels.iter().map(Vec::len).sum();
        let cols = n + signals + c + 1;
        let mut lines_len = 0;
        let mut entering = Vec::new();
        let mut dx = vec![0.0; n];
        let (mut m_dx, mut m_in, mut m_probe) = (Vec::new(), Vec::new(), Vec::new());
        for k in 0..cols {
            let mut v = vec![0.0; cols];
            v[k] = 1.0;
            let (x, rest) = v.split_at(n);
            let (sig, rest) = rest.split_at(signals);
            let (ch, one) = rest.split_at(c);
            self.evaluate_given(x, sig, ch, one[0]);
            self.derivative(x, &mut dx);
            self.entering(&mut entering);
            lines_len = entering.len();
            m_dx.push(dx.clone());
            m_in.push(entering.clone());
            m_probe.push(probes.iter().map(|p| self.probe(p)).collect::<Vec<_>>());
        }
        let row_major = |columns: &[Vec<f64>], rows: usize| {
            let mut out = vec![0.0; rows * cols];
            for (k, col) in columns.iter().enumerate() {
                for (r, v) in col.iter().enumerate() {
                    out[r * cols + k] = *v;
                }
            }
            out
        };
        let mut linear = Linear {
            cols,
            states: n,
            signals,
            channels: c,
            dx: row_major(&m_dx, n),
            entering: row_major(&m_in, lines_len),
            lines_len,
            probes: row_major(&m_probe, probes.len()),
            probe_count: probes.len(),
        };
        linear.eliminate_instant_lines(self.lp);
        linear
    }

    fn probe(&self, p: &Probe) -> f64 {
        match *p {
            Probe::Output { block, output } => self.scratch.y[block][output],
            Probe::Input { block, input } => self.scratch.u[block][input],
            Probe::Signal(k) => self.scratch.signals[k],
        }
    }
}

/// The loop as one linear map (see [`Machine::linearize`]), row-major matrices over
/// v = [x; signals; channels; 1].
struct Linear {
    cols: usize,
    states: usize,
    signals: usize,
    channels: usize,
    dx: Vec<f64>,
    entering: Vec<f64>,
    lines_len: usize,
    probes: Vec<f64>,
    probe_count: usize,
}

impl Linear {
    /// Lines without dead time carry their sources at the same instant: their channels are
    /// solved from c_Z = E_ZR v_R + E_ZZ c_Z and substituted into every row, so nothing looks
    /// them up in a history (which would lag by an interval).
    fn eliminate_instant_lines(&mut self, lp: &Loop) {
        let base = self.states + self.signals;
        let mut zero = Vec::new();
        let mut at = 0;
        for b in &lp.blocks {
            for line in b.lines() {
                let c = line.sources.len();
                if line.delay == 0.0 {
                    zero.extend(at..at + c);
                }
                at += c;
            }
        }
        if zero.is_empty() {
            return;
        }
        let k = zero.len();
        let cols = self.cols;
        // Entering rows and channel columns line up: channel j is entering row j.
        let e_zz = DMatrix::from_fn(k, k, |r, q| self.entering[zero[r] * cols + base + zero[q]]);
        let e_zr = DMatrix::from_fn(k, cols, |r, q| {
            if (base..base + self.channels).contains(&q) && zero.contains(&(q - base)) {
                0.0
            } else {
                self.entering[zero[r] * cols + q]
            }
        });
        let Some(inverse) = (DMatrix::identity(k, k) - e_zz).try_inverse() else {
            return;
        };
        let gain = inverse * e_zr;
        let substitute = |m: &mut Vec<f64>, rows: usize| {
            for r in 0..rows {
                let mz: Vec<f64> = zero.iter().map(|z| m[r * cols + base + z]).collect();
                for z in &zero {
                    m[r * cols + base + z] = 0.0;
                }
                for q in 0..cols {
                    let add: f64 = (0..k).map(|zi| mz[zi] * gain[(zi, q)]).sum();
                    m[r * cols + q] += add;
                }
            }
        };
        let (n, l, p) = (self.states, self.lines_len, self.probe_count);
        substitute(&mut self.dx, n);
        substitute(&mut self.entering, l);
        substitute(&mut self.probes, p);
    }
}

/// The run's state besides x: the lines' histories and the layout of v.
struct Runner<'a> {
    linear: Linear,
    /// The joined loop's matrices (mostly zeros: each block's rows touch only its own
    /// states and inputs).
    dx: Rows,
    entering: Rows,
    probes: Rows,
    /// Adjacent lines with one dead time, as (delay, their channels), in order; lines
    /// without dead time are solved instantly and not looked up.
    groups: Vec<(f64, std::ops::Range<usize>)>,
    cursors: Vec<Cursor>,
    history: History,
    entering_values: Vec<f64>,
    signal: &'a dyn Fn(usize, f64) -> f64,
    /// Whether signal k is constant between the `breaks` (see [`simulate_with`]).
    held: Vec<bool>,
    /// The breakpoints, sorted.
    breaks: Vec<f64>,
    /// The span [from, to) of the held signals' values in `v` (empty: none).
    held_span: (f64, f64),
    v: Vec<f64>,
    quadratures: &'a [Quadrature],
    probe_values: Vec<f64>,
    /// The time of the signals in `v` (NaN: none).
    signals_at: f64,
    /// The time of the delayed channels in `v` (NaN: none).
    delayed_at: f64,
}

impl Runner<'_> {
    /// Fills v for time `t` (signals at `t`, delayed channels at t − θ) and state `x`. The
    /// signals are kept from the last fill when it was at the same time (the last two stages
    /// of a step share theirs, and a step starts where the last ended), the delayed channels
    /// too when no history sample came since.
    fn fill(&mut self, t: f64, x: &[f64]) {
        let l = &self.linear;
        self.v[..l.states].copy_from_slice(x);
        if self.signals_at.to_bits() != t.to_bits() {
            let (from, to) = self.held_span;
            let reuse = from <= t && t < to;
            for k in 0..l.signals {
                if !(reuse && self.held[k]) {
                    self.v[l.states + k] = (self.signal)(k, t);
                }
            }
            if !reuse {
                self.held_span = span_between(&self.breaks, t);
            }
            self.signals_at = t;
        }
        if self.delayed_at.to_bits() != t.to_bits() {
            let base = l.states + l.signals;
            for ((delay, channels), cursor) in self.groups.iter().zip(&mut self.cursors) {
                let out = &mut self.v[base + channels.start..base + channels.end];
                self.history.at(t - delay, channels.clone(), cursor, out);
            }
            self.delayed_at = t;
        }
        self.v[l.cols - 1] = 1.0;
    }

    fn derivative(&mut self, t: f64, x: &[f64], dx: &mut [f64]) {
        let n = self.linear.states;
        self.fill(t, &x[..n]);
        self.dx.product(&self.v, &mut dx[..n]);
        if self.quadratures.is_empty() {
            return;
        }
        self.probes.product(&self.v, &mut self.probe_values);
        let values = &self.probe_values;
        Quadrature::integrands(self.quadratures, t, |p| values[p], &mut dx[n..]);
    }

    /// Records what enters the lines at `t` and returns the probes (after [`Runner::fill`]).
    fn record(&mut self, t: f64) -> Vec<f64> {
        let l = &self.linear;
        self.entering.product(&self.v, &mut self.entering_values);
        self.history.push(t, &self.entering_values);
        // A new sample can change the interpolation near it.
        self.delayed_at = f64::NAN;
        let mut probes = vec![0.0; l.probe_count];
        self.probes.product(&self.v, &mut probes);
        probes
    }
}

/// Blocks in an order where every block comes after those feeding it through direct
/// feedthrough; an algebraic loop is an error.
fn evaluation_order(lp: &Loop) -> Result<Vec<usize>, ReferenceError> {
    feedthrough_order(
        &lp.feeds,
        |b| lp.blocks[b].outputs(),
        |b, k, i| lp.blocks[b].feedthrough(k, i),
    )
}

/// Blocks in an order where every block comes after those feeding it through direct
/// feedthrough (`outputs(b)` outputs; `feedthrough(b, k, i)`: output k of block b depends on
/// its input i at once); an algebraic loop is an error.
pub(crate) fn feedthrough_order(
    feeds: &[Vec<Feed>],
    outputs: impl Fn(usize) -> usize,
    feedthrough: impl Fn(usize, usize, usize) -> bool,
) -> Result<Vec<usize>, ReferenceError> {
    let n = feeds.len();
    // Block b needs block s first when an input of b fed by s reaches an output of b at once.
    let depends = |b: usize, s: usize| {
        feeds[b].iter().enumerate().any(|(i, f)| {
            matches!(f, Feed::Block { block, .. } if *block == s)
                && (0..outputs(b)).any(|k| feedthrough(b, k, i))
        })
    };
    let mut order = Vec::with_capacity(n);
    let mut placed = vec![false; n];
    while order.len() < n {
        let next =
            (0..n).find(|&b| !placed[b] && (0..n).all(|s| s == b || placed[s] || !depends(b, s)));
        match next {
            Some(b) => {
                placed[b] = true;
                order.push(b);
            }
            None => {
                return Err(ReferenceError::Invalid(
                    "the blocks form an algebraic loop (direct feedthrough all around)".into(),
                ))
            }
        }
    }
    Ok(order)
}

/// The intervals a run is integrated over, one after the other: each ends at the next jump
/// or quadrature window end and is at most `spacing` long. The last two before such an end
/// share what is left when it is less than two spacings: every interval end is a history
/// sample, and a sliver of an interval (t stepping by `spacing` misses an end by a rounding)
/// would put two samples almost on top of each other, where the interpolation's weights are
/// huge and opposite and cancel the values' digits.
pub(crate) struct Intervals {
    /// (time, is a jump), sorted.
    ends: Vec<(f64, bool)>,
    next: usize,
    spacing: f64,
    stop: f64,
}

impl Intervals {
    /// Intervals over (start, stop] with `jumps` (those outside are ignored) and the ends of
    /// the `quadratures`' windows inside (start, stop).
    pub(crate) fn new(
        jumps: &[f64],
        quadratures: &[Quadrature],
        start: f64,
        stop: f64,
        spacing: f64,
    ) -> Self {
        let mut ends: Vec<(f64, bool)> = jumps
            .iter()
            .filter(|t| **t > start && **t <= stop)
            .map(|t| (*t, true))
            .chain(
                quadratures
                    .iter()
                    .flat_map(|q| [q.from, q.to])
                    .filter(|t| *t > start && *t < stop)
                    .map(|t| (t, false)),
            )
            .collect();
        ends.sort_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)));
        // A window end at a jump is that jump.
        ends.dedup_by(|later, earlier| later.0 == earlier.0);
        Self {
            ends,
            next: 0,
            spacing,
            stop,
        }
    }

    /// The end of the interval that starts at `t`, and whether a jump is there (so the
    /// left limit is to be recorded).
    pub(crate) fn after(&mut self, t: f64) -> (f64, bool) {
        while self.next < self.ends.len() && self.ends[self.next].0 <= t {
            self.next += 1;
        }
        let boundary = self
            .ends
            .get(self.next)
            .map_or(self.stop, |e| e.0)
            .min(self.stop);
        let remaining = boundary - t;
        let end = if remaining <= self.spacing * (1.0 + 1e-9) {
            boundary
        } else if remaining < 2.0 * self.spacing {
            t + 0.5 * remaining
        } else {
            t + self.spacing
        };
        let jump = self.ends.get(self.next).is_some_and(|e| e.0 == end && e.1);
        (end, jump)
    }
}

impl Quadrature {
    /// The integrands (|e|, e²) of every quadrature at `t`, zero outside its window, with
    /// e = probe(reference) − probe(signal); written pairwise into `out`.
    pub(crate) fn integrands(
        quadratures: &[Quadrature],
        t: f64,
        probe: impl Fn(usize) -> f64,
        out: &mut [f64],
    ) {
        for (k, q) in quadratures.iter().enumerate() {
            let e = probe(q.reference) - probe(q.signal);
            let inside = t >= q.from && t <= q.to;
            out[2 * k] = if inside { e.abs() } else { 0.0 };
            out[2 * k + 1] = if inside { e * e } else { 0.0 };
        }
    }
}

/// A zero-crossing search ends when its bracket is narrower than this fraction of the
/// interval: the kink of |e| then left inside the piece before it costs at most about
/// |ė|·w² of ∫|e| (w the bracket width), far below the tolerance.
const CROSSING_WIDTH: f64 = 1e-4;
/// The same on the interpolant of a step, where a trial costs no integration.
const INTERPOLATED_WIDTH: f64 = 1e-9;
/// Most regula falsi iterations of one zero-crossing search.
const CROSSING_ITERATIONS: usize = 60;

/// One integration over part of an interval (the signals are evaluated no later than the
/// interval's `last` instant, the left limit at its end).
struct Piece<'a> {
    integrator: &'a mut Dop853,
    tolerance: &'a Tolerance,
    /// The components under error control: all but the ∫|e| quadratures, whose kinks the
    /// crossings take out of every piece (between them |e| is as smooth as the state).
    controlled: &'a [bool],
    last: f64,
}

impl Piece<'_> {
    fn run(
        &mut self,
        r: &mut Runner,
        x: &mut [f64],
        from: f64,
        to: f64,
        first_step: f64,
    ) -> Result<Stats, (f64, IntegrationError)> {
        let last = self.last;
        self.integrator
            .advance_controlled(
                |tau, xs, dx| r.derivative((from + tau).min(last), xs, dx),
                x,
                to - from,
                first_step,
                self.tolerance,
                self.controlled,
            )
            .map_err(|e| (from, e))
    }

    /// The interpolant of the run just made from `from`, if it was one step (see
    /// [`Dop853::prepare_dense`]).
    fn prepare_dense(&mut self, r: &mut Runner, from: f64) -> bool {
        let last = self.last;
        self.integrator
            .prepare_dense(|tau, xs, dx| r.derivative((from + tau).min(last), xs, dx))
    }
}

/// Where a regula falsi trial landed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    /// On the start's side of the sign change.
    Start,
    /// On the end's side.
    End,
    /// Exactly on the root.
    Root,
}

/// A regula falsi (Illinois) bracket of a sign change of f: f(a) has the start's sign, f(b)
/// the end's; an end kept twice in a row has the other's value halved.
struct Bracket {
    a: f64,
    fa: f64,
    b: f64,
    fb: f64,
    last: Side,
}

impl Bracket {
    fn new(a: f64, fa: f64, b: f64, fb: f64) -> Self {
        Self {
            a,
            fa,
            b,
            fb,
            last: Side::Root,
        }
    }

    fn width(&self) -> f64 {
        self.b - self.a
    }

    /// The next trial: the secant's root, or the midpoint where that falls outside.
    fn next(&self) -> f64 {
        let s = self.b - self.fb * (self.b - self.a) / (self.fb - self.fa);
        if s > self.a && s < self.b {
            s
        } else {
            0.5 * (self.a + self.b)
        }
    }

    /// Narrows the bracket with f(s) = `fs`.
    fn take(&mut self, s: f64, fs: f64) -> Side {
        if fs == 0.0 {
            self.b = s;
            return Side::Root;
        }
        let side = if (fs > 0.0) == (self.fb > 0.0) {
            (self.b, self.fb) = (s, fs);
            if self.last == Side::End {
                self.fa *= 0.5;
            }
            Side::End
        } else {
            (self.a, self.fa) = (s, fs);
            if self.last == Side::Start {
                self.fb *= 0.5;
            }
            Side::Start
        };
        self.last = side;
        side
    }
}

/// Splits the integration at the zero crossings of every quadrature's error e, so that
/// |e| is smooth within each piece the integrator takes: an eighth-order step across a
/// kink of |e| is off by far more than its error estimate shows. A sign change of e
/// between a piece's ends is located by regula falsi (Illinois) on e at the end of trial
/// integrations from the piece's start, and the integration restarts just past it.
struct Crossings<'a> {
    quadratures: &'a [Quadrature],
    /// e at the start of the current piece, at its end, at a trial end, at the best root.
    from: Vec<f64>,
    to: Vec<f64>,
    trial_e: Vec<f64>,
    found_e: Vec<f64>,
    root_e: Vec<f64>,
    /// The state at the start of the piece, at a trial end, at the earliest root so far and
    /// the root being searched.
    saved: Vec<f64>,
    trial: Vec<f64>,
    found: Vec<f64>,
    root: Vec<f64>,
    inside: Vec<bool>,
}

impl<'a> Crossings<'a> {
    fn new(quadratures: &'a [Quadrature], states: usize) -> Self {
        let q = quadratures.len();
        Self {
            quadratures,
            from: vec![0.0; q],
            to: vec![0.0; q],
            trial_e: vec![0.0; q],
            found_e: vec![0.0; q],
            root_e: vec![0.0; q],
            saved: vec![0.0; states],
            trial: vec![0.0; states],
            found: vec![0.0; states],
            root: vec![0.0; states],
            inside: vec![false; q],
        }
    }

    /// The errors at an interval's start, from the probes recorded there.
    fn start(&mut self, probes: &[f64]) {
        for (e, q) in self.from.iter_mut().zip(self.quadratures) {
            *e = probes[q.reference] - probes[q.signal];
        }
    }

    /// e of every quadrature at `t` for state `x`.
    fn errors(&self, r: &mut Runner, t: f64, x: &[f64], out: &mut [f64]) {
        let n = r.linear.states;
        r.fill(t, &x[..n]);
        r.probes.product(&r.v, &mut r.probe_values);
        for (e, q) in out.iter_mut().zip(self.quadratures) {
            *e = r.probe_values[q.reference] - r.probe_values[q.signal];
        }
    }

    /// Advances `x` over the interval (start, end), in pieces between the crossings.
    fn advance(
        &mut self,
        piece: &mut Piece,
        r: &mut Runner,
        x: &mut [f64],
        start: f64,
        end: f64,
        suggestion: &mut f64,
    ) -> Result<(), (f64, IntegrationError)> {
        for (inside, q) in self.inside.iter_mut().zip(self.quadratures) {
            *inside = start >= q.from && end <= q.to;
        }
        let mut from = start;
        loop {
            self.saved.copy_from_slice(x);
            *suggestion = piece.run(r, x, from, end, *suggestion)?.next_step;
            if self.quadratures.is_empty() {
                return Ok(());
            }
            let mut to_e = std::mem::take(&mut self.to);
            self.errors(r, piece.last, x, &mut to_e);
            self.to = to_e;
            let flips = |c: &Self, k: usize| c.inside[k] && c.from[k] * c.to[k] < 0.0;
            if !(0..self.quadratures.len()).any(|k| flips(self, k)) {
                return Ok(());
            }
            let dense = piece.prepare_dense(r, from);
            let mut earliest = f64::INFINITY;
            for k in 0..self.quadratures.len() {
                if !flips(self, k) {
                    continue;
                }
                let b = if dense {
                    self.root_on_interpolant(k, piece, r, from, end)
                } else {
                    self.root_of(k, piece, r, x, from, end, *suggestion)?
                };
                if b < earliest {
                    earliest = b;
                    if !dense {
                        self.found.copy_from_slice(&self.root);
                        self.found_e.copy_from_slice(&self.root_e);
                    }
                }
            }
            if dense {
                // The state at the root by integration (the interpolant's |e| integral
                // would include the kink).
                self.found.copy_from_slice(&self.saved);
                let mut found = std::mem::take(&mut self.found);
                let run = piece.run(r, &mut found, from, earliest, *suggestion);
                let mut found_e = std::mem::take(&mut self.found_e);
                if run.is_ok() {
                    self.errors(r, earliest, &found, &mut found_e);
                }
                self.found = found;
                self.found_e = found_e;
                run?;
            }
            x.copy_from_slice(&self.found);
            self.from.copy_from_slice(&self.found_e);
            from = earliest;
        }
    }

    /// Locates the crossing of quadrature `k`'s error in (from, end) on the interpolant of
    /// the one step that spans it: returns the end of the final bracket on the side of
    /// `end`.
    fn root_on_interpolant(
        &mut self,
        k: usize,
        piece: &Piece,
        r: &mut Runner,
        from: f64,
        end: f64,
    ) -> f64 {
        let span = end - from;
        let mut bracket = Bracket::new(from, self.from[k], end, self.to[k]);
        let mut trial = std::mem::take(&mut self.trial);
        let mut trial_e = std::mem::take(&mut self.trial_e);
        for _ in 0..CROSSING_ITERATIONS {
            if bracket.width() <= INTERPOLATED_WIDTH * span {
                break;
            }
            let s = bracket.next();
            piece.integrator.dense_at((s - from) / span, &mut trial);
            self.errors(r, s, &trial, &mut trial_e);
            if bracket.take(s, trial_e[k]) == Side::Root {
                break;
            }
        }
        self.trial = trial;
        self.trial_e = trial_e;
        bracket.b
    }

    /// Locates the crossing of quadrature `k`'s error in (from, end), whose ends' states are
    /// `saved` and `x_end`: returns the end of the final bracket on the side of `end` (its
    /// state into `root`, the errors there into `root_e`).
    #[allow(clippy::too_many_arguments)]
    fn root_of(
        &mut self,
        k: usize,
        piece: &mut Piece,
        r: &mut Runner,
        x_end: &[f64],
        from: f64,
        end: f64,
        first_step: f64,
    ) -> Result<f64, (f64, IntegrationError)> {
        let mut bracket = Bracket::new(from, self.from[k], end, self.to[k]);
        self.root.copy_from_slice(x_end);
        self.root_e.copy_from_slice(&self.to);
        for _ in 0..CROSSING_ITERATIONS {
            if bracket.width() <= CROSSING_WIDTH * (end - from) {
                break;
            }
            let s = bracket.next();
            self.trial.copy_from_slice(&self.saved);
            let mut trial = std::mem::take(&mut self.trial);
            let run = piece.run(r, &mut trial, from, s, first_step);
            let mut trial_e = std::mem::take(&mut self.trial_e);
            if run.is_ok() {
                self.errors(r, s, &trial, &mut trial_e);
            }
            self.trial = trial;
            self.trial_e = trial_e;
            run?;
            let side = bracket.take(s, self.trial_e[k]);
            if side != Side::Start {
                self.root.copy_from_slice(&self.trial);
                self.root_e.copy_from_slice(&self.trial_e);
            }
            if side == Side::Root {
                break;
            }
        }
        Ok(bracket.b)
    }
}

/// Most discontinuity times tracked; beyond them (incommensurate dead times in a loop with
/// feedthrough) the latest echoes are left to the integrator's error control.
const MAX_DISCONTINUITIES: usize = 50_000;

/// Times where some signal of the loop may jump or kink: the signal breakpoints and the
/// start, and every echo of them through any sum of dead times (a loop with feedthrough
/// carries a jump around it forever), earliest first, within (start, stop]; times closer
/// than 1e-12 of the horizon are one. At most [`MAX_DISCONTINUITIES`], the earliest kept.
fn discontinuities(lp: &Loop, settings: &Settings, breakpoints: &[f64]) -> Vec<f64> {
    use std::collections::BTreeMap;
    let delays: Vec<f64> = {
        let mut d: Vec<f64> = lp
            .blocks
            .iter()
            .flat_map(|b| b.lines().iter().map(|l| l.delay))
            .filter(|d| *d > 0.0)
            .collect();
        d.sort_by(f64::total_cmp);
        d.dedup();
        d
    };
    let (start, stop) = (settings.start, settings.stop);
    let quantum = (stop - start).abs().max(1.0) * 1e-12;
    let key = |t: f64| ((t - start) / quantum).round() as i64;
    // Pending times by key; each popped time is final (all dead times are positive) and
    // sends its echoes further on.
    let mut pending: BTreeMap<i64, f64> = BTreeMap::new();
    let mut seen = std::collections::HashSet::new();
    // The start is a discontinuity too: the lines' values before it need not match the
    // signals at it, and the mismatch arrives one dead time later.
    for t in breakpoints.iter().copied().chain([start]) {
        if t >= start && t <= stop && seen.insert(key(t)) {
            pending.insert(key(t), t);
        }
    }
    let mut all = Vec::new();
    while let Some((_, t)) = pending.pop_first() {
        if t > start {
            all.push(t);
        }
        if all.len() >= MAX_DISCONTINUITIES {
            break;
        }
        for d in &delays {
            let next = t + d;
            if next <= stop && seen.len() < 4 * MAX_DISCONTINUITIES && seen.insert(key(next)) {
                pending.insert(key(next), next);
            }
        }
    }
    all.dedup_by(|a, b| (*a - *b).abs() <= 2.0 * quantum);
    all
}

/// The span [from, to) between consecutive `breaks` (sorted) that holds `t`: from the last
/// break at or before `t` (−∞ if none) to the first after it (+∞ if none). A signal that
/// changes only at its breaks is constant on it.
pub fn span_between(breaks: &[f64], t: f64) -> (f64, f64) {
    let i = breaks.partition_point(|b| *b <= t);
    let from = i.checked_sub(1).map_or(f64::NEG_INFINITY, |j| breaks[j]);
    (from, breaks.get(i).copied().unwrap_or(f64::INFINITY))
}

/// Integrates `lp` from `settings.start` to `settings.stop` and returns the probes' samples:
/// at every history point (at most the spacing apart) and both one-sided values at every
/// discontinuity. `signal(k, t)` evaluates signal k; `breakpoints` are the times where a
/// signal or its slope jumps.
pub fn simulate(
    lp: &Loop,
    signal: &dyn Fn(usize, f64) -> f64,
    breakpoints: &[f64],
    probes: &[Probe],
    settings: &Settings,
) -> Result<Vec<Sample>, ReferenceError> {
    simulate_with(lp, signal, breakpoints, &[], probes, &[], settings).map(|r| r.samples)
}

/// As [`simulate`], also integrating the error integrals `quadratures` (their windows'
/// ends become interval boundaries). A signal k with `held[k]` true changes its value only
/// at times in `breakpoints` (a constant, a step, a sum of them: constant on each
/// [bᵢ, bᵢ₊₁)); it is evaluated once per such span instead of at every stage.
pub fn simulate_with(
    lp: &Loop,
    signal: &dyn Fn(usize, f64) -> f64,
    breakpoints: &[f64],
    held: &[bool],
    probes: &[Probe],
    quadratures: &[Quadrature],
    settings: &Settings,
) -> Result<Run, ReferenceError> {
    if let Some(q) = quadratures.iter().find(|q| {
        q.signal >= probes.len()
            || q.reference >= probes.len()
            || q.from.partial_cmp(&q.to).is_none_or(|o| o.is_gt())
    }) {
        return Err(ReferenceError::Invalid(format!(
            "quadrature over probes {} and {} on [{}, {}]: expected probes below {} and from <= to",
            q.signal,
            q.reference,
            q.from,
            q.to,
            probes.len()
        )));
    }
    if !(settings.start.is_finite() && settings.stop.is_finite() && settings.stop > settings.start)
    {
        return Err(ReferenceError::Invalid(format!(
            "start = {}, stop = {}: expected finite start < stop",
            settings.start, settings.stop
        )));
    }
    let mut m = Machine::new(lp)?;
    let span = settings.stop - settings.start;
    let min_delay = lp
        .blocks
        .iter()
        .flat_map(|b| b.lines().iter().map(|l| l.delay))
        .filter(|d| *d > 0.0)
        .fold(f64::INFINITY, f64::min);
    let fastest = lp
        .blocks
        .iter()
        .map(LtiBlock::fastest_time_constant)
        .fold(f64::INFINITY, f64::min);
    // 0.4 of the fastest time constant: the history's interpolation error on a decay
    // e^{−t/τ} is 2.4e-4·(Δ/τ)¹⁰ ≈ 3e-8 of it.
    let spacing = (0.4 * fastest)
        .min(span / 2000.0)
        .min(settings.spacing.unwrap_or(f64::INFINITY))
        .min(min_delay)
        .min(span);
    let jumps = discontinuities(lp, settings, breakpoints);
    let mut intervals = Intervals::new(&jumps, quadratures, settings.start, settings.stop, spacing);
    let signals = Probe::signal_count(&lp.feeds, probes);
    let linear = m.linearize(signals, probes);
    let n = linear.states;
    let mut x = vec![0.0; n + 2 * quadratures.len()];
    for (b, block) in lp.blocks.iter().enumerate() {
        x[m.offsets[b]..m.offsets[b + 1]].copy_from_slice(&block.x0);
    }
    let mut groups: Vec<(f64, std::ops::Range<usize>)> = Vec::new();
    let mut initial = Vec::new();
    for line in lp.blocks.iter().flat_map(|b| b.lines()) {
        let channels = initial.len()..initial.len() + line.sources.len();
        initial.extend_from_slice(&line.initial);
        match groups.last_mut() {
            Some((delay, range)) if *delay == line.delay && range.end == channels.start => {
                range.end = channels.end;
            }
            _ => groups.push((line.delay, channels)),
        }
    }
    groups.retain(|(delay, _)| *delay > 0.0);
    let cols = linear.cols;
    let probe_count = linear.probe_count;
    debug_assert_eq!(linear.channels, initial.len());
    let history = History {
        width: initial.len(),
        initial,
        ..History::default()
    };
    let mut r = Runner {
        dx: Rows::sparse(&linear.dx, cols),
        entering: Rows::sparse(&linear.entering, cols),
        probes: Rows::sparse(&linear.probes, cols),
        entering_values: vec![0.0; linear.lines_len],
        linear,
        cursors: groups.iter().map(|_| Cursor::default()).collect(),
        groups,
        history,
        signal,
        held: (0..signals).map(|k| held.get(k) == Some(&true)).collect(),
        breaks: {
            let mut b = breakpoints.to_vec();
            b.sort_by(f64::total_cmp);
            b
        },
        // With no signal held the span is everything, so that no fill looks for one.
        held_span: if (0..signals).any(|k| held.get(k) == Some(&true)) {
            (f64::NAN, f64::NAN)
        } else {
            (f64::NEG_INFINITY, f64::INFINITY)
        },
        v: vec![0.0; cols],
        quadratures,
        probe_values: vec![0.0; probe_count],
        signals_at: f64::NAN,
        delayed_at: f64::NAN,
    };
    let mut samples = Vec::new();
    let mut t = settings.start;
    r.fill(t, &x[..n]);
    let values = r.record(t);
    samples.push(Sample {
        t,
        left: false,
        values,
    });
    let mut integrator = Dop853::default();
    let mut suggestion = 0.0;
    let mut crossings = Crossings::new(quadratures, x.len());
    let controlled: Vec<bool> = (0..x.len()).map(|i| i < n || (i - n) % 2 == 1).collect();
    crossings.start(&samples[0].values);
    while t < settings.stop {
        let (end, jump) = intervals.after(t);
        let last = end.next_down();
        let mut piece = Piece {
            integrator: &mut integrator,
            tolerance: &settings.tolerance,
            controlled: &controlled,
            last,
        };
        crossings
            .advance(&mut piece, &mut r, &mut x, t, end, &mut suggestion)
            .map_err(|(t, error)| ReferenceError::Integration { t, error })?;
        t = end;
        if jump {
            // The left limit: signals and delayed values just before the jump.
            r.fill(last, &x[..n]);
            let values = r.record(t);
            samples.push(Sample {
                t,
                left: true,
                values,
            });
        }
        r.fill(t, &x[..n]);
        let values = r.record(t);
        crossings.start(&values);
        samples.push(Sample {
            t,
            left: false,
            values,
        });
    }
    let integrals = (0..quadratures.len())
        .map(|k| [x[n + 2 * k], x[n + 2 * k + 1]])
        .collect();
    Ok(Run { samples, integrals })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tf::TransferFunction;

    #[test]
    fn the_history_interpolates_a_sinusoid_sampled_twenty_times_a_period_to_1e_8() {
        // Two channels: sin and cos of 100 Hz over ten periods, sampled 20 times a period,
        // with a jump in the cosine channel at t = 0.05 (both sides recorded).
        let omega = 2.0 * std::f64::consts::PI * 100.0;
        let dt = 0.01 / 20.0;
        let jump = 0.05;
        let mut h = History {
            width: 2,
            initial: vec![0.0, 0.0],
            ..History::default()
        };
        let channel = |t: f64, after: bool| {
            let step = if after { 1.0 } else { 0.0 };
            [(omega * t).sin(), (omega * t).cos() + step]
        };
        for k in 0..=200 {
            let t = k as f64 * dt;
            if (t - jump).abs() < 1e-12 {
                h.push(jump, &channel(jump, false));
                h.push(jump, &channel(jump, true));
            } else {
                h.push(t, &channel(t, t > jump));
            }
        }
        let mut cursor = Cursor::default();
        let (mut worst, mut inside): (f64, f64) = (0.0, 0.0);
        let mut out = [0.0; 2];
        for k in 0..4000 {
            let s = 0.1 * (k as f64 + 0.5) / 4000.0;
            h.at(s, 0..2, &mut cursor, &mut out);
            let want = channel(s, s >= jump);
            let error = (out[0] - want[0]).abs().max((out[1] - want[1]).abs());
            worst = worst.max(error);
            // Five samples from either end of a smooth piece, the window is centred.
            if (s - jump).abs() > 5.0 * dt && s > 5.0 * dt && s < 0.1 - 5.0 * dt {
                inside = inside.max(error);
            }
            // One channel alone reads the same value.
            let mut single = [0.0];
            h.at(s, 1..2, &mut cursor, &mut single);
            assert_eq!(single[0], out[1], "at {s}");
        }
        // Degree 5 on the same samples is about 5e-6 off.
        assert!(inside < 1e-8, "error {inside:e} with centred windows");
        assert!(
            worst < 2e-7,
            "error {worst:e} next to the jump and the ends"
        );
        h.at(-1.0, 0..2, &mut cursor, &mut out);
        assert_eq!(
            out,
            [0.0, 0.0],
            "the initial values before the first sample"
        );
    }

    #[test]
    fn a_lookup_near_the_newest_sample_widens_its_window_as_samples_arrive() {
        // A cubic is interpolated exactly by any window of four or more samples; near the
        // newest sample the window is one-sided and short, and must take in the samples
        // recorded after the first lookup (a kept window would stay at two samples).
        let cubic = |t: f64| t * t * t - 2.0 * t;
        let mut h = History {
            width: 1,
            initial: vec![0.0],
            ..History::default()
        };
        let mut cursor = Cursor::default();
        let mut out = [0.0];
        h.push(0.0, &[cubic(0.0)]);
        h.push(0.1, &[cubic(0.1)]);
        h.at(0.05, 0..1, &mut cursor, &mut out);
        let linear = 0.5 * (cubic(0.0) + cubic(0.1));
        assert!((out[0] - linear).abs() < 1e-15, "two samples: {}", out[0]);
        for k in 2..12 {
            let t = 0.1 * k as f64;
            h.push(t, &[cubic(t)]);
        }
        h.at(0.05, 0..1, &mut cursor, &mut out);
        assert!(
            (out[0] - cubic(0.05)).abs() < 1e-14,
            "twelve samples: {}",
            out[0]
        );
        let mut fresh = [0.0];
        h.at(0.05, 0..1, &mut Cursor::default(), &mut fresh);
        assert_eq!(out, fresh, "a kept window reads as a fresh one");
    }

    #[test]
    fn intervals_end_on_every_boundary_and_leave_no_sliver_before_it() {
        // Spacing 0.1; a jump 1e-6 past a whole number of spacings (where t + spacing would
        // leave a 1e-6 sliver), one a rounding past one, a window end, and the stop.
        let jumps = [0.3 + 1e-6, 0.6 + 1e-15, 0.95];
        let window = [Quadrature {
            signal: 0,
            reference: 1,
            from: 0.0,
            to: 1.23,
        }];
        let (spacing, stop) = (0.1, 1.5);
        let mut intervals = Intervals::new(&jumps, &window, 0.0, stop, spacing);
        let mut t = 0.0;
        let mut ends = Vec::new();
        while t < stop {
            let (end, jump) = intervals.after(t);
            assert!(end > t && end - t <= spacing * (1.0 + 1e-9), "({t}, {end})");
            ends.push((end, jump));
            t = end;
        }
        for (boundary, is_jump) in [
            (jumps[0], true),
            (jumps[1], true),
            (0.95, true),
            (1.23, false),
        ] {
            assert!(
                ends.contains(&(boundary, is_jump)),
                "{boundary} ({is_jump}) is an end: {ends:?}"
            );
        }
        assert_eq!(ends.last(), Some(&(stop, false)));
        // No two boundaries are closer than half a spacing here, so no interval is either.
        let mut from = 0.0;
        for (end, _) in &ends {
            assert!(
                end - from >= 0.5 * spacing * (1.0 - 1e-9),
                "({from}, {end}) is a sliver: {ends:?}"
            );
            from = *end;
        }
    }

    fn lag(k: f64, t: f64) -> StateSpace {
        TransferFunction::new("G", &[k], &[t, 1.0], 0.0)
            .unwrap()
            .realize()
    }

    fn settings(stop: f64) -> Settings {
        Settings {
            start: 0.0,
            stop,
            tolerance: Tolerance {
                rtol: 1e-11,
                atol: 1e-13,
                max_steps: 1_000_000,
            },
            spacing: None,
        }
    }

    #[test]
    fn a_lag_with_dead_time_in_a_loop_matches_the_method_of_steps_by_hand() {
        // y' = (−y + k e(t − θ))/T with e = r − y, r a unit step at 0: y = 0 on [0, θ] and
        // y(t) = k (1 − e^{−(t−θ)/T}) on [θ, 2θ] (e = 1 there, since y(t − θ) = 0).
        let (k, t_c, theta) = (2.0, 3.0, 1.0);
        let net = lag(k, t_c);
        // The delay on the input: a line carrying the network's external input.
        let n = net.states();
        let mut b = DMatrix::zeros(n, 2);
        b.column_mut(1).copy_from(&net.b.column(0));
        let system = StateSpace {
            b,
            d: DMatrix::zeros(1, 2),
            ..net
        };
        let block = LtiBlock::new(
            system,
            vec![0.0; n],
            DMatrix::identity(1, 1),
            DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
            vec![Line {
                delay: theta,
                sources: vec![Source::Input(0)],
                initial: vec![0.0],
            }],
        )
        .unwrap();
        // Error block: e = r − y as a static block with no states.
        let error = LtiBlock::new(
            StateSpace {
                a: DMatrix::zeros(0, 0),
                b: DMatrix::zeros(0, 2),
                c: DMatrix::zeros(1, 0),
                d: DMatrix::from_row_slice(1, 2, &[1.0, -1.0]),
            },
            vec![],
            DMatrix::identity(2, 2),
            DMatrix::from_row_slice(1, 3, &[1.0, 0.0, 0.0]),
            vec![],
        )
        .unwrap();
        let lp = Loop {
            blocks: vec![block, error],
            feeds: vec![
                vec![Feed::Block {
                    block: 1,
                    output: 0,
                }],
                vec![
                    Feed::Signal(0),
                    Feed::Block {
                        block: 0,
                        output: 0,
                    },
                ],
            ],
        };
        let probes = [Probe::Output {
            block: 0,
            output: 0,
        }];
        let s = simulate(
            &lp,
            &|_, t| if t >= 0.0 { 1.0 } else { 0.0 },
            &[],
            &probes,
            &settings(2.0),
        )
        .unwrap();
        for sample in &s {
            let t = sample.t;
            let want = if t <= theta {
                0.0
            } else {
                k * (1.0 - (-(t - theta) / t_c).exp())
            };
            assert!(
                (sample.values[0] - want).abs() < 1e-9,
                "t = {t}: {} vs {want}",
                sample.values[0]
            );
        }
        // The error integrals along the run, over [0.5, 2θ] with e = 1 − y: ∫|e| and ∫e²
        // by hand from the closed form (e = 1 on [0.5, θ], 1 − k(1 − e^{−(t−θ)/T}) after).
        let ones = [probes[0], Probe::Input { block: 1, input: 0 }];
        let run = simulate_with(
            &lp,
            &|_, t| if t >= 0.0 { 1.0 } else { 0.0 },
            &[],
            &[],
            &ones,
            &[Quadrature {
                signal: 0,
                reference: 1,
                from: 0.5,
                to: 2.0 * theta,
            }],
            &settings(2.5),
        )
        .unwrap();
        // The same reference read from its signal (no block input needed): the same run.
        let quadrature = [Quadrature {
            signal: 0,
            reference: 1,
            from: 0.5,
            to: 2.0 * theta,
        }];
        let step_or = |k: usize, t: f64| match k {
            0 if t >= 0.0 => 1.0,
            0 => 0.0,
            _ => 3.0,
        };
        let direct = [probes[0], Probe::Signal(0), Probe::Signal(1)];
        let read = simulate_with(
            &lp,
            &step_or,
            &[],
            &[],
            &direct,
            &quadrature,
            &settings(2.5),
        )
        .unwrap();
        assert_eq!(read.integrals, run.integrals);
        for (a, b) in read.samples.iter().zip(&run.samples) {
            assert_eq!(a.values[..2], b.values[..2], "t = {}", a.t);
            // A signal no block is fed by is evaluated for its probe.
            assert_eq!(a.values[2], 3.0);
        }
        let e = |t: f64| 1.0 - k * (1.0 - (-(t - theta) / t_c).exp());
        // e crosses zero at t* = θ + T ln 2 (k = 2): |e| splits there.
        let crossing = theta + t_c * 2f64.ln();
        let fine = |f: &dyn Fn(f64) -> f64, a: f64, b: f64| {
            let n = 20_000;
            let h = (b - a) / n as f64;
            // Simpson's rule on a smooth piece.
            (0..=n)
                .map(|i| {
                    let w = if i == 0 || i == n {
                        1.0
                    } else if i % 2 == 1 {
                        4.0
                    } else {
                        2.0
                    };
                    w * f(a + i as f64 * h)
                })
                .sum::<f64>()
                * h
                / 3.0
        };
        let (lo, hi) = (theta, 2.0 * theta);
        let iae = (theta - 0.5)
            + if crossing < hi {
                fine(&|t| e(t).abs(), lo, crossing) + fine(&|t| e(t).abs(), crossing, hi)
            } else {
                fine(&|t| e(t).abs(), lo, hi)
            };
        let ise = (theta - 0.5) + fine(&|t| e(t) * e(t), lo, hi);
        let [got_iae, got_ise] = run.integrals[0];
        assert!((got_iae - iae).abs() < 1e-8, "IAE {got_iae} vs {iae}");
        assert!((got_ise - ise).abs() < 1e-8, "ISE {got_ise} vs {ise}");
        // On [2θ, 3θ]: y' = (−y + k (1 − y(t − θ)))/T, solved against a fine Euler-free check
        // (the closed form of the second interval).
        let s = simulate(&lp, &|_, _| 1.0, &[], &probes, &settings(3.0)).unwrap();
        let a = 1.0 / t_c;
        let y2 = |t: f64| {
            // y(t) = k(1 − e^{−a(t−θ)}) on [θ, 2θ]; on [2θ, 3θ] with σ = t − 2θ:
            // y = e^{−aσ} y(2θ) + ∫₀^σ e^{−a(σ−v)} a k (1 − k(1 − e^{−a v})) dv.
            let y_2 = k * (1.0 - (-a * theta).exp());
            let sigma = t - 2.0 * theta;
            let e = (-a * sigma).exp();
            e * y_2 + k * (1.0 - k) * (1.0 - e) + k * k * a * sigma * e
        };
        let last = s.last().unwrap();
        assert!(
            (last.values[0] - y2(3.0)).abs() < 1e-8,
            "{} vs {}",
            last.values[0],
            y2(3.0)
        );
    }

    #[test]
    fn a_span_between_breaks_starts_at_a_break_and_ends_before_the_next() {
        let inf = f64::INFINITY;
        let breaks = [1.0, 2.0];
        assert_eq!(span_between(&breaks, 0.5), (-inf, 1.0));
        assert_eq!(span_between(&breaks, 1.0), (1.0, 2.0));
        assert_eq!(span_between(&breaks, 1.999), (1.0, 2.0));
        assert_eq!(span_between(&breaks, 2.0), (2.0, inf));
        assert_eq!(span_between(&[], 7.0), (-inf, inf));
    }

    #[test]
    fn a_held_signal_is_evaluated_once_a_span_with_the_same_run_bit_for_bit() {
        // Signal 0 steps from 1 to 3 at t = 1 (held between its breakpoints); signal 1 is a
        // sine (evaluated at every stage either way).
        let lp = Loop {
            blocks: vec![
                LtiBlock::plain(lag(2.0, 0.3), vec![0.0], vec![]).unwrap(),
                LtiBlock::plain(lag(1.0, 0.05), vec![0.0], vec![]).unwrap(),
            ],
            feeds: vec![vec![Feed::Signal(0)], vec![Feed::Signal(1)]],
        };
        let evaluations = std::cell::Cell::new(0usize);
        let signal = |k: usize, t: f64| match k {
            0 => {
                evaluations.set(evaluations.get() + 1);
                if t >= 1.0 {
                    3.0
                } else {
                    1.0
                }
            }
            _ => (40.0 * t).sin(),
        };
        let probes = [
            Probe::Input { block: 0, input: 0 },
            Probe::Output {
                block: 1,
                output: 0,
            },
        ];
        let quadrature = [Quadrature {
            signal: 0,
            reference: 1,
            from: 0.0,
            to: 2.0,
        }];
        let run = |held: &[bool]| {
            evaluations.set(0);
            let r = simulate_with(
                &lp,
                &signal,
                &[1.0],
                held,
                &probes,
                &quadrature,
                &settings(2.0),
            )
            .unwrap();
            (r, evaluations.get())
        };
        let (every, every_count) = run(&[]);
        let (held, held_count) = run(&[true, false]);
        assert_eq!(held.integrals, every.integrals);
        assert_eq!(held.samples, every.samples);
        let left = held
            .samples
            .iter()
            .find(|s| s.left)
            .expect("the jump's left limit");
        assert_eq!((left.t, left.values[0]), (1.0, 1.0));
        // Two spans, [0, 1) and [1, 2], and the left limit at the jump.
        assert!(held_count <= 3, "{held_count} evaluations");
        assert!(every_count > 100, "{every_count} evaluations");
    }

    #[test]
    fn an_error_crossing_zero_twenty_times_has_its_integrals_exact_to_1e_11() {
        // e = 0 − s(t) with s = sin 2πt + 0.3 on [0, 10]: |e| kinks twice a period. The
        // integrals from the antiderivatives, piece by piece between the roots of s.
        let lp = Loop {
            blocks: vec![
                LtiBlock::plain(lag(1.0, 0.5), vec![0.0], vec![]).unwrap(),
                LtiBlock::plain(lag(1.0, 0.5), vec![0.0], vec![]).unwrap(),
            ],
            feeds: vec![vec![Feed::Signal(0)], vec![Feed::Constant(0.0)]],
        };
        let w = 2.0 * std::f64::consts::PI;
        let s = |t: f64| (w * t).sin() + 0.3;
        let probes = [
            Probe::Input { block: 0, input: 0 },
            Probe::Input { block: 1, input: 0 },
        ];
        let settings = Settings {
            spacing: Some(1.0 / 40.0),
            tolerance: Tolerance {
                rtol: 1e-10,
                atol: 1e-12,
                max_steps: 1_000_000,
            },
            ..settings(10.0)
        };
        let run = simulate_with(
            &lp,
            &|_, t| s(t),
            &[],
            &[],
            &probes,
            &[Quadrature {
                signal: 0,
                reference: 1,
                from: 0.0,
                to: 10.0,
            }],
            &settings,
        )
        .unwrap();
        let f = |t: f64| -(w * t).cos() / w + 0.3 * t;
        let g = |t: f64| 0.59 * t - (2.0 * w * t).sin() / (4.0 * w) - 0.6 * (w * t).cos() / w;
        let a = (-0.3f64).asin().rem_euclid(2.0 * std::f64::consts::PI);
        let mut roots: Vec<f64> = (0..10)
            .flat_map(|k| {
                let base = k as f64;
                [
                    base + (std::f64::consts::PI - a).rem_euclid(w) / w,
                    base + a / w,
                ]
            })
            .collect();
        roots.sort_by(f64::total_cmp);
        let mut edges = vec![0.0];
        edges.extend(roots.iter().copied().filter(|t| *t > 0.0 && *t < 10.0));
        edges.push(10.0);
        assert_eq!(edges.len(), 22, "{edges:?}");
        let iae: f64 = edges.windows(2).map(|p| (f(p[1]) - f(p[0])).abs()).sum();
        let ise = g(10.0) - g(0.0);
        let [got_iae, got_ise] = run.integrals[0];
        assert!(
            (got_iae / iae - 1.0).abs() < 1e-11,
            "IAE {got_iae} vs {iae}"
        );
        assert!(
            (got_ise / ise - 1.0).abs() < 1e-11,
            "ISE {got_ise} vs {ise}"
        );
    }

    #[test]
    fn an_algebraic_loop_is_refused() {
        let gain = || {
            LtiBlock::new(
                StateSpace {
                    a: DMatrix::zeros(0, 0),
                    b: DMatrix::zeros(0, 1),
                    c: DMatrix::zeros(1, 0),
                    d: DMatrix::from_element(1, 1, 0.5),
                },
                vec![],
                DMatrix::identity(1, 1),
                DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
                vec![],
            )
            .unwrap()
        };
        let lp = Loop {
            blocks: vec![gain(), gain()],
            feeds: vec![
                vec![Feed::Block {
                    block: 1,
                    output: 0,
                }],
                vec![Feed::Block {
                    block: 0,
                    output: 0,
                }],
            ],
        };
        let e = simulate(&lp, &|_, _| 0.0, &[], &[], &settings(1.0)).unwrap_err();
        assert!(e.to_string().contains("algebraic loop"), "{e}");
    }
}
