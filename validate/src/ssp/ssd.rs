//! The subset of SSP 1.0's `SystemStructure.ssd` Quell writes and reads: one system of FMU
//! components with their connectors and parameter values (inline, or in `.ssv` files),
//! connections between components, the default experiment, and the step size in the Open
//! Simulation Platform's annotation (which libcosim reads) and Quell's own (exchange order
//! and coupling).
//!
//! Elements are matched by local name, so any namespace prefixes work; what the subset does not
//! cover (nested systems, connections to system connectors, signal dictionaries,
//! transformations on connections, parameter mappings) is refused with the element named,
//! never ignored.

use quick_xml::events::{BytesStart, Event};
use std::fmt::Write as _;

/// SSD namespace (SSP 1.0).
pub const NS_SSD: &str = "http://ssp-standard.org/SSP1/SystemStructureDescription";
/// SSC namespace (SSP 1.0).
pub const NS_SSC: &str = "http://ssp-standard.org/SSP1/SystemStructureCommon";
/// SSV namespace (SSP 1.0).
pub const NS_SSV: &str = "http://ssp-standard.org/SSP1/SystemStructureParameterValues";
/// The Open Simulation Platform's annotation namespace (libcosim's step size).
pub const NS_OSP: &str = "http://opensimulationplatform.com/SSP/OSPAnnotations";
/// The OSP annotation type.
pub const OSP_TYPE: &str = "com.opensimulationplatform";
/// Quell's annotation type (exchange order and coupling of the case).
pub const QUELL_TYPE: &str = "org.quell.experiment";

/// Most bytes of an `.ssd` or `.ssv` file read.
pub const MAX_FILE_BYTES: usize = 16 << 20;
/// Most components, connectors, parameters or connections of one kind.
pub const MAX_ITEMS: usize = 100_000;

/// A connector's type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConnectorType {
    /// ssc:Real.
    Real,
    /// ssc:Integer.
    Integer,
    /// ssc:Boolean.
    Boolean,
    /// ssc:String.
    String,
    /// No type given (the FMU's variable decides).
    Unspecified,
}

/// A connector of a component.
#[derive(Debug, Clone, PartialEq)]
pub struct Connector {
    /// The FMU variable's name.
    pub name: String,
    /// input, output, parameter, calculatedParameter or inout.
    pub kind: String,
    /// Its type.
    pub ty: ConnectorType,
}

/// A parameter value.
#[derive(Debug, Clone, PartialEq)]
pub enum ParameterValue {
    /// Real.
    Real(f64),
    /// Integer.
    Integer(i64),
    /// Boolean.
    Boolean(bool),
    /// String.
    String(String),
}

/// One parameter of a component's parameter set.
#[derive(Debug, Clone, PartialEq)]
pub struct Parameter {
    /// The FMU variable's name.
    pub name: String,
    /// Its value.
    pub value: ParameterValue,
}

/// A component: an FMU in the archive.
#[derive(Debug, Clone, PartialEq)]
pub struct Component {
    /// Its name in the system.
    pub name: String,
    /// The FMU, relative to the archive's root (e.g. `resources/Plant.fmu`).
    pub source: String,
    /// Its connectors.
    pub connectors: Vec<Connector>,
    /// Its first parameter set (what libcosim applies by default).
    pub parameters: Vec<Parameter>,
    /// The name of that parameter set.
    pub parameter_set: Option<String>,
}

/// A connection from a component's output to a component's input.
#[derive(Debug, Clone, PartialEq)]
pub struct Connection {
    /// Start component.
    pub start_element: String,
    /// Start connector.
    pub start_connector: String,
    /// End component.
    pub end_element: String,
    /// End connector.
    pub end_connector: String,
}

/// A system structure description (the subset above).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Ssd {
    /// The description's name.
    pub name: String,
    /// The system's name.
    pub system: String,
    /// Components.
    pub components: Vec<Component>,
    /// Connections.
    pub connections: Vec<Connection>,
    /// DefaultExperiment/@startTime.
    pub start: Option<f64>,
    /// DefaultExperiment/@stopTime.
    pub stop: Option<f64>,
    /// The OSP FixedStepAlgorithm's baseStepSize.
    pub step: Option<f64>,
    /// Quell's exchange order ("gauss-seidel", "jacobi"), if annotated.
    pub order: Option<String>,
    /// Quell's coupling ("hold", "ramp"), if annotated.
    pub coupling: Option<String>,
}

fn esc(text: &str) -> String {
    quick_xml::escape::escape(text).into_owned()
}

fn number(x: f64) -> String {
    zmij::Buffer::new().format(x).to_string()
}

impl ParameterValue {
    fn write(&self, out: &mut String) {
        let _ = match self {
            ParameterValue::Real(x) => write!(out, "<ssv:Real value=\"{}\"/>", number(*x)),
            ParameterValue::Integer(i) => write!(out, "<ssv:Integer value=\"{i}\"/>"),
            ParameterValue::Boolean(b) => write!(out, "<ssv:Boolean value=\"{b}\"/>"),
            ParameterValue::String(s) => write!(out, "<ssv:String value=\"{}\"/>", esc(s)),
        };
    }
}

impl ConnectorType {
    fn element(self) -> Option<&'static str> {
        match self {
            ConnectorType::Real => Some("<ssc:Real/>"),
            ConnectorType::Integer => Some("<ssc:Integer/>"),
            ConnectorType::Boolean => Some("<ssc:Boolean/>"),
            ConnectorType::String => Some("<ssc:String/>"),
            ConnectorType::Unspecified => None,
        }
    }
}

impl Ssd {
    /// The description as SSP 1.0 XML. Container elements carry no attributes and no comments
    /// (libcosim's reader takes every child of Elements, Connections and Parameters as an
    /// item).
    pub fn to_xml(&self) -> String {
        let mut x = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
        let _ = writeln!(
            x,
            "<ssd:SystemStructureDescription xmlns:ssd=\"{NS_SSD}\" xmlns:ssc=\"{NS_SSC}\" xmlns:ssv=\"{NS_SSV}\" xmlns:osp=\"{NS_OSP}\" version=\"1.0\" name=\"{}\">",
            esc(&self.name)
        );
        let _ = writeln!(x, "  <ssd:System name=\"{}\">", esc(&self.system));
        x.push_str("    <ssd:Elements>\n");
        for c in &self.components {
            let _ = writeln!(
                x,
                "      <ssd:Component name=\"{}\" type=\"application/x-fmu-sharedlibrary\" source=\"{}\" implementation=\"CoSimulation\">",
                esc(&c.name),
                esc(&c.source)
            );
            if !c.connectors.is_empty() {
                x.push_str("        <ssd:Connectors>\n");
                for k in &c.connectors {
                    match k.ty.element() {
                        Some(ty) => {
                            let _ = writeln!(
                                x,
                                "          <ssd:Connector name=\"{}\" kind=\"{}\">{ty}</ssd:Connector>",
                                esc(&k.name),
                                esc(&k.kind)
                            );
                        }
                        None => {
                            let _ = writeln!(
                                x,
                                "          <ssd:Connector name=\"{}\" kind=\"{}\"/>",
                                esc(&k.name),
                                esc(&k.kind)
                            );
                        }
                    }
                }
                x.push_str("        </ssd:Connectors>\n");
            }
            if !c.parameters.is_empty() {
                x.push_str("        <ssd:ParameterBindings>\n          <ssd:ParameterBinding>\n            <ssd:ParameterValues>\n");
                let _ = writeln!(
                    x,
                    "              <ssv:ParameterSet version=\"1.0\" name=\"{}\">\n                <ssv:Parameters>",
                    esc(c.parameter_set.as_deref().unwrap_or("parameters"))
                );
                for p in &c.parameters {
                    let _ = write!(
                        x,
                        "                  <ssv:Parameter name=\"{}\">",
                        esc(&p.name)
                    );
                    p.value.write(&mut x);
                    x.push_str("</ssv:Parameter>\n");
                }
                x.push_str("                </ssv:Parameters>\n              </ssv:ParameterSet>\n            </ssd:ParameterValues>\n          </ssd:ParameterBinding>\n        </ssd:ParameterBindings>\n");
            }
            x.push_str("      </ssd:Component>\n");
        }
        x.push_str("    </ssd:Elements>\n");
        if !self.connections.is_empty() {
            x.push_str("    <ssd:Connections>\n");
            for c in &self.connections {
                let _ = writeln!(
                    x,
                    "      <ssd:Connection startElement=\"{}\" startConnector=\"{}\" endElement=\"{}\" endConnector=\"{}\"/>",
                    esc(&c.start_element),
                    esc(&c.start_connector),
                    esc(&c.end_element),
                    esc(&c.end_connector)
                );
            }
            x.push_str("    </ssd:Connections>\n");
        }
        x.push_str("  </ssd:System>\n");
        let mut attributes = String::new();
        if let Some(s) = self.start {
            let _ = write!(attributes, " startTime=\"{}\"", number(s));
        }
        if let Some(s) = self.stop {
            let _ = write!(attributes, " stopTime=\"{}\"", number(s));
        }
        match self.step {
            Some(h) => {
                let _ = writeln!(
                    x,
                    "  <ssd:DefaultExperiment{attributes}>\n    <ssd:Annotations>\n      <ssc:Annotation type=\"{OSP_TYPE}\">\n        <osp:Algorithm>\n          <osp:FixedStepAlgorithm baseStepSize=\"{}\"/>\n        </osp:Algorithm>\n      </ssc:Annotation>\n    </ssd:Annotations>\n  </ssd:DefaultExperiment>",
                    number(h)
                );
            }
            None => {
                let _ = writeln!(x, "  <ssd:DefaultExperiment{attributes}/>");
            }
        }
        if self.order.is_some() || self.coupling.is_some() {
            let mut a = String::new();
            if let Some(o) = &self.order {
                let _ = write!(a, " order=\"{}\"", esc(o));
            }
            if let Some(c) = &self.coupling {
                let _ = write!(a, " coupling=\"{}\"", esc(c));
            }
            let _ = writeln!(
                x,
                "  <ssd:Annotations>\n    <ssc:Annotation type=\"{QUELL_TYPE}\">\n      <Experiment xmlns=\"urn:quell:ssp\"{a}/>\n    </ssc:Annotation>\n  </ssd:Annotations>"
            );
        }
        x.push_str("</ssd:SystemStructureDescription>\n");
        x
    }
}

/// Why a description could not be read: the file and what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {message}")]
pub struct SsdError {
    /// The file (inside the archive).
    pub file: String,
    /// What is wrong.
    pub message: String,
}

fn local(name: &str) -> String {
    match name.rsplit_once(':') {
        Some((_, l)) => l.to_string(),
        None => name.to_string(),
    }
}

fn attributes(e: &BytesStart) -> Result<Vec<(String, String)>, String> {
    e.attributes()
        .map(|a| {
            let a = a.map_err(|e| format!("a malformed attribute: {e}"))?;
            let value = a
                .normalized_value(quick_xml::XmlVersion::Implicit1_0)
                .map_err(|e| format!("attribute {}: {e}", local(a.key.as_ref())))?;
            Ok((local(a.key.as_ref()), value.into_owned()))
        })
        .collect()
}

fn attr<'a>(list: &'a [(String, String)], name: &str) -> Option<&'a str> {
    list.iter()
        .find(|(k, _)| k == name)
        .map(|(_, v)| v.as_str())
}

fn required(list: &[(String, String)], name: &str, element: &str) -> Result<String, String> {
    attr(list, name)
        .map(str::to_string)
        .ok_or_else(|| format!("<{element}> has no {name} attribute"))
}

fn real(list: &[(String, String)], name: &str, element: &str) -> Result<Option<f64>, String> {
    match attr(list, name) {
        None => Ok(None),
        Some(v) => match v.trim().parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(Some(x)),
            _ => Err(format!("<{element}> {name}=\"{v}\" is not a finite number")),
        },
    }
}

/// Reads the parameter values of an `ssv:ParameterSet` (inline or a whole `.ssv` file).
fn parameter_value(element: &str, list: &[(String, String)]) -> Result<ParameterValue, String> {
    let v = required(list, "value", element)?;
    match element {
        "Real" => match v.trim().parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(ParameterValue::Real(x)),
            _ => Err(format!("<Real value=\"{v}\">: not a finite number")),
        },
        "Integer" => v
            .trim()
            .parse::<i64>()
            .map(ParameterValue::Integer)
            .map_err(|_| format!("<Integer value=\"{v}\">: not an integer")),
        "Boolean" => match v.trim() {
            "true" | "1" => Ok(ParameterValue::Boolean(true)),
            "false" | "0" => Ok(ParameterValue::Boolean(false)),
            _ => Err(format!("<Boolean value=\"{v}\">: expected true or false")),
        },
        "String" => Ok(ParameterValue::String(v)),
        other => Err(format!(
            "parameter type <{other}> is not supported (Real, Integer, Boolean, String)"
        )),
    }
}

/// Reads a description; `ssv` reads the `.ssv` file a parameter binding names (relative to
/// the description), returning its text.
pub fn read(
    xml: &str,
    file: &str,
    ssv: &mut dyn FnMut(&str) -> Result<String, String>,
) -> Result<Ssd, SsdError> {
    let fail = |message: String| SsdError {
        file: file.to_string(),
        message,
    };
    if xml.len() > MAX_FILE_BYTES {
        return Err(fail(format!(
            "{} bytes; at most {MAX_FILE_BYTES} are read",
            xml.len()
        )));
    }
    let mut reader = quick_xml::Reader::from_str(xml);
    let mut ssd = Ssd::default();
    let mut path: Vec<String> = Vec::new();
    let mut seen_root = false;
    let mut parameter: Option<String> = None;
    let mut annotation: Option<String> = None;
    loop {
        let event = reader.read_event().map_err(|e| {
            fail(format!(
                "not well-formed XML at byte {}: {e}",
                reader.error_position()
            ))
        })?;
        let (e, empty) = match &event {
            Event::Start(e) => (e, false),
            Event::Empty(e) => (e, true),
            Event::End(_) => {
                let closed = path.pop();
                match closed.as_deref() {
                    Some("Parameter") => parameter = None,
                    Some("Annotation") => annotation = None,
                    _ => {}
                }
                continue;
            }
            Event::Eof => break,
            _ => continue,
        };
        let name = local(e.name().as_ref());
        let list = attributes(e).map_err(|m| fail(format!("<{name}>: {m}")))?;
        let parent = path.last().map(String::as_str).unwrap_or("");
        let at = |m: String| fail(format!("<{name}> in <{parent}>: {m}"));
        if path.len() > 64 {
            return Err(at("elements nest more than 64 levels".into()));
        }
        match (parent, name.as_str()) {
            ("", "SystemStructureDescription") => {
                seen_root = true;
                ssd.name = attr(&list, "name").unwrap_or_default().to_string();
                if let Some(v) = attr(&list, "version") {
                    if !v.starts_with("1.") {
                        return Err(at(format!("version {v}: this reader knows SSP 1.x")));
                    }
                }
            }
            ("", other) => {
                return Err(fail(format!(
                    "the root element is <{other}>; expected <ssd:SystemStructureDescription>"
                )))
            }
            ("SystemStructureDescription", "System") => {
                if !ssd.system.is_empty() {
                    return Err(at("a second system".into()));
                }
                ssd.system = required(&list, "name", "System").map_err(at)?;
            }
            ("Elements", "Component") => {
                if ssd.components.len() >= MAX_ITEMS {
                    return Err(at(format!("more than {MAX_ITEMS} components")));
                }
                let kind = attr(&list, "type").unwrap_or("application/x-fmu-sharedlibrary");
                if kind != "application/x-fmu-sharedlibrary" {
                    return Err(at(format!(
                        "component type {kind}: only FMUs (application/x-fmu-sharedlibrary) are supported"
                    )));
                }
                ssd.components.push(Component {
                    name: required(&list, "name", "Component").map_err(at)?,
                    source: required(&list, "source", "Component").map_err(at)?,
                    connectors: Vec::new(),
                    parameters: Vec::new(),
                    parameter_set: None,
                });
            }
            ("Elements", "System") => {
                return Err(at("nested systems are not supported (the subset: one system of FMU components, connections, parameter sets)".into()))
            }
            ("Elements", other) => {
                return Err(at(format!("<{other}> is not supported (the subset: FMU components)")))
            }
            ("Connectors", "Connector") => {
                let Some(c) = ssd.components.last_mut().filter(|_| path.len() >= 4 && path[path.len() - 2] == "Component") else {
                    return Err(at("connectors of the system itself are not supported; connect components directly".into()));
                };
                if c.connectors.len() >= MAX_ITEMS {
                    return Err(at(format!("more than {MAX_ITEMS} connectors")));
                }
                c.connectors.push(Connector {
                    name: required(&list, "name", "Connector").map_err(at)?,
                    kind: required(&list, "kind", "Connector").map_err(at)?,
                    ty: ConnectorType::Unspecified,
                });
            }
            ("Connector", ty @ ("Real" | "Integer" | "Boolean" | "String" | "Enumeration" | "Binary")) => {
                let t = match ty {
                    "Real" => ConnectorType::Real,
                    "Integer" => ConnectorType::Integer,
                    "Boolean" => ConnectorType::Boolean,
                    "String" => ConnectorType::String,
                    _ => return Err(at(format!("connector type <{ty}> is not supported"))),
                };
                if let Some(k) = ssd.components.last_mut().and_then(|c| c.connectors.last_mut()) {
                    k.ty = t;
                }
            }
            ("ParameterBindings", "ParameterBinding") => {
                let Some(c) = ssd.components.last_mut().filter(|_| path.iter().any(|p| p == "Component")) else {
                    return Err(at("parameter bindings of the system itself are not supported; bind them to components".into()));
                };
                if let Some(prefix) = attr(&list, "prefix").filter(|p| !p.is_empty()) {
                    return Err(at(format!("prefix \"{prefix}\" is not supported")));
                }
                if let Some(source) = attr(&list, "source") {
                    let text = ssv(source).map_err(|m| at(format!("source \"{source}\": {m}")))?;
                    let (set, parameters) = read_ssv(&text).map_err(|m| at(format!("{source}: {m}")))?;
                    if c.parameter_set.is_none() {
                        c.parameter_set = set;
                        c.parameters = parameters;
                    }
                }
            }
            ("ParameterBinding", "ParameterMapping") => {
                return Err(at("parameter mappings are not supported".into()))
            }
            ("ParameterValues", "ParameterSet") => {
                if let Some(c) = ssd.components.last_mut() {
                    if c.parameter_set.is_none() {
                        c.parameter_set = Some(attr(&list, "name").unwrap_or("").to_string());
                        path.push(name);
                        if empty {
                            path.pop();
                        }
                        continue;
                    }
                    // A second parameter set: libcosim applies the first by default; so does Quell.
                    skip(&mut reader, &name).map_err(at)?;
                    continue;
                }
            }
            ("Parameters", "Parameter") => {
                parameter = Some(required(&list, "name", "Parameter").map_err(at)?);
            }
            ("Parameter", ty) => {
                let Some(p) = parameter.clone() else { continue };
                let value = parameter_value(ty, &list).map_err(|m| at(format!("parameter \"{p}\": {m}")))?;
                if let Some(c) = ssd.components.last_mut() {
                    if c.parameters.len() >= MAX_ITEMS {
                        return Err(at(format!("more than {MAX_ITEMS} parameters")));
                    }
                    c.parameters.push(Parameter { name: p, value });
                }
            }
            ("Connections", "Connection") => {
                if ssd.connections.len() >= MAX_ITEMS {
                    return Err(at(format!("more than {MAX_ITEMS} connections")));
                }
                let start = attr(&list, "startElement");
                let end = attr(&list, "endElement");
                let (Some(start), Some(end)) = (start, end) else {
                    return Err(at("a connection to the system's own connectors is not supported (give startElement and endElement)".into()));
                };
                ssd.connections.push(Connection {
                    start_element: start.to_string(),
                    start_connector: required(&list, "startConnector", "Connection").map_err(at)?,
                    end_element: end.to_string(),
                    end_connector: required(&list, "endConnector", "Connection").map_err(at)?,
                });
            }
            ("Connection", t @ ("LinearTransformation" | "BooleanMappingTransformation" | "IntegerMappingTransformation" | "EnumerationMappingTransformation")) => {
                return Err(at(format!("<{t}> on a connection is not supported")))
            }
            ("SystemStructureDescription", "DefaultExperiment") => {
                ssd.start = real(&list, "startTime", "DefaultExperiment").map_err(at)?;
                ssd.stop = real(&list, "stopTime", "DefaultExperiment").map_err(at)?;
            }
            ("Annotations", "Annotation") => {
                annotation = attr(&list, "type").map(str::to_string);
            }
            ("Algorithm", "FixedStepAlgorithm") if annotation.as_deref() == Some(OSP_TYPE) => {
                ssd.step = real(&list, "baseStepSize", "FixedStepAlgorithm").map_err(at)?;
            }
            ("Annotation", "Experiment") if annotation.as_deref() == Some(QUELL_TYPE) => {
                ssd.order = attr(&list, "order").map(str::to_string);
                ssd.coupling = attr(&list, "coupling").map(str::to_string);
            }
            ("System", "SignalDictionaries") => {
                return Err(at("signal dictionaries are not supported".into()))
            }
            _ => {}
        }
        if !empty {
            path.push(name);
        }
    }
    if !seen_root {
        return Err(fail("no <ssd:SystemStructureDescription> element".into()));
    }
    if ssd.system.is_empty() {
        return Err(fail("no <ssd:System>".into()));
    }
    Ok(ssd)
}

/// Skips the element `name` just opened, to its end.
fn skip(reader: &mut quick_xml::Reader<&[u8]>, name: &str) -> Result<(), String> {
    let mut depth = 1usize;
    loop {
        match reader
            .read_event()
            .map_err(|e| format!("not well-formed XML: {e}"))?
        {
            Event::Start(e) if local(e.name().as_ref()) == name => depth += 1,
            Event::End(e) if local(e.name().as_ref()) == name => {
                depth -= 1;
                if depth == 0 {
                    return Ok(());
                }
            }
            Event::Eof => return Err(format!("<{name}> is not closed")),
            _ => {}
        }
    }
}

/// Reads an `.ssv` file: its parameter set's name and parameters.
pub fn read_ssv(xml: &str) -> Result<(Option<String>, Vec<Parameter>), String> {
    if xml.len() > MAX_FILE_BYTES {
        return Err(format!(
            "{} bytes; at most {MAX_FILE_BYTES} are read",
            xml.len()
        ));
    }
    let mut reader = quick_xml::Reader::from_str(xml);
    let mut set = None;
    let mut parameters = Vec::new();
    let mut parameter: Option<String> = None;
    let mut path: Vec<String> = Vec::new();
    loop {
        let event = reader.read_event().map_err(|e| {
            format!(
                "not well-formed XML at byte {}: {e}",
                reader.error_position()
            )
        })?;
        let (e, empty) = match &event {
            Event::Start(e) => (e, false),
            Event::Empty(e) => (e, true),
            Event::End(_) => {
                if path.pop().as_deref() == Some("Parameter") {
                    parameter = None;
                }
                continue;
            }
            Event::Eof => break,
            _ => continue,
        };
        let name = local(e.name().as_ref());
        let list = attributes(e).map_err(|m| format!("<{name}>: {m}"))?;
        let parent = path.last().map(String::as_str).unwrap_or("");
        match (parent, name.as_str()) {
            ("", "ParameterSet") => set = attr(&list, "name").map(str::to_string),
            ("", other) => {
                return Err(format!(
                    "the root element is <{other}>; expected <ssv:ParameterSet>"
                ))
            }
            ("Parameters", "Parameter") => parameter = Some(required(&list, "name", "Parameter")?),
            ("Parameter", ty) => {
                if let Some(p) = parameter.clone() {
                    let value = parameter_value(ty, &list)
                        .map_err(|m| format!("parameter \"{p}\": {m}"))?;
                    if parameters.len() >= MAX_ITEMS {
                        return Err(format!("more than {MAX_ITEMS} parameters"));
                    }
                    parameters.push(Parameter { name: p, value });
                }
            }
            _ => {}
        }
        if path.len() > 64 {
            return Err("elements nest more than 64 levels".into());
        }
        if !empty {
            path.push(name);
        }
    }
    Ok((set, parameters))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Ssd {
        Ssd {
            name: "loop & more".into(),
            system: "system".into(),
            components: vec![
                Component {
                    name: "plant".into(),
                    source: "resources/FopdtPlant.fmu".into(),
                    connectors: vec![
                        Connector {
                            name: "u".into(),
                            kind: "input".into(),
                            ty: ConnectorType::Real,
                        },
                        Connector {
                            name: "y".into(),
                            kind: "output".into(),
                            ty: ConnectorType::Real,
                        },
                    ],
                    parameters: vec![
                        Parameter {
                            name: "T".into(),
                            value: ParameterValue::Real(0.1 + 0.2),
                        },
                        Parameter {
                            name: "n".into(),
                            value: ParameterValue::Integer(-3),
                        },
                        Parameter {
                            name: "on".into(),
                            value: ParameterValue::Boolean(false),
                        },
                        Parameter {
                            name: "label".into(),
                            value: ParameterValue::String("a \"b\" <c>".into()),
                        },
                    ],
                    parameter_set: Some("case".into()),
                },
                Component {
                    name: "controller".into(),
                    source: "resources/C.fmu".into(),
                    connectors: vec![],
                    parameters: vec![],
                    parameter_set: None,
                },
            ],
            connections: vec![Connection {
                start_element: "controller".into(),
                start_connector: "u".into(),
                end_element: "plant".into(),
                end_connector: "u".into(),
            }],
            start: Some(0.0),
            stop: Some(20.0),
            step: Some(0.01),
            order: Some("jacobi".into()),
            coupling: Some("hold".into()),
        }
    }

    #[test]
    fn a_description_reads_back_what_it_writes() {
        let ssd = sample();
        let xml = ssd.to_xml();
        let back = read(&xml, "SystemStructure.ssd", &mut |_| Err("none".into())).unwrap();
        assert_eq!(back, ssd);
    }

    #[test]
    fn external_parameter_files_and_other_prefixes_are_read() {
        let xml = r#"<?xml version="1.0"?>
<a:SystemStructureDescription xmlns:a="http://ssp-standard.org/SSP1/SystemStructureDescription" xmlns:b="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0" name="x">
  <a:System name="s">
    <!-- a comment -->
    <a:Elements>
      <a:Component name="p" source="resources/P.fmu">
        <a:Connectors><a:Connector name="u" kind="input"><b:Real unit="m"/></a:Connector></a:Connectors>
        <a:ParameterBindings><a:ParameterBinding source="resources/p.ssv"/></a:ParameterBindings>
      </a:Component>
    </a:Elements>
  </a:System>
  <a:DefaultExperiment startTime="1" stopTime="5"/>
</a:SystemStructureDescription>"#;
        let ssv = r#"<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="set">
  <ssv:Parameters><ssv:Parameter name="K"><ssv:Real value="2.5"/></ssv:Parameter></ssv:Parameters>
</ssv:ParameterSet>"#;
        let ssd = read(xml, "x.ssd", &mut |s| {
            assert_eq!(s, "resources/p.ssv");
            Ok(ssv.to_string())
        })
        .unwrap();
        assert_eq!(ssd.start, Some(1.0));
        assert_eq!(ssd.step, None);
        assert_eq!(ssd.components[0].connectors[0].ty, ConnectorType::Real);
        assert_eq!(
            ssd.components[0].parameters,
            vec![Parameter {
                name: "K".into(),
                value: ParameterValue::Real(2.5)
            }]
        );
    }

    #[test]
    fn what_the_subset_does_not_cover_is_refused_by_name() {
        let base = sample().to_xml();
        let cases = [
            (
                base.replace(
                    "<ssd:Elements>",
                    "<ssd:Elements><ssd:System name=\"inner\"/>",
                ),
                "nested systems",
            ),
            (
                base.replace(
                    "endConnector=\"u\"/>",
                    "endConnector=\"u\"><ssc:LinearTransformation factor=\"2\"/></ssd:Connection>",
                ),
                "LinearTransformation",
            ),
            (
                base.replace("startElement=\"controller\" ", ""),
                "system's own connectors",
            ),
            (
                base.replace("value=\"-3\"", "value=\"x\""),
                "parameter \"n\"",
            ),
            (
                base.replace("stopTime=\"20.0\"", "stopTime=\"inf\""),
                "stopTime",
            ),
            (base.replace("</ssd:System>\n", ""), "not well-formed"),
            ("<foo/>".to_string(), "root element"),
        ];
        for (xml, needle) in cases {
            let e = read(&xml, "f.ssd", &mut |_| Err("none".into())).unwrap_err();
            assert!(e.to_string().contains(needle), "{needle}: {e}");
            assert!(e.to_string().starts_with("f.ssd: "), "{e}");
        }
    }
}
