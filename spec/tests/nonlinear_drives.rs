//! The nonlinear maadc kind's `[limits]`, `[start]` and `[sampling]`: accepted where they
//! apply, refused with the item and the reason where they do not.

use quell_spec::nonlinear::NonlinearController;

const BASE: &str = r#"
kind = "maadc"
model = "cstr"
name = "Cstr"
lambda = 0.7
tau = 0.02
[region]
lower = [0.2, -1.0]
upper = [0.95, 3.0]
"#;

fn check(extra: &str) -> Result<(), String> {
    quell_spec::parse::<NonlinearController>(&format!("{BASE}{extra}"))
        .map(|_| ())
        .map_err(|e| e.to_string())
}

#[test]
fn the_maadc_takes_a_start_a_sample_period_and_a_rate_limit_when_sampled() {
    let spec = quell_spec::parse::<NonlinearController>(&format!(
        "{BASE}[start]\nu = 0.35\ny = 0.9\n[sampling]\nperiod = 0.01\n[limits]\nu_max = 1.0\nrate_max = 2.0\n"
    ))
    .unwrap();
    assert_eq!(spec.body.sampling.period, 0.01);
    assert_eq!(spec.body.start.map(|s| (s.u, s.y)), Some((0.35, 0.9)));
}

#[test]
fn what_does_not_apply_is_refused_naming_the_item_and_why() {
    let cases = [
        (
            "[limits]\nrate_max = 2.0\n",
            "limits.rate_max",
            "no rate state",
        ),
        (
            "[sampling]\nperiod = 0.1\nmethod = \"tustin\"\n",
            "sampling.method",
            "linear controllers",
        ),
        ("[sampling]\nperiod = -1.0\n", "sampling.period", "≥ 0"),
        ("[start]\nu = nan\ny = 0.5\n", "start.u", "finite"),
    ];
    for (extra, item, why) in cases {
        let err = check(extra).unwrap_err();
        assert!(err.contains(item) && err.contains(why), "{extra}: {err}");
    }
    let observer = BASE
        .replace("kind = \"maadc\"", "kind = \"dob-observer\"")
        .replace("lambda = 0.7\n", "");
    for (extra, item) in [
        ("[start]\nu = 0.3\ny = 0.5\n", "start"),
        ("[sampling]\nperiod = 0.1\n", "sampling"),
    ] {
        let err = quell_spec::parse::<NonlinearController>(&format!("{observer}{extra}"))
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains(item) && err.contains("maadc only"),
            "{extra}: {err}"
        );
    }
}
