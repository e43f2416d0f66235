//! The importer refuses unsafe or broken archives with a clear error and extracts nothing
//! outside its folder.

use quell_validate::import::unpack::{unpack, unpack_with, Limits, UnpackError};
use quell_validate::import::{Fmu, ImportError};
use std::io::Write;
use std::path::Path;

fn archive(path: &Path, entries: &[(&str, &[u8])]) {
    let mut zip = zip::ZipWriter::new(std::fs::File::create(path).unwrap());
    let options = zip::write::SimpleFileOptions::default();
    for (name, data) in entries {
        zip.start_file(*name, options).unwrap();
        zip.write_all(data).unwrap();
    }
    zip.finish().unwrap();
}

#[test]
fn path_traversal_absolute_paths_and_symlinks_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("out");
    std::fs::create_dir(&target).unwrap();
    let a = dir.path().join("a.fmu");
    archive(&a, &[("../evil.txt", b"x")]);
    assert!(matches!(
        unpack(&a, &target),
        Err(UnpackError::UnsafePath(_))
    ));
    assert!(!dir.path().join("evil.txt").exists());
    archive(&a, &[("/tmp/quell-absolute.txt", b"x")]);
    assert!(matches!(
        unpack(&a, &target),
        Err(UnpackError::UnsafePath(_))
    ));
    archive(&a, &[("resources/../../evil.txt", b"x")]);
    assert!(matches!(
        unpack(&a, &target),
        Err(UnpackError::UnsafePath(_))
    ));
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&a).unwrap());
    zip.add_symlink(
        "link",
        "/etc/passwd",
        zip::write::SimpleFileOptions::default(),
    )
    .unwrap();
    zip.finish().unwrap();
    assert!(matches!(unpack(&a, &target), Err(UnpackError::Symlink(_))));
}

#[test]
fn oversized_and_too_many_entries_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("big.fmu");
    let big = vec![0u8; 64 * 1024];
    archive(&a, &[("modelDescription.xml", &big)]);
    let limits = Limits {
        entry_bytes: 1024,
        ..Limits::default()
    };
    assert!(matches!(
        unpack_with(&a, dir.path(), limits),
        Err(UnpackError::TooLarge(..))
    ));
    let limits = Limits {
        total_bytes: 1024,
        ..Limits::default()
    };
    assert!(matches!(
        unpack_with(&a, dir.path(), limits),
        Err(UnpackError::TooLarge(..))
    ));
    archive(&a, &[("a", b"1"), ("b", b"2"), ("c", b"3")]);
    let limits = Limits {
        entries: 2,
        ..Limits::default()
    };
    assert!(matches!(
        unpack_with(&a, dir.path(), limits),
        Err(UnpackError::TooManyEntries(3, 2))
    ));
}

#[test]
fn broken_fmus_give_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("x.fmu");
    std::fs::write(&a, b"this is not a zip file").unwrap();
    let e = Fmu::open(&a).unwrap_err();
    assert!(
        matches!(e, ImportError::Unpack(UnpackError::Zip(..))),
        "{e}"
    );
    archive(&a, &[("readme.txt", b"no description")]);
    let e = Fmu::open(&a).unwrap_err();
    assert!(e.to_string().contains("modelDescription.xml"), "{e}");
    archive(
        &a,
        &[(
            "modelDescription.xml",
            b"<fmiModelDescription fmiVersion=\"2.0\"",
        )],
    );
    assert!(matches!(
        Fmu::open(&a).unwrap_err(),
        ImportError::Description(_)
    ));
    let xml = br#"<fmiModelDescription fmiVersion="2.0" modelName="M" guid="g"><CoSimulation modelIdentifier="m"/><ModelVariables/><ModelStructure/></fmiModelDescription>"#;
    archive(&a, &[("modelDescription.xml", xml)]);
    let e = Fmu::open(&a).unwrap_err();
    assert!(matches!(e, ImportError::NoBinary(..)), "{e}");
    archive(
        &a,
        &[
            ("modelDescription.xml", xml),
            ("binaries/linux64/m.so", b"not an ELF file"),
        ],
    );
    let e = Fmu::open(&a).unwrap_err();
    assert!(matches!(e, ImportError::Load(_)), "{e}");
    let e = Fmu::open(&dir.path().join("missing.fmu")).unwrap_err();
    assert!(e.to_string().contains("missing.fmu"), "{e}");
}
