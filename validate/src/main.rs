//! `quell-validate [--scenarios DIR] [--fmus DIR] [--out DIR]`: runs every thesis scenario and
//! writes CSV results, plots and `report.md`.

use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    let mut scenarios = PathBuf::from("validate/scenarios");
    let mut fmus = PathBuf::from("target/fmus");
    let mut out = PathBuf::from("results");
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        let Some(value) = args.next() else {
            eprintln!("usage: quell-validate [--scenarios DIR] [--fmus DIR] [--out DIR]");
            return ExitCode::from(2);
        };
        match flag.as_str() {
            "--scenarios" => scenarios = value.into(),
            "--fmus" => fmus = value.into(),
            "--out" => out = value.into(),
            _ => {
                eprintln!("unknown option {flag}; usage: quell-validate [--scenarios DIR] [--fmus DIR] [--out DIR]");
                return ExitCode::from(2);
            }
        }
    }
    match quell_validate::run::run_all(&scenarios, &fmus, &out) {
        Ok(summary) => {
            println!(
                "{} scenarios, {} cases; thesis claims: {} hold, {} fail; report: {}",
                summary.scenarios,
                summary.cases,
                summary.claims_hold,
                summary.claims_failed.len(),
                summary.report.display()
            );
            for f in &summary.claims_failed {
                println!("claim does not hold: {f}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("quell-validate: {e}");
            ExitCode::FAILURE
        }
    }
}
