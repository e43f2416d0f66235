//! `quell package`: specs in, validated `.fmu` files out.

use super::Failure;
use quell_package::SpecKind;
use std::path::PathBuf;

/// Build FMUs from controller and plant specs.
#[derive(Debug, clap::Args)]
#[command(after_help = "Examples:
  quell package                                  every built-in FMU and every shipped spec
  quell package --controller my_pid_imc.toml --out my_fmus
  quell package --plant heater.toml --controller heater_maadc.toml
  quell package --source my_test_signals.toml --out my_fmus
  quell package --binaries target/fmu            binaries of cargo build --profile fmu

The FMU binaries are taken from --binaries, by default the folder of this executable
(cargo build --release).")]
pub struct Args {
    /// A controller spec to package (repeatable). Without --controller, --plant or --source,
    /// every built-in FMU and every spec of --controller-specs, --plant-specs and
    /// --source-specs is packaged.
    #[arg(long, value_name = "SPEC")]
    controller: Vec<PathBuf>,
    /// A plant spec to package (repeatable).
    #[arg(long, value_name = "SPEC")]
    plant: Vec<PathBuf>,
    /// A signal-source spec to package (repeatable).
    #[arg(long, value_name = "SPEC")]
    source: Vec<PathBuf>,
    /// Output folder.
    #[arg(long, default_value = "target/fmus")]
    out: PathBuf,
    /// Folder of the shipped controller specs.
    #[arg(long, default_value = "fmu/specs", value_name = "DIR")]
    controller_specs: PathBuf,
    /// Folder of the shipped plant specs.
    #[arg(long, default_value = "plants/specs", value_name = "DIR")]
    plant_specs: PathBuf,
    /// Folder of the shipped signal-source specs.
    #[arg(long, default_value = "fmu/sources", value_name = "DIR")]
    source_specs: PathBuf,
    /// Folder of the built FMU libraries (libquell_*.so); default: this executable's folder.
    #[arg(long, value_name = "DIR")]
    binaries: Option<PathBuf>,
}

pub fn run(args: Args, quiet: bool) -> Result<(), Failure> {
    let binary_dir = match args.binaries {
        Some(dir) => dir,
        None => std::env::current_exe()
            .ok()
            .and_then(|exe| exe.parent().map(PathBuf::from))
            .ok_or_else(|| Failure::error("cannot locate the folder of this executable"))?,
    };
    let date = std::env::var("QUELL_GENERATION_DATE").ok();
    let paths = if args.controller.is_empty() && args.plant.is_empty() && args.source.is_empty() {
        quell_package::package_all(
            &binary_dir,
            &args.out,
            &args.controller_specs,
            &args.plant_specs,
            &args.source_specs,
            date,
        )?
    } else {
        let mut paths = Vec::new();
        for (kind, specs) in [
            (SpecKind::Controller, &args.controller),
            (SpecKind::Plant, &args.plant),
        ] {
            for spec in specs {
                paths.push(quell_package::package_from_spec(
                    kind,
                    spec,
                    &binary_dir,
                    &args.out,
                    date.clone(),
                )?);
            }
        }
        for spec in &args.source {
            paths.push(quell_package::package_source_file(
                spec,
                &binary_dir,
                &args.out,
                date.clone(),
            )?);
        }
        paths
    };
    if !quiet {
        for p in &paths {
            println!("{}", p.display());
        }
    }
    Ok(())
}
