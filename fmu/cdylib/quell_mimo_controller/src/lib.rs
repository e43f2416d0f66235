//! The spec-driven MIMO IMC controller binary; each FMU carries its spec in resources/spec.toml.
quell_fmu::export_fmu!(quell_controllers::MimoSpecController);
