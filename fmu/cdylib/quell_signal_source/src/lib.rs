//! The signal-source binary; each FMU carries its signals in resources/spec.toml.
quell_fmu::export_fmu!(quell_controllers::SignalSource);
