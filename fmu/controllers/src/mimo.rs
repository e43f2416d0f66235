//! MIMO IMC controller FMUs from a MIMO spec ([`quell_spec::mimo`], thesis chapters 5-6): the
//! model matrix G_m and either a decoupling design Quell computes (`decoupling-direct`,
//! `decoupling-inverted`, `decoupling-v`, `mimo-aadc`) or a given controller matrix
//! (`imc-matrix`).
//!
//! The FMU's inputs are `r_<output>` and `<output>`; its outputs `<input>` (u) and
//! `e_<output>` (the IMC errors r − y + G_m u). The filter time constants of the
//! decoupling kinds are the parameters `lambda_<output>`; with a DOB, `dob_lambda_<output>`
//! and `dob_enabled` (false: the same FMU runs as IMC alone; tunable, switching it while
//! running is bumpless, as C is re-initialized once at the switch; with it off the observer
//! keeps estimating on the applied inputs) are parameters too, and the estimates are outputs
//! `d_hat_<input>`. Actuator limits are the parameters
//! `u_min_<input>`, `u_max_<input>`, `rate_max_<input>` (a spec's `[limits]` gives their start
//! values), `anti_windup` (the internal model and the DOB see the applied inputs) and
//! `keep_direction` (the applied vector keeps the direction of the controller's move,
//! [`quell_control::limits::limit_vector`], instead of each input being clamped on its own;
//! `validate/scenarios/windup_four_tank.toml` shows why clamping is the default with a
//! dynamic decoupler).

use quell_control::limits::{limit_slopes, limit_vector, Limiter, Limits};
use quell_control::mimo_imc::{MimoApplied, MimoImc};
use quell_control::persist::{Persist, Reader};
use quell_control::sampled::SampleClock;
use quell_fmu::{Model, ModelInfo, Setup, Step, Values, Variable};
use quell_spec::mimo::{MimoController, MimoKind};
use quell_spec::Spec;

/// The spec of a MIMO controller FMU.
pub type MimoControllerSpec = Spec<MimoController>;

mod vr {
    pub const SETPOINT: u32 = 0;
    pub const MEASUREMENT: u32 = 100;
    pub const OUTPUT: u32 = 200;
    pub const ERROR: u32 = 300;
    pub const LAMBDA: u32 = 400;
    pub const ESTIMATE: u32 = 500;
    pub const DOB_LAMBDA: u32 = 600;
    pub const U_MIN: u32 = 700;
    pub const U_MAX: u32 = 800;
    pub const RATE_MAX: u32 = 900;
    pub const DOB_ENABLED: u32 = 0;
    pub const ANTI_WINDUP: u32 = 1;
    pub const KEEP_DIRECTION: u32 = 2;
    pub const STEADY_START: u32 = 3;
    pub const AUTO: u32 = 4;
    pub const U_MANUAL: u32 = 1200;
    pub const SAMPLE_PERIOD: u32 = 1300;
    pub const U_START: u32 = 1000;
    pub const Y_START: u32 = 1100;
}

fn variables(spec: &MimoControllerSpec) -> Vec<Variable> {
    let body = &spec.body;
    let mut v = Vec::new();
    let mut all_inputs: Vec<String> = Vec::new();
    for (i, y) in body.model.outputs.iter().enumerate() {
        v.push(Variable::real_input(
            format!("r_{y}"),
            vr::SETPOINT + i as u32,
            0.0,
            format!("Setpoint of {y}"),
        ));
        all_inputs.push(format!("r_{y}"));
    }
    for (i, y) in body.model.outputs.iter().enumerate() {
        v.push(Variable::real_input(
            y.clone(),
            vr::MEASUREMENT + i as u32,
            0.0,
            format!("Measured {y}"),
        ));
        all_inputs.push(y.clone());
    }
    v.push(Variable::input(
        "auto",
        vr::AUTO,
        quell_fmu::Kind::Boolean { start: Some(true) },
        "Automatic (true) or manual (false): in manual the plant inputs are u_manual_*, the controller tracks them; switching to automatic is bumpless",
    ));
    let mut manual_inputs = vec!["auto".to_string()];
    for (j, u) in body.model.inputs.iter().enumerate() {
        v.push(Variable::real_input(
            format!("u_manual_{u}"),
            vr::U_MANUAL + j as u32,
            0.0,
            format!("Plant input {u} in manual (within its limits)"),
        ));
        manual_inputs.push(format!("u_manual_{u}"));
    }
    let deps: Vec<&str> = all_inputs.iter().map(String::as_str).collect();
    let output_deps: Vec<&str> = deps
        .iter()
        .copied()
        .chain(manual_inputs.iter().map(String::as_str))
        .collect();
    for (j, u) in body.model.inputs.iter().enumerate() {
        v.push(
            Variable::real_output(
                u.clone(),
                vr::OUTPUT + j as u32,
                format!("Plant input {u} (u_manual_{u} in manual)"),
            )
            .depends_on(&output_deps),
        );
    }
    for (i, y) in body.model.outputs.iter().enumerate() {
        v.push(
            Variable::real_output(
                format!("e_{y}"),
                vr::ERROR + i as u32,
                format!("IMC error r_{y} - {y} + (G_m u)_{y}"),
            )
            .depends_on(&deps),
        );
    }
    if !body.dob_lambda.is_empty() {
        for (j, u) in body.model.inputs.iter().enumerate() {
            v.push(
                Variable::real_output(
                    format!("d_hat_{u}"),
                    vr::ESTIMATE + j as u32,
                    format!("Disturbance estimate at {u}"),
                )
                .depends_on(&deps),
            );
        }
        for (i, (y, l)) in body.model.outputs.iter().zip(&body.dob_lambda).enumerate() {
            v.push(
                Variable::real_parameter(
                    format!("dob_lambda_{y}"),
                    vr::DOB_LAMBDA + i as u32,
                    *l,
                    format!("DOB filter time constant of loop {y}"),
                )
                .unit("s")
                .min(1e-9)
                .tunable(),
            );
        }
        v.push(
            Variable::boolean_parameter(
                "dob_enabled",
                vr::DOB_ENABLED,
                true,
                "Subtract the MIMO DOB's estimate (false = IMC alone, the observer still estimating); switching while running is bumpless",
            )
            .tunable(),
        );
    }
    for (j, u) in body.model.inputs.iter().enumerate() {
        let l = body.limits.limits(j);
        let j = j as u32;
        v.push(
            Variable::real_parameter(
                format!("u_min_{u}"),
                vr::U_MIN + j,
                l.u_min,
                format!("Lowest {u} (actuator limit)"),
            )
            .tunable(),
        );
        v.push(
            Variable::real_parameter(
                format!("u_max_{u}"),
                vr::U_MAX + j,
                l.u_max,
                format!("Highest {u} (actuator limit)"),
            )
            .tunable(),
        );
        v.push(
            Variable::real_parameter(
                format!("rate_max_{u}"),
                vr::RATE_MAX + j,
                l.rate_max,
                format!("Largest rate of change of {u}, per second"),
            )
            .min(f64::MIN_POSITIVE)
            .tunable(),
        );
    }
    v.push(
        Variable::boolean_parameter(
            "anti_windup",
            vr::ANTI_WINDUP,
            body.limits.anti_windup,
            "The internal model and the DOB see the applied (limited) inputs; false: the naive clamp after the controller",
        )
        .tunable(),
    );
    v.push(
        Variable::boolean_parameter(
            "keep_direction",
            vr::KEEP_DIRECTION,
            body.limits.keep_direction,
            "With anti-windup, scale the move of the whole input vector to keep its direction instead of clamping each input",
        )
        .tunable(),
    );
    if body.kind != MimoKind::ImcMatrix {
        for (i, (y, l)) in body.model.outputs.iter().zip(&body.lambda).enumerate() {
            v.push(
                Variable::real_parameter(
                    format!("lambda_{y}"),
                    vr::LAMBDA + i as u32,
                    *l,
                    format!("Filter time constant of loop {y}"),
                )
                .unit("s")
                .min(1e-9)
                .tunable(),
            );
        }
    }
    let start = body.start.as_ref();
    for (j, u) in body.model.inputs.iter().enumerate() {
        v.push(Variable::real_parameter(
            format!("u_start_{u}"),
            vr::U_START + j as u32,
            start.map_or(0.0, |s| s.u[j]),
            format!("Plant input {u} at the operating point the controller starts at (with steady_start)"),
        ));
    }
    for (i, y) in body.model.outputs.iter().enumerate() {
        v.push(Variable::real_parameter(
            format!("y_start_{y}"),
            vr::Y_START + i as u32,
            start.map_or(0.0, |s| s.y[i]),
            format!("Measured {y} at that operating point; its setpoint is expected there too"),
        ));
    }
    v.push(
        Variable::real_parameter(
            "sample_period",
            vr::SAMPLE_PERIOD,
            body.sample_period,
            "Sample period of the discrete-time controller (0: continuous): inputs sampled every period from the start time, plant inputs held in between (exact zero-order hold of the design)",
        )
        .unit("s")
        .min(0.0),
    );
    v.push(Variable::boolean_parameter(
        "steady_start",
        vr::STEADY_START,
        start.is_some(),
        "Start every internal state (internal models, DOB, filters, dead-time histories) at the steady state of u_start_* and y_start_*, so that a loop started there stays there",
    ));
    v
}

/// Puts `imc` at the steady state the start parameters ask for, if they do.
fn apply_start(
    imc: &mut MimoImc,
    spec: &MimoControllerSpec,
    values: &Values,
) -> Result<(), String> {
    if !values.boolean(vr::STEADY_START) {
        return Ok(());
    }
    let body = &spec.body;
    let u: Vec<f64> = (0..body.model.inputs.len() as u32)
        .map(|j| values.real(vr::U_START + j))
        .collect();
    let y: Vec<f64> = (0..body.loops() as u32)
        .map(|i| values.real(vr::Y_START + i))
        .collect();
    if let Some(bad) = u.iter().chain(&y).find(|v| !v.is_finite()) {
        return Err(format!(
            "steady_start: u_start_*/y_start_* value {bad} is not finite"
        ));
    }
    let model = body.model_matrix().map_err(|e| e.to_string())?;
    if imc.settle(&model, &y, &u) {
        Ok(())
    } else {
        Err("steady_start: the model has no steady state (G(0) is singular)".into())
    }
}

/// Whether the applied input vector keeps the direction of the move (anti-windup and
/// `keep_direction` both on).
fn keeps_direction(values: &Values) -> bool {
    values.boolean(vr::ANTI_WINDUP) && values.boolean(vr::KEEP_DIRECTION)
}

/// The spec-driven MIMO IMC controller.
#[derive(Debug, Clone)]
pub struct MimoSpecController {
    imc: MimoImc,
    n: usize,
    /// Whether the FMU declares the estimate outputs.
    dob: bool,
    /// Setpoints, measurements and their slopes (work buffers).
    r: Vec<f64>,
    y: Vec<f64>,
    dr: Vec<f64>,
    dy: Vec<f64>,
    /// Per plant input: the limits in force, the limiters, and work buffers for the raw and
    /// applied values and slopes of u and u_c.
    limits: Vec<Limits>,
    limiters: Vec<Limiter>,
    raw: Vec<f64>,
    raw_c: Vec<f64>,
    raw_s: Vec<f64>,
    raw_cs: Vec<f64>,
    applied: Vec<f64>,
    applied_c: Vec<f64>,
    applied_s: Vec<f64>,
    applied_cs: Vec<f64>,
    /// Whether the last communication point was in manual.
    manual: bool,
    /// Whether the DOB was switched since the last communication point (C is re-initialized
    /// at the next one).
    switched: bool,
    /// The sample clock of a sampled controller (held: plant inputs, errors, estimates).
    clock: Option<SampleClock>,
    /// Setpoints and measurements at a sample instant, and the values held there.
    r_at: Vec<f64>,
    y_at: Vec<f64>,
    held: Vec<f64>,
}

impl MimoSpecController {
    /// Whether the FMU is in manual now.
    fn in_manual(values: &Values) -> bool {
        !values.boolean(vr::AUTO)
    }

    /// On the first point in automatic after manual, re-initializes C so that the plant
    /// inputs continue from the outputs before the switch (the bumpless transfer).
    fn sync(&mut self, t: f64, values: &Values) {
        let manual = Self::in_manual(values);
        if !manual && (self.manual || self.switched) {
            self.switched = false;
            for j in 0..self.applied.len() {
                self.applied[j] = values.real(vr::OUTPUT + j as u32);
            }
            self.imc.rebase(t, &self.r, &self.y, &self.applied);
        }
        self.manual = manual;
    }

    /// Every sample instant of the step [t, t + h): the inputs there (along their slopes when
    /// the master ramps them), the plant inputs limited (or manual) and held, the internal
    /// model and the DOB given the applied inputs, one period propagated exactly.
    fn step_sampled(&mut self, t: f64, h: f64, values: &Values) -> Result<Step, String> {
        let ramp = self.read(values);
        let manual = Self::in_manual(values);
        let anti_windup = manual || values.boolean(vr::ANTI_WINDUP);
        let keep = keeps_direction(values);
        let (m, n) = (self.applied.len(), self.n);
        while let Some(at) = self.clock.as_ref().and_then(|c| c.next_before(t + h)) {
            let period = self.clock.as_ref().map_or(h, SampleClock::period);
            for i in 0..n {
                let (dr, dy) = if ramp {
                    (self.dr[i], self.dy[i])
                } else {
                    (0.0, 0.0)
                };
                self.r_at[i] = self.r[i] + dr * (at - t);
                self.y_at[i] = self.y[i] + dy * (at - t);
            }
            std::mem::swap(&mut self.r, &mut self.r_at);
            std::mem::swap(&mut self.y, &mut self.y_at);
            self.sync(at, values);
            let out = self.imc.outputs(at, &self.r, &self.y);
            self.raw.copy_from_slice(out.u);
            self.raw_c.copy_from_slice(out.u_c);
            self.held[m..m + n].copy_from_slice(out.e);
            if self.dob {
                self.held[m + n..].copy_from_slice(out.d_hat);
            }
            let binds = if manual {
                self.apply_manual(at, values, false);
                true
            } else {
                self.limit(at, keep)
            };
            let applied = if binds && anti_windup {
                for j in 0..m {
                    self.applied_c[j] = self.raw_c[j] + (self.applied[j] - self.raw[j]);
                }
                Some(MimoApplied {
                    u_c: &self.applied_c,
                    du_c: &[],
                    u: &self.applied,
                    du: &[],
                })
            } else {
                None
            };
            self.imc
                .advance(at, period, &self.r, &self.y, &[], &[], applied);
            for (l, u) in self.limiters.iter_mut().zip(&self.applied) {
                l.record(at, *u, period);
            }
            self.held[..m].copy_from_slice(&self.applied);
            if let Some(clock) = self.clock.as_mut() {
                clock.taken(&self.held);
            }
            std::mem::swap(&mut self.r, &mut self.r_at);
            std::mem::swap(&mut self.y, &mut self.y_at);
        }
        self.finite()
    }

    /// In manual, the applied inputs (each within its limits) and their slopes.
    fn apply_manual(&mut self, t: f64, values: &Values, ramp: bool) {
        for j in 0..self.applied.len() {
            let vr = vr::U_MANUAL + j as u32;
            self.applied[j] = self.limiters[j].value(&self.limits[j], t, values.real(vr));
            self.applied_s[j] = if ramp { values.slope(vr) } else { 0.0 };
        }
    }
    /// Reads the limit parameters, or says which is unusable.
    fn configure(&mut self, spec: &MimoControllerSpec, values: &Values) -> Result<(), String> {
        for (j, name) in spec.body.model.inputs.iter().enumerate() {
            let j32 = j as u32;
            let l = Limits {
                u_min: values.real(vr::U_MIN + j32),
                u_max: values.real(vr::U_MAX + j32),
                rate_max: values.real(vr::RATE_MAX + j32),
            };
            if let Some(why) = l.problem() {
                return Err(format!("actuator limits of {name}: {why}"));
            }
            self.limits[j] = l;
        }
        Ok(())
    }

    /// A step without limits: the controller's own u_c and u are recorded (no second output
    /// evaluation), and the limiters remember the inputs `calculate_outputs` gave at `t`, in
    /// case limits are tuned in later.
    fn step_unlimited(&mut self, t: f64, h: f64, values: &Values) -> Result<Step, String> {
        let ramp = self.read(values);
        let (dr, dy): (&[f64], &[f64]) = if ramp {
            (&self.dr, &self.dy)
        } else {
            (&[], &[])
        };
        self.imc.advance(t, h, &self.r, &self.y, dr, dy, None);
        for (l, u) in self.limiters.iter_mut().zip(&self.applied) {
            l.record(t, *u, h);
        }
        self.finite()
    }

    fn finite(&self) -> Result<Step, String> {
        if self.imc.is_finite() {
            Ok(Step::Complete)
        } else {
            Err(format!(
                "the controller state became non-finite (r = {:?}, y = {:?})",
                self.r, self.y
            ))
        }
    }

    /// The slopes of the applied inputs (`self.applied`) for the raw ones in `self.raw_s`
    /// over a step of `h` (None: as long as the last), into `self.applied_s`.
    fn limit_rates(&mut self, h: Option<f64>, keep_direction: bool) {
        if keep_direction {
            limit_slopes(
                &self.limits,
                &self.limiters,
                &self.applied,
                &self.raw_s,
                h,
                &mut self.applied_s,
            );
        } else {
            for j in 0..self.raw_s.len() {
                self.applied_s[j] =
                    self.limiters[j].slope(&self.limits[j], self.applied[j], self.raw_s[j], h);
            }
        }
    }

    /// The applied plant inputs at `t` for the raw ones in `self.raw` (into `self.applied`):
    /// the direction of the move kept, or each input clamped on its own; whether a limit
    /// binds.
    fn limit(&mut self, t: f64, keep_direction: bool) -> bool {
        if keep_direction {
            limit_vector(
                &self.limits,
                &self.limiters,
                t,
                &self.raw,
                &mut self.applied,
            );
        } else {
            for j in 0..self.raw.len() {
                self.applied[j] = self.limiters[j].value(&self.limits[j], t, self.raw[j]);
            }
        }
        self.raw
            .iter()
            .zip(&self.applied)
            .any(|(a, b)| a.to_bits() != b.to_bits())
    }
    /// The controller in continuous time with its ports labelled by value reference:
    /// inputs [r; y], outputs u, e and (with a DOB) D̂.
    pub fn continuous(&self) -> Result<quell_control::continuous::Labeled, String> {
        use quell_control::continuous::selection;
        if self.clock.is_some() {
            return Err("the controller is sampled (sample_period > 0); the continuous-time reference covers continuous controllers only".into());
        }
        if self.limits.iter().any(|l| *l != Limits::NONE) {
            return Err("the controller's actuator limits are set; the continuous-time reference covers unlimited loops only".into());
        }
        let n = self.n;
        let block = self.imc.continuous().map_err(|e| e.to_string())?;
        let width = block.outputs() + block.inputs();
        let mut keep = Vec::new();
        let mut outputs = Vec::new();
        // The plant inputs: u_c − D̂, or u_c with the DOB switched off.
        let u_block = if self.imc.dob_subtracted() { 0 } else { 2 };
        for j in 0..n {
            keep.push(self.imc.output_index(u_block, j));
            outputs.push(vr::OUTPUT + j as u32);
        }
        for i in 0..n {
            keep.push(self.imc.output_index(1, i));
            outputs.push(vr::ERROR + i as u32);
        }
        if self.dob {
            for j in 0..n {
                keep.push(self.imc.output_index(4, j));
                outputs.push(vr::ESTIMATE + j as u32);
            }
        }
        let p_in = nalgebra::DMatrix::identity(2 * n, 2 * n);
        let block = block
            .remapped(p_in, selection(&keep, width))
            .map_err(|e| e.to_string())?;
        let inputs = (0..n as u32)
            .map(|i| vr::SETPOINT + i)
            .chain((0..n as u32).map(|i| vr::MEASUREMENT + i))
            .collect();
        Ok(quell_control::continuous::Labeled {
            block,
            inputs,
            outputs,
        })
    }

    fn read(&mut self, values: &Values) -> bool {
        for i in 0..self.n {
            let i32 = i as u32;
            self.r[i] = values.real(vr::SETPOINT + i32);
            self.y[i] = values.real(vr::MEASUREMENT + i32);
            self.dr[i] = values.slope(vr::SETPOINT + i32);
            self.dy[i] = values.slope(vr::MEASUREMENT + i32);
        }
        values.interpolating()
    }

    fn build(spec: &MimoControllerSpec, values: &Values) -> Result<MimoImc, String> {
        let body = &spec.body;
        let lambda: Vec<f64> = match body.kind {
            MimoKind::ImcMatrix => Vec::new(),
            _ => (0..body.lambda.len() as u32)
                .map(|i| values.real(vr::LAMBDA + i))
                .collect(),
        };
        let (c, k) = body.controller_matrix(&lambda).map_err(|e| e.to_string())?;
        let q = if !body.dob_lambda.is_empty() {
            let l: Vec<f64> = (0..body.dob_lambda.len() as u32)
                .map(|i| values.real(vr::DOB_LAMBDA + i))
                .collect();
            body.observer(&l).map_err(|e| e.to_string())?
        } else {
            None
        };
        body.build(&c, k.as_ref(), q.as_ref())
            .map_err(|e| e.to_string())
    }
}

impl Model for MimoSpecController {
    type Config = MimoControllerSpec;

    fn info(spec: &MimoControllerSpec) -> ModelInfo {
        let body = &spec.body;
        ModelInfo {
            name: spec.header.name.clone(),
            identifier: spec.header.identifier(),
            description: if spec.header.description.is_empty() {
                format!("{}x{} IMC ({})", body.model.outputs.len(), body.model.inputs.len(), body.kind)
            } else {
                spec.header.description.clone()
            },
            thesis_section: spec.header.thesis.clone(),
            documentation: format!(
                "<p>MIMO IMC in unity-feedback form, u = C (r &minus; y + G<sub>m</sub> u), kind {:?}. \
                 Inputs r_&lt;output&gt; and &lt;output&gt; for outputs {:?}; outputs the plant inputs {:?} \
                 and the IMC errors e_&lt;output&gt;. Model dead times act exactly on the held u; \
                 controller dead times hold the error at each communication point.</p>",
                body.kind, body.model.outputs, body.model.inputs
            ),
            default_experiment: (0.0, 1000.0, 0.1),
        }
    }

    fn variables(spec: &MimoControllerSpec) -> Vec<Variable> {
        variables(spec)
    }

    fn tune(&mut self, spec: &MimoControllerSpec, values: &Values) -> Result<(), String> {
        self.configure(spec, values)?;
        let tuned = Self::build(spec, values)?;
        self.imc.retune(&tuned).map_err(|e| e.to_string())?;
        if self.dob && values.boolean(vr::DOB_ENABLED) != self.imc.dob_subtracted() {
            self.imc.set_dob_subtracted(!self.imc.dob_subtracted());
            self.switched = true;
        }
        Ok(())
    }

    fn new(spec: &MimoControllerSpec, values: &Values, setup: &Setup) -> Result<Self, String> {
        let n = spec.body.loops();
        let m = spec.body.model.inputs.len();
        let mut imc = Self::build(spec, values)?;
        if !spec.body.dob_lambda.is_empty() {
            imc.set_dob_subtracted(values.boolean(vr::DOB_ENABLED));
        }
        apply_start(&mut imc, spec, values)?;
        let mut c = Self {
            imc,
            n,
            dob: !spec.body.dob_lambda.is_empty(),
            r: vec![0.0; n],
            y: vec![0.0; n],
            dr: vec![0.0; n],
            dy: vec![0.0; n],
            limits: vec![Limits::NONE; m],
            limiters: vec![Limiter::default(); m],
            raw: vec![0.0; m],
            raw_c: vec![0.0; m],
            raw_s: vec![0.0; m],
            raw_cs: vec![0.0; m],
            applied: vec![0.0; m],
            applied_c: vec![0.0; m],
            applied_s: vec![0.0; m],
            applied_cs: vec![0.0; m],
            manual: false,
            switched: false,
            clock: None,
            r_at: vec![0.0; n],
            y_at: vec![0.0; n],
            held: vec![0.0; 2 * m + n],
        };
        c.clock = SampleClock::for_period(values.real(vr::SAMPLE_PERIOD), setup.start, 2 * m + n)?;
        c.configure(spec, values)?;
        Ok(c)
    }

    fn calculate_outputs(&mut self, t: f64, values: &mut Values) {
        if let Some(clock) = self.clock.as_ref().filter(|c| !c.due(t)) {
            let (m, n) = (self.applied.len(), self.n);
            let held = clock.held();
            for j in 0..m {
                values.set_real(vr::OUTPUT + j as u32, held[j]);
                if self.dob {
                    values.set_real(vr::ESTIMATE + j as u32, held[m + n + j]);
                }
            }
            for i in 0..n {
                values.set_real(vr::ERROR + i as u32, held[m + i]);
            }
            return;
        }
        let t = self.clock.as_ref().map_or(t, |c| c.sample_time(t));
        self.read(values);
        self.sync(t, values);
        let out = self.imc.outputs(t, &self.r, &self.y);
        self.raw.copy_from_slice(out.u);
        for (i, e) in out.e.iter().enumerate() {
            values.set_real(vr::ERROR + i as u32, *e);
        }
        if self.dob {
            for (j, d) in out.d_hat.iter().enumerate() {
                values.set_real(vr::ESTIMATE + j as u32, *d);
            }
        }
        if self.manual {
            self.apply_manual(t, values, false);
        } else {
            self.limit(t, keeps_direction(values));
        }
        for (j, u) in self.applied.iter().enumerate() {
            values.set_real(vr::OUTPUT + j as u32, *u);
        }
    }

    fn calculate_output_rates(&mut self, t: f64, values: &mut Values) {
        if self.clock.is_some() {
            for j in 0..self.applied.len() as u32 {
                values.set_rate(vr::OUTPUT + j, 0.0);
                if self.dob {
                    values.set_rate(vr::ESTIMATE + j, 0.0);
                }
            }
            for i in 0..self.n as u32 {
                values.set_rate(vr::ERROR + i, 0.0);
            }
            return;
        }
        self.read(values);
        let out = self.imc.rates(t, &self.r, &self.y, &self.dr, &self.dy);
        self.raw_s.copy_from_slice(out.u);
        for (i, e) in out.e.iter().enumerate() {
            values.set_rate(vr::ERROR + i as u32, *e);
        }
        if self.dob {
            for (j, d) in out.d_hat.iter().enumerate() {
                values.set_rate(vr::ESTIMATE + j as u32, *d);
            }
        }
        for (j, a) in self.applied.iter_mut().enumerate() {
            *a = values.real(vr::OUTPUT + j as u32);
        }
        if Self::in_manual(values) {
            for j in 0..self.raw_s.len() {
                self.raw_s[j] = values.slope(vr::U_MANUAL + j as u32);
            }
        }
        self.limit_rates(None, keeps_direction(values));
        for (j, s) in self.applied_s.iter().enumerate() {
            values.set_rate(vr::OUTPUT + j as u32, *s);
        }
    }

    fn do_step(&mut self, t: f64, h: f64, values: &Values) -> Result<Step, String> {
        if let Some(clock) = &self.clock {
            clock.check_step(t + h)?;
            return self.step_sampled(t, h, values);
        }
        let manual = Self::in_manual(values);
        if !manual && !self.manual && self.limits.iter().all(|l| *l == Limits::NONE) {
            return self.step_unlimited(t, h, values);
        }
        let ramp = self.read(values);
        self.sync(t, values);
        let out = self.imc.outputs(t, &self.r, &self.y);
        self.raw.copy_from_slice(out.u);
        self.raw_c.copy_from_slice(out.u_c);
        // In manual the internal model and the DOB always see the applied inputs.
        let anti_windup = manual || values.boolean(vr::ANTI_WINDUP);
        let mut binds = if manual {
            true
        } else {
            self.limit(t, keeps_direction(values))
        };
        if ramp {
            let rates = self.imc.rates(t, &self.r, &self.y, &self.dr, &self.dy);
            self.raw_s.copy_from_slice(rates.u);
            self.raw_cs.copy_from_slice(rates.u_c);
            if manual {
                self.apply_manual(t, values, true);
            } else {
                self.limit_rates(Some(h), keeps_direction(values));
            }
            binds |= self
                .raw_s
                .iter()
                .zip(&self.applied_s)
                .any(|(a, b)| a.to_bits() != b.to_bits());
        } else if manual {
            self.apply_manual(t, values, false);
        }
        let (dr, dy): (&[f64], &[f64]) = if ramp {
            (&self.dr, &self.dy)
        } else {
            (&[], &[])
        };
        let applied = if binds && anti_windup {
            for j in 0..self.raw.len() {
                self.applied_c[j] = self.raw_c[j] + (self.applied[j] - self.raw[j]);
                if ramp {
                    self.applied_cs[j] = self.raw_cs[j] + (self.applied_s[j] - self.raw_s[j]);
                }
            }
            let (du_c, du): (&[f64], &[f64]) = if ramp {
                (&self.applied_cs, &self.applied_s)
            } else {
                (&[], &[])
            };
            Some(MimoApplied {
                u_c: &self.applied_c,
                du_c,
                u: &self.applied,
                du,
            })
        } else {
            None
        };
        self.imc.advance(t, h, &self.r, &self.y, dr, dy, applied);
        for (l, u) in self.limiters.iter_mut().zip(&self.applied) {
            l.record(t, *u, h);
        }
        self.finite()
    }

    fn save_state(&self, out: &mut Vec<f64>) {
        self.imc.save(out);
        for l in &self.limiters {
            l.save(out);
        }
        out.push(f64::from(u8::from(self.manual)));
        out.push(f64::from(u8::from(self.switched)));
        if let Some(clock) = &self.clock {
            clock.save(out);
        }
    }

    fn load_state(&mut self, state: &[f64]) -> Result<(), String> {
        let mut reader = Reader::new(state);
        let mut imc = self.imc.clone();
        let mut limiters = self.limiters.clone();
        imc.load(&mut reader).map_err(|e| e.to_string())?;
        for l in &mut limiters {
            l.load(&mut reader).map_err(|e| e.to_string())?;
        }
        let flags = reader
            .finite(2, "operating mode")
            .map_err(|e| e.to_string())?;
        let (manual, switched) = (flags[0] != 0.0, flags[1] != 0.0);
        let mut clock = self.clock.clone();
        if let Some(c) = clock.as_mut() {
            c.load(&mut reader).map_err(|e| e.to_string())?;
        }
        reader.finish().map_err(|e| e.to_string())?;
        self.imc = imc;
        self.limiters = limiters;
        self.manual = manual;
        self.switched = switched;
        self.clock = clock;
        Ok(())
    }
}
