//! Safe extraction of an `.fmu` archive into a temporary folder.

use std::io::Read;
use std::path::Path;

/// Largest size of one archive entry (a guard against zip bombs).
pub const MAX_ENTRY_BYTES: u64 = 512 * 1024 * 1024;
/// Largest total size of all entries.
pub const MAX_TOTAL_BYTES: u64 = 2 * 1024 * 1024 * 1024;
/// Most entries an archive may have.
pub const MAX_ENTRIES: usize = 100_000;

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
    #[error("archive has {0} entries; the limit is {MAX_ENTRIES}")]
    TooManyEntries(usize),
}

/// Extracts `archive` into `target`, refusing absolute paths, '..', symbolic links and
/// oversized entries (sizes are enforced on the bytes actually inflated, not on the headers).
pub fn unpack(archive: &Path, target: &Path) -> Result<(), UnpackError> {
    let label = archive.display().to_string();
    let file = std::fs::File::open(archive).map_err(|e| UnpackError::Io(label.clone(), e))?;
    let mut zip = zip::ZipArchive::new(file).map_err(|e| UnpackError::Zip(label.clone(), e))?;
    if zip.len() > MAX_ENTRIES {
        return Err(UnpackError::TooManyEntries(zip.len()));
    }
    let mut total = 0u64;
    for i in 0..zip.len() {
        let mut entry = zip.by_index(i).map_err(|e| UnpackError::Zip(label.clone(), e))?;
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
        if entry.size() > MAX_ENTRY_BYTES {
            return Err(UnpackError::TooLarge(name, MAX_ENTRY_BYTES));
        }
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| UnpackError::Io(name.clone(), e))?;
        }
        let mut bytes = Vec::new();
        (&mut entry)
            .take(MAX_ENTRY_BYTES + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| UnpackError::Io(name.clone(), e))?;
        if bytes.len() as u64 > MAX_ENTRY_BYTES {
            return Err(UnpackError::TooLarge(name, MAX_ENTRY_BYTES));
        }
        total += bytes.len() as u64;
        if total > MAX_TOTAL_BYTES {
            return Err(UnpackError::TooLarge(label, MAX_TOTAL_BYTES));
        }
        std::fs::write(&path, &bytes).map_err(|e| UnpackError::Io(name.clone(), e))?;
    }
    Ok(())
}
