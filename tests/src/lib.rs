//! Helpers for the end-to-end tests: where the packaged FMUs are.
#![deny(unsafe_code)]
#![warn(missing_docs)]

use quell_validate::import::{Fmu, Instance, LogMessage};
use std::path::PathBuf;

/// The workspace root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The folder the packager writes to (`scripts/package.sh`).
pub fn fmu_dir() -> PathBuf {
    root().join("target/fmus")
}

/// Opens a packaged FMU by file name; panics with the remedy when it is missing.
pub fn open(name: &str) -> Fmu {
    let path = fmu_dir().join(name);
    assert!(
        path.is_file(),
        "{} is missing: run scripts/package.sh before the tests",
        path.display()
    );
    Fmu::open(&path).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// The controller FMU.
pub fn controller() -> Fmu {
    open("FopdtImcMdob.fmu")
}

/// The plant FMU.
pub fn plant() -> Fmu {
    open("FopdtPlant.fmu")
}

/// Value reference of `name` in `fmu`.
pub fn vr(fmu: &Fmu, name: &str) -> u32 {
    fmu.variable(name)
        .unwrap_or_else(|| panic!("no variable {name}"))
        .value_reference
}

/// An instance taken to the stepping state at t = 0 with a stop time.
pub fn stepping(fmu: &Fmu, name: &str) -> Instance {
    let inst = fmu.instantiate(name).expect("instantiate");
    inst.setup_experiment(None, 0.0, Some(1000.0)).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    inst
}

/// Asserts that one of `log` mentions every string in `needles`.
pub fn assert_logged(log: &[LogMessage], needles: &[&str]) {
    assert!(
        log.iter()
            .any(|m| needles.iter().all(|n| m.message.contains(n))),
        "no log message contains {needles:?}; log: {log:#?}"
    );
}

/// Packages `text` as a spec of `kind` into a temporary folder: "ok <path>" or the error.
pub fn try_spec(kind: quell_package::SpecKind, text: &str) -> String {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let path = dir.path().join("spec.toml");
    std::fs::write(&path, text).expect("writable temporary folder");
    let bin = root().join("target/release");
    match quell_package::package_from_spec(kind, &path, &bin, dir.path(), None) {
        Ok(p) => format!("ok {}", p.display()),
        Err(e) => e.to_string(),
    }
}

/// Runs the packaged `quell` binary in `dir` with its own TMPDIR (`dir/tmp`).
pub fn quell_in(dir: &std::path::Path, args: &[&str]) -> std::process::Output {
    let tmp = dir.join("tmp");
    std::fs::create_dir_all(&tmp).expect("a temporary folder");
    std::process::Command::new(root().join("target/release/quell"))
        .args(args)
        .current_dir(dir)
        .env("TMPDIR", &tmp)
        .output()
        .expect("quell runs")
}
