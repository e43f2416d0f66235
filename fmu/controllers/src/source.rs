//! The signal-source FMU: Real outputs that are time signals (steps, ramps, sines, tables,
//! sums), so that a scenario's inputs can travel with its FMUs in an SSP archive. No inputs,
//! no state but the last step size; each output is its signal at the communication point, and
//! its first derivative is the slope a master ramps the signal with over the next step
//! (`Signal::step_slope`, taking the next step to be as long as the last one, the spec's
//! step before the first): the ramp Quell's master gives a signal it drives itself, so an
//! exported system reproduces the case in fixed-step runs.

use quell_fmu::{Model, ModelInfo, Setup, Step, Values, Variable};
use quell_spec::source::SignalSourceSpec;

/// A signal source (see the module documentation).
#[derive(Debug, Clone)]
pub struct SignalSource {
    signals: Vec<quell_spec::signal::Signal>,
    step: f64,
}

impl Model for SignalSource {
    type Config = SignalSourceSpec;

    fn info(spec: &SignalSourceSpec) -> ModelInfo {
        let list: Vec<String> = spec
            .outputs
            .iter()
            .map(|o| {
                format!(
                    "<li><code>{}</code>{}: {}</li>",
                    o.name,
                    o.drives
                        .as_ref()
                        .map(|d| format!(" (drives {d})"))
                        .unwrap_or_default(),
                    o.signal.describe()
                )
            })
            .collect();
        ModelInfo {
            name: spec.name.clone(),
            identifier: quell_spec::header::identifier_for(&spec.name),
            description: if spec.description.is_empty() {
                format!("Signal source with {} outputs", spec.outputs.len())
            } else {
                spec.description.clone()
            },
            thesis_section: "none (the inputs of a scenario case)".into(),
            documentation: format!(
                "<p>Real outputs that are time signals; no inputs, no state.</p><ul>{}</ul>",
                list.join("")
            ),
            default_experiment: (spec.start, spec.stop, spec.step),
        }
    }

    fn variables(spec: &SignalSourceSpec) -> Vec<Variable> {
        spec.outputs
            .iter()
            .enumerate()
            .map(|(vr, o)| {
                let drives = o
                    .drives
                    .as_ref()
                    .map(|d| format!("{d} = "))
                    .unwrap_or_default();
                Variable::real_output(
                    &o.name,
                    vr as u32,
                    format!("{drives}{}", o.signal.describe()),
                )
                .depends_on(&[])
            })
            .collect()
    }

    fn new(spec: &SignalSourceSpec, _: &Values, _: &Setup) -> Result<Self, String> {
        Ok(Self {
            signals: spec.outputs.iter().map(|o| o.signal.clone()).collect(),
            step: spec.step,
        })
    }

    fn calculate_outputs(&mut self, t: f64, values: &mut Values) {
        for (vr, s) in self.signals.iter().enumerate() {
            values.set_real(vr as u32, s.value(t));
        }
    }

    fn calculate_output_rates(&mut self, t: f64, values: &mut Values) {
        for (vr, s) in self.signals.iter().enumerate() {
            values.set_rate(vr as u32, s.step_slope(t, self.step));
        }
    }

    fn do_step(&mut self, _: f64, h: f64, _: &Values) -> Result<Step, String> {
        self.step = h;
        Ok(Step::Complete)
    }

    fn save_state(&self, out: &mut Vec<f64>) {
        out.push(self.step);
    }

    fn load_state(&mut self, state: &[f64]) -> Result<(), String> {
        match state {
            [h] if h.is_finite() && *h > 0.0 => {
                self.step = *h;
                Ok(())
            }
            _ => Err(format!(
                "a signal source's state is its last step size (one finite value > 0); the saved state holds {} values",
                state.len()
            )),
        }
    }
}
