//! MIMO IMC in unity-feedback form (Dasgupta §5.3, Fig. 5.3.1): u = C·e + K·u with
//! e = r − y + G_m·u, for a controller matrix C (from [`crate::decoupling`] or given), an
//! optional feedback matrix K between the controller outputs (the inverted decoupling of
//! §5.5.2, whose elements must carry a dead time so that no algebraic loop forms) and a model
//! matrix G_m, each element with its own dead time.
//!
//! Dead times on the model act on the held controller outputs u, exactly as on the plant.
//! Dead times of controller elements act on e, which is continuous inside a step (it contains
//! the internal model's output); the delayed copy holds e's value at each communication
//! point, an O(h) approximation that vanishes as the step shrinks. Model elements must be
//! strictly proper (u enters them held).

use crate::error::DesignError;
use crate::held::HeldSystem;
use crate::history::HeldHistory;
use crate::network::{NetworkBuilder, Signal};
use crate::tf::TransferFunction;
use crate::tfm::TfMatrix;
use serde::{Deserialize, Serialize};

/// Outputs of the controller at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct MimoOutputs {
    /// Plant inputs u.
    pub u: Vec<f64>,
    /// IMC errors e = r − y + G_m u.
    pub e: Vec<f64>,
}

/// A running MIMO IMC controller.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MimoImc {
    system: HeldSystem,
    n: usize,
    /// For each history: true if it delays u (model), false if it delays e (controller).
    delays_u: Vec<bool>,
}

fn distinct(mut d: Vec<f64>) -> Vec<f64> {
    d.sort_by(f64::total_cmp);
    d.dedup();
    d
}

impl MimoImc {
    /// A controller at rest for the n×n controller `c` and model `model`.
    pub fn new(c: &TfMatrix, model: &TfMatrix) -> Result<Self, DesignError> {
        Self::with_feedback(c, None, model)
    }

    /// As [`MimoImc::new`] with u = C e + K u; every element of K needs a positive dead time.
    pub fn with_feedback(
        c: &TfMatrix,
        k: Option<&TfMatrix>,
        model: &TfMatrix,
    ) -> Result<Self, DesignError> {
        let n = model.outputs();
        if model.inputs() != n || c.outputs() != n || c.inputs() != n {
            return Err(DesignError::Degenerate {
                element: "MIMO IMC".into(),
                why: "controller and model must be square and of the same size",
            });
        }
        let elements = |m: &TfMatrix| -> Vec<(usize, usize, TransferFunction)> {
            (0..n)
                .flat_map(|i| (0..n).map(move |j| (i, j)))
                .filter_map(|(i, j)| m.element(i, j).map(|g| (i, j, g.clone())))
                .collect()
        };
        let (model_elements, controller_elements) = (elements(model), elements(c));
        let feedback_elements = k.map(elements).unwrap_or_default();
        if let Some(k) = k {
            if k.outputs() != n || k.inputs() != n {
                return Err(DesignError::Degenerate {
                    element: "MIMO IMC".into(),
                    why: "the feedback matrix must be n×n",
                });
            }
        }
        for (i, j, g) in &feedback_elements {
            if g.delay <= 0.0 {
                return Err(DesignError::Degenerate {
                    element: format!("K{}{}", i + 1, j + 1),
                    why: "feedback between controller outputs needs a positive dead time (else an algebraic loop)",
                });
            }
        }
        for (i, j, g) in &model_elements {
            if g.relative_degree() == 0 {
                return Err(DesignError::Degenerate {
                    element: format!("G_m{}{}", i + 1, j + 1),
                    why: "model elements must be strictly proper",
                });
            }
        }
        let model_delays = distinct(
            model_elements
                .iter()
                .chain(feedback_elements.iter())
                .map(|(_, _, g)| g.delay)
                .collect(),
        );
        let controller_delays = distinct(
            controller_elements
                .iter()
                .map(|(_, _, g)| g.delay)
                .filter(|d| *d > 0.0)
                .collect(),
        );
        let groups = model_delays.len() + controller_delays.len();
        let mut net = NetworkBuilder::new(2 * n + n * groups);
        let channel = |group: usize, k: usize| 2 * n + n * group + k;
        // Internal model: ŷ_i = Σ_j G_m,ij · u_j(t − θ_ij).
        let mut y_model = vec![Signal::zero(); n];
        for (i, j, g) in &model_elements {
            let group = model_delays
                .iter()
                .position(|d| *d == g.delay)
                .expect("listed");
            let rational = TransferFunction {
                delay: 0.0,
                ..g.clone()
            };
            let out = net.chain(&rational.cascade(), net.input(channel(group, *j)));
            y_model[*i] = y_model[*i].clone() + out;
        }
        let e: Vec<Signal> = (0..n)
            .map(|i| net.input(i) - net.input(n + i) + y_model[i].clone())
            .collect();
        let mut u = vec![Signal::zero(); n];
        for (i, j, g) in &controller_elements {
            let input = match controller_delays.iter().position(|d| *d == g.delay) {
                Some(k) => net.input(channel(model_delays.len() + k, *j)),
                None => e[*j].clone(),
            };
            let rational = TransferFunction {
                delay: 0.0,
                ..g.clone()
            };
            let out = net.chain(&rational.cascade(), input);
            u[*i] = u[*i].clone() + out;
        }
        for (i, j, g) in &feedback_elements {
            let group = model_delays
                .iter()
                .position(|d| *d == g.delay)
                .expect("listed");
            let rational = TransferFunction {
                delay: 0.0,
                ..g.clone()
            };
            let out = net.chain(&rational.cascade(), net.input(channel(group, *j)));
            u[*i] = u[*i].clone() + out;
        }
        let outputs: Vec<Signal> = u.into_iter().chain(e).collect();
        let histories = model_delays
            .iter()
            .chain(controller_delays.iter())
            .map(|d| HeldHistory::new(*d, vec![0.0; n]))
            .collect::<Result<Vec<_>, _>>()?;
        let mut delays_u = vec![true; model_delays.len()];
        delays_u.extend(vec![false; controller_delays.len()]);
        Ok(Self {
            system: HeldSystem::with_histories(net.build(&outputs), 2 * n, histories),
            n,
            delays_u,
        })
    }

    /// Outputs at `t` for setpoints `r` and measurements `y`.
    pub fn outputs(&self, t: f64, r: &[f64], y: &[f64]) -> MimoOutputs {
        let w: Vec<f64> = r.iter().chain(y).copied().collect();
        let z = self.system.outputs(t, &w);
        MimoOutputs {
            u: z.iter().take(self.n).copied().collect(),
            e: z.iter().skip(self.n).copied().collect(),
        }
    }

    /// Advances from `t` to `t + h` with `r` and `y` held.
    pub fn step(&mut self, t: f64, h: f64, r: &[f64], y: &[f64]) {
        let out = self.outputs(t, r, y);
        let w: Vec<f64> = r.iter().chain(y).copied().collect();
        let entering: Vec<&[f64]> = self
            .delays_u
            .iter()
            .map(|is_u| {
                if *is_u {
                    out.u.as_slice()
                } else {
                    out.e.as_slice()
                }
            })
            .collect();
        self.system.step_groups(t, h, &w, &entering);
    }
}
