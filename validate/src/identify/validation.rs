//! The validation co-simulation: the identified controller in a loop with the plant FMU it
//! came from, and a second copy in a loop with the identified model (packaged as a plant
//! FMU), through the same setpoint step, the same load step and the same actuator limits.
//!
//! The model loop is the design's own prediction; the difference between the two plant
//! outputs is what the model error does to the closed loop. Both loops start at the
//! operating point (u₀, y₀) with the controller at its steady state (`steady_start`); the
//! model plant runs in deviation variables from rest, shifted by its disturbance inputs
//! (d1 = −u₀ at its input, d2 = y₀ at its output), so that y = y₀ + G·(u − u₀).
//!
//! The scenario asserts that both steps settle (2 % of the setpoint step) within 80 % of
//! their windows; the identify report adds the margins and says whether the controller meets
//! the robustness target.

use super::report::short;
use std::fmt::Write as _;
use std::path::PathBuf;

/// What the validation does.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The plant FMU (absolute path).
    pub plant_fmu: PathBuf,
    /// The controller FMU's file name in the output folder.
    pub controller_fmu: String,
    /// The identified model's plant FMU's file name in the output folder.
    pub model_fmu: String,
    /// Plant input and output.
    pub input: String,
    /// Plant output fed back.
    pub output: String,
    /// Plant input that takes the load step (none: no load step).
    pub disturbance: Option<String>,
    /// Parameters set on the plant.
    pub plant_parameters: Vec<(String, toml::Value)>,
    /// Operating point.
    pub u0: f64,
    /// Operating point output.
    pub y0: f64,
    /// Setpoint step.
    pub dr: f64,
    /// Load step (added to the plant input).
    pub d: f64,
    /// Communication step.
    pub h: f64,
    /// Setpoint step time.
    pub t_r: f64,
    /// Load step time.
    pub t_d: f64,
    /// Stop time.
    pub stop: f64,
    /// Limits applied by parameter in the validation only (when the spec has none).
    pub limits: Option<(f64, f64)>,
}

fn quoted(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

fn step(time: f64, before: f64, after: f64) -> String {
    format!("{{ type = \"step\", time = {time:?}, before = {before:?}, after = {after:?} }}")
}

/// The validation scenario (TOML; its FMU paths are relative to the output folder).
pub fn scenario_text(plan: &Plan) -> String {
    let mut s = String::new();
    let (input, output) = (&plan.input, &plan.output);
    let band = 0.02 * plan.dr.abs();
    let _ = writeln!(
        s,
        "# Validation of the controller `quell identify` designed: the plant FMU and the"
    );
    let _ = writeln!(
        s,
        "# identified model, each in a loop with the controller (see the identify report)."
    );
    let _ = writeln!(s, "name = \"validation\"");
    let _ = writeln!(s, "title = \"Validation: the identified controller with the plant FMU and with the identified model\"");
    let _ = writeln!(
        s,
        "thesis = \"none (a controller designed by quell identify)\""
    );
    let limits = match plan.limits {
        Some((lo, hi)) => format!(
            "limits {} <= u <= {} (validation only: the spec has none)",
            short(lo),
            short(hi)
        ),
        None => "the spec's limits".to_string(),
    };
    let load = match &plan.disturbance {
        Some(d) => format!(
            "load step {} on {d} at t = {}",
            short(plan.d),
            short(plan.t_d)
        ),
        None => "no load step (the plant has no disturbance input; pass --disturbance)".into(),
    };
    let _ = writeln!(
        s,
        "notes = [{}]",
        quoted(&format!(
            "Operating point u0 = {}, y0 = {}; setpoint step {} at t = {}; {load}; {limits}.",
            short(plan.u0),
            short(plan.y0),
            short(plan.dr),
            short(plan.t_r)
        ))
    );
    let _ = writeln!(
        s,
        "stop = {:?}\nstep = {:?}\ncoupling = \"hold\"",
        plan.stop, plan.h
    );
    let _ = writeln!(
        s,
        "record = [\"controller.r\", \"plant.{output}\", \"controller.u\", \"controller.d_hat\", \"nominal.r\", \"model.y_measured\", \"nominal.u\"]"
    );
    let _ = writeln!(
        s,
        "connections = [[\"plant.{output}\", \"controller.y\"], [\"controller.u\", \"plant.{input}\"], [\"model.y_measured\", \"nominal.y\"], [\"nominal.u\", \"model.u\"]]"
    );
    let _ = writeln!(s, "\n[fmus]");
    let _ = writeln!(
        s,
        "plant = {}",
        quoted(&plan.plant_fmu.display().to_string())
    );
    let _ = writeln!(s, "controller = {}", quoted(&plan.controller_fmu));
    let _ = writeln!(s, "nominal = {}", quoted(&plan.controller_fmu));
    let _ = writeln!(s, "model = {}", quoted(&plan.model_fmu));
    let _ = writeln!(s, "\n[parameters]");
    for (name, value) in &plan.plant_parameters {
        let _ = writeln!(s, "{} = {value}", quoted(&format!("plant.{name}")));
    }
    if let Some((lo, hi)) = plan.limits {
        for c in ["controller", "nominal"] {
            let _ = writeln!(s, "\"{c}.u_min\" = {lo:?}\n\"{c}.u_max\" = {hi:?}");
        }
    }
    let _ = writeln!(s, "\n[signals]");
    let r = step(plan.t_r, plan.y0, plan.y0 + plan.dr);
    let _ = writeln!(s, "\"controller.r\" = {r}\n\"nominal.r\" = {r}");
    match &plan.disturbance {
        Some(d) => {
            let _ = writeln!(
                s,
                "{} = {}",
                quoted(&format!("plant.{d}")),
                step(plan.t_d, 0.0, plan.d)
            );
            let _ = writeln!(
                s,
                "\"model.d1\" = {}",
                step(plan.t_d, -plan.u0, -plan.u0 + plan.d)
            );
        }
        None => {
            let _ = writeln!(
                s,
                "\"model.d1\" = {{ type = \"constant\", value = {:?} }}",
                -plan.u0
            );
        }
    }
    let _ = writeln!(
        s,
        "\"model.d2\" = {{ type = \"constant\", value = {:?} }}",
        plan.y0
    );
    let metric = |s: &mut String, name: &str, signal: &str, reference: &str, from: f64, to: f64| {
        let _ = writeln!(
            s,
            "\n[[metrics]]\nname = \"{name}\"\nsignal = {}\nreference = \"{reference}\"\nfrom = {from:?}\nto = {to:?}\nband = {band:?}",
            quoted(signal)
        );
    };
    let plant_y = format!("plant.{output}");
    metric(
        &mut s,
        "setpoint",
        &plant_y,
        "controller.r",
        plan.t_r,
        plan.t_d,
    );
    metric(
        &mut s,
        "model_setpoint",
        "model.y_measured",
        "nominal.r",
        plan.t_r,
        plan.t_d,
    );
    if plan.disturbance.is_some() {
        metric(
            &mut s,
            "disturbance",
            &plant_y,
            "controller.r",
            plan.t_d,
            plan.stop,
        );
        metric(
            &mut s,
            "model_disturbance",
            "model.y_measured",
            "nominal.r",
            plan.t_d,
            plan.stop,
        );
    }
    metric(
        &mut s,
        "prediction",
        &plant_y,
        "model.y_measured",
        0.0,
        plan.stop,
    );
    let _ = writeln!(
        s,
        "\n[[cases]]\nname = \"validation\"\nlabel = \"identified controller\""
    );
    let _ = writeln!(
        s,
        "\n[[plots]]\nname = \"output\"\ntitle = \"Plant output (plant FMU) against the setpoint\"\nsignal = {}\nreference = \"controller.r\"",
        quoted(&plant_y)
    );
    let _ = writeln!(s, "\n[[plots]]\nname = \"model\"\ntitle = \"Identified model in the same loop\"\nsignal = \"model.y_measured\"\nreference = \"nominal.r\"");
    let _ = writeln!(s, "\n[[plots]]\nname = \"input\"\ntitle = \"Plant input u (plant FMU loop)\"\nsignal = \"controller.u\"");
    let settle = |s: &mut String, what: &str, metric: &str, window: f64| {
        let _ = writeln!(
            s,
            "\n[[assertions]]\ntext = \"With the plant FMU the {what} settles to 2 % of the setpoint step within 80 % of its window\"\nmetric = \"{metric}.settling_time\"\ncase = \"validation\"\nbelow = {:?}",
            0.8 * window
        );
    };
    settle(&mut s, "setpoint step", "setpoint", plan.t_d - plan.t_r);
    if plan.disturbance.is_some() {
        settle(&mut s, "load step", "disturbance", plan.stop - plan.t_d);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scenario_parses_and_names_both_loops() {
        let plan = Plan {
            plant_fmu: PathBuf::from("/x/Plant \"a\".fmu"),
            controller_fmu: "C.fmu".into(),
            model_fmu: "CModel.fmu".into(),
            input: "u".into(),
            output: "y_measured".into(),
            disturbance: Some("d1".into()),
            plant_parameters: vec![("K".into(), toml::Value::Float(2.0))],
            u0: 0.5,
            y0: 1.0,
            dr: 0.2,
            d: -0.05,
            h: 0.01,
            t_r: 1.0,
            t_d: 50.0,
            stop: 100.0,
            limits: Some((0.0, 1.0)),
        };
        let text = scenario_text(&plan);
        let scenario = crate::scenario::Scenario::parse(&text, "validation.toml").unwrap();
        assert_eq!(scenario.fmus.len(), 4);
        assert_eq!(scenario.claims.len(), 2);
        assert_eq!(scenario.metrics.len(), 5);
    }
}
