//! Signal sources for scenario inputs: the spec layer's [`quell_spec::signal`], shared with
//! the signal-source FMUs that `quell ssp export` writes.

pub use quell_spec::signal::*;
