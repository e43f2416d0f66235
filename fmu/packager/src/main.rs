//! `quell-package [--out DIR] [--controller-specs DIR] [--plant-specs DIR]` writes every
//! built-in FMU and every spec-driven one; `quell-package --controller FILE.toml [--out DIR]`
//! (or `--plant FILE.toml`) turns one spec into a validated `.fmu`. The shared libraries are
//! taken from the folder of this executable (run `cargo build --release --workspace` first;
//! `scripts/package.sh` does both).

use quell_package::SpecKind;
use std::path::PathBuf;
use std::process::ExitCode;

const USAGE: &str = "usage: quell-package [--out DIR] [--controller-specs DIR] [--plant-specs DIR]\n       quell-package (--controller | --plant) SPEC.toml [--out DIR]";

fn main() -> ExitCode {
    let mut args = std::env::args().skip(1);
    let mut out = PathBuf::from("target/fmus");
    let mut controller_specs = PathBuf::from("fmu/specs");
    let mut plant_specs = PathBuf::from("plants/specs");
    let mut single: Option<(SpecKind, PathBuf)> = None;
    while let Some(arg) = args.next() {
        let Some(value) = args.next() else {
            eprintln!("{USAGE}");
            return ExitCode::from(2);
        };
        match arg.as_str() {
            "--out" => out = value.into(),
            "--controller-specs" => controller_specs = value.into(),
            "--plant-specs" => plant_specs = value.into(),
            "--controller" => single = Some((SpecKind::Controller, value.into())),
            "--plant" => single = Some((SpecKind::Plant, value.into())),
            _ => {
                eprintln!("unknown option {arg}\n{USAGE}");
                return ExitCode::from(2);
            }
        }
    }
    let binary_dir = match std::env::current_exe() {
        Ok(exe) => exe.parent().map(PathBuf::from).unwrap_or_default(),
        Err(e) => {
            eprintln!("quell-package: cannot locate the build directory: {e}");
            return ExitCode::FAILURE;
        }
    };
    let date = std::env::var("QUELL_GENERATION_DATE").ok();
    let result = match single {
        Some((kind, spec)) => {
            quell_package::package_from_spec(kind, &spec, &binary_dir, &out, date).map(|p| vec![p])
        }
        None => {
            quell_package::package_all(&binary_dir, &out, &controller_specs, &plant_specs, date)
        }
    };
    match result {
        Ok(paths) => {
            for p in paths {
                println!("{}", p.display());
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("quell-package: {e}");
            ExitCode::FAILURE
        }
    }
}
