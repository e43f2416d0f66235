//! Least-squares fit of a first- or second-order-plus-dead-time model to a recorded test.
//!
//! The model is y(t) = y₀ + K·e^{-θs}·lags·(u(t) − u₀), u held between samples, the plant
//! at rest at (u₀, y₀) before the record starts (u₀ is the first input sample; y₀ is fitted).
//! The fit minimises Σ (y_k − ŷ_k)² over every sample:
//!
//! 1. a coarse grid over θ and the time constants, where K and y₀ enter linearly and are
//!    solved exactly for each grid point (variable projection), gives the start;
//! 2. Levenberg-Marquardt (the `levenberg-marquardt` crate, MINPACK's algorithm) refines every
//!    parameter, the time constants through their logarithms so that they stay positive, the
//!    Jacobian by central differences of the exact response.
//!
//! Statistics: R² = 1 − SSR/SST; the covariance σ²(JᵀJ)⁻¹ with σ² = SSR/(N − p), J the
//! Jacobian in the reported parameters; 95 % half-widths 1.96·√cov (normal approximation:
//! N ≫ p, independent residuals; the residuals of real data are correlated, which makes these
//! intervals optimistic).

use super::response::{unit_response, Lags};
use super::IdentifyError;
use crate::tf::TransferFunction;
use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use lm_nalgebra::{storage::Owned, DMatrix as LmMatrix, DVector as LmVector, Dyn};
use std::cell::Cell;

/// Which model is fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Structure {
    /// K e^{-θs}/(T s + 1).
    Fopdt,
    /// K e^{-θs}/((T1 s + 1)(T2 s + 1)), T1 ≥ T2.
    Sopdt,
}

impl Structure {
    /// Number of time constants.
    fn lags(self) -> usize {
        match self {
            Structure::Fopdt => 1,
            Structure::Sopdt => 2,
        }
    }

    /// Number of fitted parameters (K, the time constants, θ, y₀).
    pub fn parameters(self) -> usize {
        self.lags() + 3
    }

    /// The parameters' names, in the order of [`Fit::parameters`].
    pub fn names(self) -> &'static [&'static str] {
        match self {
            Structure::Fopdt => &["K", "T", "theta", "y0"],
            Structure::Sopdt => &["K", "T1", "T2", "theta", "y0"],
        }
    }

    /// "FOPDT" or "SOPDT".
    pub fn label(self) -> &'static str {
        match self {
            Structure::Fopdt => "FOPDT",
            Structure::Sopdt => "SOPDT",
        }
    }
}

/// What to fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// The model structure.
    pub structure: Structure,
}

/// One fitted parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Parameter {
    /// Its name (K, T, T1, T2, theta, y0).
    pub name: &'static str,
    /// The estimate.
    pub value: f64,
    /// Standard error.
    pub standard_error: f64,
    /// Half-width of the 95 % confidence interval.
    pub half_width: f64,
}

/// A fitted model and the statistics of the fit.
#[derive(Debug, Clone, PartialEq)]
pub struct Fit {
    /// The structure fitted.
    pub structure: Structure,
    /// The parameters (K, T or T1 ≥ T2, θ, y₀) with their confidence.
    pub parameters: Vec<Parameter>,
    /// The operating-point input u₀ (the first sample).
    pub u0: f64,
    /// R² of the fit.
    pub r_squared: f64,
    /// Root-mean-square residual.
    pub rms_residual: f64,
    /// The model's response at every sample.
    pub fitted: Vec<f64>,
    /// Measured minus fitted, at every sample.
    pub residuals: Vec<f64>,
    /// Residual evaluations the fit took.
    pub evaluations: usize,
    /// Why the optimizer stopped.
    pub termination: String,
}

impl Fit {
    fn value(&self, name: &str) -> f64 {
        self.parameters
            .iter()
            .find(|p| p.name == name)
            .map_or(f64::NAN, |p| p.value)
    }

    /// Steady-state gain K.
    pub fn gain(&self) -> f64 {
        self.value("K")
    }

    /// Dead time θ.
    pub fn delay(&self) -> f64 {
        self.value("theta")
    }

    /// Output at the operating point y₀.
    pub fn y0(&self) -> f64 {
        self.value("y0")
    }

    /// The time constants, largest first.
    pub fn time_constants(&self) -> Vec<f64> {
        match self.structure {
            Structure::Fopdt => vec![self.value("T")],
            Structure::Sopdt => vec![self.value("T1"), self.value("T2")],
        }
    }

    /// The fitted model as a transfer function (deviation variables).
    pub fn transfer_function(&self) -> TransferFunction {
        model(self.gain(), &self.time_constants(), self.delay())
    }

    /// The models at the corners of the 95 % box of K, the time constants and θ (time
    /// constants kept above 0 and θ at or above 0): the model errors the fit cannot rule out.
    pub fn corners(&self) -> Vec<TransferFunction> {
        let dynamic: Vec<Parameter> = self
            .parameters
            .iter()
            .filter(|p| p.name != "y0")
            .copied()
            .collect();
        let mut out = Vec::with_capacity(1 << dynamic.len());
        for mask in 0..(1usize << dynamic.len()) {
            let at = |i: usize| {
                let p = dynamic[i];
                let sign = if mask >> i & 1 == 1 { 1.0 } else { -1.0 };
                p.value + sign * p.half_width
            };
            let n = self.structure.lags();
            let taus: Vec<f64> = (1..=n)
                .map(|i| at(i).max(1e-12 * at(1).abs().max(1e-300)))
                .collect();
            out.push(model(at(0), &taus, at(n + 1).max(0.0)));
        }
        out
    }
}

fn model(gain: f64, taus: &[f64], delay: f64) -> TransferFunction {
    let den = taus
        .iter()
        .fold(vec![1.0], |d, t| crate::tf::poly_mul(&d, &[*t, 1.0]));
    TransferFunction {
        num: vec![gain],
        den,
        delay,
    }
}

/// The record, in fit form: time from 0, input as deviation from u₀.
struct Data {
    t: Vec<f64>,
    v: Vec<f64>,
    y: Vec<f64>,
    structure: Structure,
}

impl Data {
    /// The lags for x, time constants kept within 40 e-folds of the record's length so that
    /// an optimizer's trial step never produces 0 or ∞.
    fn lags(&self, x: &[f64]) -> Lags {
        let span = self.t.last().copied().unwrap_or(1.0).max(1e-300).ln();
        let tau = |l: f64| l.clamp(span - 40.0, span + 40.0).exp();
        match self.structure {
            Structure::Fopdt => Lags::First(tau(x[1])),
            Structure::Sopdt => Lags::Second(tau(x[1]), tau(x[2])),
        }
    }

    /// ŷ for the optimizer's vector x = [K, ln T…, θ, y₀].
    fn simulate(&self, x: &[f64], out: &mut [f64]) {
        let n = self.structure.lags();
        unit_response(self.lags(x), x[n + 1], &self.t, &self.v, out);
        for o in out.iter_mut() {
            *o = x[n + 2] + x[0] * *o;
        }
    }

    fn sse(&self, x: &[f64], scratch: &mut [f64]) -> f64 {
        self.simulate(x, scratch);
        scratch
            .iter()
            .zip(&self.y)
            .map(|(f, y)| (y - f) * (y - f))
            .sum()
    }
}

struct Problem<'a> {
    data: &'a Data,
    x: LmVector<f64>,
    evaluations: &'a Cell<usize>,
}

impl Problem<'_> {
    fn residuals_at(&self, x: &[f64]) -> Vec<f64> {
        self.evaluations.set(self.evaluations.get() + 1);
        let mut out = vec![0.0; self.data.y.len()];
        self.data.simulate(x, &mut out);
        for (o, y) in out.iter_mut().zip(&self.data.y) {
            *o = y - *o;
        }
        out
    }
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &LmVector<f64>) {
        self.x.copy_from(x);
    }

    fn params(&self) -> LmVector<f64> {
        self.x.clone()
    }

    fn residuals(&self) -> Option<LmVector<f64>> {
        let r = self.residuals_at(self.x.as_slice());
        r.iter()
            .all(|v| v.is_finite())
            .then(|| LmVector::from_vec(r))
    }

    fn jacobian(&self) -> Option<LmMatrix<f64>> {
        let x: Vec<f64> = self.x.iter().copied().collect();
        let span = self.data.t.last().copied().unwrap_or(1.0).max(1e-300);
        let mut jac = LmMatrix::zeros(self.data.y.len(), x.len());
        for i in 0..x.len() {
            let step = 1e-6
                * x[i]
                    .abs()
                    .max(if i == x.len() - 2 { 1e-3 * span } else { 1e-3 });
            let (mut up, mut down) = (x.clone(), x.clone());
            up[i] += step;
            down[i] -= step;
            let (ru, rd) = (self.residuals_at(&up), self.residuals_at(&down));
            for k in 0..ru.len() {
                jac[(k, i)] = (ru[k] - rd[k]) / (2.0 * step);
            }
        }
        jac.iter().all(|v| v.is_finite()).then_some(jac)
    }
}

fn check(t: &[f64], u: &[f64], y: &[f64], structure: Structure) -> Result<(), IdentifyError> {
    if t.len() != u.len() || t.len() != y.len() {
        return Err(IdentifyError::Lengths {
            time: t.len(),
            input: u.len(),
            output: y.len(),
        });
    }
    let needed = structure.parameters() + 5;
    if t.len() < needed {
        return Err(IdentifyError::TooFewSamples {
            samples: t.len(),
            parameters: structure.parameters(),
            needed,
        });
    }
    for (column, values) in [("time", t), ("input", u), ("output", y)] {
        if let Some(index) = values.iter().position(|v| !v.is_finite()) {
            return Err(IdentifyError::NonFinite {
                column,
                index,
                time: t[index],
                value: values[index],
            });
        }
    }
    if let Some(index) = (1..t.len()).find(|&k| t[k] <= t[k - 1]) {
        return Err(IdentifyError::TimeNotIncreasing {
            index,
            previous: t[index - 1],
            time: t[index],
        });
    }
    if u.iter().all(|v| *v == u[0]) {
        return Err(IdentifyError::NoExcitation(
            "the input never changes: the test needs a step (or any change) of the input",
        ));
    }
    if y.iter().all(|v| *v == y[0]) {
        return Err(IdentifyError::NoExcitation(
            "the output never changes: it does not respond to the input in this record",
        ));
    }
    Ok(())
}

/// The best grid point for each ratio of the time constants (one for FOPDT), best first:
/// for each (θ, time constants), K and y₀ by linear least squares. The SOPDT ratios stop
/// short of 1: from equal time constants the gradient keeps them equal.
fn grid_starts(data: &Data) -> Vec<(f64, Vec<f64>)> {
    let span = *data.t.last().unwrap_or(&1.0);
    let min_spacing = data
        .t
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(f64::INFINITY, f64::min);
    let stride = (data.t.len() / 2000).max(1);
    let sub = Data {
        t: data.t.iter().step_by(stride).copied().collect(),
        v: data.v.iter().step_by(stride).copied().collect(),
        y: data.y.iter().step_by(stride).copied().collect(),
        structure: data.structure,
    };
    let (lo, hi) = ((0.5 * min_spacing).max(1e-4 * span).ln(), span.ln());
    let taus: Vec<f64> = (0..30)
        .map(|k| (lo + (hi - lo) * k as f64 / 29.0).exp())
        .collect();
    let delays: Vec<f64> = (0..40).map(|k| 0.6 * span * k as f64 / 39.0).collect();
    let ratios: &[f64] = match data.structure {
        Structure::Fopdt => &[0.0],
        Structure::Sopdt => &[0.03, 0.1, 0.25, 0.5, 0.8],
    };
    let n = sub.y.len() as f64;
    let y_mean = sub.y.iter().sum::<f64>() / n;
    let mut s = vec![0.0; sub.y.len()];
    let mut best = vec![(f64::INFINITY, Vec::new()); ratios.len()];
    for &tau in &taus {
        for (r, &ratio) in ratios.iter().enumerate() {
            let best = &mut best[r];
            let lags = match data.structure {
                Structure::Fopdt => Lags::First(tau),
                Structure::Sopdt => Lags::Second(tau, tau * ratio),
            };
            for &theta in &delays {
                unit_response(lags, theta, &sub.t, &sub.v, &mut s);
                let s_mean = s.iter().sum::<f64>() / n;
                let (mut sy, mut ss) = (0.0, 0.0);
                for (a, b) in s.iter().zip(&sub.y) {
                    sy += (a - s_mean) * (b - y_mean);
                    ss += (a - s_mean) * (a - s_mean);
                }
                if ss <= 0.0 {
                    continue;
                }
                let k = sy / ss;
                let y0 = y_mean - k * s_mean;
                let sse: f64 = s
                    .iter()
                    .zip(&sub.y)
                    .map(|(a, b)| (b - y0 - k * a).powi(2))
                    .sum();
                if sse < best.0 {
                    let mut x = vec![k, tau.ln()];
                    if data.structure == Structure::Sopdt {
                        x.push((tau * ratio).ln());
                    }
                    x.extend([theta, y0]);
                    *best = (sse, x);
                }
            }
        }
    }
    best.retain(|b| !b.1.is_empty());
    best.sort_by(|a, b| a.0.total_cmp(&b.0));
    best
}

/// Fits `options.structure` to the record (`t`, `u`, `y`): see the module documentation.
pub fn fit(t: &[f64], u: &[f64], y: &[f64], options: FitOptions) -> Result<Fit, IdentifyError> {
    let structure = options.structure;
    check(t, u, y, structure)?;
    let data = Data {
        t: t.iter().map(|v| v - t[0]).collect(),
        v: u.iter().map(|v| v - u[0]).collect(),
        y: y.to_vec(),
        structure,
    };
    let starts = grid_starts(&data);
    if starts.is_empty() {
        return Err(IdentifyError::Failed(
            "no model on the start grid responds to the input".into(),
        ));
    }
    let evaluations = Cell::new(0);
    let mut scratch = vec![0.0; data.y.len()];
    let mut best: Option<(f64, Vec<f64>, String)> = None;
    for (sse, start) in starts.into_iter().take(3) {
        let problem = Problem {
            data: &data,
            x: LmVector::from_vec(start.clone()),
            evaluations: &evaluations,
        };
        let (solved, report) = LevenbergMarquardt::new()
            .with_patience(400)
            .minimize(problem);
        let x: Vec<f64> = solved.x.iter().copied().collect();
        let fitted = data.sse(&x, &mut scratch);
        let (sse, x) = if fitted.is_finite() && fitted <= sse {
            (fitted, x)
        } else {
            (sse, start)
        };
        if best.as_ref().is_none_or(|b| sse < b.0) {
            best = Some((sse, x, format!("{:?}", report.termination)));
        }
    }
    let (_, x, termination) = best.expect("at least one start");
    finish(&data, x, u[0], evaluations.get(), termination)
}

/// The reported parameters [K, T…, θ, y₀] (time constants largest first) for x.
fn natural(structure: Structure, x: &[f64]) -> Vec<f64> {
    let mut p = vec![x[0]];
    let mut taus: Vec<f64> = (1..=structure.lags()).map(|i| x[i].exp()).collect();
    taus.sort_by(|a, b| b.total_cmp(a));
    p.extend(taus);
    p.extend(&x[structure.lags() + 1..]);
    p
}

fn optimizer(structure: Structure, p: &[f64]) -> Vec<f64> {
    let mut x = vec![p[0]];
    x.extend((1..=structure.lags()).map(|i| p[i].ln()));
    x.extend(&p[structure.lags() + 1..]);
    x
}

fn finish(
    data: &Data,
    x: Vec<f64>,
    u0: f64,
    evaluations: usize,
    termination: String,
) -> Result<Fit, IdentifyError> {
    let structure = data.structure;
    let p = natural(structure, &x);
    if !p.iter().all(|v| v.is_finite()) {
        return Err(IdentifyError::Failed(format!(
            "non-finite parameters {p:?}"
        )));
    }
    let x = optimizer(structure, &p);
    let mut fitted = vec![0.0; data.y.len()];
    data.simulate(&x, &mut fitted);
    let residuals: Vec<f64> = data.y.iter().zip(&fitted).map(|(y, f)| y - f).collect();
    let n = data.y.len();
    let ssr: f64 = residuals.iter().map(|r| r * r).sum();
    let mean = data.y.iter().sum::<f64>() / n as f64;
    let sst: f64 = data.y.iter().map(|y| (y - mean) * (y - mean)).sum();
    // Jacobian of the fitted response in the reported parameters.
    let count = p.len();
    let span = *data.t.last().unwrap_or(&1.0);
    let mut jac = nalgebra::DMatrix::zeros(n, count);
    let (mut up, mut down) = (vec![0.0; n], vec![0.0; n]);
    for i in 0..count {
        let step = 1e-6
            * p[i]
                .abs()
                .max(if i == count - 2 { 1e-3 * span } else { 1e-9 });
        let (mut pu, mut pd) = (p.clone(), p.clone());
        pu[i] += step;
        pd[i] -= step;
        if i >= 1 && i <= structure.lags() {
            pd[i] = pd[i].max(0.5 * p[i]);
        }
        let width = pu[i] - pd[i];
        data.simulate(&optimizer(structure, &pu), &mut up);
        data.simulate(&optimizer(structure, &pd), &mut down);
        for k in 0..n {
            jac[(k, i)] = (up[k] - down[k]) / width;
        }
    }
    let sigma2 = ssr / (n - count) as f64;
    let covariance = (jac.transpose() * &jac).try_inverse();
    let names = structure.names();
    let parameters = (0..count)
        .map(|i| {
            let variance = covariance
                .as_ref()
                .map_or(f64::INFINITY, |c| sigma2 * c[(i, i)].max(0.0));
            let standard_error = variance.sqrt();
            Parameter {
                name: names[i],
                value: p[i],
                standard_error,
                half_width: 1.96 * standard_error,
            }
        })
        .collect();
    Ok(Fit {
        structure,
        parameters,
        u0,
        r_squared: 1.0 - ssr / sst,
        rms_residual: (ssr / n as f64).sqrt(),
        fitted,
        residuals,
        evaluations,
        termination,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(lags: Lags, k: f64, theta: f64, h: f64, n: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let t: Vec<f64> = (0..n).map(|i| 5.0 + h * i as f64).collect();
        let u: Vec<f64> = t
            .iter()
            .map(|&t| if t >= 8.0 - 1e-9 { 1.7 } else { 0.2 })
            .collect();
        let v: Vec<f64> = u.iter().map(|x| x - 0.2).collect();
        let mut y = vec![0.0; n];
        unit_response(lags, theta, &t, &v, &mut y);
        let y = y.iter().map(|s| 3.0 + k * s).collect();
        (t, u, y)
    }

    fn fit_as(structure: Structure, t: &[f64], u: &[f64], y: &[f64]) -> Fit {
        fit(t, u, y, FitOptions { structure }).unwrap()
    }

    #[test]
    fn clean_fopdt_data_gives_back_its_parameters() {
        let (t, u, y) = record(Lags::First(7.3), -2.5, 1.37, 0.1, 600);
        let fit = fit_as(Structure::Fopdt, &t, &u, &y);
        for (got, want) in [
            (fit.gain(), -2.5),
            (fit.time_constants()[0], 7.3),
            (fit.delay(), 1.37),
            (fit.y0(), 3.0),
        ] {
            assert!((got - want).abs() < 1e-6 * want.abs(), "{got} vs {want}");
        }
        assert!(fit.r_squared > 1.0 - 1e-12);
    }

    #[test]
    fn clean_sopdt_data_gives_back_its_parameters() {
        let (t, u, y) = record(Lags::Second(1.2, 6.0), 0.8, 2.2, 0.05, 1200);
        let fit = fit_as(Structure::Sopdt, &t, &u, &y);
        let taus = fit.time_constants();
        for (got, want) in [
            (fit.gain(), 0.8),
            (taus[0], 6.0),
            (taus[1], 1.2),
            (fit.delay(), 2.2),
        ] {
            assert!((got - want).abs() < 1e-5 * want.abs(), "{got} vs {want}");
        }
    }

    #[test]
    fn noisy_data_gives_intervals_that_cover_the_truth() {
        let (t, u, mut y) = record(Lags::First(4.0), 1.5, 0.8, 0.05, 1500);
        // A deterministic pseudo-random sequence (uniform, σ = 0.02).
        let mut state = 12345u64;
        for v in y.iter_mut() {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            *v += 0.02 * 3f64.sqrt() * (2.0 * ((state >> 11) as f64 / (1u64 << 53) as f64) - 1.0);
        }
        let fit = fit_as(Structure::Fopdt, &t, &u, &y);
        for (p, want) in fit.parameters.iter().zip([1.5, 4.0, 0.8, 3.0]) {
            assert!(p.half_width > 0.0 && p.half_width < 0.1 * want);
            assert!(
                (p.value - want).abs() < 3.0 * p.half_width,
                "{} = {} ± {} vs {want}",
                p.name,
                p.value,
                p.half_width
            );
        }
        assert!((fit.rms_residual - 0.02).abs() < 0.002);
    }

    #[test]
    fn a_record_without_a_step_is_refused() {
        let t: Vec<f64> = (0..50).map(|k| k as f64).collect();
        let err = fit(
            &t,
            &vec![1.0; 50],
            &t,
            FitOptions {
                structure: Structure::Fopdt,
            },
        )
        .unwrap_err();
        assert!(err.to_string().contains("input never changes"));
        let mut y = t.clone();
        y[7] = f64::NAN;
        let u: Vec<f64> = t.iter().map(|t| if *t > 3.0 { 1.0 } else { 0.0 }).collect();
        let err = fit(
            &t,
            &u,
            &y,
            FitOptions {
                structure: Structure::Fopdt,
            },
        )
        .unwrap_err();
        assert!(err.to_string().contains("output at sample 7"), "{err}");
    }
}
