//! The thesis's §4.3 controller family for FOPDT plants: IMC, AADC and NR-MDOB MAADC.

use quell_control::aadc::{FopdtMaadc, FopdtMaadcDesign, MAX_Q_ORDER};
use quell_fmu::{Model, ModelInfo, Setup, Step, Values, Variable};

/// Value references (Real).
pub mod vr {
    /// Setpoint r.
    pub const R: u32 = 0;
    /// Measured plant output y.
    pub const Y: u32 = 1;
    /// Plant input u = u_c − D̂.
    pub const U: u32 = 2;
    /// Disturbance estimate D̂.
    pub const D_HAT: u32 = 3;
    /// IMC output u_c.
    pub const U_C: u32 = 4;
    /// Model gain K.
    pub const K: u32 = 10;
    /// Model time constant T.
    pub const T: u32 = 11;
    /// Model dead time θ.
    pub const THETA: u32 = 12;
    /// IMC filter time constant λ.
    pub const LAMBDA: u32 = 13;
    /// DOB filter time constant τ.
    pub const Q_TAU: u32 = 14;
    /// Q filter order (Integer).
    pub const Q_ORDER: u32 = 0;
    /// DOB switch (Boolean).
    pub const DOB_ENABLED: u32 = 0;
    /// Loop structure (Boolean).
    pub const FEEDBACK_FROM_MODEL: u32 = 1;
    /// Lowest plant input (Real).
    pub const U_MIN: u32 = 15;
    /// Highest plant input (Real).
    pub const U_MAX: u32 = 16;
    /// Largest rate of the plant input (Real).
    pub const RATE_MAX: u32 = 17;
    /// Anti-windup switch (Boolean).
    pub const ANTI_WINDUP: u32 = 2;
    /// Automatic or manual (Boolean input).
    pub const AUTO: u32 = 3;
    /// Plant input in manual (Real input).
    pub const U_MANUAL: u32 = 18;
    /// Sample period, 0 for continuous (Real).
    pub const SAMPLE_PERIOD: u32 = 19;
    /// Tustin instead of the exact zero-order hold (Boolean).
    pub const TUSTIN: u32 = 4;
    /// Plant input at the steady start (Real).
    pub const U_START: u32 = 20;
    /// Measurement at the steady start (Real).
    pub const Y_START: u32 = 21;
    /// Steady-start switch (Boolean).
    pub const STEADY_START: u32 = 5;
}

const START: (u32, u32, u32) = (vr::U_START, vr::Y_START, vr::STEADY_START);

fn actuator() -> crate::siso::Actuator {
    crate::siso::Actuator {
        refs: (vr::U_MIN, vr::U_MAX, vr::RATE_MAX, vr::ANTI_WINDUP),
        limiter: quell_control::limits::Limiter::default(),
        set: quell_control::limits::Limits::NONE,
        modes: crate::modes::Modes::new(vr::AUTO, vr::U_MANUAL, vr::U),
        clock: None,
    }
}

/// IMC + modified DOB for K e^{-θs}/(T s + 1) plants (Dasgupta §4.1-§4.3).
#[derive(Debug, Clone)]
pub struct FopdtImcMdob {
    controller: FopdtMaadc,
    actuator: crate::siso::Actuator,
}

impl FopdtImcMdob {
    /// The controller in continuous time with its ports labelled by value reference.
    pub fn continuous(&self) -> Result<quell_control::continuous::Labeled, String> {
        self.actuator.unlimited()?;
        Ok(quell_control::continuous::Labeled {
            block: self
                .controller
                .siso()
                .continuous()
                .map_err(|e| e.to_string())?,
            inputs: vec![vr::R, vr::Y],
            outputs: vec![vr::U_C, vr::D_HAT, vr::U],
        })
    }
}

fn design(values: &Values) -> FopdtMaadcDesign {
    FopdtMaadcDesign {
        gain: values.real(vr::K),
        time_constant: values.real(vr::T),
        delay: values.real(vr::THETA),
        lambda: values.real(vr::LAMBDA),
        dob: values.boolean(vr::DOB_ENABLED),
        q_tau: values.real(vr::Q_TAU),
        q_order: values.integer(vr::Q_ORDER).max(0) as u32,
        feedback_from_model: values.boolean(vr::FEEDBACK_FROM_MODEL),
    }
}

impl Model for FopdtImcMdob {
    type Config = ();

    fn info(_: &()) -> ModelInfo {
        ModelInfo {
            name: "FopdtImcMdob".into(),
            identifier: "quell_fopdt_imc_mdob".into(),
            description: "IMC with modified disturbance observer (AADC / NR-MDOB MAADC) for first-order-plus-dead-time plants".into(),
            thesis_section: "Dasgupta, chapter 4: §4.1.1 (MDOB), §4.2 (NR-MDOB, MAADC, Fig. 4.2.3), §4.3 (conical tank)".into(),
            documentation: "<p>Controller for plants modelled as K&middot;e<sup>-&theta;s</sup>/(T s + 1). \
                The IMC controller c = (T s + 1)/(K (&lambda; s + 1)) runs in unity-feedback form with \
                an explicit internal model; the modified disturbance observer \
                D&#770; = Q g<sub>n</sub><sup>-1</sup> y &minus; Q e<sup>-&theta;s</sup> u, \
                Q = 1/(&tau; s + 1)<sup>n</sup>, is subtracted from the plant input. \
                <code>q_order</code> = 1 gives the thesis's AADC, 6 its NR-MDOB MAADC; \
                <code>dob_enabled</code> = false gives plain IMC. With <code>feedback_from_model</code> \
                (default) the IMC loop closes around the nominal model (Fig. 4.2.1B / 4.2.3), so \
                measurement noise enters only through the observer. Defaults are the §4.3 conical tank: \
                G(s) = 12.6 e<sup>-2.05 s</sup>/(53.6 s + 1), &lambda; = &tau; = 0.02 s.</p>\
                <p>Blocks are integrated exactly for inputs held over each communication step; the dead \
                time acts on the held plant input and is exact for any step size.</p>".into(),
            default_experiment: (0.0, 450.0, 0.001),
        }
    }

    fn variables(_: &()) -> Vec<Variable> {
        let d = FopdtMaadcDesign::conical_tank();
        vec![
            Variable::real_input("r", vr::R, 0.0, "Setpoint r"),
            Variable::real_input("y", vr::Y, 0.0, "Measured plant output y"),
            Variable::real_output("u", vr::U, "Plant input u = u_c - d_hat (u_c when the DOB is off, u_manual in manual)")
                .depends_on(&["r", "y", "auto", "u_manual"]),
            Variable::real_output("d_hat", vr::D_HAT, "Disturbance estimate Q*e^(-theta s)*d at the plant input")
                .depends_on(&["y"]),
            Variable::real_output("u_c", vr::U_C, "IMC controller output u_c").depends_on(&["r", "y", "auto", "u_manual"]),
            Variable::real_parameter("K", vr::K, d.gain, "Model gain K"),
            Variable::real_parameter("T", vr::T, d.time_constant, "Model time constant T")
                .unit("s")
                .min(1e-9),
            Variable::real_parameter("theta", vr::THETA, d.delay, "Model dead time theta")
                .unit("s")
                .min(0.0),
            Variable::real_parameter("lambda", vr::LAMBDA, d.lambda, "IMC filter time constant lambda")
                .unit("s")
                .min(1e-9)
                .tunable(),
            Variable::real_parameter("q_tau", vr::Q_TAU, d.q_tau, "DOB filter Q time constant tau")
                .unit("s")
                .min(1e-9)
                .tunable(),
            Variable::integer_parameter("q_order", vr::Q_ORDER, d.q_order as i32, "DOB filter Q order n (1 = AADC, 6 = NR-MDOB)")
                .range(1.0, MAX_Q_ORDER as f64),
            Variable::boolean_parameter("dob_enabled", vr::DOB_ENABLED, d.dob, "Subtract the DOB estimate from the plant input (false = plain IMC)")
                .tunable(),
            Variable::boolean_parameter(
                "feedback_from_model",
                vr::FEEDBACK_FROM_MODEL,
                d.feedback_from_model,
                "With the DOB on, close the IMC loop around the nominal model (Fig. 4.2.3) instead of the measurement",
            ),
        ]
        .into_iter()
        .chain(actuator().variables(&quell_control::limits::Limits::NONE, true))
        .chain(crate::siso::sampling_variables(0.0, false, (vr::SAMPLE_PERIOD, vr::TUSTIN)))
        .chain(crate::siso::start_variables(None, START))
        .collect()
    }

    fn new(_: &(), values: &Values, setup: &Setup) -> Result<Self, String> {
        let mut actuator = actuator();
        actuator.configure(values)?;
        let mut controller = FopdtMaadc::new(design(values)).map_err(|e| e.to_string())?;
        crate::siso::configure_sampling(
            controller.controller(),
            &mut actuator,
            values,
            (vr::SAMPLE_PERIOD, vr::TUSTIN),
            setup,
        )?;
        crate::siso::apply_start(controller.controller(), values, START)?;
        Ok(Self {
            controller,
            actuator,
        })
    }

    fn calculate_outputs(&mut self, t: f64, values: &mut Values) {
        let out = crate::siso::siso_outputs(
            self.controller.controller(),
            &mut self.actuator,
            t,
            values,
            (vr::R, vr::Y),
        );
        values.set_real(vr::U, out.u);
        values.set_real(vr::D_HAT, out.d_hat);
        values.set_real(vr::U_C, out.u_c);
    }

    fn calculate_output_rates(&mut self, t: f64, values: &mut Values) {
        if self.actuator.clock.is_some() {
            for v in [vr::U, vr::D_HAT, vr::U_C] {
                values.set_rate(v, 0.0);
            }
            return;
        }
        let (r, y) = (values.real(vr::R), values.real(vr::Y));
        let rates =
            self.controller
                .controller()
                .rates(t, r, y, values.slope(vr::R), values.slope(vr::Y));
        let u = values.real(vr::U);
        values.set_rate(vr::U, self.actuator.output_rate(u, rates.u, values));
        values.set_rate(vr::D_HAT, rates.d_hat);
        values.set_rate(vr::U_C, rates.u_c);
    }

    fn do_step(&mut self, t: f64, h: f64, values: &Values) -> Result<Step, String> {
        crate::siso::step_siso(
            self.controller.controller(),
            &mut self.actuator,
            t,
            h,
            values,
            (vr::R, vr::Y),
        )
    }

    fn tune(&mut self, _: &(), values: &Values) -> Result<(), String> {
        let controller = &mut self.controller;
        self.actuator.tune(values, || {
            let design = design(values);
            let switched = design.dob != controller.design().dob;
            controller.retune(design).map_err(|e| e.to_string())?;
            Ok(switched)
        })
    }

    fn save_state(&self, out: &mut Vec<f64>) {
        crate::siso::save_with_limiter(&self.controller, &self.actuator, out);
    }

    fn load_state(&mut self, state: &[f64]) -> Result<(), String> {
        crate::siso::load_with_limiter(&mut self.controller, &mut self.actuator, state)
    }
}
