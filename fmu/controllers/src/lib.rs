//! Controller models exported as FMUs. Each is only its declaration and its call into
//! `quell-control`; the FMI glue is the shared runtime in `quell-fmu`, the spec parsing the
//! shared layer in `quell-spec`.
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod fopdt_imc_mdob;
pub mod mimo;
mod modes;
pub mod nonlinear;
pub mod siso;
pub mod source;

pub use fopdt_imc_mdob::FopdtImcMdob;
pub use mimo::{MimoControllerSpec, MimoSpecController};
pub use nonlinear::{NonlinearControllerSpec, NonlinearSpecController};
pub use siso::{SisoControllerSpec, SisoSpecController};
pub use source::SignalSource;
