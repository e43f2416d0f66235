//! Signal sources for scenario inputs, evaluated at communication points.
//!
//! Every source is right-continuous: a step at time T has its new value at t = T.

use serde::{Deserialize, Serialize};

/// A signal source.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Signal {
    /// A constant value.
    Constant {
        /// The value.
        value: f64,
    },
    /// `before` until `time`, then `after`.
    Step {
        /// Switching time in s.
        time: f64,
        /// Value after the switch.
        after: f64,
        /// Value before the switch.
        #[serde(default)]
        before: f64,
    },
    /// `amplitude` on [start, start + width), 0 elsewhere; repeated every `period` if given.
    Pulse {
        /// First rising edge in s.
        start: f64,
        /// Pulse width in s.
        width: f64,
        /// Height.
        amplitude: f64,
        /// Repetition period in s.
        #[serde(default)]
        period: Option<f64>,
    },
    /// offset + amplitude for the first `duty` fraction of each period, offset − amplitude for
    /// the rest, from `start` on (offset before).
    Square {
        /// Half the peak-to-peak value.
        amplitude: f64,
        /// Period in s.
        period: f64,
        /// Mean value.
        #[serde(default)]
        offset: f64,
        /// Start time in s.
        #[serde(default)]
        start: f64,
        /// Fraction of the period spent high.
        #[serde(default = "half")]
        duty: f64,
    },
    /// offset + amplitude·sin(omega·(t − start) + phase) from `start` on (offset before), until
    /// `stop` if given (offset after: a sine packet).
    Sine {
        /// Amplitude.
        amplitude: f64,
        /// Angular frequency in rad/s.
        omega: f64,
        /// Phase in rad.
        #[serde(default)]
        phase: f64,
        /// Offset.
        #[serde(default)]
        offset: f64,
        /// Start time in s.
        #[serde(default)]
        start: f64,
        /// End of the packet in s.
        #[serde(default)]
        stop: Option<f64>,
    },
    /// offset + slope·(t − start) from `start` on, held after `stop` if given.
    Ramp {
        /// Slope per s.
        slope: f64,
        /// Start time in s.
        #[serde(default)]
        start: f64,
        /// Offset.
        #[serde(default)]
        offset: f64,
        /// Time after which the value is held.
        #[serde(default)]
        stop: Option<f64>,
    },
    /// Linear interpolation between (time, value) points, held outside.
    PiecewiseLinear {
        /// Points in increasing time.
        points: Vec<[f64; 2]>,
    },
    /// The value of the last (time, value) point at or before t, held until the next one
    /// (the first value before the first point): a table for discrete inputs.
    PiecewiseConstant {
        /// Points in increasing time.
        points: Vec<[f64; 2]>,
    },
    /// The sum of several signals.
    Sum {
        /// The terms.
        terms: Vec<Signal>,
    },
}

/// FNV-1a over the bits of a table's numbers: tables that differ describe differently.
fn checksum(points: &[[f64; 2]]) -> u64 {
    points
        .iter()
        .flatten()
        .flat_map(|x| x.to_bits().to_le_bytes())
        .fold(0xcbf2_9ce4_8422_2325, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
        })
}

fn half() -> f64 {
    0.5
}

/// Deepest nesting of sums a signal may have.
pub const MAX_DEPTH: usize = 16;

/// Most breakpoints [`Signal::breakpoints`] reports.
pub const MAX_BREAKPOINTS: usize = 100_000;

impl Signal {
    /// Checks the parameters; the error names the problem.
    pub fn check(&self) -> Result<(), String> {
        let finite = |name: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(format!("{name} = {v} is not finite"))
            }
        };
        match self {
            Signal::Constant { value } => finite("value", *value),
            Signal::Step {
                time,
                after,
                before,
            } => {
                finite("time", *time)?;
                finite("after", *after)?;
                finite("before", *before)
            }
            Signal::Pulse {
                start,
                width,
                amplitude,
                period,
            } => {
                finite("start", *start)?;
                finite("amplitude", *amplitude)?;
                if !(width.is_finite() && *width > 0.0) {
                    return Err(format!("pulse width = {width}; expected > 0"));
                }
                if let Some(p) = period {
                    if !(p.is_finite() && *p >= *width) {
                        return Err(format!("pulse period = {p}; expected ≥ width {width}"));
                    }
                }
                Ok(())
            }
            Signal::Square {
                amplitude,
                period,
                offset,
                start,
                duty,
            } => {
                finite("amplitude", *amplitude)?;
                finite("offset", *offset)?;
                finite("start", *start)?;
                if !(period.is_finite() && *period > 0.0) {
                    return Err(format!("square period = {period}; expected > 0"));
                }
                if !(*duty > 0.0 && *duty < 1.0) {
                    return Err(format!("square duty = {duty}; expected in (0, 1)"));
                }
                Ok(())
            }
            Signal::Sine {
                amplitude,
                omega,
                phase,
                offset,
                start,
                stop,
            } => {
                finite("amplitude", *amplitude)?;
                finite("omega", *omega)?;
                finite("phase", *phase)?;
                finite("offset", *offset)?;
                finite("start", *start)?;
                match stop {
                    Some(s) if !(s.is_finite() && *s > *start) => Err(format!(
                        "stop = {s} must be finite and after start = {start}"
                    )),
                    _ => Ok(()),
                }
            }
            Signal::Ramp {
                slope,
                start,
                offset,
                stop,
            } => {
                finite("slope", *slope)?;
                finite("start", *start)?;
                finite("offset", *offset)?;
                if let Some(s) = stop {
                    if !(s.is_finite() && s >= start) {
                        return Err(format!("ramp stop = {s}; expected ≥ start {start}"));
                    }
                }
                Ok(())
            }
            Signal::PiecewiseLinear { points } | Signal::PiecewiseConstant { points } => {
                if points.is_empty() {
                    return Err("piecewise-linear signal has no points".into());
                }
                points.iter().try_for_each(|p| {
                    finite("time", p[0])?;
                    finite("value", p[1])
                })?;
                match points.windows(2).find(|w| w[1][0] < w[0][0]) {
                    Some(w) => Err(format!(
                        "piecewise-linear times must not decrease ({} then {})",
                        w[0][0], w[1][0]
                    )),
                    None => Ok(()),
                }
            }
            Signal::Sum { terms } => {
                if self.depth() > MAX_DEPTH {
                    return Err(format!(
                        "signals nest {} levels deep; at most {MAX_DEPTH}",
                        self.depth()
                    ));
                }
                terms.iter().try_for_each(Signal::check)
            }
        }
    }

    /// How deeply sums nest (1 for a plain signal).
    pub fn depth(&self) -> usize {
        match self {
            Signal::Sum { terms } => 1 + terms.iter().map(Signal::depth).max().unwrap_or(0),
            _ => 1,
        }
    }

    /// Whether the value changes only at the times [`Signal::breakpoints`] reports, exactly
    /// there and constant from each to the next: constants, steps, piecewise-constant
    /// tables and sums of them. Pulses and square waves are piecewise constant too, but
    /// their periodic breakpoints are computed apart from the value's own phase arithmetic
    /// and may differ from its switching instants by rounding, so they are not counted.
    pub fn changes_only_at_breakpoints(&self) -> bool {
        match self {
            Signal::Constant { .. } | Signal::Step { .. } | Signal::PiecewiseConstant { .. } => {
                true
            }
            Signal::Sum { terms } => terms.iter().all(Signal::changes_only_at_breakpoints),
            _ => false,
        }
    }

    /// Appends the times in [start, stop] where the value or the slope jumps (at most
    /// `MAX_BREAKPOINTS` in all, the earliest first for periodic signals).
    pub fn breakpoints(&self, start: f64, stop: f64, out: &mut Vec<f64>) {
        let push = |t: f64, out: &mut Vec<f64>| {
            if t >= start && t <= stop && out.len() < MAX_BREAKPOINTS {
                out.push(t);
            }
        };
        let periodic = |first: f64, period: f64, offsets: &[f64], out: &mut Vec<f64>| {
            if !(period.is_finite() && period > 0.0) {
                return;
            }
            let mut k = ((start - first) / period).floor().max(0.0);
            while out.len() < MAX_BREAKPOINTS {
                let base = first + k * period;
                if base > stop {
                    break;
                }
                for o in offsets {
                    let t = base + o;
                    if t >= start && t <= stop && out.len() < MAX_BREAKPOINTS {
                        out.push(t);
                    }
                }
                k += 1.0;
            }
        };
        match self {
            Signal::Constant { .. } => {}
            Signal::Step { time, .. } => push(*time, out),
            Signal::Pulse {
                start: s0,
                width,
                period,
                ..
            } => match period {
                Some(p) => periodic(*s0, *p, &[0.0, *width], out),
                None => {
                    push(*s0, out);
                    push(s0 + width, out);
                }
            },
            Signal::Square {
                period,
                start: s0,
                duty,
                ..
            } => periodic(*s0, *period, &[0.0, duty * period], out),
            Signal::Sine {
                start: s0,
                stop: s1,
                ..
            }
            | Signal::Ramp {
                start: s0,
                stop: s1,
                ..
            } => {
                push(*s0, out);
                if let Some(s1) = s1 {
                    push(*s1, out);
                }
            }
            Signal::PiecewiseLinear { points } | Signal::PiecewiseConstant { points } => {
                for p in points {
                    push(p[0], out);
                }
            }
            Signal::Sum { terms } => {
                for term in terms {
                    term.breakpoints(start, stop, out);
                }
            }
        }
    }

    /// The slope a master ramps the signal with over the step [t, t + h]: the secant
    /// (value(t + h) − value(t))/h where the signal is smooth over the whole step, so the
    /// ramp interpolates it at both ends (a sinusoid ten samples a period is then carried
    /// to O(h²) instead of extrapolated from its derivative at t); the one-sided derivative
    /// [`Signal::slope`] otherwise.
    pub fn step_slope(&self, t: f64, h: f64) -> f64 {
        match self {
            _ if self.secant_over(t, h) => (self.value(t + h) - self.value(t)) / h,
            Signal::Sum { terms } => terms.iter().map(|s| s.step_slope(t, h)).sum(),
            _ => self.slope(t),
        }
    }

    /// [`Signal::step_slope`] given `at_t`, the signal's [`Signal::value`] at `t`; for a
    /// sinusoid also its value at t + h, which a master stepping on can use instead of
    /// evaluating the signal there again. The slope is the same to the bit.
    pub fn step_slope_from(&self, t: f64, h: f64, at_t: f64) -> (f64, Option<f64>) {
        if self.secant_over(t, h) {
            let next = self.value(t + h);
            ((next - at_t) / h, Some(next))
        } else {
            (self.step_slope(t, h), None)
        }
    }

    /// Whether the signal is a sinusoid smooth over the whole step [t, t + h].
    fn secant_over(&self, t: f64, h: f64) -> bool {
        matches!(self, Signal::Sine { start, stop, .. }
            if h > 0.0 && t >= *start && stop.is_none_or(|s| t + h <= s))
    }

    /// The shortest period of the signal's sinusoids (None without any): what a
    /// continuous-time reference must resolve.
    pub fn shortest_period(&self) -> Option<f64> {
        match self {
            Signal::Sine { omega, .. } if *omega != 0.0 => {
                Some(std::f64::consts::TAU / omega.abs())
            }
            Signal::Sum { terms } => terms
                .iter()
                .filter_map(Signal::shortest_period)
                .reduce(f64::min),
            _ => None,
        }
    }

    /// A one-line description in words and numbers (e.g. for an FMU variable's description).
    pub fn describe(&self) -> String {
        match self {
            Signal::Constant { value } => format!("{value}"),
            Signal::Step {
                time,
                after,
                before,
            } => format!("step {before} -> {after} at t = {time}"),
            Signal::Pulse {
                start,
                width,
                amplitude,
                period,
            } => match period {
                Some(p) => format!("pulses {amplitude} from t = {start}, width {width}, every {p}"),
                None => format!("pulse {amplitude} from t = {start}, width {width}"),
            },
            Signal::Square {
                amplitude,
                period,
                offset,
                start,
                duty,
            } => format!(
                "square {offset} +- {amplitude}, period {period}, duty {duty}, from t = {start}"
            ),
            Signal::Sine {
                amplitude,
                omega,
                phase,
                offset,
                start,
                stop,
            } => format!(
                "{offset} + {amplitude} sin({omega} (t - {start}) + {phase}) from t = {start}{}",
                stop.map(|s| format!(" to {s}")).unwrap_or_default()
            ),
            Signal::Ramp {
                slope,
                start,
                offset,
                stop,
            } => format!(
                "{offset} + ramp of slope {slope} from t = {start}{}",
                stop.map(|s| format!(" to {s}")).unwrap_or_default()
            ),
            Signal::PiecewiseLinear { points } => format!(
                "piecewise linear through {} points (checksum {:016x})",
                points.len(),
                checksum(points)
            ),
            Signal::PiecewiseConstant { points } => format!(
                "piecewise constant, {} levels (checksum {:016x})",
                points.len(),
                checksum(points)
            ),
            Signal::Sum { terms } => {
                let parts: Vec<String> = terms
                    .iter()
                    .map(|t| format!("({})", t.describe()))
                    .collect();
                parts.join(" + ")
            }
        }
    }

    /// The right derivative at time `t` (0 where the signal is piecewise constant).
    pub fn slope(&self, t: f64) -> f64 {
        match self {
            Signal::Constant { .. }
            | Signal::Step { .. }
            | Signal::Pulse { .. }
            | Signal::Square { .. }
            | Signal::PiecewiseConstant { .. } => 0.0,
            Signal::Sine {
                amplitude,
                omega,
                phase,
                start,
                stop,
                ..
            } => {
                if t < *start || stop.is_some_and(|s| t >= s) {
                    0.0
                } else {
                    amplitude * omega * (omega * (t - start) + phase).cos()
                }
            }
            Signal::Ramp {
                slope, start, stop, ..
            } => {
                if t >= *start && stop.is_none_or(|s| t < s) {
                    *slope
                } else {
                    0.0
                }
            }
            Signal::PiecewiseLinear { points } => {
                if t < points[0][0] {
                    return 0.0;
                }
                for w in points.windows(2) {
                    let (a, b) = (w[0], w[1]);
                    if t < b[0] {
                        return (b[1] - a[1]) / (b[0] - a[0]);
                    }
                }
                0.0
            }
            Signal::Sum { terms } => terms.iter().map(|s| s.slope(t)).sum(),
        }
    }

    /// Value at time `t`.
    pub fn value(&self, t: f64) -> f64 {
        match self {
            Signal::Constant { value } => *value,
            Signal::Step {
                time,
                after,
                before,
            } => {
                if t >= *time {
                    *after
                } else {
                    *before
                }
            }
            Signal::Pulse {
                start,
                width,
                amplitude,
                period,
            } => {
                if t < *start {
                    return 0.0;
                }
                let local = match period {
                    Some(p) => (t - start).rem_euclid(*p),
                    None => t - start,
                };
                if local < *width {
                    *amplitude
                } else {
                    0.0
                }
            }
            Signal::Square {
                amplitude,
                period,
                offset,
                start,
                duty,
            } => {
                if t < *start {
                    return *offset;
                }
                let phase = ((t - start) / period).fract();
                if phase < *duty {
                    offset + amplitude
                } else {
                    offset - amplitude
                }
            }
            Signal::Sine {
                amplitude,
                omega,
                phase,
                offset,
                start,
                stop,
            } => {
                if t < *start || stop.is_some_and(|s| t >= s) {
                    *offset
                } else {
                    offset + amplitude * (omega * (t - start) + phase).sin()
                }
            }
            Signal::Ramp {
                slope,
                start,
                offset,
                stop,
            } => {
                let end = stop.unwrap_or(f64::INFINITY);
                offset + slope * (t.min(end) - start).max(0.0)
            }
            Signal::PiecewiseLinear { points } => {
                let first = points[0];
                if t <= first[0] {
                    return first[1];
                }
                for w in points.windows(2) {
                    let (a, b) = (w[0], w[1]);
                    if t < b[0] {
                        return a[1] + (b[1] - a[1]) * (t - a[0]) / (b[0] - a[0]);
                    }
                }
                points[points.len() - 1][1]
            }
            Signal::PiecewiseConstant { points } => {
                let i = points.partition_point(|p| p[0] <= t);
                points[i.saturating_sub(1)][1]
            }
            Signal::Sum { terms } => terms.iter().map(|s| s.value(t)).sum(),
        }
    }
}
