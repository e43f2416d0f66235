//! The spec-driven nonlinear plant FMU binary (Test Problem C, CSTR, fermenter, quadruple tank).
quell_fmu::export_fmu!(quell_plants::NonlinearPlant);
