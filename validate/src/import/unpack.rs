//! Safe extraction of an `.fmu` archive into a temporary folder.

use std::io::Read;
use std::path::Path;

/// Size limits for extraction (guards against zip bombs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Largest size of one entry in bytes.
    pub entry_bytes: u64,
    /// Largest total size in bytes.
    pub total_bytes: u64,
    /// Most entries.
    pub entries: usize,
}

impl Default for Limits {
    /// 512 MiB per entry, 2 GiB in all, 100 000 entries.
    fn default() -> Self {
        Self {
            entry_bytes: 512 * 1024 * 1024,
            total_bytes: 2 * 1024 * 1024 * 1024,
            entries: 100_000,
        }
    }
}

/// Why an archive was rejected.
#[derive(Debug, thiserror::Error)]
pub enum UnpackError {
    /// The file could not be opened or read.
    #[error("{0}: {1}")]
    Io(String, std::io::Error),
    /// The file is not a zip archive.
    #[error("{0} is not a valid zip archive: {1}")]
    Zip(String, zip::result::ZipError),
    /// An entry's name escapes the target folder.
    #[error("entry \"{0}\" has an absolute path or '..'; refusing to extract it")]
    UnsafePath(String),
    /// An entry is a symbolic link.
    #[error("entry \"{0}\" is a symbolic link; refusing to extract it")]
    Symlink(String),
    /// An entry or the archive is too large.
    #[error("entry \"{0}\" is larger than the limit ({1} bytes)")]
    TooLarge(String, u64),
    /// Too many entries.
    #[error("archive has {0} entries; the limit is {1}")]
    TooManyEntries(usize, usize),
}

/// Extracts `archive` into `target` with the default [`Limits`].
pub fn unpack(archive: &Path, target: &Path) -> Result<(), UnpackError> {
    unpack_with(archive, target, Limits::default())
}

/// Extracts `archive` into `target`, refusing absolute paths, '..', symbolic links and
/// entries beyond `limits` (sizes are enforced on the bytes actually inflated, not on the
/// sizes the headers claim).
pub fn unpack_with(archive: &Path, target: &Path, limits: Limits) -> Result<(), UnpackError> {
    let label = archive.display().to_string();
    let file = std::fs::File::open(archive).map_err(|e| UnpackError::Io(label.clone(), e))?;
    let mut zip = zip::ZipArchive::new(file).map_err(|e| UnpackError::Zip(label.clone(), e))?;
    if zip.len() > limits.entries {
        return Err(UnpackError::TooManyEntries(zip.len(), limits.entries));
    }
    let mut total = 0u64;
    for i in 0..zip.len() {
        let mut entry = zip
            .by_index(i)
            .map_err(|e| UnpackError::Zip(label.clone(), e))?;
        let name = entry
            .name()
            .map_err(|e| UnpackError::Zip(label.clone(), e))?
            .to_string();
        let is_link = entry
            .unix_mode()
            .is_some_and(|mode| mode & 0o170000 == 0o120000);
        if is_link {
            return Err(UnpackError::Symlink(name));
        }
        let Some(relative) = entry.enclosed_name() else {
            return Err(UnpackError::UnsafePath(name));
        };
        if name.starts_with('/') || name.starts_with('\\') || name.contains("..") {
            return Err(UnpackError::UnsafePath(name));
        }
        let path = target.join(relative);
        if entry.is_dir() {
            std::fs::create_dir_all(&path).map_err(|e| UnpackError::Io(name.clone(), e))?;
            continue;
        }
        if entry.size() > limits.entry_bytes {
            return Err(UnpackError::TooLarge(name, limits.entry_bytes));
        }
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| UnpackError::Io(name.clone(), e))?;
        }
        let mut bytes = Vec::new();
        (&mut entry)
            .take(limits.entry_bytes + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| UnpackError::Io(name.clone(), e))?;
        if bytes.len() as u64 > limits.entry_bytes {
            return Err(UnpackError::TooLarge(name, limits.entry_bytes));
        }
        total += bytes.len() as u64;
        if total > limits.total_bytes {
            return Err(UnpackError::TooLarge(label, limits.total_bytes));
        }
        std::fs::write(&path, &bytes).map_err(|e| UnpackError::Io(name.clone(), e))?;
    }
    Ok(())
}
