//! A linear network with dead-time channels, advanced exactly between sample instants.

use crate::history::HeldHistory;
use crate::network::Network;
use crate::propagate::HeldPropagator;
use crate::statespace::StateSpace;
use nalgebra::DVector;
use serde::{Deserialize, Serialize};

/// A [`Network`] whose inputs are `external` held signals followed by the delayed channels of
/// one [`HeldHistory`]. `step` records the signals that enter the dead time, then advances the
/// state exactly over each sub-interval on which all inputs are constant.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct HeldSystem {
    system: StateSpace,
    external: usize,
    x: DVector<f64>,
    history: HeldHistory,
    #[serde(skip)]
    propagator: Option<HeldPropagator>,
}

impl HeldSystem {
    /// Wraps `network`, whose first `external` inputs are held signals and whose remaining
    /// inputs are the delayed channels of `history`; the state starts at zero.
    pub fn new(network: Network, external: usize, history: HeldHistory) -> Self {
        let n = network.system.states();
        Self {
            system: network.system,
            external,
            x: DVector::zeros(n),
            history,
            propagator: None,
        }
    }

    /// Replaces the matrices (a retuned design with the same structure), keeping the state
    /// and the history. Returns false, changing nothing, if the dimensions differ.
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

    fn inputs(&self, external: &[f64], delayed: &[f64]) -> DVector<f64> {
        debug_assert_eq!(external.len(), self.external);
        DVector::from_iterator(
            self.system.inputs(),
            external.iter().chain(delayed.iter()).copied(),
        )
    }

    /// Network outputs at instant `t` for the current held `external` inputs.
    pub fn outputs(&self, t: f64, external: &[f64]) -> DVector<f64> {
        let w = self.inputs(external, &self.history.delayed_at(t));
        self.system.output(&self.x, &w)
    }

    /// Records `entering` (the values that enter the dead time from `t` on) and advances the
    /// state from `t` to `t + h` with `external` held.
    pub fn step(&mut self, t: f64, h: f64, external: &[f64], entering: &[f64]) {
        self.history.record(t, entering);
        let segments = self.history.segments(t, h);
        let propagator = self.propagator.get_or_insert_with(|| {
            HeldPropagator::new(self.system.a.clone(), self.system.b.clone())
        });
        for segment in segments {
            let w = DVector::from_iterator(
                self.system.inputs(),
                external.iter().chain(segment.values.iter()).copied(),
            );
            propagator.advance(&mut self.x, &w, segment.duration);
        }
        self.history.prune(t + h);
    }

    /// The state vector.
    pub fn state(&self) -> &DVector<f64> {
        &self.x
    }

    /// The dead-time history.
    pub fn history(&self) -> &HeldHistory {
        &self.history
    }
}
