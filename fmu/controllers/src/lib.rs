//! Controller models exported as FMUs. Each is only its declaration and its call into
//! `quell-control`; the FMI glue is the shared runtime in `quell-fmu`.
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod fopdt_imc_mdob;
pub mod mimo_spec;
pub mod nonlinear_spec;
pub mod spec;

pub use fopdt_imc_mdob::FopdtImcMdob;
pub use mimo_spec::{MimoControllerSpec, MimoSpecController};
pub use nonlinear_spec::{NonlinearControllerSpec, NonlinearSpecController};
pub use spec::{ControllerSpec, SisoSpecController};
