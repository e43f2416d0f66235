//! Reading and writing the XML text.

use crate::types::ModelDescription;
use std::path::Path;

/// Why a model description could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be opened or read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The text is not a well-formed FMI 2.0 model description.
    #[error("modelDescription.xml is not a valid FMI 2.0 description: {0}")]
    Xml(String),
    /// The description is for another FMI version.
    #[error("fmiVersion is \"{0}\"; only FMI 2.0 is supported")]
    Version(String),
}

/// Parses a model description from XML text.
///
/// Unknown elements (vendor annotations, `SourceFiles`, Model Exchange details) are skipped.
/// Only structural errors fail here; semantic rules are checked by [`crate::validate`].
pub fn read(xml: &str) -> Result<ModelDescription, ReadError> {
    let md: ModelDescription =
        quick_xml::de::from_str(xml).map_err(|e| ReadError::Xml(e.to_string()))?;
    if !md.fmi_version.trim().starts_with("2.") && md.fmi_version.trim() != "2" {
        return Err(ReadError::Version(md.fmi_version));
    }
    Ok(md)
}

/// Reads and parses `path`.
pub fn read_file(path: &Path) -> Result<ModelDescription, ReadError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReadError::Io {
        path: path.display().to_string(),
        source,
    })?;
    read(&text)
}

/// Writes the description as indented UTF-8 XML with an XML declaration.
pub fn write(md: &ModelDescription) -> String {
    let mut body = String::new();
    let mut ser = quick_xml::se::Serializer::new(&mut body);
    ser.indent(' ', 2);
    serde::Serialize::serialize(md, ser).expect("a model description always serializes");
    format!("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n{body}\n")
}
