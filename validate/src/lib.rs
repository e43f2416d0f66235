//! Quell's validation harness: an FMU importer (safe unpacking, quick-xml description,
//! libloading binding), a co-simulation master, signal sources, TOML scenarios for the thesis
//! case studies, metrics, CSV results and the report.
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod accuracy;
pub mod csv;
pub mod gershgorin;
pub mod identify;
pub mod import;
pub mod junit;
pub mod master;
pub mod metrics;
pub mod reference;
pub mod report;
pub mod run;
pub mod scenario;
pub mod signal;
pub mod ssp;
pub mod sweep;
