//! CSV in FMPy's result format: a header of quoted names (first "time"), one row per point.

use crate::master::Trace;
use std::fmt::Write as _;
use std::path::Path;

/// The trace as CSV text (values in shortest round-trip form, so they read back exactly).
pub fn to_csv(trace: &Trace) -> String {
    let mut out = String::new();
    let header: Vec<String> = trace.columns.iter().map(|c| format!("\"{c}\"")).collect();
    out.push_str(&header.join(","));
    out.push('\n');
    for row in &trace.rows {
        for (i, v) in row.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            let _ = write!(out, "{v:?}");
        }
        out.push('\n');
    }
    out
}

/// Writes the trace to `path`.
pub fn write_csv(trace: &Trace, path: &Path) -> std::io::Result<()> {
    std::fs::write(path, to_csv(trace))
}

/// Parses CSV in the same format (as written by FMPy or [`to_csv`]).
pub fn parse_csv(text: &str) -> Result<Trace, String> {
    let mut lines = text.lines();
    let header = lines.next().ok_or("empty CSV")?;
    let columns: Vec<String> = header
        .split(',')
        .map(|c| c.trim().trim_matches('"').to_string())
        .collect();
    let mut rows = Vec::new();
    for (n, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let row: Result<Vec<f64>, _> = line.split(',').map(|v| v.trim().parse::<f64>()).collect();
        let row = row.map_err(|e| format!("line {}: {e}", n + 2))?;
        if row.len() != columns.len() {
            return Err(format!(
                "line {}: {} values for {} columns",
                n + 2,
                row.len(),
                columns.len()
            ));
        }
        rows.push(row);
    }
    Ok(Trace { columns, rows })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_round_trips_bit_for_bit() {
        let trace = Trace {
            columns: vec!["time".into(), "a.b".into()],
            rows: vec![vec![0.0, 0.1 + 0.2], vec![1e-300, -3.5e17]],
        };
        let back = parse_csv(&to_csv(&trace)).unwrap();
        assert_eq!(back, trace);
        assert!(to_csv(&trace).starts_with("\"time\",\"a.b\"\n"));
    }
}
