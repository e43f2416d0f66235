//! Square systems with V structure (V canonical form, Dasgupta §5.2 Fig. 5.2.2 and §5.6):
//! y_i = g_ii·(u_i + Σ_{j≠i} g_ij·y_j). The interactions are feedback couplings, so changing
//! one element changes every output. This module holds the decoupling IMC design of §5.6.1,
//! the equivalent P-form frequency response, and a held simulation.
//!
//! **Reading of §5.6.2.** The thesis prints the four-tank matrix and then uses its elements as
//! the g_ij of a V-structure plant (its C12 = −g12·g22·C22 reproduces only with g12 = 0.41
//! e^{-120s}/(256s + 1)). The printed controller decouples that V-structure plant exactly; it
//! does not decouple the P-structure four-tank of §5.5.1 (there G11 C12 + G12 C22 has gain
//! 0.49 at s = 0). Quell therefore simulates the §5.6 plant and the IMC's internal model in
//! V form.
//!
//! **Simulation.** Inputs are held over a step and their dead times are exact. The coupling
//! signals y_j are outputs of the loop itself and vary inside a step; each coupling path needs
//! a positive total dead time θ_ii + θ_ij (else the loop is algebraic), and its delayed y_j is
//! held over internal substeps of at most `max_substep`, an O(substep) approximation that
//! vanishes as the substep shrinks (tested).

use crate::error::DesignError;
use crate::held::HeldSystem;
use crate::history::DelayLine;
use crate::imc;
use crate::network::{NetworkBuilder, Signal};
use crate::persist::{Persist, PersistError, Reader};
use crate::tf::TransferFunction;
use crate::tfm::TfMatrix;
use nalgebra::DMatrix;
use num_complex::Complex64;
use serde::{Deserialize, Serialize};

/// Which signal a dead-time group of a V-structure loop delays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub(crate) enum VSource {
    /// The loop's external input u.
    Input,
    /// The loop's own output y (a coupling path).
    Output,
}

fn rational(g: &TransferFunction) -> TransferFunction {
    TransferFunction {
        delay: 0.0,
        ..g.clone()
    }
}

/// Checks `g` is square with non-zero, strictly proper diagonal elements and coupling paths
/// with a positive total dead time.
pub(crate) fn check_v(g: &TfMatrix) -> Result<(), DesignError> {
    let n = g.outputs();
    if g.inputs() != n {
        return Err(DesignError::Degenerate {
            element: "G".into(),
            why: "a V-structure model must be square",
        });
    }
    for i in 0..n {
        let name = format!("g{}{}", i + 1, i + 1);
        let gii = g.element(i, i).ok_or_else(|| DesignError::Degenerate {
            element: name.clone(),
            why: "the diagonal elements of a V-structure model must be non-zero",
        })?;
        if gii.relative_degree() == 0 {
            return Err(DesignError::Degenerate {
                element: name,
                why: "the diagonal elements of a V-structure model must be strictly proper",
            });
        }
        for j in (0..n).filter(|&j| j != i) {
            if let Some(gij) = g.element(i, j) {
                if gii.delay + gij.delay <= 0.0 {
                    return Err(DesignError::Degenerate {
                        element: format!("g{}{}", i + 1, j + 1),
                        why: "a coupling path of a V-structure model needs a positive dead time (else the loop is algebraic)",
                    });
                }
            }
        }
    }
    Ok(())
}

/// The dead-time groups a V-structure loop of `g` needs: (source, delay).
pub(crate) fn v_groups(g: &TfMatrix) -> Vec<(VSource, f64)> {
    let n = g.outputs();
    let mut list: Vec<(VSource, f64)> = Vec::new();
    let mut add = |s: VSource, d: f64| {
        if !list.contains(&(s, d)) {
            list.push((s, d));
        }
    };
    for i in 0..n {
        let gii = g.element(i, i).expect("checked");
        add(VSource::Input, gii.delay);
        for j in (0..n).filter(|&j| j != i) {
            if let Some(gij) = g.element(i, j) {
                add(VSource::Output, gii.delay + gij.delay);
            }
        }
    }
    list
}

/// The outputs of the V-structure loop of `g` inside `net`: y_i = g_ii[u_i(t − θ_ii)
/// + Σ g_ij[y_j(t − θ_ii − θ_ij)]] (delays commute with the rational parts). `delayed(source,
/// delay, j)` gives the network signal of input or output j delayed by `delay`.
pub(crate) fn v_outputs(
    net: &mut NetworkBuilder,
    g: &TfMatrix,
    mut delayed: impl FnMut(&mut NetworkBuilder, VSource, f64, usize) -> Signal,
) -> Vec<Signal> {
    let n = g.outputs();
    (0..n)
        .map(|i| {
            let gii = g.element(i, i).expect("checked");
            let mut sum = delayed(net, VSource::Input, gii.delay, i);
            for j in (0..n).filter(|&j| j != i) {
                if let Some(gij) = g.element(i, j) {
                    let y_j = delayed(net, VSource::Output, gii.delay + gij.delay, j);
                    sum = sum + net.chain(&rational(gij).cascade(), y_j);
                }
            }
            net.chain(&rational(gii).cascade(), sum)
        })
        .collect()
}

/// The P-form frequency response of the V-structure model `g` at `s`:
/// y = (I − G_d G_c)⁻¹ G_d u with G_d = diag(g_ii) and G_c the couplings (eq. 5.6.2).
pub fn equivalent_response(g: &TfMatrix, s: Complex64) -> Option<DMatrix<Complex64>> {
    let n = g.outputs();
    let full = g.eval(s);
    let gd = DMatrix::from_fn(n, n, |i, j| if i == j { full[(i, i)] } else { 0.0.into() });
    let gc = DMatrix::from_fn(n, n, |i, j| if i == j { 0.0.into() } else { full[(i, j)] });
    let loop_matrix = DMatrix::<Complex64>::identity(n, n) - &gd * gc;
    loop_matrix.try_inverse().map(|inv| inv * gd)
}

/// The decoupling IMC of §5.6.1 for a 2×2 V-structure model with filter time constants λ1,
/// λ2 (eqs. 5.6.8-5.6.13): C_ii = (g_ii⁻)⁻¹·q_i, the IMC design of each diagonal element with
/// the lowest filter order ([`imc::design`]), C12 = −g12·g22·C22 = −g12·g22⁺·q2 and
/// C21 = −g21·g11·C11 = −g21·g11⁺·q1, where g⁺ is the dead time and all-pass part. In the loop
/// u = C (r − y + ŷ) with the V-structure model ŷ, G·C = diag(g11⁺ q1, g22⁺ q2) exactly.
pub fn v_design_2x2(g: &TfMatrix, lambda: [f64; 2]) -> Result<TfMatrix, DesignError> {
    if g.outputs() != 2 || g.inputs() != 2 {
        return Err(DesignError::Degenerate {
            element: "G".into(),
            why: "the V-structure design here is for 2×2 models",
        });
    }
    check_v(g)?;
    let coupling = |i: usize, j: usize| {
        g.element(i, j).ok_or_else(|| DesignError::Degenerate {
            element: format!("g{}{}", i + 1, j + 1),
            why: "a zero coupling; use a diagonal (decentralized) design instead",
        })
    };
    let (g12, g21) = (coupling(0, 1)?, coupling(1, 0)?);
    let d1 = imc::design(g.element(0, 0).expect("checked"), "g11", lambda[0], None)?;
    let d2 = imc::design(g.element(1, 1).expect("checked"), "g22", lambda[1], None)?;
    let negate = |t: TransferFunction| TransferFunction {
        num: t.num.iter().map(|x| -x).collect(),
        ..t
    };
    let c12 = negate(g12.series(&d2.non_invertible).series(&d2.filter));
    let c21 = negate(g21.series(&d1.non_invertible).series(&d1.filter));
    TfMatrix::new(vec![
        vec![Some(d1.controller), Some(c12)],
        vec![Some(c21), Some(d2.controller)],
    ])
}

/// A running V-structure system: inputs held (or ramped) over each step, couplings
/// recorded with their slopes at internal substeps (see the module documentation).
#[derive(Debug, Clone)]
pub struct VSimulation {
    system: HeldSystem,
    groups: Vec<VSource>,
    n: usize,
    max_substep: f64,
    /// Inputs and outputs at a substep, and their slopes (work buffers).
    u: Vec<f64>,
    y: Vec<f64>,
    dy: Vec<f64>,
}

impl VSimulation {
    /// The V-structure system of `g` at rest, with internal substeps of at most `max_substep`.
    pub fn new(g: &TfMatrix, max_substep: f64) -> Result<Self, DesignError> {
        imc::check_positive("max_substep", max_substep)?;
        check_v(g)?;
        let n = g.outputs();
        let list = v_groups(g);
        let mut net = NetworkBuilder::new(n + n * list.len());
        let outputs = v_outputs(&mut net, g, |net, source, delay, j| {
            if source == VSource::Input && delay == 0.0 {
                return net.input(j);
            }
            let k = list
                .iter()
                .position(|e| *e == (source, delay))
                .expect("listed");
            net.input(n + n * k + j)
        });
        let lines = list
            .iter()
            .map(|(_, d)| DelayLine::new(*d, vec![0.0; n]))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            system: HeldSystem::with_lines(net.build(&outputs), n, lines),
            groups: list.into_iter().map(|(s, _)| s).collect(),
            n,
            max_substep,
            u: vec![0.0; n],
            y: vec![0.0; n],
            dy: vec![0.0; n],
        })
    }

    /// Outputs at `t` for the inputs `u`.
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
        let substeps = (h / self.max_substep).ceil().max(1.0) as usize;
        let dt = h / substeps as f64;
        let ramp = !du.is_empty();
        for k in 0..substeps {
            let tk = t + k as f64 * dt;
            let offset = tk - t;
            for j in 0..self.n {
                self.u[j] = if ramp { u[j] + du[j] * offset } else { u[j] };
            }
            let uk = std::mem::take(&mut self.u);
            let mut y = std::mem::take(&mut self.y);
            let mut dy = std::mem::take(&mut self.dy);
            y.copy_from_slice(self.system.outputs(tk, &uk));
            if ramp {
                dy.copy_from_slice(self.system.output_rates(tk, &uk, du));
            } else {
                dy.fill(0.0);
            }
            for (g, source) in self.groups.iter().enumerate() {
                match source {
                    VSource::Input => self.system.record(g, tk, &uk, if ramp { du } else { &[] }),
                    VSource::Output => self.system.record(g, tk, &y, &dy),
                }
            }
            self.system
                .advance(tk, dt, &uk, if ramp { du } else { &[] });
            self.u = uk;
            self.y = y;
            self.dy = dy;
        }
    }

    /// Advances from `t` to `t + h` with `u` held.
    pub fn step(&mut self, t: f64, h: f64, u: &[f64]) {
        self.advance(t, h, u, &[]);
    }

    /// Whether every state is finite.
    pub fn is_finite(&self) -> bool {
        self.system.is_finite()
    }

    /// The loop in continuous time, from its current state: inputs u, outputs y; the dead
    /// times carry u or y (the coupling paths) exactly, without substeps.
    pub fn continuous(&self) -> Result<crate::continuous::LtiBlock, DesignError> {
        use crate::continuous::{LtiBlock, Source};
        let sources = self
            .groups
            .iter()
            .map(|g| match g {
                VSource::Input => (0..self.n).map(Source::Input).collect(),
                VSource::Output => (0..self.n).map(Source::Output).collect(),
            })
            .collect();
        let (system, x0, lines) = self.system.continuous(0, sources);
        LtiBlock::plain(system, x0, lines)
    }
}

impl Persist for VSimulation {
    fn save(&self, out: &mut Vec<f64>) {
        self.system.save(out);
    }

    fn load(&mut self, input: &mut Reader) -> Result<(), PersistError> {
        self.system.load(input)
    }
}
