//! Quell's control algorithms as plain Rust: linear blocks, dead time, filters, IMC designs,
//! disturbance observers, decoupling designs (P and V structure) and their AADC/MAADC
//! compositions, SISO and MIMO (Dasgupta, chapters 3-6).
//!
//! Nothing here knows about FMI: a controller is a [`network::Network`] of linear blocks whose
//! inputs are held constant between sample instants (exactly what a Co-Simulation master
//! guarantees), advanced by the exact zero-order-hold solution of the combined system
//! ([`propagate::HeldPropagator`]). Dead times act on held signals and are therefore exact too
//! ([`history::HeldHistory`]).
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod aadc;
pub mod analysis;
pub mod continuous;
pub mod decoupling;
pub mod direct_nxn;
pub mod error;
pub mod held;
pub mod history;
pub mod identify;
pub mod imc;
pub mod limits;
pub mod mimo_imc;
pub mod network;
pub mod nonlinear;
pub mod ode_loop;
pub mod persist;
pub mod propagate;
pub mod roots;
mod rows;
pub mod sampled;
pub mod sensitivity;
pub mod siso;
pub mod statespace;
pub mod tf;
pub mod tfm;
pub mod vstructure;

pub use error::DesignError;
