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
    /// A controller spec.
    Controller,
    /// A plant spec.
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
    text: String,
    library: &str,
    binary_dir: &Path,
    out_dir: &Path,
    date: Option<String>,
) -> Result<PathBuf, Error> {
    let config = checked::<M>(spec, &text)?;
    let resources = vec![("spec.toml".to_string(), text.into_bytes())];
    Ok(package_model::<M>(
        &config, library, binary_dir, out_dir, date, &resources,
    )?)
}

/// Parses and designs a spec for model `M` and checks the description it gives.
fn checked<M: Model>(spec: &Path, text: &str) -> Result<M::Config, Error> {
    let config =
        <M::Config as Config>::parse(text).map_err(|e| Error::Spec(spec.to_path_buf(), e))?;
    quell_fmu::check_variable_names::<M>(&config)
        .map_err(|e| Error::Spec(spec.to_path_buf(), e))?;
    check_description::<M>(&config, spec)?;
    Ok(config)
}

/// Checks a spec's text as packaging would (parse, design, variable names, the generated
/// description) without writing anything; `label` names it in errors.
pub fn check_spec(kind: SpecKind, label: &Path, text: &str) -> Result<(), Error> {
    use quell_spec::Family;
    let role = match kind {
        SpecKind::Controller => quell_spec::Role::Controller,
        SpecKind::Plant => quell_spec::Role::Plant,
    };
    let family = quell_spec::family(text, role)
        .map_err(|e| Error::Spec(label.to_path_buf(), e.to_string()))?;
    match family {
        Family::SisoController => checked::<SisoSpecController>(label, text).map(drop),
        Family::MimoController => checked::<MimoSpecController>(label, text).map(drop),
        Family::NonlinearController => checked::<NonlinearSpecController>(label, text).map(drop),
        Family::SisoPlant => checked::<SisoSpecPlant>(label, text).map(drop),
        Family::MimoPlant => checked::<MimoSpecPlant>(label, text).map(drop),
        Family::NonlinearPlant => checked::<NonlinearPlant>(label, text).map(drop),
    }
}

/// Largest spec file read (the spec layer's own bound).
const MAX_SPEC_BYTES: u64 = quell_spec::bounds::MAX_SPEC_BYTES as u64;

fn read_spec(spec: &Path) -> Result<String, Error> {
    let fail = |e: String| Error::Spec(spec.to_path_buf(), e);
    let size = std::fs::metadata(spec)
        .map_err(|e| fail(e.to_string()))?
        .len();
    if size > MAX_SPEC_BYTES {
        return Err(fail(format!(
            "{size} bytes; a spec is at most {MAX_SPEC_BYTES} bytes"
        )));
    }
    std::fs::read_to_string(spec).map_err(|e| fail(e.to_string()))
}

/// Turns one spec into a validated `.fmu` in `out_dir`; the spec's family (from its model
/// section, [`quell_spec::family`]) picks the binary.
pub fn package_from_spec(
    kind: SpecKind,
    spec: &Path,
    binary_dir: &Path,
    out_dir: &Path,
    date: Option<String>,
) -> Result<PathBuf, Error> {
    use quell_spec::Family;
    let text = read_spec(spec)?;
    let role = match kind {
        SpecKind::Controller => quell_spec::Role::Controller,
        SpecKind::Plant => quell_spec::Role::Plant,
    };
    let family = quell_spec::family(&text, role)
        .map_err(|e| Error::Spec(spec.to_path_buf(), e.to_string()))?;
    let (b, o) = (binary_dir, out_dir);
    match family {
        Family::SisoController => {
            package_spec::<SisoSpecController>(spec, text, "quell_siso_controller", b, o, date)
        }
        Family::MimoController => {
            package_spec::<MimoSpecController>(spec, text, "quell_mimo_controller", b, o, date)
        }
        Family::NonlinearController => package_spec::<NonlinearSpecController>(
            spec,
            text,
            "quell_nonlinear_controller",
            b,
            o,
            date,
        ),
        Family::SisoPlant => {
            package_spec::<SisoSpecPlant>(spec, text, "quell_siso_plant", b, o, date)
        }
        Family::MimoPlant => {
            package_spec::<MimoSpecPlant>(spec, text, "quell_mimo_plant", b, o, date)
        }
        Family::NonlinearPlant => {
            package_spec::<NonlinearPlant>(spec, text, "quell_nonlinear_plant", b, o, date)
        }
    }
}

/// Packages a signal source (the inputs of a scenario case, see `quell ssp export`) into
/// `out_dir`; `label` names it in errors.
pub fn package_signal_source(
    spec: &quell_spec::source::SignalSourceSpec,
    label: &Path,
    binary_dir: &Path,
    out_dir: &Path,
    date: Option<String>,
) -> Result<PathBuf, Error> {
    use quell_controllers::SignalSource;
    let fail = |e: String| Error::Spec(label.to_path_buf(), e);
    spec.check().map_err(|e| fail(e.to_string()))?;
    quell_fmu::check_variable_names::<SignalSource>(spec).map_err(fail)?;
    check_description::<SignalSource>(spec, label)?;
    let text = spec.to_toml().map_err(|e| fail(e.to_string()))?;
    let resources = vec![("spec.toml".to_string(), text.into_bytes())];
    Ok(package_model::<SignalSource>(
        spec,
        "quell_signal_source",
        binary_dir,
        out_dir,
        date,
        &resources,
    )?)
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

/// Packages the signal-source spec file `spec` (see [`quell_spec::source`]) into `out_dir`.
pub fn package_source_file(
    spec: &Path,
    binary_dir: &Path,
    out_dir: &Path,
    date: Option<String>,
) -> Result<PathBuf, Error> {
    let text = read_spec(spec)?;
    let parsed = quell_spec::source::SignalSourceSpec::parse(&text)
        .map_err(|e| Error::Spec(spec.to_path_buf(), e.to_string()))?;
    package_signal_source(&parsed, spec, binary_dir, out_dir, date)
}

/// Packages every built-in FMU and every spec in `controller_specs`, `plant_specs` and
/// `source_specs` (signal sources).
pub fn package_all(
    binary_dir: &Path,
    out_dir: &Path,
    controller_specs: &Path,
    plant_specs: &Path,
    source_specs: &Path,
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
    for spec in specs_in(source_specs) {
        out.push(package_source_file(
            &spec,
            binary_dir,
            out_dir,
            date.clone(),
        )?);
    }
    Ok(out)
}
