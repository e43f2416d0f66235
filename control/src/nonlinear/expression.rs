//! Control-affine models written as expressions in a spec (f, g, h over named states and
//! parameters), so a user gets the same observers and controllers as for a built-in model
//! without writing Rust.
//!
//! The text is parsed by an operator-precedence (shunting-yard) parser, without recursion,
//! into a postfix program that evaluates with a fixed stack in any [`Scalar`] type, dual
//! numbers included, so the Lie derivatives are exact and an evaluation allocates nothing.
//! Supported: numbers, names, + − * / ^ (right-associative, above unary minus: −x^2 is
//! −(x^2)), unary minus and plus, parentheses, and the smooth functions exp, ln, sqrt, sin,
//! cos, tan, tanh, sinh, cosh, atan. Everything else (comparisons, assignments, strings,
//! unknown names or functions) is refused with the offending text named. Sizes are bounded:
//! at most [`MAX_LENGTH`] characters, [`MAX_DEPTH`] levels of nesting and a stack of
//! [`MAX_STACK`] values, so any text is parsed and evaluated in bounded time and memory.

use super::Values;
use super::{ControlAffine, Scalar};
use serde::{Deserialize, Serialize};

/// Longest expression, in characters.
pub const MAX_LENGTH: usize = 10_000;
/// Deepest nesting of parentheses, function calls and unary operators.
pub const MAX_DEPTH: usize = 64;
/// Largest evaluation stack.
pub const MAX_STACK: usize = 64;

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

/// One instruction of a compiled expression.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
enum Op {
    Const(f64),
    Var(usize),
    Add,
    Sub,
    Mul,
    Div,
    /// a^n with an integer constant n.
    PowI(i32),
    /// a^b in general (exp(b ln a)).
    Pow,
    Neg,
    Call(Function),
}

/// A compiled expression over numbered variables: a postfix program.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Expr {
    ops: Vec<Op>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Token<'a> {
    Number(f64),
    Name(&'a str),
    Op(char),
    Open,
    Close,
}

fn tokenize(text: &str) -> Result<Vec<Token<'_>>, String> {
    let bytes = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let c = bytes[i] as char;
        if c.is_ascii_whitespace() {
            i += 1;
        } else if c.is_ascii_digit()
            || (c == '.' && bytes.get(i + 1).is_some_and(|b| b.is_ascii_digit()))
        {
            let start = i;
            while i < bytes.len() && (bytes[i].is_ascii_digit() || bytes[i] == b'.') {
                i += 1;
            }
            if i < bytes.len() && (bytes[i] == b'e' || bytes[i] == b'E') {
                let mut j = i + 1;
                if j < bytes.len() && (bytes[j] == b'+' || bytes[j] == b'-') {
                    j += 1;
                }
                if j < bytes.len() && bytes[j].is_ascii_digit() {
                    i = j;
                    while i < bytes.len() && bytes[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let word = &text[start..i];
            let x: f64 = word
                .parse()
                .map_err(|_| format!("\"{word}\" is not a number"))?;
            out.push(Token::Number(x));
        } else if c.is_ascii_alphabetic() || c == '_' {
            let start = i;
            while i < bytes.len() && (bytes[i].is_ascii_alphanumeric() || bytes[i] == b'_') {
                i += 1;
            }
            out.push(Token::Name(&text[start..i]));
        } else if "+-*/^".contains(c) {
            out.push(Token::Op(c));
            i += 1;
        } else if c == '(' {
            out.push(Token::Open);
            i += 1;
        } else if c == ')' {
            out.push(Token::Close);
            i += 1;
        } else {
            let rest: String = text[i..].chars().take(12).collect();
            return Err(format!(
                "\"{rest}\": {:?} is not allowed in a model expression (only numbers, names, + − * / ^, parentheses and smooth functions)",
                text[i..].chars().next().unwrap_or(c)
            ));
        }
    }
    Ok(out)
}

/// An entry of the operator stack.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Pending {
    Binary(char),
    Neg,
    Plus,
    Open,
    Call(Function),
}

fn precedence(p: Pending) -> u8 {
    match p {
        Pending::Binary('+' | '-') => 1,
        Pending::Binary('*' | '/') => 2,
        Pending::Neg | Pending::Plus => 3,
        Pending::Binary(_) => 4,
        Pending::Open | Pending::Call(_) => 0,
    }
}

fn emit(ops: &mut Vec<Op>, p: Pending) {
    match p {
        Pending::Binary('+') => ops.push(Op::Add),
        Pending::Binary('-') => ops.push(Op::Sub),
        Pending::Binary('*') => ops.push(Op::Mul),
        Pending::Binary('/') => ops.push(Op::Div),
        Pending::Binary(_) => {
            // a^n with an integer constant exponent evaluates as powi.
            match ops.last() {
                Some(Op::Const(n)) if n.fract() == 0.0 && n.abs() <= 64.0 => {
                    let n = *n as i32;
                    ops.pop();
                    ops.push(Op::PowI(n));
                }
                _ => ops.push(Op::Pow),
            }
        }
        Pending::Neg => ops.push(Op::Neg),
        Pending::Plus => {}
        Pending::Call(f) => ops.push(Op::Call(f)),
        Pending::Open => {}
    }
}

impl Expr {
    /// Compiles `text` against the variable names `names` (their order numbers the variables).
    pub fn compile(text: &str, names: &[String]) -> Result<Self, String> {
        let context = |e: String| {
            let shown: String = text.chars().take(60).collect();
            let more = if text.chars().count() > 60 { "…" } else { "" };
            format!("in \"{shown}{more}\": {e}")
        };
        if text.chars().count() > MAX_LENGTH {
            return Err(context(format!(
                "{} characters; an expression is at most {MAX_LENGTH}",
                text.chars().count()
            )));
        }
        let tokens = tokenize(text).map_err(context)?;
        let mut ops: Vec<Op> = Vec::new();
        let mut stack: Vec<Pending> = Vec::new();
        // Whether the next token must start an operand (else it must be an operator or ')').
        let mut operand = true;
        let mut depth = 0usize;
        let deeper = |stack: &[Pending]| -> Result<(), String> {
            if stack.len() >= MAX_DEPTH {
                Err(format!("nested more than {MAX_DEPTH} levels deep"))
            } else {
                Ok(())
            }
        };
        let mut k = 0;
        while k < tokens.len() {
            let token = tokens[k];
            match (token, operand) {
                (Token::Number(x), true) => {
                    ops.push(Op::Const(x));
                    operand = false;
                }
                (Token::Name(name), true) => {
                    if tokens.get(k + 1) == Some(&Token::Open) {
                        let f = Function::named(name).ok_or_else(|| {
                            context(format!(
                                "unknown or non-smooth function \"{name}\" (use exp, ln, sqrt, sin, cos, tan, tanh, sinh, cosh, atan)"
                            ))
                        })?;
                        deeper(&stack).map_err(context)?;
                        stack.push(Pending::Call(f));
                        k += 2;
                        depth += 1;
                        continue;
                    }
                    let i = names.iter().position(|n| n == name).ok_or_else(|| {
                        context(format!(
                            "unknown name \"{name}\" (known: {})",
                            names.join(", ")
                        ))
                    })?;
                    ops.push(Op::Var(i));
                    operand = false;
                }
                (Token::Op('-'), true) => {
                    deeper(&stack).map_err(context)?;
                    stack.push(Pending::Neg);
                }
                (Token::Op('+'), true) => {
                    deeper(&stack).map_err(context)?;
                    stack.push(Pending::Plus);
                }
                (Token::Open, true) => {
                    deeper(&stack).map_err(context)?;
                    stack.push(Pending::Open);
                    depth += 1;
                }
                (Token::Op(c), false) => {
                    let incoming = Pending::Binary(c);
                    let right = c == '^';
                    while let Some(&top) = stack.last() {
                        let (pt, pi) = (precedence(top), precedence(incoming));
                        let pops = matches!(top, Pending::Binary(_) | Pending::Neg | Pending::Plus)
                            && (pt > pi || (pt == pi && !right));
                        if !pops {
                            break;
                        }
                        emit(&mut ops, top);
                        stack.pop();
                    }
                    deeper(&stack).map_err(context)?;
                    stack.push(incoming);
                    operand = true;
                }
                (Token::Close, false) => {
                    loop {
                        match stack.pop() {
                            Some(Pending::Open) => break,
                            Some(Pending::Call(f)) => {
                                emit(&mut ops, Pending::Call(f));
                                break;
                            }
                            Some(p) => emit(&mut ops, p),
                            None => return Err(context("a ')' without its '('".into())),
                        }
                    }
                    depth = depth.saturating_sub(1);
                }
                (Token::Close, true) => {
                    return Err(context("an operand is missing before ')'".into()))
                }
                (t, true) => return Err(context(format!("an operand is missing before {t:?}"))),
                (t, false) => {
                    return Err(context(format!(
                        "an operator is missing before {}",
                        match t {
                            Token::Number(x) => x.to_string(),
                            Token::Name(n) => format!("\"{n}\""),
                            Token::Open => "'('".into(),
                            _ => format!("{t:?}"),
                        }
                    )))
                }
            }
            k += 1;
        }
        let _ = depth;
        if operand {
            return Err(context(if tokens.is_empty() {
                "an empty expression".into()
            } else {
                "the expression ends with an operator".into()
            }));
        }
        while let Some(p) = stack.pop() {
            if matches!(p, Pending::Open | Pending::Call(_)) {
                return Err(context("a '(' without its ')'".into()));
            }
            emit(&mut ops, p);
        }
        let mut height = 0usize;
        let mut highest = 0usize;
        for op in &ops {
            match op {
                Op::Const(_) | Op::Var(_) => height += 1,
                Op::Add | Op::Sub | Op::Mul | Op::Div | Op::Pow => height -= 1,
                Op::PowI(_) | Op::Neg | Op::Call(_) => {}
            }
            highest = highest.max(height);
        }
        if highest > MAX_STACK {
            return Err(context(format!(
                "needs {highest} intermediate values; at most {MAX_STACK} (nest less deeply)"
            )));
        }
        debug_assert_eq!(height, 1);
        Ok(Self { ops })
    }

    /// The value for variables `vars`.
    pub fn eval<T: Scalar>(&self, vars: &[T]) -> T {
        let mut stack = [T::zero(); MAX_STACK];
        let mut top = 0;
        for op in &self.ops {
            match *op {
                Op::Const(c) => {
                    stack[top] = T::from(c);
                    top += 1;
                }
                Op::Var(i) => {
                    stack[top] = vars[i];
                    top += 1;
                }
                Op::Neg => stack[top - 1] = -stack[top - 1],
                Op::PowI(n) => stack[top - 1] = stack[top - 1].powi(n),
                Op::Call(f) => stack[top - 1] = f.apply(stack[top - 1]),
                Op::Add | Op::Sub | Op::Mul | Op::Div | Op::Pow => {
                    let (a, b) = (stack[top - 2], stack[top - 1]);
                    top -= 1;
                    stack[top - 1] = match op {
                        Op::Add => a + b,
                        Op::Sub => a - b,
                        Op::Mul => a * b,
                        Op::Div => a / b,
                        _ => (b * a.ln()).exp(),
                    };
                }
            }
        }
        stack[0]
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

    /// States then parameter values, the variables the expressions index (inline up to 16).
    fn table<T: Scalar>(&self, x: &[T]) -> smallvec::SmallVec<[T; 16]> {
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
    fn f<T: Scalar>(&self, x: &[T]) -> Values<T> {
        let v = self.table(x);
        self.f.iter().map(|e| e.eval(&v)).collect()
    }
    fn g<T: Scalar>(&self, x: &[T], j: usize) -> Values<T> {
        let v = self.table(x);
        self.g[j].iter().map(|e| e.eval(&v)).collect()
    }
    fn h<T: Scalar>(&self, x: &[T]) -> Values<T> {
        let v = self.table(x);
        self.h.iter().map(|e| e.eval(&v)).collect()
    }
    fn output_state(&self, i: usize) -> Option<(usize, f64)> {
        match self.h.get(i)?.ops.as_slice() {
            [Op::Var(k)] if *k < self.spec.states.len() => Some((*k, 1.0)),
            _ => None,
        }
    }
}
