//! Sample rows and their CSV form: the shard files the workers write and the merged
//! `samples.csv`. Numbers are written shortest-round-trip (zmij), so a row read back is the
//! row written, bit for bit.

use std::fmt::Write as _;

/// One sample's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Sample index.
    pub index: usize,
    /// The varied parameters' values.
    pub parameters: Vec<f64>,
    /// The reported metrics (NaN where the run failed or the metric is undefined).
    pub metrics: Vec<f64>,
    /// Why the run failed, if it did.
    pub error: Option<String>,
}

impl Row {
    /// Whether the row is bit for bit `other` (NaN equal to NaN).
    pub fn same(&self, other: &Row) -> bool {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        self.index == other.index
            && bits(&self.parameters) == bits(&other.parameters)
            && bits(&self.metrics) == bits(&other.metrics)
            && self.error == other.error
    }
}

/// Writes `x` shortest-round-trip.
pub fn number(out: &mut String, x: f64) {
    let mut buffer = zmij::Buffer::new();
    out.push_str(if x.is_finite() {
        buffer.format_finite(x)
    } else if x.is_nan() {
        "NaN"
    } else if x > 0.0 {
        "inf"
    } else {
        "-inf"
    });
}

/// A CSV field: quoted when it holds a comma, a quote or a line break.
pub fn field(out: &mut String, text: &str) {
    if text.contains([',', '"', '\n', '\r']) {
        out.push('"');
        out.push_str(&text.replace('"', "\"\""));
        out.push('"');
    } else {
        out.push_str(text);
    }
}

/// The header of a shard file.
pub fn shard_header(parameters: &[String], metrics: &[String]) -> String {
    let mut out = String::from("sample");
    for name in parameters.iter().chain(metrics) {
        out.push(',');
        field(&mut out, name);
    }
    out.push_str(",error\n");
    out
}

/// A shard file: header and rows.
pub fn shard_text(parameters: &[String], metrics: &[String], rows: &[Row]) -> String {
    let mut out = shard_header(parameters, metrics);
    for row in rows {
        let _ = write!(out, "{}", row.index);
        for x in row.parameters.iter().chain(&row.metrics) {
            out.push(',');
            number(&mut out, *x);
        }
        out.push(',');
        if let Some(e) = &row.error {
            field(&mut out, &e.replace(['\n', '\r'], " "));
        }
        out.push('\n');
    }
    out
}

fn unquote(text: &str) -> Result<String, String> {
    match text.strip_prefix('"') {
        None => Ok(text.to_string()),
        Some(rest) => rest
            .strip_suffix('"')
            .map(|inner| inner.replace("\"\"", "\""))
            .ok_or_else(|| "an unterminated quoted error field".to_string()),
    }
}

/// Reads a shard file written by [`shard_text`] with the expected header; errors name the line.
pub fn parse_shard(
    text: &str,
    parameters: &[String],
    metrics: &[String],
) -> Result<Vec<Row>, String> {
    let mut lines = text.lines().enumerate();
    let header = lines.next().map(|(_, h)| h).unwrap_or_default();
    let expected = shard_header(parameters, metrics);
    if header != expected.trim_end() {
        return Err(format!(
            "line 1: header \"{header}\" is not this sweep's (\"{}\"): a shard of another sweep?",
            expected.trim_end()
        ));
    }
    let numbers = parameters.len() + metrics.len();
    let mut rows = Vec::new();
    for (n, line) in lines {
        let at = |e: String| format!("line {}: {e}", n + 1);
        let mut parts = line.splitn(numbers + 2, ',');
        let index = parts
            .next()
            .and_then(|s| s.parse::<usize>().ok())
            .ok_or_else(|| at("the sample index is not a whole number".into()))?;
        let values = (0..numbers)
            .map(|_| {
                let s = parts
                    .next()
                    .ok_or_else(|| at(format!("{} values expected", numbers)))?;
                s.parse::<f64>()
                    .map_err(|_| at(format!("\"{s}\" is not a number")))
            })
            .collect::<Result<Vec<f64>, String>>()?;
        let error = parts
            .next()
            .ok_or_else(|| at("the error field is missing".into()))?;
        let error = if error.is_empty() {
            None
        } else {
            Some(unquote(error).map_err(at)?)
        };
        rows.push(Row {
            index,
            parameters: values[..parameters.len()].to_vec(),
            metrics: values[parameters.len()..].to_vec(),
            error,
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_read_back_bit_for_bit() {
        let p = vec!["plant.T".to_string()];
        let m = vec!["tracking.iae".to_string(), "tracking.ise".to_string()];
        let rows = vec![
            Row {
                index: 3,
                parameters: vec![0.1 + 0.2],
                metrics: vec![1e-300, f64::NAN],
                error: Some("FMU \"plant\": fmi2DoStep, failed, \"badly\"\nat t = 1".into()),
            },
            Row {
                index: 4,
                parameters: vec![-5.0],
                metrics: vec![f64::INFINITY, 2.5],
                error: None,
            },
        ];
        let text = shard_text(&p, &m, &rows);
        let back = parse_shard(&text, &p, &m).unwrap();
        assert_eq!(back.len(), 2);
        assert!(back[1].same(&rows[1]));
        assert_eq!(back[0].parameters[0].to_bits(), (0.1f64 + 0.2).to_bits());
        assert!(back[0].metrics[1].is_nan());
        assert_eq!(
            back[0].error.as_deref(),
            Some("FMU \"plant\": fmi2DoStep, failed, \"badly\" at t = 1")
        );
        let other = vec!["plant.K".to_string()];
        assert!(parse_shard(&text, &other, &m)
            .unwrap_err()
            .contains("line 1"));
        assert!(parse_shard(
            "sample,plant.T,tracking.iae,tracking.ise,error\nx,1,2,3,\n",
            &p,
            &m
        )
        .unwrap_err()
        .starts_with("line 2"));
    }
}
