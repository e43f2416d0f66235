//! The `quell` command on bad input, as a user meets it: exit codes, messages that name the
//! file and the item, no panic text or Rust Debug output, partial results kept, nothing written
//! outside the output folder, nothing left behind in the temporary folder.

use quell_tests::root;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn quell() -> PathBuf {
    let bin = root().join("target/release/quell");
    assert!(
        bin.is_file(),
        "{} is missing: run scripts/package.sh",
        bin.display()
    );
    bin
}

fn test_fmu(name: &str) -> PathBuf {
    let path = root().join("target/test-fmus").join(name);
    assert!(
        path.is_file(),
        "{} is missing: run target/release/package_test_fmus target/test-fmus",
        path.display()
    );
    path
}

/// Runs quell in `dir` with its own TMPDIR (`dir/tmp`) and RUST_BACKTRACE=1.
fn run_in(dir: &Path, args: &[&str]) -> Output {
    let tmp = dir.join("tmp");
    std::fs::create_dir_all(&tmp).unwrap();
    Command::new(quell())
        .args(args)
        .current_dir(dir)
        .env("TMPDIR", &tmp)
        .env("RUST_BACKTRACE", "1")
        .output()
        .expect("quell runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The checks every failing command passes: the exit code, the message names what it must,
/// and nothing in it is panic text, a backtrace, Rust Debug output or (unless a usage error)
/// the usage text.
fn assert_fails(o: &Output, code: i32, names: &[&str]) {
    let text = stderr(o);
    assert_eq!(o.status.code(), Some(code), "{text}");
    for n in names {
        assert!(text.contains(n), "the message does not name {n:?}: {text}");
    }
    for bad in [
        "panicked at",
        "stack backtrace",
        "RUST_BACKTRACE",
        "Some(",
        "None)",
        "{ source",
        "Usage:",
        "[\"",
    ] {
        assert!(!text.contains(bad), "the message contains {bad:?}: {text}");
    }
}

/// Nothing named `quell-fmu-*` is left in the command's temporary folder.
fn assert_no_leftovers(dir: &Path) {
    let left: Vec<_> = std::fs::read_dir(dir.join("tmp"))
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("quell-fmu-"))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != "tmp")
        .collect();
    v.sort();
    v
}

/// Feedthrough with every value reference set to 0: a description FMI 2.0 forbids.
fn shared_value_references(dir: &Path) -> PathBuf {
    let source = std::fs::read(test_fmu("Feedthrough.fmu")).unwrap();
    let mut archive = zip::ZipArchive::new(std::io::Cursor::new(source)).unwrap();
    let path = dir.join("Shared.fmu");
    let mut out = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
    for i in 0..archive.len() {
        let mut entry = archive.by_index(i).unwrap();
        let name = entry.name().unwrap().to_string();
        let mut bytes = Vec::new();
        std::io::Read::read_to_end(&mut entry, &mut bytes).unwrap();
        if name == "modelDescription.xml" {
            let text = String::from_utf8(bytes).unwrap();
            let mut fixed = String::new();
            let mut rest = text.as_str();
            while let Some(i) = rest.find("valueReference=\"") {
                let (head, tail) = rest.split_at(i + "valueReference=\"".len());
                fixed.push_str(head);
                fixed.push('0');
                rest = &tail[tail.find('"').unwrap()..];
            }
            fixed.push_str(rest);
            bytes = fixed.into_bytes();
        }
        out.start_file(name, zip::write::SimpleFileOptions::default())
            .unwrap();
        std::io::Write::write_all(&mut out, &bytes).unwrap();
    }
    out.finish().unwrap();
    path
}

#[test]
fn files_that_are_not_fmus_are_named_and_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let o = run_in(d, &["simulate", "missing.fmu"]);
    assert_fails(&o, 2, &["missing.fmu", "cannot open"]);
    std::fs::write(d.join("garbage.fmu"), b"not a zip at all").unwrap();
    for cmd in ["simulate", "inspect"] {
        let o = run_in(d, &[cmd, "garbage.fmu"]);
        assert_fails(&o, 2, &["garbage.fmu", "zip"]);
    }
    assert_eq!(files(d), ["garbage.fmu"]);
    assert_no_leftovers(d);
}

#[test]
fn a_description_that_breaks_fmi_rules_is_not_simulated_unless_asked() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let fmu = shared_value_references(d);
    let fmu = fmu.to_str().unwrap();
    let o = run_in(d, &["inspect", fmu]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let shown = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(shown.contains("valueReference 0 is shared by"), "{shown}");
    let o = run_in(d, &["simulate", fmu, "--out", "x.csv"]);
    assert_fails(
        &o,
        2,
        &["Shared.fmu", "int_out", "--ignore-description-errors"],
    );
    assert!(!d.join("x.csv").exists());
    let o = run_in(
        d,
        &[
            "simulate",
            fmu,
            "--out",
            "x.csv",
            "--ignore-description-errors",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).contains("warning"));
    assert!(d.join("x.csv").is_file());
    assert_no_leftovers(d);
}

#[test]
fn bad_settings_name_the_file_the_option_and_the_variable() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let fmu = test_fmu("Feedthrough.fmu");
    let fmu = fmu.to_str().unwrap();
    let cases: &[(&[&str], &[&str])] = &[
        (
            &["--set", "int_in=9999999999"],
            &["Feedthrough.fmu", "int_in", "fmi2Integer"],
        ),
        (&["--set", "nosuch=1"], &["Feedthrough.fmu", "nosuch"]),
        (
            &["--set", "bool_in=maybe"],
            &["bool_in", "Boolean", "maybe"],
        ),
        (&["--set", "int_in"], &["int_in", "name=value"]),
        (&["--record", "nothing"], &["--record", "nothing"]),
        (
            &["--stop", "1e12", "--step", "1"],
            &["Feedthrough.fmu", "--max-steps", "1e12"],
        ),
        (&["--step", "1e-300"], &["--max-steps"]),
        (&["--step=-1"], &["step = -1"]),
        (&["--step", "NaN"], &["step = NaN"]),
        (&["--tolerance", "2"], &["tolerance = 2"]),
    ];
    for (args, names) in cases {
        let mut all = vec!["simulate", fmu, "--out", "x.csv"];
        all.extend_from_slice(args);
        let o = run_in(d, &all);
        assert_fails(&o, 2, names);
        assert_eq!(files(d), Vec::<String>::new(), "{args:?} wrote a file");
    }
    let o = run_in(d, &["simulate", fmu, "--bogus"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("Usage:"), "usage errors show the usage");
    assert_no_leftovers(d);
}

#[test]
fn a_panicking_fmu_prints_no_panic_text_and_keeps_the_rows_so_far() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let fmu = test_fmu("Stair.fmu");
    let fmu = fmu.to_str().unwrap();
    let o = run_in(
        d,
        &["simulate", fmu, "--set", "panic_at=1", "--out", "s.csv"],
    );
    assert_fails(&o, 2, &["Stair.fmu", "t = 1", "Fatal", "s.partial.csv"]);
    assert_eq!(files(d), ["s.partial.csv"]);
    let partial = std::fs::read_to_string(d.join("s.partial.csv")).unwrap();
    let last = partial.lines().last().unwrap();
    assert!(
        last.starts_with("1.0,") || last.starts_with("0.8"),
        "{last}"
    );
    // The FMU's own stop is not an error: every row up to it is kept.
    let o = run_in(d, &["simulate", fmu, "--out", "s.csv"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).contains("ended the simulation at t = 10"));
    let full = std::fs::read_to_string(d.join("s.csv")).unwrap();
    assert_eq!(full.lines().count(), 53);
    assert_no_leftovers(d);
}

#[test]
fn a_file_size_limit_ends_the_run_with_a_message_and_a_rerun_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let fmu = test_fmu("ToleranceOscillator.fmu");
    let script = format!(
        "ulimit -f 3072; exec '{}' simulate '{}' --stop 100000 --out big.csv",
        quell().display(),
        fmu.display()
    );
    std::fs::create_dir_all(d.join("tmp")).unwrap();
    let o = Command::new("sh")
        .arg("-c")
        .arg(&script)
        .current_dir(d)
        .env("TMPDIR", d.join("tmp"))
        .output()
        .unwrap();
    // Not killed by SIGXFSZ: a message naming the file and exit 2.
    assert_fails(&o, 2, &["big.csv", "limit"]);
    assert!(!d.join("big.csv").exists(), "no complete-looking file");
    assert!(d.join("big.partial.csv").is_file());
    // A limit the FMU's own files do not fit: the unpacking error names archive and entry.
    let o = Command::new("sh")
        .arg("-c")
        .arg(format!(
            "ulimit -f 64; exec '{}' simulate '{}' --out small.csv",
            quell().display(),
            fmu.display()
        ))
        .current_dir(d)
        .env("TMPDIR", d.join("tmp"))
        .output()
        .unwrap();
    assert_fails(&o, 2, &["ToleranceOscillator.fmu", "binaries/linux64"]);
    let o = run_in(
        d,
        &[
            "simulate",
            fmu.to_str().unwrap(),
            "--stop",
            "100000",
            "--out",
            "big.csv",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let rows = std::fs::read_to_string(d.join("big.csv")).unwrap();
    assert_eq!(rows.lines().count(), 200_002);
    assert!(
        !d.join("big.partial.csv").exists(),
        "the rerun replaces the partial result"
    );
    assert_no_leftovers(d);
}

#[test]
fn stale_extraction_folders_of_dead_processes_are_removed() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let stale = d.join("tmp/quell-fmu-4194999-abcdef");
    std::fs::create_dir_all(stale.join("binaries")).unwrap();
    std::fs::write(stale.join("binaries/x.so"), b"x").unwrap();
    let foreign = d.join("tmp/someone-else");
    std::fs::create_dir_all(&foreign).unwrap();
    let fmu = test_fmu("Feedthrough.fmu");
    let o = run_in(d, &["inspect", fmu.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(!stale.exists(), "the dead process's folder is removed");
    assert!(foreign.exists(), "other folders are left alone");
    assert_no_leftovers(d);
}

fn scenario_text() -> String {
    std::fs::read_to_string(root().join("tests/scenarios/closed_loop_short.toml")).unwrap()
}

/// Writes a scenario into `d/in/` and runs it into `d/out/x`.
fn run_scenario(d: &Path, text: &str, extra: &[&str]) -> Output {
    std::fs::create_dir_all(d.join("in")).unwrap();
    std::fs::write(d.join("in/s.toml"), text).unwrap();
    let fmus = root().join("target/fmus");
    let mut args = vec![
        "run",
        "in/s.toml",
        "--fmus",
        fmus.to_str().unwrap(),
        "--out",
        "out/x",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    run_in(d, &args)
}

#[test]
fn names_that_would_write_outside_the_output_folder_are_refused() {
    let base = scenario_text();
    let cases = [
        (
            base.replace("name = \"closed_loop_short\"", "name = \"../../x\""),
            "../../x",
        ),
        (
            base.replace("name = \"imc\"", "name = \"/tmp/x\""),
            "/tmp/x",
        ),
        (
            format!("{base}\n[[plots]]\nname = \"../p\"\ntitle = \"t\"\nsignal = \"plant.y\"\ncases = [\"imc\"]\n"),
            "../p",
        ),
    ];
    for (text, name) in cases {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let o = run_scenario(d, &text, &[]);
        assert_fails(&o, 2, &["s.toml", name]);
        assert_eq!(files(d), ["in"], "{name}: nothing written");
    }
}

#[test]
fn nonsense_settings_in_a_scenario_are_refused_with_the_field_named() {
    let base = scenario_text();
    let cases = [
        (
            "step = 0.01",
            "step = 0.01\noutput_interval = 0.0",
            "output_interval",
        ),
        (
            "step = 0.01",
            "step = 0.01\noutput_interval = -1.0",
            "output_interval",
        ),
        (
            "step = 0.01",
            "step = 0.01\noutput_interval = nan",
            "output_interval",
        ),
        (
            "reference = \"controller.r\"",
            "reference = \"controller.r\"\nfrom = 10.0\nto = 5.0",
            "tracking",
        ),
        (
            "reference = \"controller.r\"",
            "reference = \"controller.r\"\nfrom = nan",
            "tracking",
        ),
        ("stop = 20.0", "stop = 1e12", "--max-steps"),
        ("step = 0.01", "step = 1e-300", "--max-steps"),
        ("after = -0.2", "after = inf", "controller.r"),
        (
            "\"controller.theta\" = 0.5",
            "\"controller.q_order\" = 9999999999",
            "q_order",
        ),
    ];
    for (from, to, named) in cases {
        let text = base.replacen(from, to, 1);
        assert_ne!(text, base, "{from}");
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let o = run_scenario(d, &text, &[]);
        assert_fails(&o, 2, &[named]);
        assert!(!d.join("out/x/report.md").exists(), "{to}");
    }
}

#[test]
fn a_run_owns_its_output_folder() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::create_dir_all(d.join("out/x")).unwrap();
    std::fs::write(d.join("out/x/thesis.pdf"), b"mine").unwrap();
    let o = run_scenario(d, &scenario_text(), &[]);
    assert_fails(&o, 2, &["out/x", "--force"]);
    assert_eq!(std::fs::read(d.join("out/x/thesis.pdf")).unwrap(), b"mine");
    let o = run_scenario(d, &scenario_text(), &["--force"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(!d.join("out/x/thesis.pdf").exists());
    assert!(d.join("out/x/report.md").is_file());
    // A rerun empties what the earlier run wrote: no stale file survives beside new ones.
    std::fs::write(d.join("out/x/stale.csv"), b"old").unwrap();
    let o = run_scenario(d, &scenario_text(), &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(!d.join("out/x/stale.csv").exists());
    assert!(d.join("out/x/report.md").is_file());
    assert_eq!(files(&d.join("out")), ["x"], "nothing beside the folder");
    assert_no_leftovers(d);
}

#[test]
fn assertions_gate_the_run_and_the_junit_file_names_value_and_bound() {
    use quick_xml::events::Event;
    let dir = tempfile::tempdir().unwrap();
    let scenario = root().join("tests/scenarios/assertions_short.toml");
    let fmus = root().join("target/fmus");
    let junit = dir.path().join("junit.xml");
    let o = run_in(
        dir.path(),
        &[
            "run",
            scenario.to_str().unwrap(),
            "--fmus",
            fmus.to_str().unwrap(),
            "--out",
            "out",
            "--no-accuracy",
            "--junit",
            junit.to_str().unwrap(),
        ],
    );
    // One assertion fails: exit 1 (a check), naming it.
    assert_fails(
        &o,
        1,
        &["Every controller keeps the overshoot below 0.3 [maadc]"],
    );
    let xml = std::fs::read_to_string(&junit).unwrap();
    let mut reader = quick_xml::Reader::from_str(&xml);
    let (mut cases, mut failures, mut skipped) = (Vec::new(), Vec::new(), 0);
    loop {
        match reader.read_event().unwrap() {
            Event::Start(e) | Event::Empty(e) => {
                let attr = |name: &str| {
                    e.attributes()
                        .flatten()
                        .find(|a| a.key.into_inner() == name)
                        .map(|a| {
                            a.normalized_value(quick_xml::XmlVersion::Explicit1_0)
                                .unwrap()
                                .into_owned()
                        })
                };
                match e.name().into_inner() {
                    "testcase" => cases.push(attr("name").unwrap()),
                    "failure" => failures.push(attr("message").unwrap()),
                    "skipped" => skipped += 1,
                    _ => {}
                }
            }
            Event::Eof => break,
            _ => {}
        }
    }
    // Five assertions, one of them on each of the three cases, and each case's implicit
    // "runs without FMU error".
    assert_eq!(cases.len(), 10, "{cases:?}");
    assert!(cases.iter().any(|c| c == "maadc runs without FMU error"));
    assert!(cases
        .iter()
        .any(|c| c == "MAADC's overshoot is at least 0.1 (it is detuned here)"));
    assert_eq!(skipped, 1, "the documented finding is skipped, not failed");
    assert_eq!(failures.len(), 1, "{failures:?}");
    assert!(
        failures[0].starts_with("maadc tracking.overshoot = 3.78")
            && failures[0].ends_with("expected below 3e-1"),
        "{}",
        failures[0]
    );
    // The HTML report stands alone: the plot is inline, nothing is linked.
    let html = std::fs::read_to_string(dir.path().join("out/report.html")).unwrap();
    assert!(
        html.contains("<svg") && !html.contains("<img"),
        "{}",
        &html[..html.len().min(400)]
    );
    assert!(html.contains("<table>"));
}

#[test]
fn a_run_that_fails_in_an_fmu_fails_its_assertion_and_the_other_scenarios_go_on() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let text = std::fs::read_to_string(root().join("tests/scenarios/assertions_short.toml"))
        .unwrap()
        .replacen(
            "\n[[assertions]]\n",
            "\n[[cases]]\nname = \"broken\"\nlabel = \"overflowing disturbance\"\nsignals = { \"plant.d1\" = { type = \"step\", time = 1.0, after = 1e308 } }\n\n[[assertions]]\n",
            1,
        );
    std::fs::create_dir_all(d.join("in")).unwrap();
    std::fs::write(d.join("in/a.toml"), text).unwrap();
    std::fs::copy(
        root().join("tests/scenarios/closed_loop_short.toml"),
        d.join("in/b.toml"),
    )
    .unwrap();
    let fmus = root().join("target/fmus");
    let o = run_in(
        d,
        &[
            "run",
            "in",
            "--fmus",
            fmus.to_str().unwrap(),
            "--out",
            "out",
            "--no-accuracy",
            "--junit",
            "junit.xml",
        ],
    );
    assert_fails(
        &o,
        1,
        &["broken runs without FMU error", "numerical failure"],
    );
    let report = std::fs::read_to_string(d.join("out/report.md")).unwrap();
    assert!(report.contains("Not every run completed"), "{report}");
    // The other scenario is reported in full.
    assert!(
        report.contains("Conical tank closed loop, 20 s (cross-check)")
            && report.contains("| IMC |")
    );
    let junit = std::fs::read_to_string(d.join("junit.xml")).unwrap();
    assert!(
        junit.contains("name=\"broken runs without FMU error\">\n      <failure"),
        "{junit}"
    );
}

#[test]
fn package_takes_the_libraries_of_binaries_and_names_a_missing_one() {
    // scripts/package.sh packages the whole-program optimized libraries of target/fmu.
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::create_dir_all(d.join("empty")).unwrap();
    let spec = root().join("fmu/specs/test_problem_a_aadc.toml");
    let spec = spec.to_str().unwrap();
    let o = run_in(
        d,
        &[
            "package",
            "--controller",
            spec,
            "--binaries",
            "empty",
            "--out",
            "out",
        ],
    );
    assert_fails(&o, 2, &["empty/libquell_siso_controller.so", "not found"]);
    assert!(!d.join("out").exists(), "nothing written");
    let binaries = root().join("target/fmu");
    let o = run_in(
        d,
        &[
            "-q",
            "package",
            "--controller",
            spec,
            "--binaries",
            binaries.to_str().unwrap(),
            "--out",
            "out",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let fmu = std::fs::File::open(d.join("out/TestProblemAAadc.fmu")).unwrap();
    let mut archive = zip::ZipArchive::new(fmu).unwrap();
    let mut packaged = Vec::new();
    std::io::Read::read_to_end(
        &mut archive
            .by_name("binaries/linux64/quell_testproblemaaadc.so")
            .unwrap(),
        &mut packaged,
    )
    .unwrap();
    let built = std::fs::read(binaries.join("libquell_siso_controller.so")).unwrap();
    assert!(packaged == built, "the packaged library is target/fmu's");
}
