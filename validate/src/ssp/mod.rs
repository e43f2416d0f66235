//! SSP 1.0: a scenario case exported as a System Structure Package that other tools run
//! (libcosim, FMPy), and SSP archives from other tools run by Quell's master.

pub mod export;
pub mod run;
pub mod ssd;
