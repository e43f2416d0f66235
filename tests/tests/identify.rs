//! `quell identify` end to end: plants with known parameters (FOPDT, SOPDT, thesis plants as
//! FMUs, a nonlinear plant linearized by the step test) give back their parameters; a
//! recorded noisy test gives intervals that hold the truth; the validation co-simulation
//! passes, the stated gain margin is the co-simulated one, a loop started at its operating
//! point stays there; bad input is refused naming the file and the item.

use quell_tests::{fmu_dir, quell_in, root};
use std::path::Path;

fn run(dir: &Path, args: &[&str]) -> (i32, String, String) {
    let out = quell_in(dir, args);
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `quell identify` with a step test on `fmu` at h = 0.01 s into `dir/id`.
fn identify(
    dir: &Path,
    fmu: &str,
    input: &str,
    output: &str,
    extra: &[&str],
) -> (i32, String, String) {
    let mut args = vec![
        "identify",
        "--plant-fmu",
        fmu,
        "--input",
        input,
        "--output",
        output,
        "--step",
        "0.01",
    ];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--out", "id"]);
    run(dir, &args)
}

/// Packages the plant spec `spec` (relative to the repository) into `dir/fmus`.
fn package_plant(dir: &Path, spec: &str) {
    let spec = root().join(spec);
    let (code, _, stderr) = run(
        dir,
        &[
            "package",
            "--plant",
            spec.to_str().unwrap(),
            "--out",
            "fmus",
        ],
    );
    assert_eq!(code, 0, "{stderr}");
}

/// The model of a written controller spec: K, the time constants (largest first), θ.
fn spec_model(path: &Path) -> (f64, Vec<f64>, f64) {
    let spec: toml::Table = std::fs::read_to_string(path).unwrap().parse().unwrap();
    let model = spec["model"].as_table().unwrap();
    let list = |k: &str| -> Vec<f64> {
        model[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_float().unwrap())
            .collect()
    };
    let (num, den) = (list("num"), list("den"));
    let taus = match den.len() {
        2 => vec![den[0]],
        3 => {
            let (a, b) = (den[0], den[1]);
            let root = (b * b - 4.0 * a).sqrt();
            vec![(b + root) / 2.0, (b - root) / 2.0]
        }
        n => panic!("a denominator of degree {}", n - 1),
    };
    (num[0], taus, model["delay"].as_float().unwrap())
}

fn close(got: f64, want: f64, tolerance: f64, what: &str) {
    assert!(
        (got - want).abs() <= tolerance * want.abs(),
        "{what}: {got} against {want} (tolerance {tolerance})"
    );
}

fn fmu(name: &str) -> String {
    fmu_dir().join(name).display().to_string()
}

/// The gain margin the spec's header states.
fn stated_gain_margin(spec: &Path) -> f64 {
    let text = std::fs::read_to_string(spec).unwrap();
    let at = text.find("gain margin ").unwrap() + "gain margin ".len();
    text[at..].split(',').next().unwrap().parse().unwrap()
}

#[test]
fn the_thesis_conical_tank_plant_is_recovered_and_its_gain_margin_is_the_co_simulated_one() {
    let dir = tempfile::tempdir().unwrap();
    let (code, stdout, stderr) =
        identify(dir.path(), &fmu("FopdtPlant.fmu"), "u", "y_measured", &[]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(stdout.contains("meets the robustness target"), "{stdout}");
    // The §4.3 conical tank: 12.6 e^(-2.05 s)/(53.6 s + 1), recovered far inside 1 %.
    let spec = dir.path().join("id/IdentifiedController.toml");
    let (k, taus, theta) = spec_model(&spec);
    close(k, 12.6, 1e-6, "K");
    close(taus[0], 53.6, 1e-6, "T");
    close(theta, 2.05, 1e-6, "theta");
    // The same validation with the plant's gain scaled by 0.8 and 1.2 times the stated gain
    // margin: it settles below the margin and not above it.
    let gm = stated_gain_margin(&spec);
    assert!(gm > 1.5 && gm < 10.0, "{gm}");
    let scenario = std::fs::read_to_string(dir.path().join("id/validation.toml")).unwrap();
    for (factor, expected) in [(0.8, 0), (1.2, 1)] {
        let text = scenario
            .replacen(
                "name = \"validation\"",
                &format!("name = \"gain_{factor}\""),
                1,
            )
            .replacen(
                "[parameters]\n",
                &format!("[parameters]\n\"plant.K\" = {:?}\n", 12.6 * gm * factor),
                1,
            );
        let file = dir.path().join(format!("id/gain_{factor}.toml"));
        std::fs::write(&file, text).unwrap();
        let (code, stdout, stderr) = run(
            dir.path(),
            &[
                "run",
                file.to_str().unwrap(),
                "--fmus",
                "id",
                "--out",
                &format!("gain_{factor}"),
                "--no-accuracy",
                "--jobs",
                "1",
            ],
        );
        assert_eq!(code, expected, "gain {factor}·GM: {stdout}{stderr}");
    }
}

#[test]
fn a_second_order_plant_is_recovered_and_chosen_over_the_first_order_fit() {
    let dir = tempfile::tempdir().unwrap();
    package_plant(dir.path(), "tests/identify/sopdt_plant.toml");
    let (code, stdout, stderr) = identify(
        dir.path(),
        "fmus/SopdtPlant.fmu",
        "u",
        "y_measured",
        &["--kind", "imc"],
    );
    assert_eq!(code, 0, "{stdout}{stderr}");
    let report = std::fs::read_to_string(dir.path().join("id/report.md")).unwrap();
    assert!(report.contains("Chosen: **SOPDT**"), "{report}");
    let (k, taus, theta) = spec_model(&dir.path().join("id/IdentifiedController.toml"));
    close(k, 1.8, 1e-6, "K");
    close(taus[0], 6.0, 1e-6, "T1");
    close(taus[1], 2.0, 1e-6, "T2");
    close(theta, 1.5, 1e-6, "theta");
}

#[test]
fn one_element_of_the_wood_berry_column_is_recovered_through_the_mimo_plant_fmu() {
    let dir = tempfile::tempdir().unwrap();
    let (code, stdout, stderr) = identify(
        dir.path(),
        &fmu("WoodBerry.fmu"),
        "R",
        "XD_measured",
        &["--kind", "aadc"],
    );
    assert_eq!(code, 0, "{stdout}{stderr}");
    // §5.5.2: G(XD, R) = 12.8 e^(-s)/(16.7 s + 1); the load step goes to d_R.
    let (k, taus, theta) = spec_model(&dir.path().join("id/IdentifiedController.toml"));
    close(k, 12.8, 1e-6, "K");
    close(taus[0], 16.7, 1e-6, "T");
    close(theta, 1.0, 1e-6, "theta");
    let scenario = std::fs::read_to_string(dir.path().join("id/validation.toml")).unwrap();
    assert!(scenario.contains("\"plant.d_R\""), "{scenario}");
}

fn column(csv: &str, name: &str) -> Vec<f64> {
    let mut lines = csv.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(|s| s.trim_matches('"').to_string())
        .collect();
    let i = header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"));
    lines
        .map(|l| l.split(',').nth(i).unwrap().parse().unwrap())
        .collect()
}

#[test]
fn a_nonlinear_tank_is_linearized_to_one_percent_and_its_loop_starts_at_rest() {
    let dir = tempfile::tempdir().unwrap();
    package_plant(dir.path(), "tests/identify/tank_plant.toml");
    let (code, stdout, stderr) = identify(
        dir.path(),
        "fmus/SquareRootTank.fmu",
        "u",
        "y_measured",
        &["--u0", "0.5", "--du", "0.001"],
    );
    assert_eq!(code, 0, "{stdout}{stderr}");
    // The linearization at u0 = 0.5 (h0 = 1): K = 2 u0/c² = 4, T = 2 A √h0/c = 8, no dead
    // time; the 0.2 % step adds a second-order error of about Δu/(2 u0) = 0.1 %.
    let (k, taus, theta) = spec_model(&dir.path().join("id/IdentifiedController.toml"));
    close(k, 4.0, 0.01, "K");
    close(taus[0], 8.0, 0.01, "T");
    assert!(theta < 0.01 * 8.0, "theta = {theta}");
    // Both loops start at the operating point with the controller's steady start, and stay
    // there until the setpoint step.
    let csv = std::fs::read_to_string(dir.path().join("id/validation/validation.csv")).unwrap();
    let time = column(&csv, "time");
    let t_r = column(&csv, "controller.r")
        .iter()
        .zip(&time)
        .find(|(r, _)| (**r - 1.0).abs() > 1e-6)
        .map(|(_, t)| *t)
        .unwrap();
    for (name, value) in [
        ("plant.y_measured", 1.0),
        ("controller.u", 0.5),
        ("model.y_measured", 1.0),
        ("nominal.u", 0.5),
    ] {
        let values = column(&csv, name);
        let worst = values
            .iter()
            .zip(&time)
            .filter(|(_, t)| **t < t_r)
            .map(|(v, _)| (v - value).abs())
            .fold(0.0, f64::max);
        assert!(
            worst <= 1e-9,
            "{name} moves by {worst} before the setpoint step at {t_r}"
        );
    }
}

/// Parses "name = value ± half-width" items from the CLI's fit line.
fn fitted(stdout: &str, name: &str) -> (f64, f64) {
    let line = stdout.lines().find(|l| l.contains(" fit (R²")).unwrap();
    let item = line
        .split([':', ','])
        .map(str::trim)
        .find(|i| i.starts_with(&format!("{name} =")))
        .unwrap();
    let rest = item.trim_start_matches(&format!("{name} ="));
    let (v, w) = rest.split_once('±').unwrap();
    (v.trim().parse().unwrap(), w.trim().parse().unwrap())
}

#[test]
fn the_readme_worked_example_recovers_the_heater_within_its_intervals() {
    let dir = tempfile::tempdir().unwrap();
    let data = root().join("examples/heater/step_test.csv");
    let (code, stdout, stderr) = run(
        dir.path(),
        &[
            "identify",
            "--data",
            data.to_str().unwrap(),
            "--input",
            "u",
            "--output",
            "y_measured",
            "--plant-fmu",
            &fmu("FopdtPlant.fmu"),
            "--set",
            "K=2",
            "--set",
            "T=10",
            "--set",
            "theta=1",
            "--u-min",
            "0",
            "--u-max",
            "100",
            "--name",
            "HeaterMaadc",
            "--out",
            "heater",
        ],
    );
    assert_eq!(code, 0, "{stdout}{stderr}");
    // The heater is 2 e^(-s)/(10 s + 1), its sensor noise uniform ±0.2: each estimate within
    // 2.5 of its 95 % half-widths of the truth, and the intervals not wider than 5 %.
    for (name, truth) in [("K", 2.0), ("T", 10.0), ("theta", 1.0)] {
        let (value, half) = fitted(&stdout, name);
        assert!(
            (value - truth).abs() <= 2.5 * half,
            "{name} = {value} ± {half}, truth {truth}"
        );
        assert!(half < 0.05 * truth, "{name}: ± {half}");
    }
    let spec = std::fs::read_to_string(dir.path().join("heater/HeaterMaadc.toml")).unwrap();
    assert!(
        spec.contains("[limits]\nu_min = 0.0\nu_max = 100.0"),
        "{spec}"
    );
    assert!(dir.path().join("heater/HeaterMaadc.fmu").is_file());
}

#[test]
fn bad_input_is_refused_naming_the_file_and_the_item() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| std::fs::write(dir.path().join(name), text).unwrap();
    let mut rows = String::from("time,u,y\n");
    for k in 0..50 {
        rows.push_str(&format!(
            "{k},{},{}\n",
            if k > 10 { 1.0 } else { 0.0 },
            if k > 12 { 2.0 } else { 0.0 }
        ));
    }
    write("ok.csv", &rows);
    write("flat.csv", &rows.replace(",1,", ",0,"));
    write("nan.csv", &rows.replacen("\n20,1,2\n", "\n20,1,NaN\n", 1));
    let cases: [(&[&str], &str); 5] = [
        (
            &["--data", "ok.csv", "--input", "u", "--output", "level"],
            "ok.csv: no column \"level\"",
        ),
        (
            &["--data", "flat.csv", "--input", "u", "--output", "y"],
            "input never changes",
        ),
        (
            &["--data", "nan.csv", "--input", "u", "--output", "y"],
            "nan.csv: line 22, column y",
        ),
        (
            &[
                "--data", "ok.csv", "--input", "u", "--output", "y", "--ms", "1.2",
            ],
            "--ms 1.2: the lowest Ms",
        ),
        (&["--input", "u", "--output", "y"], "give --data"),
    ];
    for (i, (args, expected)) in cases.iter().enumerate() {
        let mut all = vec!["identify"];
        all.extend_from_slice(args);
        let out = format!("out{i}");
        all.extend_from_slice(&["--out", &out]);
        let (code, stdout, stderr) = run(dir.path(), &all);
        assert_eq!(code, 2, "{args:?}: {stdout}{stderr}");
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
    }
    // An output folder holding something else is not touched.
    std::fs::create_dir_all(dir.path().join("mine")).unwrap();
    write("mine/keep.txt", "mine");
    let (code, _, stderr) = run(
        dir.path(),
        &[
            "identify", "--data", "ok.csv", "--input", "u", "--output", "y", "--out", "mine",
        ],
    );
    assert_eq!(code, 2, "{stderr}");
    assert_eq!(
        std::fs::read_to_string(dir.path().join("mine/keep.txt")).unwrap(),
        "mine"
    );
}
