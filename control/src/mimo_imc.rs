//! MIMO IMC in unity-feedback form (Dasgupta §5.3, Fig. 5.3.1) with an optional MIMO
//! disturbance observer (§6.2, Figs. 6.2.1-6.2.2):
//!
//! * u_c = C·e + K·u_c with e = r − y + G_m·u_c, for a controller matrix C (from
//!   [`crate::decoupling`] or given) and an optional feedback matrix K between the controller
//!   outputs (the inverted decoupling of §5.5.2; its elements need a dead time, so that no
//!   algebraic loop forms);
//! * with a DOB: D̂ = C_Q·(y − G_m·u) and u = u_c − D̂, where C_Q is the model inverse with the
//!   DOB filters (the direct-method inverse of §5.5.1 with filter time constants of its own).
//!   This is the MIMO form of the SISO modified DOB Q·g⁻¹·y − Q·e^{-θs}·u = Q·g⁻¹·(y − G·u):
//!   the figures of §6.2 are not reproduced in the text, and this reading reduces to §4.1.1's
//!   MDOB for one loop.
//!
//! Model dead times act on the held controller outputs exactly, as on the plant. Dead times
//! of controller or observer elements act on internal signals that vary inside a step (e, and
//! y − G_m·u); their delayed copies hold the values at each communication point, an O(h)
//! approximation that vanishes as the step shrinks. Model elements must be strictly proper.

use crate::error::DesignError;
use crate::held::HeldSystem;
use crate::history::DelayLine;
use crate::network::{NetworkBuilder, Signal};
use crate::persist::{Persist, PersistError, Reader};
use crate::tf::TransferFunction;
use crate::tfm::TfMatrix;
use crate::vstructure::VSource;
use serde::{Deserialize, Serialize};

/// Outputs of the controller (or their time derivatives) at one instant, as views into the
/// controller's output buffer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MimoOutputs<'a> {
    /// Plant inputs u (u_c − D̂ with the DOB, else u_c).
    pub u: &'a [f64],
    /// IMC errors e = r − y + G_m u_c.
    pub e: &'a [f64],
    /// IMC outputs u_c.
    pub u_c: &'a [f64],
    /// Disturbance estimates D̂ (zeros without a DOB).
    pub d_hat: &'a [f64],
}

/// What was applied over a step, for the internal model (u_c) and the DOB (u), with slopes
/// (empty: held).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MimoApplied<'a> {
    /// The IMC outputs the internal model (and the feedback K) is driven with.
    pub u_c: &'a [f64],
    /// Their slopes.
    pub du_c: &'a [f64],
    /// The plant inputs the DOB compares the measurements with.
    pub u: &'a [f64],
    /// Their slopes.
    pub du: &'a [f64],
}

/// The internal signals that can enter a dead time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
enum Source {
    /// IMC output u_c.
    ControllerOutput,
    /// Plant input u.
    PlantInput,
    /// IMC error e.
    Error,
    /// Observer input y − G_m u.
    Residual,
    /// Internal model output ŷ (the couplings of a V-structure model).
    ModelOutput,
}

const OUT_U: usize = 0;
const OUT_E: usize = 1;
const OUT_UC: usize = 2;
const OUT_V: usize = 3;
const OUT_DHAT: usize = 4;
const OUT_YM: usize = 5;

/// A MIMO disturbance observer D̂ = C_Q·(y − G_o·u): its inverse C_Q and the model G_o whose
/// residual it filters.
#[derive(Debug, Clone, PartialEq)]
pub struct Observer {
    /// C_Q: the model inverse with the observer's filters.
    pub inverse: TfMatrix,
    /// G_o: the model the residual is taken against.
    pub model: TfMatrix,
}

impl Observer {
    /// The observer of §6.2 on the full model: D̂ = C_Q (y − G_m u).
    pub fn full(inverse: &TfMatrix, model: &TfMatrix) -> Self {
        Self {
            inverse: inverse.clone(),
            model: model.clone(),
        }
    }

    /// The improved MIMO DOB of §6.4.1 (Zhou 2012) for non-minimum-phase delayed models:
    /// Q = diag(Q_ii) with Q_ii = G_ii⁺·1/(a_i s + 1)^{n_i}, G_ii⁺ the dead time and all-pass
    /// factor of G_ii ([`crate::imc::factor`]) and n_i the relative degree of the rest, and
    /// K = Q·diag(G_ii)⁻¹, so D̂ = K y − Q u = K (y − diag(G_ii) u). The thesis writes
    /// K = Q G_m⁻¹ but prints the diagonal K, and that is what this builds (for the grinding
    /// circuit Q11 = (−2.2s + 1)e^{-8.5s}/((2.2s + 1)(a11 s + 1)) and
    /// K11 = −2(1.2s + 1)(20s + 1)/((2.2s + 1)(a11 s + 1)), as printed).
    pub fn improved(model: &TfMatrix, a: &[f64]) -> Result<Self, DesignError> {
        let n = model.outputs();
        square(model, n, "G_m")?;
        if a.len() != n {
            return Err(DesignError::Degenerate {
                element: "dob_lambda".into(),
                why: "the improved MIMO DOB needs one filter time constant per loop",
            });
        }
        let mut inverse = vec![vec![None; n]; n];
        let mut diagonal = vec![vec![None; n]; n];
        for i in 0..n {
            let name = format!("G{}{}", i + 1, i + 1);
            let g = model.element(i, i).ok_or_else(|| DesignError::Degenerate {
                element: name.clone(),
                why: "the improved MIMO DOB inverts the diagonal elements; this one is zero",
            })?;
            inverse[i][i] = Some(crate::imc::design(g, &name, a[i], None)?.controller);
            diagonal[i][i] = Some(g.clone());
        }
        Ok(Self {
            inverse: TfMatrix::new(inverse)?,
            model: TfMatrix::new(diagonal)?,
        })
    }
}

/// A running MIMO IMC controller (with or without DOB).
#[derive(Debug, Clone)]
pub struct MimoImc {
    system: HeldSystem,
    n: usize,
    groups: Vec<Source>,
    dob: bool,
    /// Whether the plant inputs are u_c − D̂ (true) or u_c, the DOB switched off while its
    /// observer keeps running on the applied inputs.
    subtract: bool,
    max_substep: f64,
    /// Work buffers: [r; y] and their slopes, outputs and rates at t, zeros.
    w: Vec<f64>,
    ws: Vec<f64>,
    z: Vec<f64>,
    zd: Vec<f64>,
    zeros: Vec<f64>,
    /// The limiter's corrections of u_c and u at the step's start, and a corrected block.
    fix: Vec<f64>,
    fixed: Vec<f64>,
    /// The observer's C_Q(0) and G_o(0), for a steady start (None without a DOB).
    observer_dc: Option<(nalgebra::DMatrix<f64>, nalgebra::DMatrix<f64>)>,
    /// The blocks of C: (row i, column j, first state, direction of a bumpless move).
    c_blocks: Vec<(usize, usize, usize, Vec<f64>)>,
}

type Elements = Vec<(usize, usize, TransferFunction)>;

fn elements(m: &TfMatrix) -> Elements {
    let n = m.outputs();
    (0..n)
        .flat_map(|i| (0..m.inputs()).map(move |j| (i, j)))
        .filter_map(|(i, j)| m.element(i, j).map(|g| (i, j, g.clone())))
        .collect()
}

/// The (source, delay) groups and the builder that hands out their channels.
struct Groups {
    list: Vec<(Source, f64)>,
}

impl Groups {
    fn group(&mut self, source: Source, delay: f64) -> usize {
        match self
            .list
            .iter()
            .position(|(s, d)| *s == source && *d == delay)
        {
            Some(g) => g,
            None => {
                self.list.push((source, delay));
                self.list.len() - 1
            }
        }
    }
}

fn square(m: &TfMatrix, n: usize, what: &str) -> Result<(), DesignError> {
    if m.outputs() != n || m.inputs() != n {
        return Err(DesignError::Degenerate {
            element: what.into(),
            why: "matrices must be square and of the model's size",
        });
    }
    Ok(())
}

impl MimoImc {
    /// A controller at rest for the n×n controller `c` and model `model`.
    pub fn new(c: &TfMatrix, model: &TfMatrix) -> Result<Self, DesignError> {
        Self::build(c, None, model, None)
    }

    /// As [`MimoImc::new`] with u_c = C e + K u_c; every element of K needs a positive
    /// dead time.
    pub fn with_feedback(
        c: &TfMatrix,
        k: Option<&TfMatrix>,
        model: &TfMatrix,
    ) -> Result<Self, DesignError> {
        Self::build(c, k, model, None)
    }

    /// The general controller: IMC (C, optional K) and an optional DOB with inverse `c_q`
    /// acting on the residual of the full model, D̂ = C_Q (y − G_m u).
    pub fn build(
        c: &TfMatrix,
        k: Option<&TfMatrix>,
        model: &TfMatrix,
        c_q: Option<&TfMatrix>,
    ) -> Result<Self, DesignError> {
        let observer = c_q.map(|q| Observer::full(q, model));
        Self::build_with_prefilter(c, k, model, observer.as_ref(), None)
    }

    /// The IMC of a V-structure model (§5.6): u = C (r − y + ŷ) with ŷ the V-form model
    /// ([`crate::vstructure`]), whose coupling signals are held over internal substeps of at
    /// most `max_substep`.
    pub fn v_structure(
        c: &TfMatrix,
        model: &TfMatrix,
        max_substep: f64,
    ) -> Result<Self, DesignError> {
        crate::imc::check_positive("max_substep", max_substep)?;
        let mut imc = Self::build_general(c, None, model, true, None, None)?;
        imc.max_substep = max_substep;
        Ok(imc)
    }

    /// As [`MimoImc::build`] with a command modifier (§5.5.2 (B), Fig. 5.5.17): every
    /// setpoint passes through the delay-free `prefilter` before it enters the loop.
    pub fn build_with_prefilter(
        c: &TfMatrix,
        k: Option<&TfMatrix>,
        model: &TfMatrix,
        observer: Option<&Observer>,
        prefilter: Option<&TransferFunction>,
    ) -> Result<Self, DesignError> {
        Self::build_general(c, k, model, false, observer, prefilter)
    }

    fn build_general(
        c: &TfMatrix,
        k: Option<&TfMatrix>,
        model: &TfMatrix,
        v_model: bool,
        observer: Option<&Observer>,
        prefilter: Option<&TransferFunction>,
    ) -> Result<Self, DesignError> {
        if v_model {
            crate::vstructure::check_v(model)?;
        }
        let c_q = observer.map(|o| &o.inverse);
        if prefilter.is_some_and(|p| p.delay != 0.0) {
            return Err(DesignError::Degenerate {
                element: "prefilter".into(),
                why: "the command modifier takes no dead time",
            });
        }
        let n = model.outputs();
        square(model, n, "G_m")?;
        square(c, n, "C")?;
        if let Some(k) = k {
            square(k, n, "K")?;
        }
        if let Some(o) = observer {
            square(&o.inverse, n, "C_Q")?;
            square(&o.model, n, "the observer's model")?;
        }
        let (model_el, c_el) = (elements(model), elements(c));
        let observer_el = observer.map(|o| elements(&o.model)).unwrap_or_default();
        let k_el = k.map(elements).unwrap_or_default();
        let q_el = c_q.map(elements).unwrap_or_default();
        let p_model_el = if v_model { &[][..] } else { &model_el[..] };
        for (i, j, g) in p_model_el.iter().chain(&observer_el) {
            if g.relative_degree() == 0 {
                return Err(DesignError::Degenerate {
                    element: format!("G_m{}{}", i + 1, j + 1),
                    why: "model elements must be strictly proper",
                });
            }
        }
        for (i, j, g) in &k_el {
            if g.delay <= 0.0 {
                return Err(DesignError::Degenerate {
                    element: format!("K{}{}", i + 1, j + 1),
                    why: "feedback between controller outputs needs a positive dead time (else an algebraic loop)",
                });
            }
        }
        // Every delayed element needs a channel group; list them first (they fix the inputs).
        let mut groups = Groups { list: Vec::new() };
        if v_model {
            for (source, delay) in crate::vstructure::v_groups(model) {
                match source {
                    VSource::Input => groups.group(Source::ControllerOutput, delay),
                    VSource::Output => groups.group(Source::ModelOutput, delay),
                };
            }
        } else {
            for (_, _, g) in &model_el {
                groups.group(Source::ControllerOutput, g.delay);
            }
        }
        for (_, _, g) in &k_el {
            groups.group(Source::ControllerOutput, g.delay);
        }
        for (_, _, g) in &observer_el {
            groups.group(Source::PlantInput, g.delay);
        }
        for (_, _, g) in c_el.iter().filter(|(_, _, g)| g.delay > 0.0) {
            groups.group(Source::Error, g.delay);
        }
        for (_, _, g) in q_el.iter().filter(|(_, _, g)| g.delay > 0.0) {
            groups.group(Source::Residual, g.delay);
        }
        let list = groups.list.clone();
        let mut net = NetworkBuilder::new(2 * n + n * list.len());
        let channel = |g: usize, k: usize| 2 * n + n * g + k;
        let find = |source: Source, delay: f64| {
            list.iter()
                .position(|(s, d)| *s == source && *d == delay)
                .expect("listed")
        };
        let rational = |g: &TransferFunction| TransferFunction {
            delay: 0.0,
            ..g.clone()
        };
        // Internal model of the IMC, driven by u_c.
        let mut y_model = vec![Signal::zero(); n];
        if v_model {
            y_model = crate::vstructure::v_outputs(&mut net, model, |net, source, delay, j| {
                let source = match source {
                    VSource::Input => Source::ControllerOutput,
                    VSource::Output => Source::ModelOutput,
                };
                net.input(channel(find(source, delay), j))
            });
        } else {
            for (i, j, g) in &model_el {
                let input = net.input(channel(find(Source::ControllerOutput, g.delay), *j));
                let out = net.chain(&rational(g).cascade(), input);
                y_model[*i] = y_model[*i].clone() + out;
            }
        }
        let setpoints: Vec<Signal> = (0..n)
            .map(|i| match prefilter {
                Some(p) => net.chain(&p.cascade(), net.input(i)),
                None => net.input(i),
            })
            .collect();
        let e: Vec<Signal> = (0..n)
            .map(|i| setpoints[i].clone() - net.input(n + i) + y_model[i].clone())
            .collect();
        let mut u_c = vec![Signal::zero(); n];
        let mut c_blocks = Vec::with_capacity(c_el.len());
        for (i, j, g) in &c_el {
            let input = if g.delay > 0.0 {
                net.input(channel(find(Source::Error, g.delay), *j))
            } else {
                e[*j].clone()
            };
            let cascade = rational(g).cascade();
            let offset = net.states();
            let states = cascade.iter().map(|s| s.states()).sum::<usize>();
            c_blocks.push((
                *i,
                *j,
                offset,
                crate::network::unit_steady_state(&cascade),
                states,
            ));
            let out = net.chain(&cascade, input);
            u_c[*i] = u_c[*i].clone() + out;
        }
        for (i, j, g) in &k_el {
            let input = net.input(channel(find(Source::ControllerOutput, g.delay), *j));
            let out = net.chain(&rational(g).cascade(), input);
            u_c[*i] = u_c[*i].clone() + out;
        }
        // Observer: v = y − G_m u (model driven by the plant input), D̂ = C_Q v.
        let mut v = vec![Signal::zero(); n];
        let mut d_hat = vec![Signal::zero(); n];
        if c_q.is_some() {
            let mut y_dob = vec![Signal::zero(); n];
            for (i, j, g) in &observer_el {
                let input = net.input(channel(find(Source::PlantInput, g.delay), *j));
                let out = net.chain(&rational(g).cascade(), input);
                y_dob[*i] = y_dob[*i].clone() + out;
            }
            v = (0..n)
                .map(|i| net.input(n + i) - y_dob[i].clone())
                .collect();
            for (i, j, g) in &q_el {
                let input = if g.delay > 0.0 {
                    net.input(channel(find(Source::Residual, g.delay), *j))
                } else {
                    v[*j].clone()
                };
                let out = net.chain(&rational(g).cascade(), input);
                d_hat[*i] = d_hat[*i].clone() + out;
            }
        }
        let u: Vec<Signal> = (0..n).map(|i| u_c[i].clone() - d_hat[i].clone()).collect();
        let outputs: Vec<Signal> = [u, e, u_c, v, d_hat, y_model]
            .into_iter()
            .flatten()
            .collect();
        let lines = list
            .iter()
            .map(|(_, d)| DelayLine::new(*d, vec![0.0; n]))
            .collect::<Result<Vec<_>, _>>()?;
        let network = net.build(&outputs);
        // A block without a steady state (an integrating element) moves by its row of C.
        let c_blocks = c_blocks
            .into_iter()
            .map(|(i, j, offset, direction, states)| {
                let direction = direction.unwrap_or_else(|| {
                    (0..states)
                        .map(|k| network.system.c[(OUT_U * n + i, offset + k)])
                        .collect()
                });
                (i, j, offset, direction)
            })
            .collect();
        Ok(Self {
            system: HeldSystem::with_lines(network, 2 * n, lines),
            n,
            groups: list.into_iter().map(|(s, _)| s).collect(),
            dob: c_q.is_some(),
            subtract: true,
            max_substep: f64::INFINITY,
            w: vec![0.0; 2 * n],
            ws: vec![0.0; 2 * n],
            z: vec![0.0; 6 * n],
            zd: vec![0.0; 6 * n],
            zeros: vec![0.0; n],
            fix: vec![0.0; 2 * n],
            fixed: vec![0.0; n],
            observer_dc: observer.map(|o| {
                let dc = |m: &TfMatrix| m.eval(num_complex::Complex64::new(0.0, 0.0)).map(|c| c.re);
                (dc(&o.inverse), dc(&o.model))
            }),
            c_blocks,
        })
    }

    fn view<'a>(
        z: &'a [f64],
        n: usize,
        (dob, subtract): (bool, bool),
        zeros: &'a [f64],
    ) -> MimoOutputs<'a> {
        let block = |k: usize| &z[k * n..(k + 1) * n];
        MimoOutputs {
            u: block(if subtract { OUT_U } else { OUT_UC }),
            e: block(OUT_E),
            u_c: block(OUT_UC),
            d_hat: if dob { block(OUT_DHAT) } else { zeros },
        }
    }

    /// Number of loops.
    pub fn loops(&self) -> usize {
        self.n
    }

    /// Whether the controller has a DOB.
    pub fn has_dob(&self) -> bool {
        self.dob
    }

    /// Switches the DOB's estimate into the plant inputs (u = u_c − D̂) or out of them
    /// (u = u_c); the observer keeps running on the plant inputs either way, so switching it
    /// back on finds a current estimate. The outputs jump by D̂ unless the caller re-initializes
    /// C ([`MimoImc::rebase`]) at the switch.
    pub fn set_dob_subtracted(&mut self, on: bool) {
        self.subtract = on || !self.dob;
    }

    /// Whether the plant inputs are u_c − D̂.
    pub fn dob_subtracted(&self) -> bool {
        self.subtract
    }

    /// Takes over the matrices of `tuned`, a controller built the same way with other filter
    /// time constants, keeping the state and the dead-time records (tunable λ while
    /// running). Refused, changing nothing, if the structure differs.
    pub fn retune(&mut self, tuned: &MimoImc) -> Result<(), DesignError> {
        let same = tuned.n == self.n
            && tuned.groups == self.groups
            && tuned.dob == self.dob
            && tuned.max_substep == self.max_substep;
        if !same || !self.system.retune_like(&tuned.system) {
            return Err(DesignError::Degenerate {
                element: "MIMO IMC".into(),
                why: "the retuned controller has another structure; only filter time constants can change while running",
            });
        }
        Ok(())
    }

    fn load_inputs(&mut self, r: &[f64], y: &[f64], dr: &[f64], dy: &[f64]) -> bool {
        let n = self.n;
        self.w[..n].copy_from_slice(r);
        self.w[n..].copy_from_slice(y);
        let ramp = !(dr.is_empty() && dy.is_empty());
        if ramp {
            for i in 0..n {
                self.ws[i] = dr.get(i).copied().unwrap_or(0.0);
                self.ws[n + i] = dy.get(i).copied().unwrap_or(0.0);
            }
        }
        ramp
    }

    /// Outputs at `t` for setpoints `r` and measurements `y`.
    pub fn outputs(&mut self, t: f64, r: &[f64], y: &[f64]) -> MimoOutputs<'_> {
        self.load_inputs(r, y, &[], &[]);
        self.z.copy_from_slice(self.system.outputs(t, &self.w));
        Self::view(&self.z, self.n, (self.dob, self.subtract), &self.zeros)
    }

    /// Time derivatives of the outputs at `t` with `r` and `y` rising at `dr` and `dy`.
    pub fn rates(
        &mut self,
        t: f64,
        r: &[f64],
        y: &[f64],
        dr: &[f64],
        dy: &[f64],
    ) -> MimoOutputs<'_> {
        if self.load_inputs(r, y, dr, dy) {
            self.zd
                .copy_from_slice(self.system.output_rates(t, &self.w, &self.ws));
        } else {
            self.zd.fill(0.0);
        }
        Self::view(&self.zd, self.n, (self.dob, self.subtract), &self.zeros)
    }

    /// Advances from `t` to `t + h` with `r` and `y` starting at their values and rising at
    /// `dr`, `dy` (empty: held; given, even zero, the internal signals that enter dead times
    /// are recorded with their slopes too), the internal model and the DOB seeing `applied` (None: the
    /// controller's own u_c and u). A V-structure model runs internal substeps of at most
    /// `max_substep`; with a limited input its u_c carries the limiter's correction at `t`.
    #[allow(clippy::too_many_arguments)]
    pub fn advance(
        &mut self,
        t: f64,
        h: f64,
        r: &[f64],
        y: &[f64],
        dr: &[f64],
        dy: &[f64],
        applied: Option<MimoApplied>,
    ) {
        let n = self.n;
        let substeps = if self.max_substep.is_finite() {
            (h / self.max_substep).ceil().max(1.0) as usize
        } else {
            1
        };
        let dt = h / substeps as f64;
        let mut corrected = false;
        for step in 0..substeps {
            let tk = t + step as f64 * dt;
            let offset = tk - t;
            let ramp = self.load_inputs(r, y, dr, dy);
            if ramp && offset != 0.0 {
                for i in 0..2 * n {
                    self.w[i] += self.ws[i] * offset;
                }
            }
            self.z.copy_from_slice(self.system.outputs(tk, &self.w));
            if ramp {
                self.zd
                    .copy_from_slice(self.system.output_rates(tk, &self.w, &self.ws));
            }
            if applied.is_none() && !self.subtract {
                // The DOB is off: the plant inputs (and what the observer sees) are u_c.
                for i in 0..n {
                    self.fix[i] = 0.0;
                    self.fix[n + i] = self.z[OUT_UC * n + i] - self.z[OUT_U * n + i];
                }
                corrected = true;
            }
            if step == 0 {
                if let Some(a) = &applied {
                    let same = |x: &[f64], y: &[f64]| {
                        x.iter().zip(y).all(|(a, b)| a.to_bits() == b.to_bits())
                    };
                    let uc = &self.z[OUT_UC * n..(OUT_UC + 1) * n];
                    let u = &self.z[OUT_U * n..(OUT_U + 1) * n];
                    corrected = !(same(a.u_c, uc) && same(a.u, u));
                    if corrected {
                        for i in 0..n {
                            self.fix[i] = a.u_c[i] - uc[i];
                            self.fix[n + i] = a.u[i] - u[i];
                        }
                    }
                }
            }
            for g in 0..self.groups.len() {
                let source = self.groups[g];
                let k = match source {
                    Source::ControllerOutput => OUT_UC,
                    Source::PlantInput => OUT_U,
                    Source::Error => OUT_E,
                    Source::Residual => OUT_V,
                    Source::ModelOutput => OUT_YM,
                };
                let block = k * n..(k + 1) * n;
                let fix = match source {
                    Source::ControllerOutput if corrected => Some(&self.fix[..n]),
                    Source::PlantInput if corrected => Some(&self.fix[n..]),
                    _ => None,
                };
                let slopes: &[f64] = match (&applied, source) {
                    (Some(a), Source::ControllerOutput) if step == 0 => a.du_c,
                    (Some(a), Source::PlantInput) if step == 0 => a.du,
                    (None, Source::PlantInput) if ramp && !self.subtract => {
                        &self.zd[OUT_UC * n..(OUT_UC + 1) * n]
                    }
                    _ if ramp => &self.zd[block.clone()],
                    _ => &[],
                };
                match fix {
                    Some(c) => {
                        for (i, v) in self.z[block].iter().enumerate() {
                            self.fixed[i] = v + c[i];
                        }
                        self.system.record(g, tk, &self.fixed, slopes);
                    }
                    None => self.system.record(g, tk, &self.z[block], slopes),
                }
            }
            let slopes: &[f64] = if ramp { &self.ws } else { &[] };
            self.system.advance(tk, dt, &self.w, slopes);
        }
    }

    /// The controller in continuous time, from its current state: inputs [r; y], outputs the
    /// network's blocks [u; e; u_c; v; D̂; ŷ] of n each (those the design has; with the DOB
    /// switched off the plant inputs are the block u_c, and the observer sees it); the dead
    /// times carry their signals exactly, without substeps, as the unlimited controller
    /// records them.
    pub fn continuous(&self) -> Result<crate::continuous::LtiBlock, DesignError> {
        use crate::continuous::{LtiBlock, Source as From};
        let n = self.n;
        let sources = self
            .groups
            .iter()
            .map(|g| {
                let k = match g {
                    Source::ControllerOutput => OUT_UC,
                    Source::PlantInput if self.subtract => OUT_U,
                    Source::PlantInput => OUT_UC,
                    Source::Error => OUT_E,
                    Source::Residual => OUT_V,
                    Source::ModelOutput => OUT_YM,
                };
                (0..n).map(|i| From::Output(k * n + i)).collect()
            })
            .collect();
        let (system, x0, lines) = self.system.continuous(0, sources);
        LtiBlock::plain(system, x0, lines)
    }

    /// Network output index of block `block` (0 u, 1 e, 2 u_c, 3 v, 4 D̂, 5 ŷ), entry `i`,
    /// if the design has it.
    pub fn output_index(&self, block: usize, i: usize) -> Option<usize> {
        let k = block * self.n + i;
        (k < self.system.outputs_len()).then_some(k)
    }

    /// Advances from `t` to `t + h` with `r` and `y` held and nothing limited.
    pub fn step(&mut self, t: f64, h: f64, r: &[f64], y: &[f64]) {
        self.advance(t, h, r, y, &[], &[], None);
    }

    /// Puts every internal state at the steady state of measurements `y` with plant inputs
    /// `u` and setpoints at `y`: the DOB at D̂ = C_Q(0)·(y − G_o(0)·u) (its own observer's DC
    /// gains: G(0)⁻¹ y − u for the full observer, the diagonal form for the improved one), the
    /// internal model driven by u_c = u + D̂ (u_c = u with the DOB switched off, the observer
    /// still estimating). `model` is the model matrix the controller was
    /// built for. Returns false when there is no steady state (singular dynamics).
    pub fn settle(&mut self, model: &TfMatrix, y: &[f64], u: &[f64]) -> bool {
        let n = self.n;
        let g0 = model
            .eval(num_complex::Complex64::new(0.0, 0.0))
            .map(|c| c.re);
        let times = |m: &nalgebra::DMatrix<f64>, x: &[f64]| -> Vec<f64> {
            (0..m.nrows())
                .map(|i| (0..m.ncols()).map(|j| m[(i, j)] * x[j]).sum())
                .collect()
        };
        let (d_hat, v): (Vec<f64>, Vec<f64>) = match (&self.observer_dc, self.dob) {
            (Some((inverse, observed)), true) => {
                let v: Vec<f64> = y
                    .iter()
                    .zip(times(observed, u))
                    .map(|(a, b)| a - b)
                    .collect();
                (times(inverse, &v), v)
            }
            _ => (
                vec![0.0; n],
                y.iter().zip(times(&g0, u)).map(|(a, b)| a - b).collect(),
            ),
        };
        if !d_hat.iter().all(|d| d.is_finite()) {
            return false;
        }
        let subtract = self.subtract;
        let u_c: Vec<f64> = u
            .iter()
            .zip(&d_hat)
            .map(|(a, b)| if subtract { a + b } else { *a })
            .collect();
        let y_model = times(&g0, &u_c);
        let e = y_model.clone();
        let mut delayed = Vec::new();
        for g in &self.groups {
            delayed.extend_from_slice(match g {
                Source::ControllerOutput => &u_c,
                Source::PlantInput => u,
                Source::Error => &e,
                Source::Residual => &v,
                Source::ModelOutput => &y_model,
            });
        }
        let w: Vec<f64> = y.iter().chain(y).copied().collect();
        self.system.settle_with(&w, &delayed)
    }

    /// Re-initializes the controller matrix C (and only it) so that the plant inputs it
    /// computes at `t` for `r` and `y` are `target`: the blocks of each column j move along
    /// their own steady state by α_j, with α solving S α = target − u for the sensitivity S of
    /// the plant inputs to those moves. The bumpless transfer of a switch to automatic.
    /// Returns false, changing nothing, when S is singular (a static C).
    pub fn rebase(&mut self, t: f64, r: &[f64], y: &[f64], target: &[f64]) -> bool {
        let n = self.n;
        let mut s = nalgebra::DMatrix::<f64>::zeros(n, n);
        for (i, j, offset, direction) in &self.c_blocks {
            s[(*i, *j)] += self
                .system
                .output_sensitivity(OUT_U * n + i, *offset, direction);
        }
        let now = self.outputs(t, r, y).u.to_vec();
        let gap = nalgebra::DVector::from_iterator(n, target.iter().zip(&now).map(|(a, b)| a - b));
        let Some(alpha) = s.lu().solve(&gap) else {
            return false;
        };
        if !alpha.iter().all(|a| a.is_finite()) {
            return false;
        }
        for (_, j, offset, direction) in &self.c_blocks {
            self.system.shift_state(*offset, direction, alpha[*j]);
        }
        true
    }

    /// Whether every state is finite.
    pub fn is_finite(&self) -> bool {
        self.system.is_finite()
    }
}

impl Persist for MimoImc {
    fn save(&self, out: &mut Vec<f64>) {
        self.system.save(out);
        crate::persist::push_flag(out, self.subtract);
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        let mut system = self.system.clone();
        system.load(input)?;
        let subtract = input.flag("DOB switch")?;
        self.system = system;
        self.set_dob_subtracted(subtract);
        Ok(())
    }
}
