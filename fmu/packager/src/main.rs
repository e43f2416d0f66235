//! `quell-package [--out DIR]`: writes every `.fmu` from the release shared libraries that sit
//! next to this executable (run `cargo build --release --workspace` first; `scripts/package.sh`
//! does both).

use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    let mut args = std::env::args().skip(1);
    let mut out = PathBuf::from("target/fmus");
    while let Some(arg) = args.next() {
        match (arg.as_str(), args.next()) {
            ("--out", Some(dir)) => out = PathBuf::from(dir),
            _ => {
                eprintln!("usage: quell-package [--out DIR]");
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
    let generated_at = std::env::var("QUELL_GENERATION_DATE").ok();
    match quell_package::package_all(&binary_dir, &out, generated_at) {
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
