//! The thesis benchmark plants: Rust models (usable without FMI) and their FMU declarations.
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod fopdt;
pub mod spec;

pub use fopdt::{Fopdt, FopdtPlantFmu};
pub use spec::{PlantSpec, SisoSpecPlant};
