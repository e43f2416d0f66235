//! The spec-driven MIMO plant binary; each FMU carries its spec in resources/spec.toml.
quell_fmu::export_fmu!(quell_plants::MimoSpecPlant);
