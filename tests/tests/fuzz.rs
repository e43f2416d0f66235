//! Fuzz targets on stable Rust (proptest): the modelDescription reader, the unpacker, the spec,
//! scenario, expression and CSV parsers and the model fit of `quell identify`, each seeded with the shipped files and mutated; and
//! random fmi2 call sequences (wrong order, bad values, saved and corrupted states) against
//! every FMU kind, checked against the FMI 2.0 Co-Simulation state machine written out here.
//!
//! Each target runs a bounded number of cases from a fixed seed, so the test command is
//! deterministic; `QUELL_FUZZ_CASES` and `QUELL_FUZZ_SEED` run longer or other campaigns. A
//! failing case is shrunk and kept by proptest in `tests/tests/fuzz.proptest-regressions`,
//! which every later run replays first.

use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, TestCaseError, TestRunner};
use quell_tests::root;
use quell_validate::import::{CallError, Fmu, FmuState, Instance, Status};
use std::path::{Path, PathBuf};

fn config(default_cases: u32) -> Config {
    let env = |name: &str| std::env::var(name).ok().and_then(|v| v.parse::<u64>().ok());
    let cases = env("QUELL_FUZZ_CASES").map_or(default_cases, |n| n as u32);
    // A fixed seed keeps the test command deterministic; QUELL_FUZZ_SEED explores others.
    let seed = env("QUELL_FUZZ_SEED").unwrap_or(0x5155_454c_4c00_0001);
    Config {
        cases,
        max_shrink_iters: 500,
        rng_seed: proptest::test_runner::RngSeed::Fixed(seed),
        source_file: Some(file!()),
        ..Config::default()
    }
}

/// One edit of a seed file.
#[derive(Debug, Clone)]
enum Edit {
    Delete(usize, usize),
    /// Insert token `t` repeated `r` times at `p` (long repeats: deep nesting, huge sizes).
    Insert(usize, usize, usize),
    Flip(usize, u8),
    Duplicate(usize, usize),
    Truncate(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        1 => (any::<usize>(), 1usize..200).prop_map(|(p, l)| Edit::Delete(p, l)),
        4 => (
            any::<usize>(),
            any::<usize>(),
            prop_oneof![9 => 1usize..4, 1 => 100usize..20_000]
        )
            .prop_map(|(p, t, r)| Edit::Insert(p, t, r)),
        1 => (any::<usize>(), 1u8..=255).prop_map(|(p, b)| Edit::Flip(p, b)),
        1 => (any::<usize>(), 1usize..400).prop_map(|(p, l)| Edit::Duplicate(p, l)),
        1 => any::<usize>().prop_map(Edit::Truncate),
    ]
}

fn apply(seed: &[u8], edits: &[Edit], tokens: &[&str]) -> Vec<u8> {
    let mut v = seed.to_vec();
    for e in edits {
        match *e {
            Edit::Delete(p, l) if !v.is_empty() => {
                let p = p % v.len();
                let end = (p + l).min(v.len());
                v.drain(p..end);
            }
            Edit::Insert(p, t, r) => {
                let p = p % (v.len() + 1);
                let token = tokens[t % tokens.len()].repeat(r);
                v.splice(p..p, token.into_bytes());
            }
            Edit::Flip(p, b) if !v.is_empty() => {
                let p = p % v.len();
                v[p] ^= b;
            }
            Edit::Duplicate(p, l) if !v.is_empty() => {
                let p = p % v.len();
                let end = (p + l).min(v.len());
                let chunk = v[p..end].to_vec();
                v.splice(p..p, chunk);
            }
            Edit::Truncate(p) => {
                let p = p % (v.len() + 1);
                v.truncate(p);
            }
            _ => {}
        }
    }
    v
}

/// A seed (by index) and the edits made to it.
fn mutated(seeds: usize) -> impl Strategy<Value = (usize, Vec<Edit>)> {
    (0..seeds, prop::collection::vec(edit(), 1..6))
}

fn files_with_extension(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == ext))
        .collect();
    v.sort();
    v
}

fn every_fmu() -> Vec<PathBuf> {
    let mut v = files_with_extension(&root().join("target/fmus"), "fmu");
    v.extend(files_with_extension(
        &root().join("target/test-fmus"),
        "fmu",
    ));
    assert!(
        v.len() >= 40,
        "run scripts/package.sh and package_test_fmus first"
    );
    v
}

fn entry(fmu: &Path, name: &str) -> Vec<u8> {
    let file = std::fs::File::open(fmu).unwrap();
    let mut archive = zip::ZipArchive::new(file).unwrap();
    let mut e = archive.by_name(name).unwrap();
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut e, &mut bytes).unwrap();
    bytes
}

const XML_TOKENS: &[&str] = &[
    "<",
    ">",
    "\"",
    "'",
    "=",
    "/>",
    "</ScalarVariable>",
    "<ScalarVariable name=\"x\" valueReference=\"4294967295\" causality=\"input\"><Real start=\"1\"/></ScalarVariable>",
    "<Real start=\"nan\"/>",
    "&amp;",
    "&#0;",
    "&bogus;",
    "<!--",
    "-->",
    "<![CDATA[",
    "]]>",
    "fmiVersion=\"3.0\"",
    "valueReference=\"-1\"",
    "1e999",
    "\u{0}",
    "\u{feff}",
    "<Unknown index=\"0\"/>",
    "index=\"99999999\"",
    "dependencies=\"1 2 3\"",
    " ",
    "\n",
    "é",
    "<!DOCTYPE x [<!ENTITY a \"aaaaaaaaaa\">]>",
    "&a;",
    "<ModelStructure>",
];

#[test]
fn model_description_reader_survives_mutated_descriptions() {
    let seeds: Vec<Vec<u8>> = every_fmu()
        .iter()
        .map(|f| entry(f, "modelDescription.xml"))
        .collect();
    let mut runner = TestRunner::new(config(2000));
    runner
        .run(&mutated(seeds.len()), |(i, edits)| {
            let bytes = apply(&seeds[i], &edits, XML_TOKENS);
            let text = String::from_utf8_lossy(&bytes);
            match quell_modeldescription::read(&text) {
                Ok(md) => {
                    let _ = quell_modeldescription::validate(&md);
                    let again = quell_modeldescription::write(&md);
                    let back = quell_modeldescription::read(&again);
                    prop_assert!(
                        back.is_ok(),
                        "written description does not read back: {back:?}"
                    );
                }
                Err(e) => prop_assert!(!e.to_string().is_empty()),
            }
            Ok(())
        })
        .unwrap();
}

const NAMES: &[&str] = &[
    "modelDescription.xml",
    "binaries/linux64/x.so",
    "resources/a..b.txt",
    "../escape.txt",
    "a/../../escape.txt",
    "/tmp/absolute.txt",
    "C:\\windows.txt",
    "binaries\\..\\..\\escape.txt",
    "",
    ".",
    "a//b",
    "resources/",
    "résumé.txt",
    "documentation/index.html",
    "aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa.txt",
];

#[derive(Debug, Clone)]
enum EntryKind {
    File(Vec<u8>),
    /// Many zeros, compressed: a small archive entry that inflates far.
    Zeros(usize),
    Directory,
    Symlink(usize),
}

fn entry_kind() -> impl Strategy<Value = EntryKind> {
    prop_oneof![
        4 => prop::collection::vec(any::<u8>(), 0..64).prop_map(EntryKind::File),
        1 => (1usize..8_000_000).prop_map(EntryKind::Zeros),
        1 => Just(EntryKind::Directory),
        1 => any::<usize>().prop_map(EntryKind::Symlink),
    ]
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let p = e.path();
            out.push(p.clone());
            if e.file_type().map(|t| t.is_dir()).unwrap_or(false) {
                walk(&p, out);
            }
        }
    }
}

/// Only the archive and the target folder exist beside each other; nothing escaped.
fn assert_contained(case: &Path, target: &Path) -> Result<(), TestCaseError> {
    let mut all = Vec::new();
    walk(case, &mut all);
    for p in all {
        let ok = p == case.join("arch.fmu") || p.starts_with(target) || target.starts_with(&p);
        prop_assert!(ok, "written outside the target: {}", p.display());
    }
    Ok(())
}

#[test]
fn unpacker_contains_every_hostile_archive() {
    use quell_validate::import::unpack::{unpack_with, Limits};
    use std::io::Write;
    let limits = Limits {
        entry_bytes: 4 << 20,
        total_bytes: 6 << 20,
        entries: 20,
    };
    let strategy = prop::collection::vec((0..NAMES.len(), entry_kind()), 0..8);
    let mut runner = TestRunner::new(config(400));
    runner
        .run(&strategy, |entries| {
            let dir = tempfile::tempdir().unwrap();
            let case = dir.path().canonicalize().unwrap();
            let archive = case.join("arch.fmu");
            {
                let mut z = zip::ZipWriter::new(std::fs::File::create(&archive).unwrap());
                let options = zip::write::SimpleFileOptions::default()
                    .compression_method(zip::CompressionMethod::Deflated);
                for (name, kind) in &entries {
                    let name = NAMES[*name];
                    let written = match kind {
                        EntryKind::File(bytes) => z
                            .start_file(name, options)
                            .and_then(|()| z.write_all(bytes).map_err(Into::into)),
                        EntryKind::Zeros(n) => z
                            .start_file(name, options)
                            .and_then(|()| z.write_all(&vec![0u8; *n]).map_err(Into::into)),
                        EntryKind::Directory => z.add_directory(name, options),
                        EntryKind::Symlink(t) => {
                            z.add_symlink(name, NAMES[t % NAMES.len()], options)
                        }
                    };
                    if written.is_err() {
                        // The writer refused the name; the archive stays as it is.
                        continue;
                    }
                }
                let _ = z.finish();
            }
            let target = case.join("out/deep");
            let _ = unpack_with(&archive, &target, limits);
            assert_contained(&case, &target)?;
            Ok(())
        })
        .unwrap();
    // Real archives with flipped bytes.
    let seed = std::fs::read(root().join("target/test-fmus/Feedthrough.fmu")).unwrap();
    let strategy = prop::collection::vec((any::<usize>(), 1u8..=255), 1..20);
    let mut runner = TestRunner::new(config(150));
    runner
        .run(&strategy, |flips| {
            let mut bytes = seed.clone();
            for (p, b) in flips {
                let p = p % bytes.len();
                bytes[p] ^= b;
            }
            let dir = tempfile::tempdir().unwrap();
            let case = dir.path().canonicalize().unwrap();
            std::fs::write(case.join("arch.fmu"), &bytes).unwrap();
            let target = case.join("out/deep");
            if let Err(e) = unpack_with(&case.join("arch.fmu"), &target, limits) {
                prop_assert!(e.to_string().contains("arch.fmu"), "{e}");
            }
            assert_contained(&case, &target)?;
            Ok(())
        })
        .unwrap();
}

const TOML_TOKENS: &[&str] = &[
    "=",
    "\"",
    "'",
    "[",
    "]",
    "[[model]]",
    "{",
    "}",
    ",",
    "\n",
    "nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "0",
    "-1",
    "4294967295",
    "18446744073709551616",
    "0.0",
    "1e-300",
    "true",
    "\"../../x\"",
    "\nden = [1, ",
    "\nnum = [0]\n",
    "\nimc_order = ",
    "\nkind = \"maadc\"\n",
    "\ndelay = ",
    "x",
    "#",
    "é",
    "1.0, ",
    "-(",
];

#[test]
fn spec_checks_survive_mutated_specs() {
    use quell_package::SpecKind;
    let mut seeds: Vec<(SpecKind, Vec<u8>)> = Vec::new();
    for p in files_with_extension(&root().join("fmu/specs"), "toml") {
        seeds.push((SpecKind::Controller, std::fs::read(p).unwrap()));
    }
    for p in files_with_extension(&root().join("plants/specs"), "toml") {
        seeds.push((SpecKind::Plant, std::fs::read(p).unwrap()));
    }
    let mut runner = TestRunner::new(config(1500));
    runner
        .run(&mutated(seeds.len()), |(i, edits)| {
            let (kind, seed) = &seeds[i];
            let bytes = apply(seed, &edits, TOML_TOKENS);
            let text = String::from_utf8_lossy(&bytes);
            if let Err(e) = quell_package::check_spec(*kind, Path::new("fuzz.toml"), &text) {
                let m = e.to_string();
                prop_assert!(m.starts_with("fuzz.toml"), "{m}");
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn scenario_parser_survives_mutated_scenarios() {
    use quell_validate::scenario::Scenario;
    let mut seeds: Vec<Vec<u8>> = files_with_extension(&root().join("validate/scenarios"), "toml")
        .into_iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    seeds.push(std::fs::read(root().join("tests/scenarios/closed_loop_short.toml")).unwrap());
    let mut runner = TestRunner::new(config(2000));
    runner
        .run(&mutated(seeds.len()), |(i, edits)| {
            let bytes = apply(&seeds[i], &edits, TOML_TOKENS);
            let text = String::from_utf8_lossy(&bytes);
            if let Err(e) = Scenario::parse(&text, "fuzz.toml") {
                prop_assert!(!e.to_string().is_empty());
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn sweep_spec_parser_survives_mutated_sweeps() {
    use quell_validate::sweep::{design, spec::SweepSpec};
    let mut seeds: Vec<Vec<u8>> = files_with_extension(&root().join("validate/sweeps"), "toml")
        .into_iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    for name in ["sweep_short.toml", "sweep_oat.toml"] {
        seeds.push(std::fs::read(root().join("tests/scenarios").join(name)).unwrap());
    }
    let mut runner = TestRunner::new(config(2000));
    runner
        .run(&mutated(seeds.len()), |(i, edits)| {
            let bytes = apply(&seeds[i], &edits, TOML_TOKENS);
            let text = String::from_utf8_lossy(&bytes);
            match SweepSpec::parse(&text, "fuzz.toml") {
                Err(e) => {
                    let m = e.to_string();
                    prop_assert!(m.starts_with("fuzz.toml"), "{m}");
                }
                // An accepted spec makes its samples without panicking, each with one value
                // per parameter (the first and the last sample, not all: a count is bounded
                // but may be large).
                Ok(spec) => {
                    let n = spec.count();
                    let nominal = vec![1.0; spec.parameters.len()];
                    for index in [0, n.saturating_sub(1)].into_iter().filter(|i| *i < n) {
                        let values = design::sample(&spec, &nominal, index);
                        prop_assert_eq!(values.len(), spec.parameters.len());
                    }
                }
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn shard_reader_survives_mutated_shard_files() {
    use quell_validate::sweep::table::{parse_shard, shard_text, Row};
    let parameters = vec!["plant.K".to_string(), "plant.T".to_string()];
    let metrics = vec!["tracking.iae".to_string()];
    let rows: Vec<Row> = (0..6)
        .map(|i| Row {
            index: i,
            parameters: vec![12.6 * (1.0 + i as f64 / 100.0), 53.6],
            metrics: vec![if i == 3 {
                f64::NAN
            } else {
                1.0 / (i + 1) as f64
            }],
            error: (i == 3).then(|| "FMU \"plant\": refused, badly".to_string()),
        })
        .collect();
    let seed = shard_text(&parameters, &metrics, &rows).into_bytes();
    const TOKENS: &[&str] = &[
        ",",
        "\"",
        "\n",
        "NaN",
        "inf",
        "-",
        "1e999",
        "9999999999999999999999",
        "\r\n",
        "",
    ];
    let mut runner = TestRunner::new(config(3000));
    runner
        .run(&mutated(1), |(_, edits)| {
            let bytes = apply(&seed, &edits, TOKENS);
            let text = String::from_utf8_lossy(&bytes);
            match parse_shard(&text, &parameters, &metrics) {
                Err(e) => prop_assert!(e.starts_with("line "), "{e}"),
                Ok(back) => {
                    for r in back {
                        prop_assert_eq!(r.parameters.len(), 2);
                        prop_assert_eq!(r.metrics.len(), 1);
                    }
                }
            }
            Ok(())
        })
        .unwrap();
}

const SSD_TOKENS: &[&str] = &[
    "<",
    ">",
    "/>",
    "</",
    "\"",
    "=",
    "&amp;",
    "&",
    "<ssd:System name=\"x\">",
    "<ssd:Elements>",
    "<ssd:Component name=\"c\" source=\"../x.fmu\">",
    "<ssv:Real value=\"nan\"/>",
    "<ssd:Connection startElement=\"a\" startConnector=\"b\"/>",
    "<![CDATA[",
    "]]>",
    "<!--",
    "-->",
    "<?xml version=\"1.0\"?>",
    "\u{0}",
    "é",
    "1e999",
    "startTime=\"-1\"",
];

#[test]
fn ssd_reader_survives_mutated_descriptions() {
    use quell_validate::ssp::ssd::{
        self, Component, Connection, Connector, ConnectorType, Parameter, ParameterValue, Ssd,
    };
    let written = Ssd {
        name: "n".into(),
        system: "s".into(),
        components: vec![Component {
            name: "plant".into(),
            source: "resources/P.fmu".into(),
            connectors: vec![Connector {
                name: "u".into(),
                kind: "input".into(),
                ty: ConnectorType::Real,
            }],
            parameters: vec![
                Parameter {
                    name: "T".into(),
                    value: ParameterValue::Real(2.5),
                },
                Parameter {
                    name: "on".into(),
                    value: ParameterValue::Boolean(true),
                },
            ],
            parameter_set: Some("p".into()),
        }],
        connections: vec![Connection {
            start_element: "plant".into(),
            start_connector: "y".into(),
            end_element: "plant".into(),
            end_connector: "u".into(),
        }],
        start: Some(0.0),
        stop: Some(1.0),
        step: Some(0.1),
        order: Some("jacobi".into()),
        coupling: Some("hold".into()),
    }
    .to_xml();
    let ssv = "<ssv:ParameterSet xmlns:ssv=\"http://ssp-standard.org/SSP1/SystemStructureParameterValues\" name=\"x\"><ssv:Parameters><ssv:Parameter name=\"K\"><ssv:Integer value=\"3\"/></ssv:Parameter></ssv:Parameters></ssv:ParameterSet>";
    let seeds = [written.into_bytes(), ssv.as_bytes().to_vec()];
    let mut runner = TestRunner::new(config(3000));
    runner
        .run(&mutated(seeds.len()), |(i, edits)| {
            let bytes = apply(&seeds[i], &edits, SSD_TOKENS);
            let text = String::from_utf8_lossy(&bytes);
            if i == 0 {
                let mut files =
                    |name: &str| -> Result<String, String> { Err(format!("{name}: no such file")) };
                if let Err(e) = ssd::read(&text, "fuzz.ssd", &mut files) {
                    prop_assert!(e.to_string().starts_with("fuzz.ssd: "), "{e}");
                }
            } else if let Ok((_, parameters)) = ssd::read_ssv(&text) {
                prop_assert!(parameters.len() <= ssd::MAX_ITEMS);
            }
            Ok(())
        })
        .unwrap();
}

const EXPRESSION_TOKENS: &[&str] = &[
    "x", "y", "z", "k", "1", "0", "2.5", "1e308", "1e-308", "nan", "+", "-", "*", "/", "^", "(",
    ")", ",", "sin", "cos", "exp", "ln", "sqrt", "tanh", "abs", "pow", "max", "min", " ",
    "unknown", "((", "e", ".", "1e", "--", "**",
];

#[test]
fn expression_parser_survives_random_and_deep_expressions() {
    use quell_control::nonlinear::expression::Expr;
    let names: Vec<String> = ["x", "y", "z", "k"].iter().map(|s| s.to_string()).collect();
    let token_list = prop::collection::vec(0..EXPRESSION_TOKENS.len(), 0..80);
    let nesting = (0usize..4, 0usize..200_000);
    let mut runner = TestRunner::new(config(5000));
    runner
        .run(&(token_list, nesting), |(tokens, (wrap, depth))| {
            let mut text: String = tokens.iter().map(|&t| EXPRESSION_TOKENS[t]).collect();
            // Deep nesting and long chains: bounded by the parser's limits, not the stack.
            match wrap {
                1 => text = format!("{}{text}{}", "(".repeat(depth), ")".repeat(depth)),
                2 => text = format!("{}{text}", "-".repeat(depth)),
                3 => text = format!("{text}{}", "+x".repeat(depth / 2)),
                _ => {}
            }
            if let Ok(e) = Expr::compile(&text, &names) {
                let _ = e.eval(&[1.0f64, 2.0, -0.5, 3.0]);
            }
            Ok(())
        })
        .unwrap();
}

const CSV_TOKENS: &[&str] = &[
    ",", "\"", "\n", "\r\n", "nan", "inf", "1e309", "-0", "time", "x", "  ", "1.5", "abc", "\u{0}",
    "\"time\"", "-1",
];

#[test]
fn csv_parser_survives_mutated_tables() {
    let seeds: Vec<Vec<u8>> = vec![
        b"\"time\",\"x\",\"y\"\n0.0,1.0,2.0\n0.5,1.5,2.5\n1.0,2.0,3.0\n".to_vec(),
        b"time,u\n0,0\n1,1\n1,2\n2,2\n".to_vec(),
    ];
    let mut runner = TestRunner::new(config(3000));
    runner
        .run(&mutated(seeds.len()), |(i, edits)| {
            let bytes = apply(&seeds[i], &edits, CSV_TOKENS);
            let text = String::from_utf8_lossy(&bytes);
            if let Ok(t) = quell_validate::csv::parse_csv(&text) {
                let times = t.time();
                prop_assert!(times.windows(2).all(|w| w[0] <= w[1]));
                prop_assert!(t.rows.iter().flatten().all(|x| x.is_finite()));
            }
            Ok(())
        })
        .unwrap();
}

fn record_value() -> impl Strategy<Value = f64> {
    prop_oneof![
        300 => -10.0..10.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(1e300),
        1 => Just(-1e-300),
        1 => Just(0.0),
    ]
}

#[test]
fn model_fit_survives_random_records() {
    // Any record: refused with a typed error, or fitted with finite parameters, in bounded
    // time (records of up to 40 samples, increments that may be zero, negative or huge).
    let dt = prop_oneof![20 => 0.01..2.0f64, 1 => record_value()];
    let record = proptest::collection::vec((dt, record_value(), record_value()), 0..40);
    let fitted = std::sync::atomic::AtomicUsize::new(0);
    let mut runner = TestRunner::new(config(300));
    runner
        .run(&(record, any::<bool>()), |(rows, second)| {
            let mut t = Vec::with_capacity(rows.len());
            let mut now = 0.0;
            for (dt, _, _) in &rows {
                now += dt;
                t.push(now);
            }
            let u: Vec<f64> = rows.iter().map(|r| r.1).collect();
            let y: Vec<f64> = rows.iter().map(|r| r.2).collect();
            let structure = if second {
                quell_control::identify::Structure::Sopdt
            } else {
                quell_control::identify::Structure::Fopdt
            };
            let options = quell_control::identify::FitOptions { structure };
            if let Ok(fit) = quell_control::identify::fit(&t, &u, &y, options) {
                prop_assert!(
                    fit.parameters.iter().all(|p| p.value.is_finite()),
                    "{:?}",
                    fit.parameters
                );
                fitted.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
            Ok(())
        })
        .unwrap();
    // The campaign reaches the optimizer, not only the checks.
    assert!(fitted.into_inner() > 30);
}

// ---------------------------------------------------------------------------------------------
// fmi2 call sequences

/// The FMI 2.0 Co-Simulation states a caller can reach without asynchronous steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum S {
    Instantiated,
    Init,
    StepComplete,
    StepFailed,
    Terminated,
    Error,
}

#[derive(Debug, Clone)]
enum Call {
    Setup {
        tolerance: usize,
        start: usize,
        stop: usize,
    },
    EnterInit,
    ExitInit,
    SetReal {
        var: Index,
        value: usize,
    },
    SetInteger {
        var: Index,
        value: i32,
    },
    SetBoolean {
        var: Index,
        value: bool,
    },
    SetString {
        var: Index,
        value: usize,
    },
    Get {
        var: Index,
    },
    GetUnknown,
    DoStep {
        h: usize,
        t: usize,
    },
    SetInputDerivative {
        var: Index,
        order: i32,
        value: usize,
    },
    GetOutputDerivative {
        var: Index,
        order: i32,
    },
    GetState,
    SetState(Index),
    FreeState(Index),
    Serialize(Index),
    Deserialize {
        saved: Index,
        flip: Option<(usize, u8)>,
    },
    Terminate,
    Reset,
    RealStatus,
    BooleanStatus,
    CancelStep,
    DebugLogging(bool),
}

const TOLERANCES: &[Option<f64>] = &[None, Some(1e-6), Some(0.0), Some(f64::NAN), Some(2.0)];
const STARTS: &[f64] = &[0.0, 0.0, 0.0, 5.0, f64::NAN, -1e308];
const STOPS: &[Option<f64>] = &[
    None,
    Some(100.0),
    Some(1.0),
    Some(-1.0),
    Some(f64::INFINITY),
];
const STEPS: &[f64] = &[
    0.01,
    0.01,
    0.1,
    0.5,
    0.0,
    -0.1,
    f64::NAN,
    f64::INFINITY,
    1e-9,
    3.0,
];
/// Real values: 0 = the start value, 1 = near it, then hostile ones.
const REALS: &[f64] = &[
    f64::NAN,
    f64::NAN,
    0.0,
    1.0,
    -1.0,
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    1e308,
    0.5,
];
const STRINGS: &[&str] = &["", "a", "päss ✓", "0.5", "x\ny"];

fn call() -> impl Strategy<Value = Call> {
    prop_oneof![
        3 => (0..TOLERANCES.len(), 0..STARTS.len(), 0..STOPS.len())
            .prop_map(|(tolerance, start, stop)| Call::Setup { tolerance, start, stop }),
        3 => Just(Call::EnterInit),
        3 => Just(Call::ExitInit),
        6 => (any::<Index>(), 0..REALS.len()).prop_map(|(var, value)| Call::SetReal { var, value }),
        1 => (any::<Index>(), any::<i32>()).prop_map(|(var, value)| Call::SetInteger { var, value }),
        1 => (any::<Index>(), any::<bool>()).prop_map(|(var, value)| Call::SetBoolean { var, value }),
        1 => (any::<Index>(), 0..STRINGS.len()).prop_map(|(var, value)| Call::SetString { var, value }),
        4 => any::<Index>().prop_map(|var| Call::Get { var }),
        1 => Just(Call::GetUnknown),
        12 => (0..STEPS.len(), prop_oneof![8 => Just(0usize), 1 => Just(1usize), 1 => Just(2usize)])
            .prop_map(|(h, t)| Call::DoStep { h, t }),
        1 => (any::<Index>(), 0i32..3, 0..REALS.len())
            .prop_map(|(var, order, value)| Call::SetInputDerivative { var, order, value }),
        1 => (any::<Index>(), 0i32..3).prop_map(|(var, order)| Call::GetOutputDerivative { var, order }),
        2 => Just(Call::GetState),
        2 => any::<Index>().prop_map(Call::SetState),
        1 => any::<Index>().prop_map(Call::FreeState),
        1 => any::<Index>().prop_map(Call::Serialize),
        2 => (any::<Index>(), prop::option::of((any::<usize>(), 1u8..=255)))
            .prop_map(|(saved, flip)| Call::Deserialize { saved, flip }),
        1 => Just(Call::Terminate),
        1 => Just(Call::Reset),
        1 => Just(Call::RealStatus),
        1 => Just(Call::BooleanStatus),
        1 => Just(Call::CancelStep),
        1 => any::<bool>().prop_map(Call::DebugLogging),
    ]
}

/// The state machine's expectation for one call.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Expect {
    /// The call must fail with fmi2Error and change nothing.
    Refused,
    /// The call is allowed with these arguments (its result is checked by the caller).
    Allowed,
    /// Allowed or refused (a model may reject a value); never Fatal, and a refusal changes
    /// nothing.
    Either,
    /// A step with good arguments: done, or fmi2Discard (the FMU cannot take it or ends the
    /// simulation), or fmi2Error (the model failed: Error state).
    Step,
}

use Expect::*;

/// What the FMI 2.0 CS state table (section 4.2.4) and the function descriptions say.
fn in_states(s: S, states: &[S]) -> Expect {
    if states.contains(&s) {
        Allowed
    } else {
        Refused
    }
}

const READABLE: &[S] = &[
    S::Init,
    S::StepComplete,
    S::StepFailed,
    S::Terminated,
    S::Error,
];
const WRITABLE: &[S] = &[S::Instantiated, S::Init, S::StepComplete];
const STATEFUL: &[S] = &[
    S::Instantiated,
    S::Init,
    S::StepComplete,
    S::StepFailed,
    S::Terminated,
    S::Error,
];

struct Saved {
    state: FmuState,
    s: S,
    t: f64,
    stop: Option<f64>,
    ended: bool,
}

/// Serialized bytes with the state, time, stop time and ended flag they hold.
type Serialized = (Vec<u8>, S, f64, Option<f64>, bool);

struct Model<'a> {
    fmu: &'a Fmu,
    inst: Instance,
    s: S,
    t: f64,
    stop: Option<f64>,
    saved: Vec<Saved>,
    serialized: Vec<Serialized>,
    /// Set after an fmi2Discard that ended the simulation (fmi2Terminated).
    ended: bool,
}

/// The variables the calls use (Stair's `panic_at`, which asks for a panic, left out).
fn variables(fmu: &Fmu) -> Vec<&quell_modeldescription::ScalarVariable> {
    fmu.description
        .model_variables
        .variables
        .iter()
        .filter(|v| v.name != "panic_at")
        .collect()
}

fn check_call<T>(
    what: &str,
    expect: Expect,
    result: &Result<T, CallError>,
) -> Result<bool, TestCaseError> {
    if let Err(e) = result {
        prop_assert!(
            e.status != Status::Fatal,
            "{what}: fmi2Fatal without a panic: {e}"
        );
        if e.status == Status::Error {
            prop_assert!(
                e.messages.iter().any(|m| m.message.contains(e.function)),
                "{what}: the error log does not name {}: {:?}",
                e.function,
                e.messages
            );
        }
    }
    match expect {
        Refused => {
            let refused = matches!(result, Err(e) if e.status == Status::Error);
            prop_assert!(refused, "{what}: expected fmi2Error");
        }
        Allowed => {
            prop_assert!(
                result.is_ok(),
                "{what}: expected success, got {:?}",
                result.as_ref().err()
            );
        }
        Either => {
            if let Err(e) = result {
                prop_assert!(e.status == Status::Error, "{what}: {e}");
            }
        }
        Step => {
            if let Err(e) = result {
                prop_assert!(
                    matches!(e.status, Status::Error | Status::Discard),
                    "{what}: {e}"
                );
            }
        }
    }
    Ok(result.is_ok())
}

impl Model<'_> {
    fn step(&mut self, call: &Call) -> Result<(), TestCaseError> {
        let vars = variables(self.fmu);
        let what = format!("{call:?} in {:?} at t = {}", self.s, self.t);
        let s = self.s;
        match call {
            Call::Setup {
                tolerance,
                start,
                stop,
            } => {
                let (tol, t0, tstop) = (TOLERANCES[*tolerance], STARTS[*start], STOPS[*stop]);
                let good = tol.is_none_or(|x| x.is_finite() && x > 0.0 && x < 1.0)
                    && t0.is_finite()
                    && tstop.is_none_or(|x| x.is_finite() && x > t0);
                let expect = match in_states(s, &[S::Instantiated]) {
                    Allowed if good => Allowed,
                    _ => Refused,
                };
                let r = self.inst.setup_experiment(tol, t0, tstop);
                if check_call(&what, expect, &r)? {
                    self.t = t0;
                    self.stop = tstop;
                }
            }
            Call::EnterInit => {
                let r = self.inst.enter_initialization_mode();
                if check_call(&what, in_states(s, &[S::Instantiated]), &r)? {
                    self.s = S::Init;
                }
            }
            Call::ExitInit => {
                let expect = match in_states(s, &[S::Init]) {
                    Allowed => Either,
                    e => e,
                };
                let r = self.inst.exit_initialization_mode();
                if check_call(&what, expect, &r)? {
                    self.s = S::StepComplete;
                }
            }
            Call::SetReal { var, value } => {
                let reals: Vec<_> = vars.iter().filter(|v| v.real.is_some()).collect();
                if reals.is_empty() {
                    return Ok(());
                }
                let v = reals[var.index(reals.len())];
                let start = v.real.as_ref().and_then(|r| r.start).unwrap_or(0.0);
                let x = match value {
                    0 => start,
                    1 => start * 1.01 + 0.001,
                    i => REALS[*i],
                };
                let expect = self.set_expectation(v, x.is_finite());
                let r = self.inst.set_real(&[v.value_reference], &[x]);
                check_call(&what, expect, &r)?;
            }
            Call::SetInteger { var, value } => {
                let ints: Vec<_> = vars
                    .iter()
                    .filter(|v| v.integer.is_some() || v.enumeration.is_some())
                    .collect();
                if ints.is_empty() {
                    return Ok(());
                }
                let v = ints[var.index(ints.len())];
                let expect = self.set_expectation(v, true);
                let r = self.inst.set_integer(&[v.value_reference], &[*value]);
                check_call(&what, expect, &r)?;
            }
            Call::SetBoolean { var, value } => {
                let bools: Vec<_> = vars.iter().filter(|v| v.boolean.is_some()).collect();
                if bools.is_empty() {
                    return Ok(());
                }
                let v = bools[var.index(bools.len())];
                let expect = self.set_expectation(v, true);
                let r = self.inst.set_boolean(&[v.value_reference], &[*value]);
                check_call(&what, expect, &r)?;
            }
            Call::SetString { var, value } => {
                let strings: Vec<_> = vars.iter().filter(|v| v.string.is_some()).collect();
                if strings.is_empty() {
                    return Ok(());
                }
                let v = strings[var.index(strings.len())];
                let expect = self.set_expectation(v, true);
                let r = self
                    .inst
                    .set_string(&[v.value_reference], &[STRINGS[*value]]);
                check_call(&what, expect, &r)?;
            }
            Call::Get { var } => {
                let v = vars[var.index(vars.len())];
                let vr = [v.value_reference];
                let expect = in_states(s, READABLE);
                // Reading may find a numerical failure (an output that overflowed for huge
                // inputs): fmi2Error saying so, and the Error state.
                let expect = if expect == Allowed { Either } else { expect };
                let r = if v.real.is_some() {
                    self.inst.get_real(&vr).map(drop)
                } else if v.integer.is_some() || v.enumeration.is_some() {
                    self.inst.get_integer(&vr).map(drop)
                } else if v.boolean.is_some() {
                    self.inst.get_boolean(&vr).map(drop)
                } else {
                    self.inst.get_string(&vr).map(drop)
                };
                check_call(&what, expect, &r)?;
                if let (Err(e), Either) = (&r, expect) {
                    let failure = e
                        .messages
                        .iter()
                        .any(|m| m.message.contains("numerical failure"));
                    prop_assert!(failure, "{what}: {e}");
                    self.s = S::Error;
                }
            }
            Call::GetUnknown => {
                let unknown = vars.iter().map(|v| v.value_reference).max().unwrap_or(0) + 1000;
                check_call(&what, Refused, &self.inst.get_real(&[unknown]))?;
            }
            Call::DoStep { h, t } => {
                let h = STEPS[*h];
                let t = match t {
                    0 => self.t,
                    1 => self.t + 1.0,
                    _ => f64::NAN,
                };
                let good = t == self.t
                    && h.is_finite()
                    && h > 0.0
                    && self
                        .stop
                        .is_none_or(|stop| t + h <= stop + 1e-9 * stop.abs().max(1.0));
                let expect = match in_states(s, &[S::StepComplete]) {
                    Allowed if good => Step,
                    _ => Refused,
                };
                let r = self.inst.do_step(t, h);
                check_call(&what, expect, &r)?;
                match &r {
                    Ok(_) => self.t += h,
                    Err(e) if e.status == Status::Discard => {
                        prop_assert!(good, "{what}: fmi2Discard for arguments that are wrong");
                        self.s = S::StepFailed;
                        self.ended = self.inst.get_boolean_status(3).unwrap_or(false);
                    }
                    Err(_) if good && s == S::StepComplete => self.s = S::Error,
                    Err(_) => {}
                }
            }
            Call::SetInputDerivative { var, order, value } => {
                // Value references are per type: pick among the Reals.
                let reals: Vec<_> = vars.iter().filter(|v| v.real.is_some()).collect();
                if reals.is_empty() {
                    return Ok(());
                }
                let v = reals[var.index(reals.len())];
                let continuous_input = v.real.is_some()
                    && v.causality() == quell_modeldescription::Causality::Input
                    && v.variability() == quell_modeldescription::Variability::Continuous;
                let x = REALS[*value];
                let what = format!("{what} ({} {:?} {:?})", v.name, v.causality, v.variability);
                let expect = if continuous_input && *order == 1 && x.is_finite() {
                    match in_states(s, WRITABLE) {
                        Allowed => Either,
                        e => e,
                    }
                } else {
                    Refused
                };
                let r = self
                    .inst
                    .set_real_input_derivative(v.value_reference, *order, x);
                check_call(&what, expect, &r)?;
            }
            Call::GetOutputDerivative { var, order } => {
                let reals: Vec<_> = vars.iter().filter(|v| v.real.is_some()).collect();
                if reals.is_empty() {
                    return Ok(());
                }
                let v = reals[var.index(reals.len())];
                let output =
                    v.real.is_some() && v.causality() == quell_modeldescription::Causality::Output;
                let expect = if output && *order == 1 {
                    Either
                } else {
                    Refused
                };
                let expect = if matches!(s, S::Instantiated) {
                    Refused
                } else {
                    expect
                };
                let r = self
                    .inst
                    .get_real_output_derivative(v.value_reference, *order);
                check_call(&what, expect, &r)?;
            }
            Call::GetState => {
                let r = self.inst.get_fmu_state();
                check_call(&what, in_states(s, STATEFUL), &r)?;
                if let Ok(state) = r {
                    if self.saved.len() < 8 {
                        self.saved.push(Saved {
                            state,
                            s,
                            t: self.t,
                            stop: self.stop,
                            ended: self.ended,
                        });
                    } else {
                        self.inst.free_fmu_state(state).unwrap();
                    }
                }
            }
            Call::SetState(k) => {
                if self.saved.is_empty() {
                    return Ok(());
                }
                let saved = &self.saved[k.index(self.saved.len())];
                let r = self.inst.set_fmu_state(&saved.state);
                if check_call(&what, in_states(s, STATEFUL), &r)? {
                    self.s = saved.s;
                    self.t = saved.t;
                    self.stop = saved.stop;
                    self.ended = saved.ended;
                }
            }
            Call::FreeState(k) => {
                if self.saved.is_empty() {
                    return Ok(());
                }
                let saved = self.saved.remove(k.index(self.saved.len()));
                let r = self.inst.free_fmu_state(saved.state);
                check_call(&what, in_states(s, STATEFUL), &r)?;
            }
            Call::Serialize(k) => {
                if self.saved.is_empty() {
                    return Ok(());
                }
                let saved = &self.saved[k.index(self.saved.len())];
                let r = self.inst.serialize_fmu_state(&saved.state);
                // A state that overflowed (huge inputs or slopes) is refused with the reason,
                // never handed out as bytes that de-serialization would refuse.
                let expect = match in_states(s, STATEFUL) {
                    Allowed => Either,
                    e => e,
                };
                check_call(&what, expect, &r)?;
                if let (Err(e), Allowed) = (&r, in_states(s, STATEFUL)) {
                    let why = e
                        .messages
                        .iter()
                        .any(|m| m.message.contains("cannot be serialized"));
                    prop_assert!(why, "{what}: {e}");
                }
                if let Ok(bytes) = r {
                    let (ss, t, stop, ended) = (saved.s, saved.t, saved.stop, saved.ended);
                    self.serialized.push((bytes, ss, t, stop, ended));
                }
            }
            Call::Deserialize { saved, flip } => {
                if self.serialized.is_empty() {
                    return Ok(());
                }
                let (bytes, ss, t, stop, ended) =
                    self.serialized[saved.index(self.serialized.len())].clone();
                let mut bytes = bytes;
                if let Some((p, b)) = flip {
                    let p = p % bytes.len();
                    bytes[p] ^= b;
                }
                let expect = match in_states(s, STATEFUL) {
                    Allowed if flip.is_some() => Refused,
                    e => e,
                };
                let r = self.inst.deserialize_fmu_state(&bytes);
                check_call(&what, expect, &r)?;
                if let Ok(state) = r {
                    if self.saved.len() < 8 {
                        self.saved.push(Saved {
                            state,
                            s: ss,
                            t,
                            stop,
                            ended,
                        });
                    } else {
                        self.inst.free_fmu_state(state).unwrap();
                    }
                }
            }
            Call::Terminate => {
                // Terminate computes the final outputs, which may be a numerical failure.
                let expect = match s {
                    S::StepComplete | S::StepFailed | S::Error => Either,
                    _ => Refused,
                };
                let r = self.inst.terminate();
                if check_call(&what, expect, &r)? {
                    self.s = S::Terminated;
                } else if expect == Either && s != S::Error {
                    let e = r.unwrap_err();
                    let failure = e
                        .messages
                        .iter()
                        .any(|m| m.message.contains("numerical failure"));
                    prop_assert!(failure, "{what}: {e}");
                    self.s = S::Error;
                }
            }
            Call::Reset => {
                let r = self.inst.reset();
                check_call(&what, Allowed, &r)?;
                self.s = S::Instantiated;
                self.t = 0.0;
                self.stop = None;
                self.ended = false;
            }
            Call::RealStatus => {
                let expect = match s {
                    S::StepComplete | S::StepFailed | S::Terminated => Allowed,
                    S::Error => Either,
                    _ => Refused,
                };
                let r = self.inst.get_real_status(2);
                check_call(&what, expect, &r)?;
                if let (Ok(last), S::StepComplete) = (&r, s) {
                    prop_assert!(
                        (last - self.t).abs() <= 1e-9 * self.t.abs().max(1.0),
                        "{what}: fmi2LastSuccessfulTime = {last}"
                    );
                }
            }
            Call::BooleanStatus => {
                let expect = match s {
                    S::StepComplete | S::StepFailed | S::Terminated => Allowed,
                    S::Error => Either,
                    _ => Refused,
                };
                let r = self.inst.get_boolean_status(3);
                check_call(&what, expect, &r)?;
                if let (Ok(terminated), S::StepFailed) = (&r, s) {
                    prop_assert_eq!(*terminated, self.ended, "{}", what);
                }
            }
            Call::CancelStep => {
                // No step is ever pending (steps are synchronous).
                check_call(&what, Refused, &self.inst.cancel_step())?;
            }
            Call::DebugLogging(on) => {
                let r = self.inst.set_debug_logging(*on, &[]);
                check_call(&what, in_states(s, STATEFUL), &r)?;
            }
        }
        Ok(())
    }

    /// A set call: refused outside the writable states, for outputs and locals, for fixed
    /// parameters once stepping, and for non-finite Reals; otherwise the model may still
    /// refuse a value (out of range, a failed design).
    fn set_expectation(&self, v: &quell_modeldescription::ScalarVariable, finite: bool) -> Expect {
        use quell_modeldescription::{Causality as C, Variability as V};
        if in_states(self.s, WRITABLE) == Refused || !finite {
            return Refused;
        }
        let settable = match (v.causality(), v.variability()) {
            (C::Input, _) => true,
            (C::Parameter, V::Tunable) => true,
            (C::Parameter, V::Fixed) => self.s != S::StepComplete,
            _ => false,
        };
        if settable {
            Either
        } else {
            Refused
        }
    }
}

#[test]
fn every_fmu_kind_follows_the_fmi2_state_machine_under_random_calls() {
    // One FMU per binary (every cdylib the packager uses) and the test FMUs.
    let names = [
        "target/fmus/FopdtImcMdob.fmu",
        "target/fmus/FopdtPlant.fmu",
        "target/fmus/ConicalTankMaadc.fmu",
        "target/fmus/TestProblemA.fmu",
        "target/fmus/FourTankDirect.fmu",
        "target/fmus/WoodBerry.fmu",
        "target/fmus/CstrMaadc.fmu",
        "target/fmus/Cstr.fmu",
        "target/fmus/ConicalTankSignals.fmu",
        "target/test-fmus/Feedthrough.fmu",
        "target/test-fmus/Stair.fmu",
        "target/test-fmus/ToleranceOscillator.fmu",
    ];
    let fmus: Vec<Fmu> = names
        .iter()
        .map(|n| Fmu::open(&root().join(n)).unwrap_or_else(|e| panic!("{n}: {e}")))
        .collect();
    let strategy = (0..fmus.len(), prop::collection::vec(call(), 1..60));
    let mut runner = TestRunner::new(config(5000));
    runner
        .run(&strategy, |(k, calls)| {
            let fmu = &fmus[k];
            let inst = fmu.instantiate("fuzz").unwrap();
            let mut model = Model {
                fmu,
                inst,
                s: S::Instantiated,
                t: 0.0,
                stop: None,
                saved: Vec::new(),
                serialized: Vec::new(),
                ended: false,
            };
            for c in &calls {
                model
                    .step(c)
                    .map_err(|e| TestCaseError::fail(format!("{}: {e}", names[k])))?;
            }
            let Model { inst, saved, .. } = model;
            for s in saved {
                let _ = inst.free_fmu_state(s.state);
            }
            Ok(())
        })
        .unwrap();
}

/// Regression for the hangs found above (a matrix exponential of a huge norm asked for 2⁶⁴
/// squarings): every packaged FMU, every Real parameter and input set to extreme finite
/// values, one initialization and two steps: each call ends, and none is fmi2Fatal.
#[test]
fn extreme_values_in_every_variable_of_every_fmu_end_every_call() {
    for path in every_fmu() {
        let fmu = Fmu::open(&path).unwrap();
        let settable: Vec<_> = variables(&fmu)
            .into_iter()
            .filter(|v| {
                v.real.is_some()
                    && matches!(
                        v.causality(),
                        quell_modeldescription::Causality::Parameter
                            | quell_modeldescription::Causality::Input
                    )
            })
            .collect();
        for v in settable {
            for x in [1e308, -1e308, 1e-308, 1e150] {
                let what = format!("{}: {} = {x}", path.display(), v.name);
                let inst = fmu.instantiate("extreme").unwrap();
                inst.setup_experiment(None, 0.0, None).unwrap();
                let calls = [
                    inst.set_real(&[v.value_reference], &[x]).err(),
                    inst.enter_initialization_mode().err(),
                    inst.exit_initialization_mode().err(),
                    inst.do_step(0.0, 0.01).err(),
                    inst.do_step(0.01, 0.01).err(),
                    inst.get_real(&[v.value_reference]).err(),
                ];
                for e in calls.into_iter().flatten() {
                    assert!(e.status != Status::Fatal, "{what}: {e}");
                }
            }
        }
    }
}
