//! Parameter sweeps (`quell sweep`): each sample equals the case run directly with its
//! parameters; local, multi-threaded, sharded-and-merged runs write the same files byte for
//! byte; failed runs are kept as rows; bad specs and broken shard folders are refused with the
//! file and the item named.

use quell_tests::{fmu_dir, root};
use quell_validate::scenario::{RunOptions, Scenario};
use quell_validate::sweep::spec::SweepSpec;
use quell_validate::sweep::{Shard, Study};
use std::path::{Path, PathBuf};
use std::process::Output;

fn quell(dir: &Path, args: &[&str]) -> Output {
    quell_tests::quell_in(dir, args)
}

fn spec_path(name: &str) -> PathBuf {
    root().join("tests/scenarios").join(name)
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn every_sample_equals_the_case_run_directly_with_its_parameters() {
    let spec = SweepSpec::load(&spec_path("sweep_oat.toml")).unwrap();
    let study = Study::open(spec, &fmu_dir()).unwrap();
    // Nominal values: theta from the scenario's parameters, T from the FMU's start value.
    assert_eq!(study.nominal, vec![0.5, 53.6]);
    assert_eq!(study.count(), 6);
    let scenario = Scenario::load(&spec_path("closed_loop_short.toml")).unwrap();
    let fmus = scenario.import(&fmu_dir()).unwrap();
    let expected = [
        (0.5, 53.6),
        (0.5 * 0.9, 53.6),
        (0.5 * 1.1, 53.6),
        (0.5, 48.24),
        (0.5, 58.96),
    ];
    for (i, (theta, t)) in expected.iter().enumerate() {
        let row = study.run_sample(i);
        assert_eq!(row.parameters, vec![*theta, *t], "sample {i}");
        let mut case = scenario.case("imc").unwrap().clone();
        case.parameters
            .insert("controller.lambda".into(), toml::Value::Float(1.0));
        case.parameters
            .insert("plant.theta".into(), toml::Value::Float(*theta));
        case.parameters
            .insert("plant.T".into(), toml::Value::Float(*t));
        let direct = scenario
            .run_case(&case, &fmus, &RunOptions::default())
            .unwrap();
        let m = &direct.metrics["tracking"];
        assert_eq!(row.metrics, vec![m.iae, m.rmse], "sample {i}");
        assert!(row.error.is_none());
    }
    // The plant refuses T = -1: the row keeps the error, its metrics are NaN.
    let failed = study.run_sample(5);
    assert!(failed.metrics.iter().all(|x| x.is_nan()));
    let error = failed.error.unwrap();
    assert!(error.contains("plant.T") && error.contains("-1"), "{error}");
    // A longer dead time worsens the IMC loop's IAE, a shorter one improves it (the
    // controller's model is the nominal one): the sweep's values order as physics says.
    let iae = |i: usize| study.run_sample(i).metrics[0];
    assert!(iae(1) < iae(0) && iae(0) < iae(2));
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    ["samples.csv", "summary.json", "summary.md"]
        .iter()
        .map(|n| (n.to_string(), std::fs::read(dir.join(n)).unwrap()))
        .collect()
}

#[test]
fn local_threaded_and_sharded_runs_write_the_same_files() {
    let dir = tempfile::tempdir().unwrap();
    let spec = spec_path("sweep_short.toml");
    let spec = spec.to_str().unwrap();
    let fmus = fmu_dir();
    let fmus = fmus.to_str().unwrap();
    let run = |args: &[&str]| {
        let mut all = vec!["sweep", spec, "--fmus", fmus];
        all.extend_from_slice(args);
        let o = quell(dir.path(), &all);
        assert!(o.status.success(), "{args:?}: {}", text(&o));
        o
    };
    run(&["--out", "one", "--jobs", "1", "--quiet"]);
    run(&["--out", "two", "--jobs", "2", "--quiet"]);
    for k in [2, 0, 4, 1, 3] {
        run(&[
            "--out",
            "sharded",
            "--shard",
            &format!("{k}/5"),
            "--jobs",
            "1",
        ]);
    }
    let merged = run(&["--out", "sharded", "--merge"]);
    assert!(text(&merged).contains("24 samples"), "{}", text(&merged));
    let one = files(&dir.path().join("one"));
    assert_eq!(one, files(&dir.path().join("two")));
    assert_eq!(one, files(&dir.path().join("sharded")));
    let samples = String::from_utf8(one[0].1.clone()).unwrap();
    assert_eq!(samples.lines().count(), 25);
    assert!(dir.path().join("one/cdf_tracking_iae.svg").is_file());
    let summary: serde_json::Value = serde_json::from_slice(&one[1].1).unwrap();
    assert_eq!(summary["samples"], 24);
    assert_eq!(summary["seed"], 42);
    let accuracy = &summary["nominal_accuracy"][0];
    assert_eq!(accuracy["metric"], "tracking.iae");
    // The nominal sample against the continuous-time reference (hold coupling at 10 ms:
    // first order, about 0.1 %).
    let relative = accuracy["reference_relative"].as_f64().unwrap();
    assert!(relative < 3e-3, "{relative}");
}

#[test]
fn shards_are_split_evenly_and_cover_every_sample_once() {
    for count in [0usize, 1, 7, 24, 10_000] {
        for n in [1usize, 2, 3, 5, 16] {
            let mut next = 0;
            for k in 0..n {
                let r = Shard { k, n }.range(count);
                assert_eq!(r.start, next);
                assert!(r.len() <= count.div_ceil(n));
                next = r.end;
            }
            assert_eq!(next, count);
        }
    }
    assert!("3/2".parse::<Shard>().is_err());
    assert!("1/0".parse::<Shard>().is_err());
    assert!("x".parse::<Shard>().unwrap_err().contains("K/N"));
}

#[test]
fn a_merge_refuses_missing_or_mixed_shards_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    let spec = spec_path("sweep_short.toml");
    let spec = spec.to_str().unwrap();
    let fmus = fmu_dir();
    let fmus = fmus.to_str().unwrap();
    let go = |args: &[&str]| {
        let mut all = vec!["sweep", spec, "--fmus", fmus, "--out", "out"];
        all.extend_from_slice(args);
        quell(dir.path(), &all)
    };
    assert!(go(&["--shard", "0/3"]).status.success());
    assert!(go(&["--shard", "2/3"]).status.success());
    let o = go(&["--merge"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o).contains("1 of 3 shards missing: 1"),
        "{}",
        text(&o)
    );
    assert!(go(&["--shard", "1/4"]).status.success());
    let o = go(&["--merge"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("two splits"), "{}", text(&o));
    std::fs::remove_file(dir.path().join("out/shards/shard-1-of-4.csv")).unwrap();
    std::fs::write(
        dir.path().join("out/shards/shard-1-of-3.csv"),
        "sample,a.x,error\n8,1,\n",
    )
    .unwrap();
    let o = go(&["--merge"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o).contains("shard-1-of-3.csv: line 1"),
        "{}",
        text(&o)
    );
    assert!(!dir.path().join("out/samples.csv").exists());
}

#[test]
fn failing_assertions_exit_1_and_bad_specs_exit_2_naming_the_item() {
    let dir = tempfile::tempdir().unwrap();
    let fmus = fmu_dir();
    let fmus = fmus.to_str().unwrap();
    let spec = spec_path("sweep_oat.toml");
    let o = quell(
        dir.path(),
        &[
            "sweep",
            spec.to_str().unwrap(),
            "--fmus",
            fmus,
            "--out",
            "oat",
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("tracking.iae < 1000000: 1 of 6 samples fail"),
        "{}",
        text(&o)
    );
    let samples = std::fs::read_to_string(dir.path().join("oat/samples.csv")).unwrap();
    assert!(samples.lines().last().unwrap().contains("refused by FMU"));

    let scenario = spec_path("closed_loop_short.toml");
    let base = format!(
        "name = \"s\"\ntitle = \"t\"\nscenario = \"{}\"\ncase = \"imc\"\ndesign = \"one-at-a-time\"\nmetrics = [\"tracking.iae\"]\n",
        scenario.display()
    );
    let cases = [
        (
            format!("{base}[[parameters]]\nname = \"plant.nope\"\nvalues = [1.0]\n"),
            "plant.nope",
        ),
        (
            format!("{base}[[parameters]]\nname = \"plant.y\"\nvalues = [1.0]\n"),
            "plant.y",
        ),
        (
            format!("{base}[[parameters]]\nname = \"plant.T\"\nvalues = [1.0]\nsd = 2.0\n"),
            "distribution is for the monte-carlo design",
        ),
        (
            format!("{base}[[parameters]]\nname = \"plant.T\"\nfactors = []\n"),
            "plant.T",
        ),
        (
            base.replace("tracking.iae", "tracking.nonsense")
                + "[[parameters]]\nname = \"plant.T\"\nvalues = [1.0]\n",
            "tracking.nonsense",
        ),
        (
            base.replace("tracking.iae", "missing.iae")
                + "[[parameters]]\nname = \"plant.T\"\nvalues = [1.0]\n",
            "no metric \"missing\"",
        ),
        (
            base.replace("case = \"imc\"", "case = \"nothing\"")
                + "[[parameters]]\nname = \"plant.T\"\nvalues = [1.0]\n",
            "no case \"nothing\"",
        ),
        (
            base.replace("one-at-a-time", "monte-carlo")
                + "samples = 100000000\n[[parameters]]\nname = \"plant.T\"\ndistribution = \"uniform\"\nlow = 1.0\nhigh = 2.0\n",
            "at most 10000000",
        ),
        (
            base.replace("one-at-a-time", "monte-carlo")
                + "samples = 10\n[[parameters]]\nname = \"plant.T\"\ndistribution = \"uniform\"\nlow = 3.0\nhigh = 2.0\n",
            "must be below high",
        ),
        (
            format!("{base}bogus = 1\n"),
            "bogus",
        ),
    ];
    for (k, (text_of_spec, needle)) in cases.iter().enumerate() {
        let path = dir.path().join(format!("bad{k}.toml"));
        std::fs::write(&path, text_of_spec).unwrap();
        let o = quell(
            dir.path(),
            &[
                "sweep",
                path.to_str().unwrap(),
                "--fmus",
                fmus,
                "--out",
                "bad",
            ],
        );
        let message = text(&o);
        assert_eq!(o.status.code(), Some(2), "case {k}: {message}");
        assert!(
            message.contains(&format!("bad{k}.toml")),
            "case {k}: {message}"
        );
        assert!(message.contains(needle), "case {k}: {message}");
        assert!(!message.contains("panicked"), "case {k}: {message}");
    }
}
