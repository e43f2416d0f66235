//! Writing `.fmu` archives.

use crate::describe::{documentation, model_description};
use crate::model::Model;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Why an FMU could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PackageError {
    /// The shared library is missing.
    #[error("binary {0} not found; build it first (cargo build --release)")]
    MissingBinary(PathBuf),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The archive could not be written.
    #[error("{path}: {source}")]
    Zip {
        /// The archive.
        path: PathBuf,
        /// The cause.
        source: zip::result::ZipError,
    },
}

/// The file name cargo gives the shared library of `identifier` on this platform.
pub fn library_file_name(identifier: &str) -> String {
    format!("lib{identifier}.so")
}

/// Writes `<out_dir>/<name>.fmu` for model `M` from the shared library `library` (a base name
/// in `binary_dir`): modelDescription.xml, binaries/linux64/<identifier>.so,
/// documentation/index.html and `resources` (name, content) under resources/. A generic
/// binary serves several FMUs: it is copied under each one's identifier. Returns the path.
pub fn package_model<M: Model>(
    config: &M::Config,
    library: &str,
    binary_dir: &Path,
    out_dir: &Path,
    generated_at: Option<String>,
    resources: &[(String, Vec<u8>)],
) -> Result<PathBuf, PackageError> {
    let info = M::info(config);
    let binary = binary_dir.join(library_file_name(library));
    if !binary.is_file() {
        return Err(PackageError::MissingBinary(binary));
    }
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| PackageError::Io { path, source }
    };
    let so = std::fs::read(&binary).map_err(io(&binary))?;
    std::fs::create_dir_all(out_dir).map_err(io(out_dir))?;
    let target = out_dir.join(format!("{}.fmu", info.name));
    let xml = quell_modeldescription::write(&model_description::<M>(config, generated_at));
    let mut entries: Vec<(String, Vec<u8>)> = vec![
        ("modelDescription.xml".into(), xml.into_bytes()),
        (format!("binaries/linux64/{}.so", info.identifier), so),
        (
            "documentation/index.html".into(),
            documentation::<M>(config).into_bytes(),
        ),
    ];
    entries.extend(
        resources
            .iter()
            .map(|(name, data)| (format!("resources/{name}"), data.clone())),
    );
    write_archive(&target, &entries)?;
    Ok(target)
}

/// Writes a zip archive with the given entries (name, content). Binaries are stored, the
/// rest deflated: inflating a shared library of a few MB costs every importer tens of
/// milliseconds per load, more than the whole closed loop of a short case; the archive is
/// about 2.5 times larger for it.
pub fn write_archive(target: &Path, entries: &[(String, Vec<u8>)]) -> Result<(), PackageError> {
    let zip_err = |source| PackageError::Zip {
        path: target.to_path_buf(),
        source,
    };
    let io_err = |source| PackageError::Io {
        path: target.to_path_buf(),
        source,
    };
    let file = std::fs::File::create(target).map_err(io_err)?;
    let mut zip = zip::ZipWriter::new(file);
    let options = zip::write::SimpleFileOptions::default().unix_permissions(0o644);
    for (name, content) in entries {
        let method = if name.starts_with("binaries/") {
            zip::CompressionMethod::Stored
        } else {
            zip::CompressionMethod::Deflated
        };
        zip.start_file(name.as_str(), options.compression_method(method))
            .map_err(zip_err)?;
        zip.write_all(content).map_err(io_err)?;
    }
    zip.finish().map_err(zip_err)?;
    Ok(())
}
