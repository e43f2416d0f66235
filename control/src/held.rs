//! A linear network with dead-time channels, advanced exactly between sample instants.

use crate::history::HeldHistory;
use crate::network::Network;
use crate::propagate::HeldPropagator;
use crate::statespace::StateSpace;
use nalgebra::DVector;
use serde::{Deserialize, Serialize};

/// A [`Network`] whose inputs are `external` held signals followed by the delayed channels of
/// one or more [`HeldHistory`] (one per distinct dead time, in order). `step` records the
/// signals that enter each dead time, then advances the state exactly over each sub-interval
/// on which all inputs are constant (the union of every history's switching instants).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct HeldSystem {
    system: StateSpace,
    external: usize,
    x: DVector<f64>,
    histories: Vec<HeldHistory>,
    #[serde(skip)]
    propagator: Option<HeldPropagator>,
}

impl HeldSystem {
    /// Wraps `network`, whose first `external` inputs are held signals and whose remaining
    /// inputs are the delayed channels of `history`; the state starts at zero.
    pub fn new(network: Network, external: usize, history: HeldHistory) -> Self {
        Self::with_histories(network, external, vec![history])
    }

    /// As [`HeldSystem::new`] with several dead times: the delayed inputs are the channels of
    /// `histories` one after the other.
    pub fn with_histories(network: Network, external: usize, histories: Vec<HeldHistory>) -> Self {
        let n = network.system.states();
        debug_assert_eq!(
            network.system.inputs(),
            external + histories.iter().map(HeldHistory::channels).sum::<usize>()
        );
        Self {
            system: network.system,
            external,
            x: DVector::zeros(n),
            histories,
            propagator: None,
        }
    }

    /// As [`HeldSystem::retune`] with the matrices of `other`, which must also have the same
    /// dead times; returns false, changing nothing, otherwise.
    pub fn retune_like(&mut self, other: &HeldSystem) -> bool {
        let delays = |h: &HeldSystem| {
            h.histories
                .iter()
                .map(HeldHistory::delay)
                .collect::<Vec<_>>()
        };
        if other.external != self.external || delays(other) != delays(self) {
            return false;
        }
        self.retune(Network {
            system: other.system.clone(),
        })
    }

    /// Replaces the matrices (a retuned design with the same structure), keeping the state
    /// and the histories. Returns false, changing nothing, if the dimensions differ.
    pub fn retune(&mut self, network: Network) -> bool {
        let s = &network.system;
        if s.states() != self.system.states()
            || s.inputs() != self.system.inputs()
            || s.outputs() != self.system.outputs()
        {
            return false;
        }
        self.system = network.system;
        self.propagator = None;
        true
    }

    fn inputs(&self, external: &[f64], delayed: impl Iterator<Item = f64>) -> DVector<f64> {
        debug_assert_eq!(external.len(), self.external);
        DVector::from_iterator(
            self.system.inputs(),
            external.iter().copied().chain(delayed),
        )
    }

    /// Network outputs at instant `t` for the current held `external` inputs.
    pub fn outputs(&self, t: f64, external: &[f64]) -> DVector<f64> {
        let delayed = self.histories.iter().flat_map(|h| h.delayed_at(t));
        let w = self.inputs(external, delayed);
        self.system.output(&self.x, &w)
    }

    /// Records `entering` (the values that enter the single dead time from `t` on) and
    /// advances the state from `t` to `t + h` with `external` held.
    pub fn step(&mut self, t: f64, h: f64, external: &[f64], entering: &[f64]) {
        self.step_groups(t, h, external, &[entering]);
    }

    /// As [`HeldSystem::step`] with one slice of entering values per history.
    pub fn step_groups(&mut self, t: f64, h: f64, external: &[f64], entering: &[&[f64]]) {
        for (history, values) in self.histories.iter_mut().zip(entering) {
            history.record(t, values);
        }
        let mut offsets = vec![0.0];
        for history in &self.histories {
            offsets.extend(history.breakpoints(t, h));
        }
        offsets.sort_by(f64::total_cmp);
        offsets.dedup();
        let mut propagator = self
            .propagator
            .take()
            .unwrap_or_else(|| HeldPropagator::new(self.system.a.clone(), self.system.b.clone()));
        for (i, offset) in offsets.iter().enumerate() {
            let end = offsets.get(i + 1).copied().unwrap_or(h);
            let delayed = self
                .histories
                .iter()
                .flat_map(|hist| hist.values_at(t, h, *offset));
            let w = self.inputs(external, delayed);
            propagator.advance(&mut self.x, &w, end - offset);
        }
        self.propagator = Some(propagator);
        for history in &mut self.histories {
            history.prune(t + h);
        }
    }

    /// Sets the state to the equilibrium for `external` held forever, x = −A⁻¹ B w (the
    /// matched initial condition of a filter bank). Only for systems without dead times and
    /// with an invertible A; returns false, changing nothing, otherwise.
    pub fn settle(&mut self, external: &[f64]) -> bool {
        if !self.histories.is_empty() || external.len() != self.external {
            return false;
        }
        let w = nalgebra::DVector::from_column_slice(external);
        let rhs = -(&self.system.b * w);
        match self.system.a.clone().lu().solve(&rhs) {
            Some(x) if x.iter().all(|v| v.is_finite()) => {
                self.x = x;
                true
            }
            _ => false,
        }
    }

    /// The state vector.
    pub fn state(&self) -> &DVector<f64> {
        &self.x
    }

    /// The dead-time histories.
    pub fn histories(&self) -> &[HeldHistory] {
        &self.histories
    }
}
