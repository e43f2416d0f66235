//! The thesis benchmark plants: Rust models (usable without FMI) and their FMU declarations.
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod fopdt;
pub mod mimo_spec;
pub mod nonlinear;
pub mod spec;

pub use fopdt::{Fopdt, FopdtPlantFmu};
pub use mimo_spec::{MimoPlantSpec, MimoSpecPlant};
pub use nonlinear::{NonlinearPlant, NonlinearPlantSpec};
pub use spec::{PlantSpec, SisoSpecPlant};
