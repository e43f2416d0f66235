//! The thesis's nonlinear models behind one type, with their parameters by name, so that a
//! spec can pick a model and an FMU can expose its parameters (§9.4's off-nominal runs set
//! them).

use super::expression::{ExpressionModel, ExpressionSpec};
use super::models::{Cstr, Fermenter, QuadrupleTank, TestProblemC};
use super::Values;
use super::{ControlAffine, Scalar};
use serde::{Deserialize, Serialize};

/// One of the built-in models.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Builtin {
    /// Test Problem C (§7.4.1).
    TestProblemC,
    /// The dimensionless CSTR (§7.4.2, §9.4).
    Cstr(Cstr),
    /// The continuous fermenter (§8.3.2).
    Fermenter(Fermenter),
    /// The quadruple tank (§10.3).
    QuadrupleTank(QuadrupleTank),
    /// A model written as expressions in a spec.
    Expression(Box<ExpressionModel>),
}

/// A named model parameter: name, nominal value, description.
pub type Parameter = (String, f64, String);

macro_rules! dispatch {
    ($self:ident, $m:ident => $e:expr) => {
        match $self {
            Builtin::TestProblemC => {
                let $m = &TestProblemC;
                $e
            }
            Builtin::Cstr($m) => $e,
            Builtin::Fermenter($m) => $e,
            Builtin::QuadrupleTank($m) => $e,
            Builtin::Expression($m) => $e,
        }
    };
}

impl Builtin {
    /// The model called `name` (`test-problem-c`, `cstr`, `fermenter`, `quadruple-tank`) with
    /// the thesis's nominal parameters.
    pub fn named(name: &str) -> Result<Self, String> {
        Ok(match name {
            "test-problem-c" => Self::TestProblemC,
            "cstr" => Self::Cstr(Cstr::default()),
            "fermenter" => Self::Fermenter(Fermenter::default()),
            "quadruple-tank" => Self::QuadrupleTank(QuadrupleTank::default()),
            other => {
                return Err(format!(
                    "unknown model \"{other}\"; built-in models are test-problem-c, cstr, fermenter, quadruple-tank"
                ))
            }
        })
    }

    /// The model a spec names: a built-in one, or `expression` with the spec's expressions.
    pub fn from_spec(name: &str, expression: Option<&ExpressionSpec>) -> Result<Self, String> {
        match (name, expression) {
            ("expression", Some(spec)) => Ok(Self::Expression(Box::new(ExpressionModel::new(spec)?))),
            ("expression", None) => Err("model = \"expression\" needs an [expression] table with states, inputs, outputs, f, g, h and initial".into()),
            (other, None) => Self::named(other),
            (other, Some(_)) => Err(format!("an [expression] table needs model = \"expression\", not \"{other}\"")),
        }
    }

    /// As [`Builtin::from_spec`], with nominal parameter values `overrides` by name (a spec's
    /// `[parameters]` table); an unknown name is an error listing the model's parameters.
    pub fn from_spec_with(
        name: &str,
        expression: Option<&ExpressionSpec>,
        overrides: &std::collections::BTreeMap<String, f64>,
    ) -> Result<Self, String> {
        let model = Self::from_spec(name, expression)?;
        let known = model.parameters();
        for key in overrides.keys() {
            if !known.iter().any(|(n, _, _)| n == key) {
                return Err(format!(
                    "model {name} has no parameter \"{key}\" (it has {:?})",
                    known.iter().map(|p| p.0.as_str()).collect::<Vec<_>>()
                ));
            }
        }
        let values: Vec<f64> = known
            .iter()
            .map(|(n, v, _)| overrides.get(n).copied().unwrap_or(*v))
            .collect();
        model.with_parameters(&values)
    }

    /// The thesis's initial state: the equilibrium at zero input where the thesis starts from
    /// one. For the CSTR the thesis prints (0.625, 0.48), which is not an equilibrium (there
    /// ẋ1 = −0.026); the equilibrium at u = 0 near it, (0.61321, 0.47170), is used.
    pub fn initial_state(&self) -> Vec<f64> {
        match self {
            Self::TestProblemC => vec![0.0, 0.0],
            Self::Cstr(_) => vec![0.613_211_651_158_976_8, 0.471_701_270_122_289_85],
            Self::Fermenter(_) => vec![0.0, 0.0],
            Self::QuadrupleTank(_) => QuadrupleTank::OPERATING_POINT.to_vec(),
            Self::Expression(m) => m.initial_state(),
        }
    }

    /// The parameters an FMU exposes, with their current values.
    pub fn parameters(&self) -> Vec<Parameter> {
        match self {
            Self::TestProblemC => Vec::new(),
            Self::Expression(m) => m
                .parameters()
                .into_iter()
                .map(|(n, v)| {
                    let d = format!("Model parameter {n}");
                    (n, v, d)
                })
                .collect(),
            Self::Cstr(m) => vec![
                (
                    "damkohler".into(),
                    m.damkohler,
                    "Damkoehler number D_a".into(),
                ),
                (
                    "alpha".into(),
                    m.alpha,
                    "Dimensionless coefficient alpha".into(),
                ),
                (
                    "beta".into(),
                    m.beta,
                    "Dimensionless heat-transfer coefficient beta".into(),
                ),
                (
                    "gamma".into(),
                    m.gamma,
                    "Dimensionless activation energy gamma".into(),
                ),
                ("B".into(), m.b, "Dimensionless heat of reaction B".into()),
            ],
            Self::Fermenter(m) => vec![
                ("V".into(), m.volume, "Volume V".into()),
                (
                    "S_F".into(),
                    m.feed,
                    "Substrate feed concentration S_F".into(),
                ),
                (
                    "Y".into(),
                    m.yield_coefficient,
                    "Yield coefficient Y".into(),
                ),
                (
                    "mu_max".into(),
                    m.mu_max,
                    "Maximal growth rate mu_max".into(),
                ),
                ("K1".into(), m.k1, "Saturation parameter K1".into()),
                ("K2".into(), m.k2, "Inhibition parameter K2".into()),
                ("X0".into(), m.x0, "Operating-point biomass X0".into()),
                ("S0".into(), m.s0, "Operating-point substrate S0".into()),
                ("F0".into(), m.f0, "Operating-point feed rate F0".into()),
            ],
            Self::QuadrupleTank(m) => vec![
                (
                    "A1".into(),
                    m.area[0],
                    "Cross-section of tank 1 (cm2)".into(),
                ),
                (
                    "A2".into(),
                    m.area[1],
                    "Cross-section of tank 2 (cm2)".into(),
                ),
                (
                    "A3".into(),
                    m.area[2],
                    "Cross-section of tank 3 (cm2)".into(),
                ),
                (
                    "A4".into(),
                    m.area[3],
                    "Cross-section of tank 4 (cm2)".into(),
                ),
                ("a1".into(), m.outlet[0], "Outlet of tank 1 (cm2)".into()),
                ("a2".into(), m.outlet[1], "Outlet of tank 2 (cm2)".into()),
                ("a3".into(), m.outlet[2], "Outlet of tank 3 (cm2)".into()),
                ("a4".into(), m.outlet[3], "Outlet of tank 4 (cm2)".into()),
                ("k1".into(), m.pump[0], "Pump 1 gain (cm3/(V s))".into()),
                ("k2".into(), m.pump[1], "Pump 2 gain (cm3/(V s))".into()),
                ("gamma1".into(), m.valve[0], "Valve setting gamma1".into()),
                ("gamma2".into(), m.valve[1], "Valve setting gamma2".into()),
                ("k_c".into(), m.sensor, "Level sensor gain (V/cm)".into()),
                ("g".into(), m.gravity, "Gravity (cm/s2)".into()),
            ],
        }
    }

    /// The model with its parameters set to `values` (in the order of [`Builtin::parameters`]).
    pub fn with_parameters(&self, values: &[f64]) -> Result<Self, String> {
        let expected = self.parameters().len();
        if values.len() != expected {
            return Err(format!(
                "{expected} parameters expected, {} given",
                values.len()
            ));
        }
        if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(format!(
                "parameter {} = {v} is not finite",
                self.parameters()[i].0
            ));
        }
        let v = values;
        Ok(match self {
            Self::TestProblemC => Self::TestProblemC,
            Self::Expression(m) => Self::Expression(Box::new(m.with_parameters(v))),
            Self::Cstr(_) => Self::Cstr(Cstr {
                damkohler: v[0],
                alpha: v[1],
                beta: v[2],
                gamma: v[3],
                b: v[4],
            }),
            Self::Fermenter(_) => Self::Fermenter(Fermenter {
                volume: v[0],
                feed: v[1],
                yield_coefficient: v[2],
                mu_max: v[3],
                k1: v[4],
                k2: v[5],
                x0: v[6],
                s0: v[7],
                f0: v[8],
            }),
            Self::QuadrupleTank(_) => Self::QuadrupleTank(QuadrupleTank {
                area: [v[0], v[1], v[2], v[3]],
                outlet: [v[4], v[5], v[6], v[7]],
                pump: [v[8], v[9]],
                valve: [v[10], v[11]],
                sensor: v[12],
                gravity: v[13],
            }),
        })
    }
}

impl ControlAffine for Builtin {
    fn states(&self) -> Vec<String> {
        dispatch!(self, m => m.states())
    }
    fn inputs(&self) -> Vec<String> {
        dispatch!(self, m => m.inputs())
    }
    fn outputs(&self) -> Vec<String> {
        dispatch!(self, m => m.outputs())
    }
    fn f<T: Scalar>(&self, x: &[T]) -> Values<T> {
        dispatch!(self, m => m.f(x))
    }
    fn g<T: Scalar>(&self, x: &[T], j: usize) -> Values<T> {
        dispatch!(self, m => m.g(x, j))
    }
    fn h<T: Scalar>(&self, x: &[T]) -> Values<T> {
        dispatch!(self, m => m.h(x))
    }
    fn output<T: Scalar>(&self, x: &[T], i: usize) -> T {
        dispatch!(self, m => m.output(x, i))
    }
    fn output_state(&self, i: usize) -> Option<(usize, f64)> {
        dispatch!(self, m => m.output_state(i))
    }
    fn fields_into(&self, x: &[f64], j: usize, f: &mut [f64], g: &mut [f64]) {
        dispatch!(self, m => m.fields_into(x, j, f, g))
    }
    fn derivative_into(&self, x: &[f64], v: &[f64], dx: &mut [f64]) {
        dispatch!(self, m => m.derivative_into(x, v, dx))
    }
    fn derivative(&self, x: &[f64], v: &[f64]) -> Values<f64> {
        // One dispatch, and f and g of the model compiled together.
        dispatch!(self, m => m.derivative(x, v))
    }
}

#[cfg(test)]
mod tests {
    use super::Builtin;
    use crate::nonlinear::ControlAffine;

    #[test]
    fn every_named_model_writes_the_fields_and_derivative_it_returns_bit_for_bit() {
        for name in ["test-problem-c", "cstr", "fermenter", "quadruple-tank"] {
            let m = Builtin::named(name).unwrap();
            let n = m.states().len();
            for shift in [-0.3, 0.0, 0.7] {
                let x: Vec<f64> = (0..n).map(|k| 0.4 + shift + 0.1 * k as f64).collect();
                for j in 0..m.inputs().len() {
                    let (mut f, mut g) = (vec![f64::NAN; n], vec![f64::NAN; n]);
                    m.fields_into(&x, j, &mut f, &mut g);
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&f), bits(&m.f(&x)), "{name}: f at {x:?}");
                    assert_eq!(bits(&g), bits(&m.g(&x, j)), "{name}: g_{j} at {x:?}");
                }
                let v: Vec<f64> = (0..m.inputs().len())
                    .map(|j| shift - 0.2 * j as f64)
                    .collect();
                let mut dx = vec![f64::NAN; n];
                m.derivative_into(&x, &v, &mut dx);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&dx), bits(&m.derivative(&x, &v)), "{name}: ẋ at {x:?}");
            }
        }
    }
}
