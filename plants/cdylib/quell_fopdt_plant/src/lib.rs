//! The FopdtPlant FMU binary: the shared FMI glue instantiated for one model.
quell_fmu::export_fmu!(quell_plants::FopdtPlantFmu);
