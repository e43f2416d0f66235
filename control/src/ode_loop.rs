//! Loops of general blocks without dead times (the nonlinear plants, controllers and
//! observers of chapters 7-10) joined and integrated as one ODE: the continuous-time
//! reference of the nonlinear case studies, as [`crate::continuous`] is for the linear ones.
//!
//! Each block is ẋ = F(x, u), y = G(x, u). At every evaluation the blocks' outputs are
//! computed in an order where each block comes after those feeding it through direct
//! feedthrough, then every block's derivative from the complete inputs. The state (and the
//! error integrals of the [`Quadrature`]s) is integrated by the adaptive Dormand-Prince 5(4)
//! method, interval by interval between the signals' breakpoints.

use crate::continuous::{
    Feed, Intervals, Probe, Quadrature, ReferenceError, Run, Sample, Settings,
};
use crate::nonlinear::integrate::Integrator;

/// One block: ẋ = F(x, u), y = G(x, u).
pub trait Block {
    /// State dimension.
    fn states(&self) -> usize;
    /// Number of inputs.
    fn inputs(&self) -> usize;
    /// Number of outputs.
    fn outputs(&self) -> usize;
    /// The state at the start (before [`Block::start`]).
    fn initial(&self) -> Vec<f64>;
    /// Moves the start state for the inputs present at the start (filters at rest on their
    /// inputs, as the FMU does at its first instant). Default: unchanged.
    fn start(&self, _x: &mut [f64], _u: &[f64]) {}
    /// The outputs y = G(x, u).
    fn outputs_at(&self, x: &[f64], u: &[f64], y: &mut [f64]);
    /// The derivative ẋ = F(x, u).
    fn derivative(&self, x: &[f64], u: &[f64], dx: &mut [f64]);
    /// Whether output `output` depends on input `input` at the same instant.
    fn feedthrough(&self, output: usize, input: usize) -> bool;
}

/// Blocks and, per block input, what feeds it.
pub struct OdeLoop {
    /// The blocks.
    pub blocks: Vec<Box<dyn Block>>,
    /// feeds[b][i] feeds input i of block b.
    pub feeds: Vec<Vec<Feed>>,
}

struct Evaluator<'a> {
    lp: &'a OdeLoop,
    order: Vec<usize>,
    offsets: Vec<usize>,
    u: Vec<Vec<f64>>,
    y: Vec<Vec<f64>>,
    signals: Vec<f64>,
}

impl<'a> Evaluator<'a> {
    fn new(lp: &'a OdeLoop, probes: &[Probe]) -> Result<Self, ReferenceError> {
        if lp.feeds.len() != lp.blocks.len() {
            return Err(ReferenceError::Invalid(format!(
                "{} blocks but feeds for {}",
                lp.blocks.len(),
                lp.feeds.len()
            )));
        }
        for (b, (block, feeds)) in lp.blocks.iter().zip(&lp.feeds).enumerate() {
            if feeds.len() != block.inputs() {
                return Err(ReferenceError::Invalid(format!(
                    "block {b}: {} inputs but {} feeds",
                    block.inputs(),
                    feeds.len()
                )));
            }
            for f in feeds {
                match *f {
                    Feed::Block { block: s, output } => {
                        if s >= lp.blocks.len() || output >= lp.blocks[s].outputs() {
                            return Err(ReferenceError::Invalid(format!(
                                "block {b} is fed by output {output} of block {s}, which does not exist"
                            )));
                        }
                    }
                    Feed::Signal(_) | Feed::Constant(_) => {}
                }
            }
        }
        let order = crate::continuous::feedthrough_order(
            &lp.feeds,
            |b| lp.blocks[b].outputs(),
            |b, k, i| lp.blocks[b].feedthrough(k, i),
        )?;
        let mut offsets = vec![0];
        for b in &lp.blocks {
            offsets.push(offsets.last().copied().unwrap_or(0) + b.states());
        }
        Ok(Self {
            lp,
            order,
            offsets,
            u: lp.blocks.iter().map(|b| vec![0.0; b.inputs()]).collect(),
            y: lp.blocks.iter().map(|b| vec![0.0; b.outputs()]).collect(),
            signals: vec![0.0; Probe::signal_count(&lp.feeds, probes)],
        })
    }

    fn gather(&mut self, b: usize) {
        for (i, f) in self.lp.feeds[b].iter().enumerate() {
            self.u[b][i] = match *f {
                Feed::Block { block, output } => self.y[block][output],
                Feed::Signal(k) => self.signals[k],
                Feed::Constant(c) => c,
            };
        }
    }

    /// Every block's inputs and outputs at (t, x).
    fn evaluate(&mut self, t: f64, x: &[f64], signal: &dyn Fn(usize, f64) -> f64) {
        for (k, s) in self.signals.iter_mut().enumerate() {
            *s = signal(k, t);
        }
        for k in 0..self.order.len() {
            let b = self.order[k];
            self.gather(b);
            let xs = &x[self.offsets[b]..self.offsets[b + 1]];
            let (u, y) = (&self.u[b], &mut self.y[b]);
            self.lp.blocks[b].outputs_at(xs, u, y);
        }
        // Inputs through no feedthrough may have been read before their sources: again.
        for b in 0..self.lp.blocks.len() {
            self.gather(b);
        }
    }

    fn derivative(
        &mut self,
        t: f64,
        x: &[f64],
        dx: &mut [f64],
        signal: &dyn Fn(usize, f64) -> f64,
    ) {
        self.evaluate(t, x, signal);
        for (b, block) in self.lp.blocks.iter().enumerate() {
            let (a, e) = (self.offsets[b], self.offsets[b + 1]);
            block.derivative(&x[a..e], &self.u[b], &mut dx[a..e]);
        }
    }

    fn probe(&self, p: &Probe) -> f64 {
        match *p {
            Probe::Output { block, output } => self.y[block][output],
            Probe::Input { block, input } => self.u[block][input],
            Probe::Signal(k) => self.signals[k],
        }
    }
}

/// Integrates `lp` from `settings.start` to `settings.stop` and returns the probes' samples
/// (at most `settings.spacing` or 1/2000 of the span apart, and both sides of every
/// breakpoint) with the error integrals of `quadratures`.
pub fn simulate(
    lp: &OdeLoop,
    signal: &dyn Fn(usize, f64) -> f64,
    breakpoints: &[f64],
    probes: &[Probe],
    quadratures: &[Quadrature],
    settings: &Settings,
) -> Result<Run, ReferenceError> {
    let (start, stop) = (settings.start, settings.stop);
    if !(start.is_finite() && stop.is_finite() && stop > start) {
        return Err(ReferenceError::Invalid(format!(
            "start = {start}, stop = {stop}: expected finite start < stop"
        )));
    }
    let mut ev = Evaluator::new(lp, probes)?;
    let n = *ev.offsets.last().unwrap_or(&0);
    let mut x = vec![0.0; n + 2 * quadratures.len()];
    for (b, block) in lp.blocks.iter().enumerate() {
        let init = block.initial();
        x[ev.offsets[b]..ev.offsets[b + 1]].copy_from_slice(&init);
    }
    // Start states on the inputs at the start, blocks in evaluation order.
    ev.evaluate(start, &x[..n], signal);
    for k in 0..ev.order.len() {
        let b = ev.order[k];
        let (a, e) = (ev.offsets[b], ev.offsets[b + 1]);
        lp.blocks[b].start(&mut x[a..e], &ev.u[b]);
        ev.evaluate(start, &x[..n], signal);
    }
    let spacing = ((stop - start) / 2000.0).min(settings.spacing.unwrap_or(f64::INFINITY));
    // Signal breakpoints at the stop end the run; they are not jumps inside it.
    let inside: Vec<f64> = breakpoints.iter().copied().filter(|t| *t < stop).collect();
    let mut intervals = Intervals::new(&inside, quadratures, start, stop, spacing);
    let record = |ev: &Evaluator, t: f64, left: bool| Sample {
        t,
        left,
        values: probes.iter().map(|p| ev.probe(p)).collect(),
    };
    let mut samples = vec![record(&ev, start, false)];
    let mut integrator = Integrator::default();
    let (mut t, mut suggestion) = (start, 0.0);
    let mut dx_scratch = vec![0.0; n];
    while t < stop {
        let (end, jump) = intervals.after(t);
        let last = end.next_down();
        let t0 = t;
        let stats = integrator
            .advance(
                |tau, xs, dx| {
                    let at = (t0 + tau).min(last);
                    ev.derivative(at, &xs[..n], &mut dx_scratch, signal);
                    dx[..n].copy_from_slice(&dx_scratch);
                    Quadrature::integrands(quadratures, at, |p| ev.probe(&probes[p]), &mut dx[n..]);
                },
                &mut x,
                end - t,
                suggestion,
                &settings.tolerance,
            )
            .map_err(|error| ReferenceError::Integration { t, error })?;
        suggestion = stats.next_step;
        t = end;
        if jump {
            ev.evaluate(last, &x[..n], signal);
            samples.push(record(&ev, t, true));
        }
        ev.evaluate(t, &x[..n], signal);
        samples.push(record(&ev, t, false));
    }
    let integrals = (0..quadratures.len())
        .map(|k| [x[n + 2 * k], x[n + 2 * k + 1]])
        .collect();
    Ok(Run { samples, integrals })
}

/// A block with `extra` more inputs that it does not read (an FMU input its equations do not
/// use, such as a measured output an observer of measured states ignores).
pub struct WithUnused {
    /// The block.
    pub inner: Box<dyn Block>,
    /// Trailing inputs ignored.
    pub extra: usize,
}

impl Block for WithUnused {
    fn states(&self) -> usize {
        self.inner.states()
    }
    fn inputs(&self) -> usize {
        self.inner.inputs() + self.extra
    }
    fn outputs(&self) -> usize {
        self.inner.outputs()
    }
    fn initial(&self) -> Vec<f64> {
        self.inner.initial()
    }
    fn start(&self, x: &mut [f64], u: &[f64]) {
        self.inner.start(x, &u[..self.inner.inputs()]);
    }
    fn outputs_at(&self, x: &[f64], u: &[f64], y: &mut [f64]) {
        self.inner.outputs_at(x, &u[..self.inner.inputs()], y);
    }
    fn derivative(&self, x: &[f64], u: &[f64], dx: &mut [f64]) {
        self.inner.derivative(x, &u[..self.inner.inputs()], dx);
    }
    fn feedthrough(&self, output: usize, input: usize) -> bool {
        input < self.inner.inputs() && self.inner.feedthrough(output, input)
    }
}

/// A block with the value references of its inputs and outputs in the FMU it stands for.
pub struct Labeled {
    /// The block.
    pub block: Box<dyn Block>,
    /// Input value references, in block input order.
    pub inputs: Vec<u32>,
    /// Output value references, in block output order.
    pub outputs: Vec<u32>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nonlinear::integrate::Tolerance;

    /// ẋ = −x³ + u, y = x: a nonlinear lag.
    struct Cubic;
    impl Block for Cubic {
        fn states(&self) -> usize {
            1
        }
        fn inputs(&self) -> usize {
            1
        }
        fn outputs(&self) -> usize {
            1
        }
        fn initial(&self) -> Vec<f64> {
            vec![1.0]
        }
        fn outputs_at(&self, x: &[f64], _u: &[f64], y: &mut [f64]) {
            y[0] = x[0];
        }
        fn derivative(&self, x: &[f64], u: &[f64], dx: &mut [f64]) {
            dx[0] = -x[0].powi(3) + u[0];
        }
        fn feedthrough(&self, _: usize, _: usize) -> bool {
            false
        }
    }

    /// u = −k y: a static gain with feedthrough.
    struct Gain(f64);
    impl Block for Gain {
        fn states(&self) -> usize {
            0
        }
        fn inputs(&self) -> usize {
            1
        }
        fn outputs(&self) -> usize {
            1
        }
        fn initial(&self) -> Vec<f64> {
            vec![]
        }
        fn outputs_at(&self, _x: &[f64], u: &[f64], y: &mut [f64]) {
            y[0] = -self.0 * u[0];
        }
        fn derivative(&self, _: &[f64], _: &[f64], _: &mut [f64]) {}
        fn feedthrough(&self, _: usize, _: usize) -> bool {
            true
        }
    }

    #[test]
    fn a_cubic_lag_without_input_decays_as_its_closed_form() {
        // ẋ = −x³, x(0) = 1: x(t) = 1/sqrt(1 + 2t); ∫x² dt over [0, T] = ln(1 + 2T)/2.
        let lp = OdeLoop {
            blocks: vec![Box::new(Cubic), Box::new(Gain(0.0))],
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
        let probes = [
            Probe::Output {
                block: 0,
                output: 0,
            },
            Probe::Input { block: 0, input: 0 },
            // A signal no block is fed by, evaluated for its probe.
            Probe::Signal(0),
        ];
        let settings = Settings {
            start: 0.0,
            stop: 3.0,
            tolerance: Tolerance {
                rtol: 1e-11,
                atol: 1e-13,
                max_steps: 1_000_000,
            },
            spacing: None,
        };
        let run = simulate(
            &lp,
            &|_, t| 2.0 * t,
            &[],
            &probes,
            &[Quadrature {
                signal: 0,
                reference: 1,
                from: 0.0,
                to: 3.0,
            }],
            &settings,
        )
        .unwrap();
        for s in &run.samples {
            assert_eq!(s.values[2], 2.0 * s.t);
            let want = 1.0 / (1.0 + 2.0 * s.t).sqrt();
            assert!(
                (s.values[0] - want).abs() < 1e-9,
                "t = {}: {}",
                s.t,
                s.values[0]
            );
        }
        let [iae, ise] = run.integrals[0];
        assert!((ise - 7f64.ln() / 2.0).abs() < 1e-9, "{ise}");
        // ∫ 1/sqrt(1 + 2t) dt = sqrt(1 + 2t) − 1.
        assert!((iae - (7f64.sqrt() - 1.0)).abs() < 1e-9, "{iae}");
    }

    #[test]
    fn an_algebraic_loop_of_gains_is_refused() {
        let lp = OdeLoop {
            blocks: vec![Box::new(Gain(1.0)), Box::new(Gain(2.0))],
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
        assert!(Evaluator::new(&lp, &[]).is_err());
    }
}
