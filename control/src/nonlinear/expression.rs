//! Control-affine models written as expressions in a spec (f, g, h over named states and
//! parameters), so a user gets the same observers and controllers as for a built-in model
//! without writing Rust.
//!
//! The text is parsed by `evalexpr` into its operator tree, which Quell compiles into a small
//! expression tree of its own that evaluates in any [`Scalar`] type, dual numbers included, so
//! the Lie derivatives are exact. Supported: numbers, names, + − * / ^, unary minus, and the
//! smooth functions exp, ln, sqrt, sin, cos, tan, tanh, sinh, cosh, atan. Everything else
//! (comparisons, assignments, strings, unknown names or functions, non-smooth functions) is
//! refused at export with the offending text named.

use super::{ControlAffine, Scalar};
use evalexpr::{build_operator_tree, DefaultNumericTypes, Node, Operator, Value};
use serde::{Deserialize, Serialize};

/// A smooth function of one argument.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Function {
    /// e^x.
    Exp,
    /// Natural logarithm.
    Ln,
    /// Square root.
    Sqrt,
    /// Sine.
    Sin,
    /// Cosine.
    Cos,
    /// Tangent.
    Tan,
    /// Hyperbolic tangent.
    Tanh,
    /// Hyperbolic sine.
    Sinh,
    /// Hyperbolic cosine.
    Cosh,
    /// Arc tangent.
    Atan,
}

impl Function {
    fn named(name: &str) -> Option<Self> {
        Some(match name {
            "exp" => Self::Exp,
            "ln" => Self::Ln,
            "sqrt" => Self::Sqrt,
            "sin" => Self::Sin,
            "cos" => Self::Cos,
            "tan" => Self::Tan,
            "tanh" => Self::Tanh,
            "sinh" => Self::Sinh,
            "cosh" => Self::Cosh,
            "atan" => Self::Atan,
            _ => return None,
        })
    }

    fn apply<T: Scalar>(self, x: T) -> T {
        match self {
            Self::Exp => x.exp(),
            Self::Ln => x.ln(),
            Self::Sqrt => x.sqrt(),
            Self::Sin => x.sin(),
            Self::Cos => x.cos(),
            Self::Tan => x.tan(),
            Self::Tanh => x.tanh(),
            Self::Sinh => x.sinh(),
            Self::Cosh => x.cosh(),
            Self::Atan => x.atan(),
        }
    }
}

/// A compiled expression over numbered variables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Expr {
    /// A number.
    Const(f64),
    /// Variable `i` of the table the expression was compiled against.
    Var(usize),
    /// a + b.
    Add(Box<Expr>, Box<Expr>),
    /// a − b.
    Sub(Box<Expr>, Box<Expr>),
    /// a · b.
    Mul(Box<Expr>, Box<Expr>),
    /// a / b.
    Div(Box<Expr>, Box<Expr>),
    /// a^n with an integer constant n.
    PowI(Box<Expr>, i32),
    /// a^b in general (exp(b ln a)).
    Pow(Box<Expr>, Box<Expr>),
    /// −a.
    Neg(Box<Expr>),
    /// f(a).
    Call(Function, Box<Expr>),
}

fn describe(node: &Node<DefaultNumericTypes>) -> String {
    format!("{node}")
}

fn compile_node(node: &Node<DefaultNumericTypes>, names: &[String]) -> Result<Expr, String> {
    let children = node.children();
    let two = |f: fn(Box<Expr>, Box<Expr>) -> Expr| -> Result<Expr, String> {
        if children.len() != 2 {
            return Err(format!(
                "\"{}\": an operator needs two operands",
                describe(node)
            ));
        }
        Ok(f(
            Box::new(compile_node(&children[0], names)?),
            Box::new(compile_node(&children[1], names)?),
        ))
    };
    match node.operator() {
        Operator::RootNode => match children {
            [single] => compile_node(single, names),
            [] => Err("an empty expression".into()),
            _ => Err(format!("\"{}\": more than one expression", describe(node))),
        },
        Operator::Add => two(Expr::Add),
        Operator::Sub => two(Expr::Sub),
        Operator::Mul => two(Expr::Mul),
        Operator::Div => two(Expr::Div),
        Operator::Exp => {
            if children.len() != 2 {
                return Err(format!("\"{}\": ^ needs two operands", describe(node)));
            }
            let base = Box::new(compile_node(&children[0], names)?);
            let exponent = compile_node(&children[1], names)?;
            Ok(match exponent {
                Expr::Const(n) if n.fract() == 0.0 && n.abs() <= 64.0 => Expr::PowI(base, n as i32),
                other => Expr::Pow(base, Box::new(other)),
            })
        }
        Operator::Neg => match children {
            [a] => Ok(Expr::Neg(Box::new(compile_node(a, names)?))),
            _ => Err(format!("\"{}\": unary minus needs one operand", describe(node))),
        },
        Operator::Const { value } => match value {
            Value::Float(v) => Ok(Expr::Const(*v)),
            Value::Int(v) => Ok(Expr::Const(*v as f64)),
            other => Err(format!("\"{other}\" is not a number")),
        },
        Operator::VariableIdentifierRead { identifier } => names
            .iter()
            .position(|n| n == identifier)
            .map(Expr::Var)
            .ok_or_else(|| format!("unknown name \"{identifier}\" (known: {names:?})")),
        Operator::FunctionIdentifier { identifier } => {
            let f = Function::named(identifier).ok_or_else(|| {
                format!(
                    "unknown or non-smooth function \"{identifier}\" (use exp, ln, sqrt, sin, cos, tan, tanh, sinh, cosh, atan)"
                )
            })?;
            match children {
                [argument] => Ok(Expr::Call(f, Box::new(compile_node(argument, names)?))),
                _ => Err(format!("{identifier} takes one argument")),
            }
        }
        other => Err(format!(
            "\"{}\": {other:?} is not allowed in a model expression (only + − * / ^, numbers, names and smooth functions)",
            describe(node)
        )),
    }
}

impl Expr {
    /// Compiles `text` against the variable names `names` (their order numbers the variables).
    pub fn compile(text: &str, names: &[String]) -> Result<Self, String> {
        let tree = build_operator_tree::<DefaultNumericTypes>(text)
            .map_err(|e| format!("\"{text}\": {e}"))?;
        compile_node(&tree, names).map_err(|e| format!("in \"{text}\": {e}"))
    }

    /// The value for variables `vars`.
    pub fn eval<T: Scalar>(&self, vars: &[T]) -> T {
        match self {
            Expr::Const(c) => T::from(*c),
            Expr::Var(i) => vars[*i],
            Expr::Add(a, b) => a.eval(vars) + b.eval(vars),
            Expr::Sub(a, b) => a.eval(vars) - b.eval(vars),
            Expr::Mul(a, b) => a.eval(vars) * b.eval(vars),
            Expr::Div(a, b) => a.eval(vars) / b.eval(vars),
            Expr::PowI(a, n) => a.eval(vars).powi(*n),
            Expr::Pow(a, b) => (b.eval(vars) * a.eval(vars).ln()).exp(),
            Expr::Neg(a) => -a.eval(vars),
            Expr::Call(f, a) => f.apply(a.eval(vars)),
        }
    }
}

/// A model as written in a spec.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpressionSpec {
    /// State names.
    pub states: Vec<String>,
    /// Input names.
    pub inputs: Vec<String>,
    /// Output names.
    pub outputs: Vec<String>,
    /// Parameter names and nominal values.
    #[serde(default)]
    pub parameters: Vec<(String, f64)>,
    /// f, one expression per state.
    pub f: Vec<String>,
    /// g_j, per input one expression per state.
    pub g: Vec<Vec<String>>,
    /// h, one expression per output.
    pub h: Vec<String>,
    /// The initial state (an operating point).
    pub initial: Vec<f64>,
}

/// A compiled expression model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExpressionModel {
    spec: ExpressionSpec,
    values: Vec<f64>,
    f: Vec<Expr>,
    g: Vec<Vec<Expr>>,
    h: Vec<Expr>,
}

impl ExpressionModel {
    /// Compiles `spec`; errors name the expression and what is wrong.
    pub fn new(spec: &ExpressionSpec) -> Result<Self, String> {
        let n = spec.states.len();
        let mut names: Vec<String> = spec.states.clone();
        names.extend(spec.parameters.iter().map(|(p, _)| p.clone()));
        for (i, a) in names.iter().enumerate() {
            if names[..i].contains(a) {
                return Err(format!(
                    "the name \"{a}\" is used twice among states and parameters"
                ));
            }
            if Function::named(a).is_some() {
                return Err(format!(
                    "\"{a}\" is a function name; rename the state or parameter"
                ));
            }
        }
        let shape = |what: &str, got: usize, want: usize| {
            if got == want {
                Ok(())
            } else {
                Err(format!("{what}: {got} expressions for {want}"))
            }
        };
        shape("f", spec.f.len(), n)?;
        shape("g (one list per input)", spec.g.len(), spec.inputs.len())?;
        for (j, gj) in spec.g.iter().enumerate() {
            shape(&format!("g[{j}] (input {})", spec.inputs[j]), gj.len(), n)?;
        }
        shape("h", spec.h.len(), spec.outputs.len())?;
        shape("initial", spec.initial.len(), n)?;
        if n == 0 || spec.inputs.is_empty() || spec.outputs.is_empty() {
            return Err("a model needs states, inputs and outputs".into());
        }
        let compile = |list: &[String]| -> Result<Vec<Expr>, String> {
            list.iter().map(|t| Expr::compile(t, &names)).collect()
        };
        Ok(Self {
            spec: spec.clone(),
            values: spec.parameters.iter().map(|(_, v)| *v).collect(),
            f: compile(&spec.f)?,
            g: spec
                .g
                .iter()
                .map(|gj| compile(gj))
                .collect::<Result<_, _>>()?,
            h: compile(&spec.h)?,
        })
    }

    /// The parameter names and current values.
    pub fn parameters(&self) -> Vec<(String, f64)> {
        self.spec
            .parameters
            .iter()
            .zip(&self.values)
            .map(|((n, _), v)| (n.clone(), *v))
            .collect()
    }

    /// The model with other parameter values.
    pub fn with_parameters(&self, values: &[f64]) -> Self {
        Self {
            values: values.to_vec(),
            ..self.clone()
        }
    }

    /// The spec's initial state.
    pub fn initial_state(&self) -> Vec<f64> {
        self.spec.initial.clone()
    }

    fn table<T: Scalar>(&self, x: &[T]) -> Vec<T> {
        x.iter()
            .copied()
            .chain(self.values.iter().map(|v| T::from(*v)))
            .collect()
    }
}

impl ControlAffine for ExpressionModel {
    fn states(&self) -> Vec<String> {
        self.spec.states.clone()
    }
    fn inputs(&self) -> Vec<String> {
        self.spec.inputs.clone()
    }
    fn outputs(&self) -> Vec<String> {
        self.spec.outputs.clone()
    }
    fn f<T: Scalar>(&self, x: &[T]) -> Vec<T> {
        let v = self.table(x);
        self.f.iter().map(|e| e.eval(&v)).collect()
    }
    fn g<T: Scalar>(&self, x: &[T], j: usize) -> Vec<T> {
        let v = self.table(x);
        self.g[j].iter().map(|e| e.eval(&v)).collect()
    }
    fn h<T: Scalar>(&self, x: &[T]) -> Vec<T> {
        let v = self.table(x);
        self.h.iter().map(|e| e.eval(&v)).collect()
    }
}
