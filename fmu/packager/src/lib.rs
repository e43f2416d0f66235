//! The list of Quell FMUs and the function that packages them all.
#![deny(unsafe_code)]
#![warn(missing_docs)]

use quell_fmu::package::{package_model, PackageError};
use std::path::{Path, PathBuf};

/// Packages every FMU from the shared libraries in `binary_dir` into `out_dir`.
pub fn package_all(
    binary_dir: &Path,
    out_dir: &Path,
    generated_at: Option<String>,
) -> Result<Vec<PathBuf>, PackageError> {
    Ok(vec![
        package_model::<quell_controllers::FopdtImcMdob>(
            binary_dir,
            out_dir,
            generated_at.clone(),
        )?,
        package_model::<quell_plants::FopdtPlantFmu>(binary_dir, out_dir, generated_at)?,
    ])
}
