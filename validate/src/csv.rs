//! CSV in FMPy's result format: a header of quoted names (first "time"), one row per point.
//!
//! [`CsvWriter`] streams rows to a temporary file next to the target and renames it into place
//! only when the run completes, so a file at the target name is always complete; a run that
//! fails keeps what it wrote as `<name>.partial.csv`. Numbers are written in shortest
//! round-trip form (zmij), so they read back exactly. A write error (disk full) or the
//! process's file-size limit (`ulimit -f`) ends the run with a message naming the file
//! instead of a signal.

use crate::master::{Sample, Sink, Trace};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A streaming CSV writer (see the module documentation).
#[derive(Debug)]
pub struct CsvWriter {
    target: PathBuf,
    temp: PathBuf,
    out: Option<std::io::BufWriter<std::fs::File>>,
    written: u64,
    limit: u64,
    line: String,
    columns: usize,
}

fn size_limit() -> u64 {
    match rlimit::getrlimit(rlimit::Resource::FSIZE) {
        Ok((soft, _)) if soft != rlimit::INFINITY => soft,
        _ => u64::MAX,
    }
}

/// The name a partial result is kept under: `x.csv` → `x.partial.csv`.
pub fn partial_path(target: &Path) -> PathBuf {
    let stem = target
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    target.with_file_name(format!("{stem}.partial.csv"))
}

impl CsvWriter {
    /// A writer for `target` (created through a temporary file in the same folder).
    pub fn create(target: &Path) -> Result<Self, String> {
        let temp = crate::run::temporary_beside(target);
        let file = std::fs::File::create(&temp)
            .map_err(|e| format!("{}: cannot create: {e}", target.display()))?;
        Ok(Self {
            target: target.to_path_buf(),
            temp,
            out: Some(std::io::BufWriter::with_capacity(1 << 16, file)),
            written: 0,
            limit: size_limit(),
            line: String::with_capacity(256),
            columns: 0,
        })
    }

    fn write_line(&mut self) -> Result<(), String> {
        let bytes = self.line.len() as u64;
        if self.written + bytes > self.limit {
            return Err(format!(
                "{}: the file-size limit of {} bytes (ulimit -f) is reached; {} bytes were written",
                self.target.display(),
                self.limit,
                self.written
            ));
        }
        let out = self.out.as_mut().expect("open until finished");
        out.write_all(self.line.as_bytes())
            .map_err(|e| format!("{}: write failed: {e}", self.target.display()))?;
        self.written += bytes;
        Ok(())
    }

    /// Closes the file: renames it to the target if `complete` (removing an earlier partial
    /// result), else to the partial name.
    /// Returns the path the rows are in.
    pub fn finish(mut self, complete: bool) -> Result<PathBuf, String> {
        let mut out = self.out.take().expect("finished once");
        let flushed = out
            .flush()
            .and_then(|()| out.get_ref().sync_all())
            .map_err(|e| format!("{}: write failed: {e}", self.target.display()));
        drop(out);
        let dest = if complete && flushed.is_ok() {
            self.target.clone()
        } else {
            partial_path(&self.target)
        };
        std::fs::rename(&self.temp, &dest)
            .map_err(|e| format!("{}: cannot rename into place: {e}", dest.display()))?;
        if dest == self.target {
            // A partial result of an earlier failed run is superseded.
            let _ = std::fs::remove_file(partial_path(&self.target));
        }
        flushed.map(|()| dest)
    }
}

impl Drop for CsvWriter {
    fn drop(&mut self) {
        if self.out.is_some() {
            let _ = std::fs::remove_file(&self.temp);
        }
    }
}

fn push_number(line: &mut String, x: f64) {
    if x.is_finite() {
        let mut buf = zmij::Buffer::new();
        let text = buf.format_finite(x);
        line.push_str(text);
    } else if x.is_nan() {
        line.push_str("nan");
    } else if x > 0.0 {
        line.push_str("inf");
    } else {
        line.push_str("-inf");
    }
}

fn push_quoted(line: &mut String, s: &str) {
    line.push('"');
    for c in s.chars() {
        if c == '"' {
            line.push('"');
        }
        line.push(c);
    }
    line.push('"');
}

impl Sink for CsvWriter {
    fn columns(&mut self, names: &[String]) -> Result<(), String> {
        self.line.clear();
        for (i, n) in names.iter().enumerate() {
            if i > 0 {
                self.line.push(',');
            }
            push_quoted(&mut self.line, n);
        }
        self.line.push('\n');
        self.columns = names.len();
        self.write_line()
    }

    fn row(&mut self, time: f64, values: &[Sample]) -> Result<(), String> {
        self.line.clear();
        push_number(&mut self.line, time);
        for v in values {
            self.line.push(',');
            match v {
                Sample::Real(x) => push_number(&mut self.line, *x),
                Sample::Integer(x) => {
                    let mut buf = itoa::Buffer::new();
                    self.line.push_str(buf.format(*x));
                }
                Sample::Boolean(b) => self.line.push(if *b { '1' } else { '0' }),
                Sample::String(s) => push_quoted(&mut self.line, s),
            }
        }
        self.line.push('\n');
        self.write_line()
    }
}

/// The trace as CSV text (values in shortest round-trip form, so they read back exactly).
pub fn to_csv(trace: &Trace) -> String {
    let mut out = String::new();
    for (i, c) in trace.columns.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        push_quoted(&mut out, c);
    }
    out.push('\n');
    for row in &trace.rows {
        for (i, v) in row.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            push_number(&mut out, *v);
        }
        out.push('\n');
    }
    out
}

/// Writes the trace to `path` (through a temporary file, so `path` is complete or absent).
pub fn write_csv(trace: &Trace, path: &Path) -> Result<(), String> {
    let mut w = CsvWriter::create(path)?;
    w.columns(&trace.columns)?;
    let mut samples = Vec::new();
    for row in &trace.rows {
        samples.clear();
        samples.extend(row[1..].iter().map(|x| Sample::Real(*x)));
        w.row(row[0], &samples)?;
    }
    w.finish(true).map(|_| ())
}

/// Largest CSV read as an input table.
pub const MAX_TABLE_BYTES: u64 = 1 << 30;

/// Parses CSV in the same format (as written by FMPy or [`to_csv`]): a header of names and
/// rows of finite numbers with non-decreasing times. Errors name the line and column.
pub fn parse_csv(text: &str) -> Result<Trace, String> {
    let mut lines = text.lines().enumerate();
    let (_, header) = lines.next().ok_or("the file is empty")?;
    let columns: Vec<String> = header
        .split(',')
        .map(|c| c.trim().trim_matches('"').to_string())
        .collect();
    if columns.first().is_none_or(|c| c.is_empty()) {
        return Err("line 1: expected a header of column names, the first being time".into());
    }
    let mut rows: Vec<Vec<f64>> = Vec::new();
    for (n, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let mut row = Vec::with_capacity(columns.len());
        for (k, v) in line.split(',').enumerate() {
            let x: f64 = v.trim().parse().map_err(|_| {
                format!(
                    "line {}, column {}: \"{}\" is not a number",
                    n + 1,
                    columns.get(k).map_or("?", String::as_str),
                    v.trim()
                )
            })?;
            if !x.is_finite() {
                return Err(format!(
                    "line {}, column {}: {x} is not finite",
                    n + 1,
                    columns.get(k).map_or("?", String::as_str)
                ));
            }
            row.push(x);
        }
        if row.len() != columns.len() {
            return Err(format!(
                "line {}: {} values for {} columns",
                n + 1,
                row.len(),
                columns.len()
            ));
        }
        if let Some(last) = rows.last() {
            if row[0] < last[0] {
                return Err(format!(
                    "line {}: time {} is before the previous row's {}",
                    n + 1,
                    row[0],
                    last[0]
                ));
            }
        }
        rows.push(row);
    }
    Ok(Trace { columns, rows })
}

/// Reads and parses an input table, refusing files larger than [`MAX_TABLE_BYTES`].
pub fn read_table(path: &Path) -> Result<Trace, String> {
    let size = std::fs::metadata(path)
        .map_err(|e| format!("{}: {e}", path.display()))?
        .len();
    if size > MAX_TABLE_BYTES {
        return Err(format!(
            "{}: {size} bytes; an input table is at most {MAX_TABLE_BYTES} bytes",
            path.display()
        ));
    }
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    parse_csv(&text).map_err(|e| format!("{}: {e}", path.display()))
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

    #[test]
    fn bad_tables_are_refused_with_line_and_column() {
        assert!(parse_csv("").unwrap_err().contains("empty"));
        let e = parse_csv("time,u\n0,1\n1,x\n").unwrap_err();
        assert!(e.contains("line 3, column u"), "{e}");
        assert!(parse_csv("time,u\n0,1\n1,nan\n")
            .unwrap_err()
            .contains("not finite"));
        assert!(parse_csv("time,u\n1,1\n0,2\n")
            .unwrap_err()
            .contains("before"));
        assert!(parse_csv("time,u\n0,1,2\n")
            .unwrap_err()
            .contains("3 values for 2"));
    }
}
