//! `quell ssp export` and `quell ssp run`: an exported case runs back in Quell's master as
//! `quell case` runs it (to rounding, in either exchange order, held or ramped inputs);
//! an archive written in another tool's style (other prefixes, an external .ssv, comments,
//! no annotations) runs as the equivalent scenario does; hostile archives are refused by name.

use quell_tests::{fmu_dir, root};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Output;

fn quell(dir: &Path, args: &[&str]) -> Output {
    quell_tests::quell_in(dir, args)
}

fn ok(o: Output) -> Output {
    assert!(
        o.status.success(),
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn scenario() -> PathBuf {
    root().join("tests/scenarios/closed_loop_short.toml")
}

fn table(path: &Path) -> quell_validate::master::Trace {
    quell_validate::csv::parse_csv(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn column(t: &quell_validate::master::Trace, name: &str) -> Vec<f64> {
    t.column(name)
        .unwrap_or_else(|| panic!("no column {name} in {:?}", t.columns))
}

const SETTINGS: [&str; 6] = [
    "--order",
    "jacobi",
    "--coupling",
    "hold",
    "--recording",
    "after-step",
];

#[test]
fn an_exported_case_runs_back_as_quell_case_runs_it() {
    let dir = tempfile::tempdir().unwrap();
    let (s, f) = (scenario(), fmu_dir());
    let (s, f) = (s.to_str().unwrap(), f.to_str().unwrap());
    ok(quell(
        dir.path(),
        &[
            "ssp",
            "export",
            s,
            "--case",
            "maadc",
            "-o",
            "maadc.ssp",
            "--fmus",
            f,
        ],
    ));
    for (order, coupling) in [
        ("jacobi", "hold"),
        ("jacobi", "ramp"),
        ("gauss-seidel", "hold"),
        ("gauss-seidel", "ramp"),
    ] {
        let mut settings = SETTINGS.to_vec();
        settings[1] = order;
        settings[3] = coupling;
        let mut args = vec!["case", s, "maadc", "--fmus", f, "--out", "case.csv"];
        args.extend_from_slice(&settings);
        ok(quell(dir.path(), &args));
        let mut args = vec!["ssp", "run", "maadc.ssp", "--out", "ssp.csv"];
        args.extend_from_slice(&settings);
        ok(quell(dir.path(), &args));
        let (case, ssp) = (
            table(&dir.path().join("case.csv")),
            table(&dir.path().join("ssp.csv")),
        );
        assert_eq!(case.rows.len(), ssp.rows.len());
        for name in [
            "plant.y",
            "plant.y_measured",
            "controller.u",
            "controller.d_hat",
        ] {
            let (a, b) = (column(&case, name), column(&ssp, name));
            let diff = a
                .iter()
                .zip(&b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            // The source FMU's time is its own sum of steps, the master's t0 + n·h: the
            // signals agree to rounding, and so do the traces.
            let scale = a.iter().fold(1.0f64, |m, x| m.max(x.abs()));
            assert!(diff <= 1e-12 * scale, "{order} {coupling} {name}: {diff}");
        }
        // The signal source's outputs are the case's signals.
        let r = column(&ssp, "signals.controller_r");
        assert_eq!(r[0], 0.5);
        assert_eq!(*r.last().unwrap(), 0.3);
    }
    // The archive carries the case's own settings (Gauss-Seidel, held inputs here), which
    // `ssp run` takes when not told otherwise.
    ok(quell(
        dir.path(),
        &["ssp", "run", "maadc.ssp", "--out", "own.csv"],
    ));
    let own = table(&dir.path().join("own.csv"));
    assert_eq!(own.rows.len(), 2001);
}

const FOREIGN_SSD: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<!-- Written by hand in the style of another tool: default prefixes differ, parameters in an
     .ssv file, connector types with units, no step annotation. -->
<a:SystemStructureDescription xmlns:a="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:c="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0" name="foreign">
  <a:System name="loop" description="controller and plant">
    <a:Elements>
      <a:Component name="ctrl" source="resources/FopdtImcMdob.fmu">
        <a:Connectors>
          <a:Connector name="y" kind="input"><c:Real/></a:Connector>
          <a:Connector name="u" kind="output"><c:Real/></a:Connector>
        </a:Connectors>
        <a:ParameterBindings>
          <a:ParameterBinding source="resources/ctrl.ssv"/>
        </a:ParameterBindings>
      </a:Component>
      <a:Component name="tank" source="./resources/FopdtPlant.fmu">
        <a:Connectors>
          <a:Connector name="u" kind="input"><c:Real unit="1"/></a:Connector>
          <a:Connector name="y_measured" kind="output"><c:Real/></a:Connector>
        </a:Connectors>
      </a:Component>
    </a:Elements>
    <a:Connections>
      <a:Connection startElement="tank" startConnector="y_measured" endElement="ctrl" endConnector="y"/>
      <a:Connection startElement="ctrl" startConnector="u" endElement="tank" endConnector="u"/>
    </a:Connections>
  </a:System>
  <a:DefaultExperiment startTime="0" stopTime="15"/>
</a:SystemStructureDescription>
"#;

const FOREIGN_SSV: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="tuning">
  <ssv:Parameters>
    <ssv:Parameter name="r"><ssv:Real value="0.4"/></ssv:Parameter>
    <ssv:Parameter name="q_order"><ssv:Integer value="6"/></ssv:Parameter>
    <ssv:Parameter name="q_tau"><ssv:Real value="0.5"/></ssv:Parameter>
    <ssv:Parameter name="dob_enabled"><ssv:Boolean value="false"/></ssv:Parameter>
  </ssv:Parameters>
</ssv:ParameterSet>
"#;

const EQUIVALENT_SCENARIO: &str = r#"
name = "foreign_equivalent"
title = "The foreign SSP as a scenario"
thesis = "none"
stop = 15.0
step = 0.01
order = "jacobi"
coupling = "hold"
record = ["tank.y_measured", "ctrl.u"]
connections = [["tank.y_measured", "ctrl.y"], ["ctrl.u", "tank.u"]]

[fmus]
ctrl = "FopdtImcMdob.fmu"
tank = "FopdtPlant.fmu"

[parameters]
"ctrl.r" = 0.4
"ctrl.q_order" = 6
"ctrl.q_tau" = 0.5
"ctrl.dob_enabled" = false

[[cases]]
name = "base"
label = "base"
"#;

/// Archive entries: name and content.
type Entries<'a> = Vec<(&'a str, Vec<u8>)>;

fn zip(path: &Path, entries: &[(&str, Vec<u8>)]) {
    let file = std::fs::File::create(path).unwrap();
    let mut w = zip::ZipWriter::new(file);
    for (name, data) in entries {
        w.start_file(*name, zip::write::SimpleFileOptions::default())
            .unwrap();
        w.write_all(data).unwrap();
    }
    w.finish().unwrap();
}

fn fmu_bytes(name: &str) -> Vec<u8> {
    std::fs::read(fmu_dir().join(name)).unwrap()
}

#[test]
fn an_archive_in_another_tools_style_runs_as_its_scenario_does() {
    let dir = tempfile::tempdir().unwrap();
    let ssp = dir.path().join("foreign.ssp");
    zip(
        &ssp,
        &[
            ("SystemStructure.ssd", FOREIGN_SSD.as_bytes().to_vec()),
            ("resources/ctrl.ssv", FOREIGN_SSV.as_bytes().to_vec()),
            ("resources/FopdtImcMdob.fmu", fmu_bytes("FopdtImcMdob.fmu")),
            ("resources/FopdtPlant.fmu", fmu_bytes("FopdtPlant.fmu")),
        ],
    );
    // No step in the archive: the run says so.
    let o = quell(dir.path(), &["ssp", "run", "foreign.ssp"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("pass --step"));
    ok(quell(
        dir.path(),
        &[
            "ssp",
            "run",
            "foreign.ssp",
            "--step",
            "0.01",
            "--order",
            "jacobi",
            "--coupling",
            "hold",
            "--out",
            "foreign.csv",
        ],
    ));
    std::fs::write(dir.path().join("equivalent.toml"), EQUIVALENT_SCENARIO).unwrap();
    let f = fmu_dir();
    ok(quell(
        dir.path(),
        &[
            "case",
            "equivalent.toml",
            "base",
            "--fmus",
            f.to_str().unwrap(),
            "--out",
            "scenario.csv",
        ],
    ));
    let (a, b) = (
        table(&dir.path().join("foreign.csv")),
        table(&dir.path().join("scenario.csv")),
    );
    assert_eq!(a.rows.len(), 1501);
    for name in ["tank.y_measured", "ctrl.u"] {
        assert_eq!(column(&a, name), column(&b, name), "{name}");
    }
    // The setpoint from the .ssv took effect: the tank settles near 0.4 (the Boolean too:
    // with the DOB on, the trace differs).
    let y = column(&a, "tank.y_measured");
    assert!(
        (y.last().unwrap() - 0.4).abs() < 5e-2,
        "{}",
        y.last().unwrap()
    );
}

#[test]
fn hostile_or_unsupported_archives_are_refused_naming_the_item() {
    let dir = tempfile::tempdir().unwrap();
    let plant = fmu_bytes("FopdtPlant.fmu");
    let cases: Vec<(String, Entries, &str)> = vec![
        (
            "escape".into(),
            vec![(
                "SystemStructure.ssd",
                FOREIGN_SSD
                    .replace("resources/ctrl.ssv", "../ctrl.ssv")
                    .into_bytes(),
            )],
            "leaves the archive",
        ),
        (
            "absolute".into(),
            vec![
                (
                    "SystemStructure.ssd",
                    FOREIGN_SSD
                        .replace("resources/FopdtImcMdob.fmu", "/etc/passwd")
                        .into_bytes(),
                ),
                ("resources/ctrl.ssv", FOREIGN_SSV.as_bytes().to_vec()),
            ],
            "leaves the archive",
        ),
        (
            "uri".into(),
            vec![(
                "SystemStructure.ssd",
                FOREIGN_SSD
                    .replace("resources/ctrl.ssv", "http://example.com/ctrl.ssv")
                    .into_bytes(),
            )],
            "only paths relative",
        ),
        (
            "missing".into(),
            vec![
                ("SystemStructure.ssd", FOREIGN_SSD.as_bytes().to_vec()),
                ("resources/ctrl.ssv", FOREIGN_SSV.as_bytes().to_vec()),
                ("resources/FopdtPlant.fmu", plant.clone()),
            ],
            "component ctrl",
        ),
        (
            "bad-ssv".into(),
            vec![
                ("SystemStructure.ssd", FOREIGN_SSD.as_bytes().to_vec()),
                (
                    "resources/ctrl.ssv",
                    FOREIGN_SSV.replace("0.4", "zero").into_bytes(),
                ),
            ],
            "parameter \"r\"",
        ),
        (
            "no-ssd".into(),
            vec![("resources/FopdtPlant.fmu", plant.clone())],
            "SystemStructure.ssd",
        ),
        (
            "nested".into(),
            vec![(
                "SystemStructure.ssd",
                FOREIGN_SSD
                    .replace("<a:Elements>", "<a:Elements><a:System name=\"inner\"/>")
                    .into_bytes(),
            )],
            "nested systems",
        ),
        ("not-zip".into(), vec![], "zip"),
    ];
    for (name, entries, needle) in cases {
        let path = dir.path().join(format!("{name}.ssp"));
        if entries.is_empty() {
            std::fs::write(&path, b"not a zip archive").unwrap();
        } else {
            zip(&path, &entries);
        }
        let o = quell(
            dir.path(),
            &["ssp", "run", path.to_str().unwrap(), "--step", "0.01"],
        );
        let text = String::from_utf8_lossy(&o.stderr).to_string();
        assert_eq!(o.status.code(), Some(2), "{name}: {text}");
        assert!(text.contains(needle), "{name}: {text}");
        assert!(text.contains(&format!("{name}.ssp")), "{name}: {text}");
        assert!(!text.contains("panicked"), "{name}: {text}");
    }
    assert!(!dir.path().join("ssp.csv").exists());
}
