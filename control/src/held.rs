//! A linear network with dead-time channels, advanced exactly between communication points.
//!
//! Inputs are held (or, with input derivatives, ramps) over a step; the network's delayed
//! inputs come from [`DelayLine`]s. A step is split at every switching instant of a delayed
//! signal, and each piece is advanced by the exact solution for its constant or ramped
//! inputs ([`Discretizer`]). Work buffers are allocated once, so a steady step allocates
//! nothing; outputs and their rates are cached for the instant and inputs they were computed
//! for.

use crate::history::DelayLine;
use crate::network::Network;
use crate::persist::{Persist, PersistError, Reader};
use crate::propagate::Discretizer;
use crate::rows::{row_major, Rows};
use crate::statespace::StateSpace;
use nalgebra::{DMatrix, DVector};

#[derive(Debug, Clone, Default)]
struct Work {
    /// Network inputs (external, then every line's channels).
    w: Vec<f64>,
    /// Their slopes.
    ws: Vec<f64>,
    /// Scratch for the discretizer.
    scratch: Vec<f64>,
    /// Sub-interval offsets of a step.
    offsets: Vec<f64>,
    /// Outputs.
    z: Vec<f64>,
    /// Output rates.
    zd: Vec<f64>,
    /// Whether some slope in `ws` is non-zero.
    ramp: bool,
    /// Whether an external input's slope in `ws` is non-zero (`w`, `ws` are then not the
    /// held inputs a held step can start from).
    external_ramp: bool,
    /// Whether a line's slope in `ws` is non-zero.
    lines_ramp: bool,
    /// Whether `z` holds the outputs for (`t`, `external`).
    cached: bool,
    t: f64,
    external: Vec<f64>,
    /// Whether `zd` holds the output rates for (`rates_t`, `rates_external`,
    /// `rates_slopes`).
    rates_cached: bool,
    rates_t: f64,
    rates_external: Vec<f64>,
    rates_slopes: Vec<f64>,
}

impl Work {
    /// Forgets the cached outputs and rates (the state or the lines changed).
    fn stale(&mut self) {
        self.cached = false;
        self.rates_cached = false;
    }

    /// Whether `z` holds the outputs for instant `t` and `external`.
    fn holds_outputs(&self, t: f64, external: &[f64]) -> bool {
        self.cached && self.t.to_bits() == t.to_bits() && same_bits(&self.external, external)
    }

    /// Whether `zd` holds the output rates for instant `t`, `external` and `slopes`.
    fn holds_rates(&self, t: f64, external: &[f64], slopes: &[f64]) -> bool {
        self.rates_cached
            && self.rates_t.to_bits() == t.to_bits()
            && same_bits(&self.rates_external, external)
            && same_bits(&self.rates_slopes, slopes)
    }
}

/// Whether `a` and `b` hold the same values, bit for bit.
fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// The bilinear (Tustin) discretization of a network at one sample period T, in the causal
/// realization x̃_{k+1} = A_d x̃_k + B_d w_k, z_k = C_d x̃_k + D_d w_k with M = I − A T/2,
/// A_d = M⁻¹(I + A T/2), B_d = M⁻¹ B T, C_d = C M⁻¹, D_d = D + C M⁻¹ B T/2; x̃ = M x − B T/2 w
/// relates it to the trapezoidal state x (x̃ = 0: the controller at rest with no past
/// inputs). Matrices row-major.
#[derive(Debug, Clone)]
struct Tustin {
    period: f64,
    ad: Rows,
    bd: Rows,
    cd: Rows,
    dd: Rows,
    m: Vec<f64>,
    /// B T/2, for the change of coordinates of a steady start.
    half_b: DMatrix<f64>,
}

impl Tustin {
    fn new(s: &StateSpace, period: f64) -> Option<Self> {
        let n = s.states();
        let m = DMatrix::identity(n, n) - &s.a * (0.5 * period);
        let inverse = m.clone().try_inverse()?;
        let ad = &inverse * (DMatrix::identity(n, n) + &s.a * (0.5 * period));
        let bd = &inverse * &s.b * period;
        let cd = &s.c * &inverse;
        let dd = &s.d + &cd * &s.b * (0.5 * period);
        let all = [&ad, &bd, &cd, &dd, &m];
        all.iter()
            .all(|x| x.iter().all(|v| v.is_finite()))
            .then(|| Self {
                period,
                ad: Rows::of(&ad),
                bd: Rows::of(&bd),
                cd: Rows::of(&cd),
                dd: Rows::of(&dd),
                m: row_major(&m),
                half_b: &s.b * (0.5 * period),
            })
    }
}

/// A [`Network`] whose inputs are `external` held (or ramped) signals followed by the
/// channels of one or more [`DelayLine`]s (one per distinct dead time, in order).
#[derive(Debug, Clone)]
pub struct HeldSystem {
    system: StateSpace,
    external: usize,
    x: Vec<f64>,
    lines: Vec<DelayLine>,
    disc: Discretizer,
    /// C·A and C·B: the output rates ż = C·A x + C·B w + D ẇ in p·(n + m) products instead
    /// of n·(n + m) + p·n.
    ca: Rows,
    cb: Rows,
    c: Rows,
    d: Rows,
    work: Work,
    /// The Tustin discretization in force (the state is then x̃), if any.
    tustin: Option<Tustin>,
}

impl HeldSystem {
    /// Wraps `network`, whose first `external` inputs are held signals and whose remaining
    /// inputs are the delayed channels of `line`; the state starts at zero.
    pub fn new(network: Network, external: usize, line: DelayLine) -> Self {
        Self::with_lines(network, external, vec![line])
    }

    /// As [`HeldSystem::new`] with several dead times: the delayed inputs are the channels of
    /// `lines` one after the other.
    pub fn with_lines(network: Network, external: usize, lines: Vec<DelayLine>) -> Self {
        let s = network.system;
        let (n, m, p) = (s.states(), s.inputs(), s.outputs());
        assert_eq!(
            m,
            external + lines.iter().map(DelayLine::channels).sum::<usize>(),
            "network inputs = external inputs + delayed channels"
        );
        let work = Work {
            w: vec![0.0; m],
            ws: vec![0.0; m],
            scratch: vec![0.0; n],
            offsets: Vec::with_capacity(8),
            z: vec![0.0; p],
            zd: vec![0.0; p],
            ramp: false,
            external_ramp: false,
            lines_ramp: false,
            cached: false,
            t: 0.0,
            external: vec![0.0; external],
            rates_cached: false,
            rates_t: 0.0,
            rates_external: vec![0.0; external],
            rates_slopes: vec![0.0; external],
        };
        Self {
            disc: Discretizer::new(s.a.clone(), s.b.clone()),
            ca: Rows::of(&(&s.c * &s.a)),
            cb: Rows::of(&(&s.c * &s.b)),
            c: Rows::of(&s.c),
            d: Rows::of(&s.d),
            system: s,
            external,
            x: vec![0.0; n],
            lines,
            work,
            tustin: None,
        }
    }

    /// Switches to the Tustin discretization at sample period `period` (state x̃ from now on:
    /// call it on a system at rest, or settle it afterwards), or back to the exact held
    /// propagation with None. Returns false, changing nothing, when I − A T/2 is singular.
    pub fn set_tustin(&mut self, period: Option<f64>) -> bool {
        match period {
            None => {
                self.tustin = None;
                true
            }
            Some(p) => match Tustin::new(&self.system, p) {
                Some(t) => {
                    self.tustin = Some(t);
                    self.work.stale();
                    true
                }
                None => false,
            },
        }
    }

    /// The Tustin outputs z_k = C_d x̃ + D_d w at sample instant `t` (the lines' values at
    /// `t`); the held outputs without a Tustin discretization.
    pub fn sample_outputs(&mut self, t: f64, external: &[f64]) -> &[f64] {
        if self.tustin.is_none() {
            return self.outputs(t, external);
        }
        self.fill_inputs(t, 0.0, 0.0, external, &[]);
        let tustin = self.tustin.as_ref().expect("checked above");
        let Work { w, z, .. } = &mut self.work;
        tustin.cd.product(&self.x, z);
        tustin.dd.add_product(w, z);
        self.work.stale();
        &self.work.z
    }

    /// Advances one sample period from sample instant `t` with `external` sampled there (the
    /// lines given their values from `t` on): x̃ ← A_d x̃ + B_d w with Tustin, the exact
    /// held propagation over the period otherwise.
    pub fn sample_advance(&mut self, t: f64, period: f64, external: &[f64]) {
        let Some(tustin) = &self.tustin else {
            self.advance(t, period, external, &[]);
            return;
        };
        debug_assert_eq!(tustin.period.to_bits(), period.to_bits());
        self.fill_inputs(t, 0.0, 0.0, external, &[]);
        let tustin = self.tustin.as_ref().expect("checked above");
        let Work { w, scratch, .. } = &mut self.work;
        tustin.ad.product(&self.x, scratch);
        tustin.bd.add_product(w, scratch);
        self.x.copy_from_slice(scratch);
        for line in &mut self.lines {
            line.prune(t + period);
        }
        self.work.stale();
    }

    /// The continuous-time form for reference solutions: the network with `extra` external
    /// inputs of no effect appended after its own (signals that only its lines carry), the
    /// current state, and the lines with `sources[l][c]` feeding channel c of line l (each
    /// line's values before the start are its current initial values).
    pub fn continuous(
        &self,
        extra: usize,
        sources: Vec<Vec<crate::continuous::Source>>,
    ) -> (StateSpace, Vec<f64>, Vec<crate::continuous::Line>) {
        let s = &self.system;
        let (n, p, e) = (s.states(), s.outputs(), self.external);
        let channels = s.inputs() - e;
        let widen = |m: &DMatrix<f64>, rows: usize| {
            let mut out = DMatrix::zeros(rows, e + extra + channels);
            out.view_mut((0, 0), (rows, e))
                .copy_from(&m.view((0, 0), (rows, e)));
            out.view_mut((0, e + extra), (rows, channels))
                .copy_from(&m.view((0, e), (rows, channels)));
            out
        };
        let system = StateSpace {
            a: s.a.clone(),
            b: widen(&s.b, n),
            c: s.c.clone(),
            d: widen(&s.d, p),
        };
        let lines = self
            .lines
            .iter()
            .zip(sources)
            .map(|(line, sources)| crate::continuous::Line {
                delay: line.delay(),
                sources,
                initial: line.initial().to_vec(),
            })
            .collect();
        (system, self.x.clone(), lines)
    }

    /// The lines' dead times and, per channel, the index of the recorded vector it keeps.
    pub fn line_layout(&self) -> Vec<(f64, Vec<usize>)> {
        self.lines
            .iter()
            .map(|l| (l.delay(), l.source_indices()))
            .collect()
    }

    /// The combined system.
    pub fn system(&self) -> &StateSpace {
        &self.system
    }

    /// Number of external inputs.
    pub fn external(&self) -> usize {
        self.external
    }

    /// Number of outputs.
    pub fn outputs_len(&self) -> usize {
        self.system.outputs()
    }

    /// As [`HeldSystem::retune`] with the matrices of `other`, which must also have the same
    /// dead times; returns false, changing nothing, otherwise.
    pub fn retune_like(&mut self, other: &HeldSystem) -> bool {
        let delays = |h: &HeldSystem| h.lines.iter().map(DelayLine::delay).collect::<Vec<_>>();
        if other.external != self.external || delays(other) != delays(self) {
            return false;
        }
        self.retune(Network {
            system: other.system.clone(),
        })
    }

    /// Replaces the matrices (a retuned design with the same structure), keeping the state
    /// and the dead-time records. Returns false, changing nothing, if the dimensions differ.
    pub fn retune(&mut self, network: Network) -> bool {
        let s = network.system;
        if s.states() != self.system.states()
            || s.inputs() != self.system.inputs()
            || s.outputs() != self.system.outputs()
        {
            return false;
        }
        self.disc.retune(s.a.clone(), s.b.clone());
        self.ca = Rows::of(&(&s.c * &s.a));
        self.cb = Rows::of(&(&s.c * &s.b));
        self.c = Rows::of(&s.c);
        self.d = Rows::of(&s.d);
        if let Some(t) = &self.tustin {
            match Tustin::new(&s, t.period) {
                Some(t) => self.tustin = Some(t),
                None => return false,
            }
        }
        self.system = s;
        self.work.stale();
        true
    }

    /// Fills the network inputs at `t + at` of the step [t, t + h): the external values
    /// (moved along their slopes) and every line's delayed channels. Returns whether any
    /// input ramps.
    fn fill_inputs(&mut self, t: f64, h: f64, at: f64, external: &[f64], slopes: &[f64]) -> bool {
        self.fill_external(at, external, slopes);
        let Work { w, ws, .. } = &mut self.work;
        let mut lines_ramp = false;
        let mut offset = self.external;
        for line in &self.lines {
            let c = line.channels();
            lines_ramp |= line.values_at(
                t,
                h,
                at,
                &mut w[offset..offset + c],
                &mut ws[offset..offset + c],
            );
            offset += c;
        }
        self.work.lines_ramp = lines_ramp;
        self.work.ramp = self.work.external_ramp || lines_ramp;
        self.work.ramp
    }

    /// The external inputs' part of [`HeldSystem::fill_inputs`] at `at` into the step; alone,
    /// at `at` = 0, when `w`, `ws` already hold the lines' values at that instant.
    fn fill_external(&mut self, at: f64, external: &[f64], slopes: &[f64]) {
        let Work {
            w,
            ws,
            ramp,
            external_ramp,
            lines_ramp,
            ..
        } = &mut self.work;
        *external_ramp = false;
        for (k, x) in external.iter().enumerate().take(self.external) {
            let s = slopes.get(k).copied().unwrap_or(0.0);
            w[k] = if s == 0.0 {
                *x
            } else {
                *external_ramp = true;
                x + s * at
            };
            ws[k] = s;
        }
        *ramp = *external_ramp || *lines_ramp;
    }

    /// The outputs at instant `t` for the current `external` inputs (cached: a second call
    /// with the same instant and inputs computes nothing).
    pub fn outputs(&mut self, t: f64, external: &[f64]) -> &[f64] {
        debug_assert_eq!(external.len(), self.external);
        if !self.work.holds_outputs(t, external) {
            self.fill_inputs(t, 0.0, 0.0, external, &[]);
            let Work { w, z, .. } = &mut self.work;
            self.c.product(&self.x, z);
            self.d.add_product(w, z);
            self.work.cached = true;
            self.work.t = t;
            self.work.external.copy_from_slice(external);
        }
        &self.work.z
    }

    /// The outputs at `t` as a new vector (for analysis and tests; allocates).
    pub fn outputs_vec(&self, t: f64, external: &[f64]) -> Vec<f64> {
        let mut copy = self.clone();
        copy.outputs(t, external).to_vec()
    }

    /// The time derivatives of the outputs at `t` for `external` inputs rising at
    /// `external_slopes` (empty: held): ż = C (A x + B w) + D ẇ, the delayed inputs' slopes
    /// included.
    pub fn output_rates(&mut self, t: f64, external: &[f64], external_slopes: &[f64]) -> &[f64] {
        if self.work.holds_rates(t, external, external_slopes) {
            return &self.work.zd;
        }
        // The outputs just computed for this instant and these inputs left the lines'
        // values at t in w, ws (anything that changes the lines or the state makes them
        // stale).
        if self.work.holds_outputs(t, external) {
            self.fill_external(0.0, external, external_slopes);
        } else {
            self.fill_inputs(t, 0.0, 0.0, external, external_slopes);
        }
        let Work { w, ws, zd, .. } = &mut self.work;
        self.ca.product(&self.x, zd);
        self.cb.add_product(w, zd);
        self.d.add_product(ws, zd);
        let work = &mut self.work;
        work.rates_t = t;
        work.rates_external.clear();
        work.rates_external.extend_from_slice(external);
        work.rates_slopes.clear();
        work.rates_slopes.extend_from_slice(external_slopes);
        work.rates_cached = true;
        &self.work.zd
    }

    /// Records that line `line` carries `values` rising at `slopes` (empty: held) from `t` on.
    pub fn record(&mut self, line: usize, t: f64, values: &[f64], slopes: &[f64]) {
        self.lines[line].record(t, values, slopes);
        if self.lines[line].delay() == 0.0 {
            // Without a dead time the record acts at once: cached outputs are stale.
            self.work.stale();
        }
    }

    /// Advances the state from `t` to `t + h` with `external` held or, with slopes, ramping
    /// (the lines must have been given their values from `t` on with [`HeldSystem::record`]).
    pub fn advance(&mut self, t: f64, h: f64, external: &[f64], external_slopes: &[f64]) {
        let mut offsets = std::mem::take(&mut self.work.offsets);
        offsets.clear();
        offsets.push(0.0);
        for line in &self.lines {
            line.breakpoints(t, h, &mut offsets);
        }
        if offsets.len() > 2 {
            offsets.sort_by(f64::total_cmp);
            offsets.dedup();
        }
        // The inputs at the step's start are those the outputs were computed with, when they
        // are cached for this instant and these held inputs, and no ramped evaluation (output
        // rates) has filled them since.
        let reuse = external_slopes.iter().all(|s| *s == 0.0)
            && !self.work.external_ramp
            && self.work.holds_outputs(t, external);
        for i in 0..offsets.len() {
            let at = offsets[i];
            let end = offsets.get(i + 1).copied().unwrap_or(h);
            let ramp = if i == 0 && reuse {
                self.work.ramp
            } else {
                self.fill_inputs(t, h, at, external, external_slopes)
            };
            let Work { w, ws, scratch, .. } = &mut self.work;
            self.disc
                .advance(&mut self.x, w, ramp.then_some(&ws[..]), end - at, scratch);
        }
        self.work.offsets = offsets;
        for line in &mut self.lines {
            line.prune(t + h);
        }
        self.work.stale();
    }

    /// Records `entering` (the held values that enter the single dead time from `t` on) and
    /// advances from `t` to `t + h` with `external` held.
    pub fn step(&mut self, t: f64, h: f64, external: &[f64], entering: &[f64]) {
        if !self.lines.is_empty() {
            self.record(0, t, entering, &[]);
        }
        self.advance(t, h, external, &[]);
    }

    /// As [`HeldSystem::step`] with one slice of held entering values per line.
    pub fn step_groups(&mut self, t: f64, h: f64, external: &[f64], entering: &[&[f64]]) {
        for (k, values) in entering.iter().enumerate() {
            self.record(k, t, values, &[]);
        }
        self.advance(t, h, external, &[]);
    }

    /// Sets the state to the equilibrium for the inputs held forever at `external` and every
    /// line's inputs at `delayed` (one vector per line, laid out as for `record`; the lines
    /// then forget their records and hold those values for all past time): x = −A⁻¹ B w. Returns false, changing nothing, when A is
    /// singular or the sizes do not fit.
    pub fn settle_with(&mut self, external: &[f64], delayed: &[f64]) -> bool {
        let width: usize = self.lines.iter().map(DelayLine::width).sum();
        if external.len() != self.external || delayed.len() != width {
            return false;
        }
        let mut w = DVector::zeros(self.system.inputs());
        w.as_mut_slice()[..self.external].copy_from_slice(external);
        let (mut from, mut to) = (0, self.external);
        for line in &self.lines {
            let mut held = line.clone();
            held.reset_to(&delayed[from..from + line.width()]);
            let c = line.channels();
            held.at_instant(0.0, &mut w.as_mut_slice()[to..to + c], &mut vec![0.0; c]);
            from += line.width();
            to += c;
        }
        let rhs = -(&self.system.b * &w);
        let x = if self.x.is_empty() {
            Some(DVector::zeros(0))
        } else {
            self.system.a.clone().lu().solve(&rhs)
        };
        let x = match (&self.tustin, x) {
            (Some(t), Some(x)) => {
                let m = DMatrix::from_row_slice(x.len(), x.len(), &t.m);
                Some(m * x - &t.half_b * &w)
            }
            (None, x) => x,
            (Some(_), None) => None,
        };
        match x {
            Some(x) if x.iter().all(|v| v.is_finite()) => {
                self.x.copy_from_slice(x.as_slice());
                let mut offset = 0;
                for line in &mut self.lines {
                    let width = line.width();
                    line.reset_to(&delayed[offset..offset + width]);
                    offset += width;
                }
                self.work.stale();
                true
            }
            _ => false,
        }
    }

    /// Moves the states from `offset` on by `scale`·`direction` (a re-initialization of one
    /// block, e.g. for a bumpless mode switch); the records and the other states stay.
    pub fn shift_state(&mut self, offset: usize, direction: &[f64], scale: f64) {
        for (x, d) in self.x[offset..offset + direction.len()]
            .iter_mut()
            .zip(direction)
        {
            *x += scale * d;
        }
        self.work.stale();
    }

    /// How output `row` changes per unit of [`HeldSystem::shift_state`] along `direction`
    /// from `offset`.
    pub fn output_sensitivity(&self, row: usize, offset: usize, direction: &[f64]) -> f64 {
        direction
            .iter()
            .enumerate()
            .map(|(j, d)| self.system.c[(row, offset + j)] * d)
            .sum()
    }

    /// Sets the state to the equilibrium for `external` held forever, x = −A⁻¹ B w (the
    /// matched initial condition of a filter bank). Only for systems without dead times and
    /// with an invertible A; returns false, changing nothing, otherwise.
    pub fn settle(&mut self, external: &[f64]) -> bool {
        self.lines.is_empty() && self.settle_with(external, &[])
    }

    /// The state vector.
    pub fn state(&self) -> &[f64] {
        &self.x
    }

    /// Whether every state is finite.
    pub fn is_finite(&self) -> bool {
        // 0·v is ±0 for a finite v and NaN otherwise: one sum, no branch per state.
        self.x.iter().map(|v| 0.0 * v).sum::<f64>() == 0.0
    }

    /// The dead-time lines.
    pub fn lines(&self) -> &[DelayLine] {
        &self.lines
    }
}

impl Persist for HeldSystem {
    fn save(&self, out: &mut Vec<f64>) {
        out.extend_from_slice(&self.x);
        for line in &self.lines {
            line.save(out);
        }
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        let x = input.finite(self.x.len(), "network state")?.to_vec();
        let mut lines = self.lines.clone();
        for line in &mut lines {
            line.load(input)?;
        }
        self.x = x;
        self.lines = lines;
        self.work.stale();
        Ok(())
    }
}
