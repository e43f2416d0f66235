//! The list of Quell FMUs and the functions that package them: the built-in models, and the
//! spec-driven ones (a TOML spec in, a validated `.fmu` out).
#![deny(unsafe_code)]
#![warn(missing_docs)]

use quell_controllers::{MimoSpecController, NonlinearSpecController, SisoSpecController};
use quell_fmu::package::{package_model, PackageError};
use quell_fmu::{Config, Model};
use quell_plants::{MimoSpecPlant, NonlinearPlant, SisoSpecPlant};
use std::path::{Path, PathBuf};

/// What a spec describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpecKind {
    /// A controller (`quell_controllers::spec`).
    Controller,
    /// A plant (`quell_plants::spec`, or `quell_plants::mimo_spec` when the spec has
    /// `elements` or `state_space`, `quell_plants::nonlinear` when `model` names a built-in
    /// nonlinear model).
    Plant,
}

/// Why packaging failed.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Writing the archive failed.
    #[error(transparent)]
    Package(#[from] PackageError),
    /// The spec cannot be read or is invalid.
    #[error("{0}: {1}")]
    Spec(PathBuf, String),
    /// The generated description breaks an FMI 2.0 rule.
    #[error("{0}: the generated modelDescription.xml has problems: {1}")]
    Invalid(PathBuf, String),
}

fn check_description<M: Model>(config: &M::Config, source: &Path) -> Result<(), Error> {
    let md = quell_fmu::describe::model_description::<M>(config, None);
    let problems = quell_modeldescription::validate(&md);
    if problems.is_empty() {
        Ok(())
    } else {
        let text: Vec<String> = problems.iter().map(|p| p.to_string()).collect();
        Err(Error::Invalid(source.to_path_buf(), text.join("; ")))
    }
}

fn package_spec<M: Model>(
    spec: &Path,
    library: &str,
    binary_dir: &Path,
    out_dir: &Path,
    date: Option<String>,
) -> Result<PathBuf, Error> {
    let text = std::fs::read_to_string(spec)
        .map_err(|e| Error::Spec(spec.to_path_buf(), e.to_string()))?;
    let config =
        <M::Config as Config>::parse(&text).map_err(|e| Error::Spec(spec.to_path_buf(), e))?;
    check_description::<M>(&config, spec)?;
    let resources = vec![("spec.toml".to_string(), text.into_bytes())];
    Ok(package_model::<M>(
        &config, library, binary_dir, out_dir, date, &resources,
    )?)
}

/// Turns one spec into a validated `.fmu` in `out_dir`.
pub fn package_from_spec(
    kind: SpecKind,
    spec: &Path,
    binary_dir: &Path,
    out_dir: &Path,
    date: Option<String>,
) -> Result<PathBuf, Error> {
    match kind {
        SpecKind::Controller => {
            let text = std::fs::read_to_string(spec)
                .map_err(|e| Error::Spec(spec.to_path_buf(), e.to_string()))?;
            let mimo = text.parse::<toml::Table>().is_ok_and(|t| {
                t.get("model").is_some_and(toml::Value::is_array)
                    || t.contains_key("model_state_space")
            });
            let nonlinear = text
                .parse::<toml::Table>()
                .is_ok_and(|t| t.get("model").is_some_and(toml::Value::is_str));
            if nonlinear {
                package_spec::<NonlinearSpecController>(
                    spec,
                    "quell_nonlinear_controller",
                    binary_dir,
                    out_dir,
                    date,
                )
            } else if mimo {
                package_spec::<MimoSpecController>(
                    spec,
                    "quell_mimo_controller",
                    binary_dir,
                    out_dir,
                    date,
                )
            } else {
                package_spec::<SisoSpecController>(
                    spec,
                    "quell_siso_controller",
                    binary_dir,
                    out_dir,
                    date,
                )
            }
        }
        SpecKind::Plant => {
            let text = std::fs::read_to_string(spec)
                .map_err(|e| Error::Spec(spec.to_path_buf(), e.to_string()))?;
            let table = text.parse::<toml::Table>().ok();
            if table
                .as_ref()
                .is_some_and(|t| t.get("model").is_some_and(toml::Value::is_str))
            {
                package_spec::<NonlinearPlant>(
                    spec,
                    "quell_nonlinear_plant",
                    binary_dir,
                    out_dir,
                    date,
                )
            } else if table
                .as_ref()
                .is_some_and(|t| t.contains_key("elements") || t.contains_key("state_space"))
            {
                package_spec::<MimoSpecPlant>(spec, "quell_mimo_plant", binary_dir, out_dir, date)
            } else {
                package_spec::<SisoSpecPlant>(spec, "quell_siso_plant", binary_dir, out_dir, date)
            }
        }
    }
}

fn specs_in(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "toml"))
                .collect()
        })
        .unwrap_or_default();
    files.sort();
    files
}

/// Packages every built-in FMU and every spec in `controller_specs` and `plant_specs`.
pub fn package_all(
    binary_dir: &Path,
    out_dir: &Path,
    controller_specs: &Path,
    plant_specs: &Path,
    date: Option<String>,
) -> Result<Vec<PathBuf>, Error> {
    let mut out = vec![
        package_model::<quell_controllers::FopdtImcMdob>(
            &(),
            "quell_fopdt_imc_mdob",
            binary_dir,
            out_dir,
            date.clone(),
            &[],
        )?,
        package_model::<quell_plants::FopdtPlantFmu>(
            &(),
            "quell_fopdt_plant",
            binary_dir,
            out_dir,
            date.clone(),
            &[],
        )?,
    ];
    for spec in specs_in(controller_specs) {
        out.push(package_from_spec(
            SpecKind::Controller,
            &spec,
            binary_dir,
            out_dir,
            date.clone(),
        )?);
    }
    for spec in specs_in(plant_specs) {
        out.push(package_from_spec(
            SpecKind::Plant,
            &spec,
            binary_dir,
            out_dir,
            date.clone(),
        )?);
    }
    Ok(out)
}
