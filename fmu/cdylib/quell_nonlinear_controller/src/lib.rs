//! The spec-driven nonlinear observer/controller FMU binary (chapters 7-10).
quell_fmu::export_fmu!(quell_controllers::NonlinearSpecController);
