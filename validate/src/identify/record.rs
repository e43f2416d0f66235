//! The record a model is fitted to: time, plant input and plant output.
//!
//! The input is read as held from each sample to the next (a zero-order hold: a logged step
//! happens at a sample instant), which is what a master applies over a communication step.

use crate::master::Trace;

/// A test record.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Where it came from, for messages and the report.
    pub source: String,
    /// Name of the input column.
    pub input_name: String,
    /// Name of the output column.
    pub output_name: String,
    /// Sample instants.
    pub time: Vec<f64>,
    /// Plant input at each instant (held until the next).
    pub input: Vec<f64>,
    /// Plant output at each instant.
    pub output: Vec<f64>,
}

impl Record {
    /// The `input` and `output` columns of `table` (time is its first column); `source`
    /// names the table in errors.
    pub fn from_table(
        table: &Trace,
        source: &str,
        input: &str,
        output: &str,
    ) -> Result<Self, String> {
        let column = |name: &str| {
            table.column(name).ok_or_else(|| {
                format!(
                    "{source}: no column \"{name}\" (columns: {})",
                    table.columns.join(", ")
                )
            })
        };
        let record = Self {
            source: source.to_string(),
            input_name: input.to_string(),
            output_name: output.to_string(),
            time: table.time(),
            input: column(input)?,
            output: column(output)?,
        };
        Ok(record)
    }

    /// The record as a table (time, input, output).
    pub fn table(&self) -> Trace {
        Trace {
            columns: vec![
                "time".into(),
                self.input_name.clone(),
                self.output_name.clone(),
            ],
            rows: (0..self.time.len())
                .map(|k| vec![self.time[k], self.input[k], self.output[k]])
                .collect(),
        }
    }
}
