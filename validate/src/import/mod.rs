//! The FMU importer: safe unpacking, the model description, and the loaded binary.

#[allow(unsafe_code)]
pub mod binding;
pub mod unpack;

pub use binding::{Binary, CallError, FmuState, Instance, InstantiateArgs, LogMessage, Status};

use quell_modeldescription::{self as md, ModelDescription, Problem, ScalarVariable};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Why an FMU could not be imported.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// The archive is unsafe or unreadable.
    #[error(transparent)]
    Unpack(#[from] unpack::UnpackError),
    /// The temporary folder could not be created.
    #[error("cannot create a temporary folder: {0}")]
    Temp(std::io::Error),
    /// modelDescription.xml is missing or unreadable.
    #[error("{0}: {1}")]
    Description(String, md::ReadError),
    /// The FMU has no Co-Simulation interface.
    #[error("{0} has no CoSimulation element; only Co-Simulation FMUs are supported")]
    NotCoSimulation(String),
    /// The binary for this platform is missing.
    #[error("{0} has no binary for linux64 ({1})")]
    NoBinary(String, String),
    /// The binary could not be loaded.
    #[error("{0}: {1}")]
    Load(String, binding::LoadError),
}

/// An imported FMU: unpacked, described and loaded. Clones share the unpacked folder and the
/// loaded binary (removed and unloaded when the last clone goes).
#[derive(Clone)]
pub struct Fmu {
    /// The parsed model description.
    pub description: ModelDescription,
    /// Problems the FMI 2.0 rules find in it (the FMU is loaded anyway).
    pub problems: Vec<Problem>,
    /// The `.fmu` file it came from.
    pub source: PathBuf,
    binary: Arc<Binary>,
    dir: Arc<tempfile::TempDir>,
}

impl std::fmt::Debug for Fmu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Fmu").field("source", &self.source).finish()
    }
}

fn file_uri(path: &Path) -> String {
    let text = path.display().to_string();
    let encoded: String = text
        .chars()
        .map(|c| match c {
            ' ' => "%20".to_string(),
            '%' => "%25".to_string(),
            '#' => "%23".to_string(),
            c => c.to_string(),
        })
        .collect();
    format!("file://{encoded}")
}

/// An unpacked FMU whose description has been read and checked but whose binary is not
/// loaded: enough to inspect FMUs from any exporter.
#[derive(Clone)]
pub struct Package {
    /// The parsed model description.
    pub description: ModelDescription,
    /// Problems the FMI 2.0 rules find in it.
    pub problems: Vec<Problem>,
    dir: Arc<tempfile::TempDir>,
}

impl Package {
    /// Unpacks the FMU at `path` safely and reads its model description.
    pub fn open(path: &Path) -> Result<Self, ImportError> {
        let dir = tempfile::Builder::new()
            .prefix(&format!("quell-fmu-{}-", std::process::id()))
            .tempdir()
            .map_err(ImportError::Temp)?;
        unpack::unpack(path, dir.path())?;
        let description = md::read_file(&dir.path().join("modelDescription.xml"))
            .map_err(|e| ImportError::Description(path.display().to_string(), e))?;
        let problems = md::validate(&description);
        Ok(Self {
            description,
            problems,
            dir: Arc::new(dir),
        })
    }

    /// The folder it was unpacked into.
    pub fn folder(&self) -> &Path {
        self.dir.path()
    }
}

impl Fmu {
    /// Unpacks, reads and loads the FMU at `path`.
    pub fn open(path: &Path) -> Result<Self, ImportError> {
        Self::from_package(path, Package::open(path)?)
    }

    /// Loads the binary of an FMU already unpacked from `path`.
    pub fn from_package(path: &Path, package: Package) -> Result<Self, ImportError> {
        let Package {
            description,
            problems,
            dir,
        } = package;
        let label = path.display().to_string();
        let cs = description
            .co_simulation
            .as_ref()
            .ok_or_else(|| ImportError::NotCoSimulation(label.clone()))?;
        let so = dir
            .path()
            .join("binaries/linux64")
            .join(format!("{}.so", cs.model_identifier));
        if !so.is_file() {
            return Err(ImportError::NoBinary(
                label,
                format!("expected {}", so.display()),
            ));
        }
        let binary = Binary::load(&so).map_err(|e| ImportError::Load(label.clone(), e))?;
        Ok(Self {
            description,
            problems,
            source: path.to_path_buf(),
            binary,
            dir,
        })
    }

    /// The loaded shared library.
    pub fn binary(&self) -> &Arc<Binary> {
        &self.binary
    }

    /// The folder the FMU was unpacked into (removed when the `Fmu` is dropped).
    pub fn folder(&self) -> &Path {
        self.dir.path()
    }

    /// The unpacked `resources/` folder.
    pub fn resource_dir(&self) -> PathBuf {
        self.dir.path().join("resources")
    }

    /// The `file:` URI of the unpacked resources folder.
    pub fn resource_uri(&self) -> String {
        file_uri(&self.dir.path().join("resources"))
    }

    /// The arguments for a correct fmi2Instantiate of this FMU.
    pub fn instantiate_args(&self, name: &str) -> InstantiateArgs {
        InstantiateArgs {
            name: name.to_string(),
            fmu_type: 1,
            guid: self.description.guid.clone(),
            resource_location: self.resource_uri(),
            logging_on: false,
            null_callbacks: false,
        }
    }

    /// A new instance named `name`.
    pub fn instantiate(&self, name: &str) -> Result<Instance, CallError> {
        Instance::instantiate(&self.binary, &self.instantiate_args(name))
    }

    /// The variable called `name`.
    pub fn variable(&self, name: &str) -> Option<&ScalarVariable> {
        self.description
            .model_variables
            .variables
            .iter()
            .find(|v| v.name == name)
    }

    /// 1-based index of the variable called `name`.
    pub fn index_of(&self, name: &str) -> Option<u32> {
        self.description
            .model_variables
            .variables
            .iter()
            .position(|v| v.name == name)
            .map(|i| i as u32 + 1)
    }
}
