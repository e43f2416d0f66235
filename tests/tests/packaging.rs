//! The packaged FMUs: archive layout, content-derived GUID, description generated from the
//! declaration and valid by Quell's own rules, documentation naming the thesis section.

use quell_controllers::FopdtImcMdob;
use quell_fmu::describe::{guid, model_description};
use quell_fmu::Model;
use quell_plants::FopdtPlantFmu;
use quell_tests::{controller, fmu_dir, plant};
use std::io::Read;

fn entries(name: &str) -> Vec<String> {
    let file = std::fs::File::open(fmu_dir().join(name)).unwrap();
    let zip = zip::ZipArchive::new(file).unwrap();
    zip.file_names().map(|n| n.unwrap().to_string()).collect()
}

fn read_entry(name: &str, entry: &str) -> String {
    let file = std::fs::File::open(fmu_dir().join(name)).unwrap();
    let mut zip = zip::ZipArchive::new(file).unwrap();
    let mut text = String::new();
    zip.by_name(entry)
        .unwrap()
        .read_to_string(&mut text)
        .unwrap();
    text
}

#[test]
fn archives_hold_description_binary_and_documentation() {
    for (fmu, id) in [
        ("FopdtImcMdob.fmu", "quell_fopdt_imc_mdob"),
        ("FopdtPlant.fmu", "quell_fopdt_plant"),
    ] {
        let names = entries(fmu);
        for expected in [
            "modelDescription.xml".to_string(),
            format!("binaries/linux64/{id}.so"),
            "documentation/index.html".to_string(),
        ] {
            assert!(
                names.contains(&expected),
                "{fmu} lacks {expected}: {names:?}"
            );
        }
    }
}

#[test]
fn binaries_are_stored_and_the_rest_deflated() {
    // Inflating the library cost every load about 20 ms; see quell_fmu::package::write_archive.
    let file = std::fs::File::open(fmu_dir().join("FopdtImcMdob.fmu")).unwrap();
    let mut zip = zip::ZipArchive::new(file).unwrap();
    for i in 0..zip.len() {
        let entry = zip.by_index(i).unwrap();
        let name = entry.name().unwrap().to_string();
        let want = if name.starts_with("binaries/") {
            zip::CompressionMethod::Stored
        } else {
            zip::CompressionMethod::Deflated
        };
        assert_eq!(entry.compression(), want, "{name}");
    }
}

#[test]
fn the_description_is_the_declaration_and_is_valid() {
    let c = controller();
    assert!(c.problems.is_empty(), "{:?}", c.problems);
    assert!(plant().problems.is_empty());
    let mut packaged = c.description.clone();
    packaged.generation_date_and_time = None;
    assert_eq!(packaged, model_description::<FopdtImcMdob>(&(), None));
    let names: Vec<String> = c
        .description
        .model_variables
        .variables
        .iter()
        .map(|v| v.name.clone())
        .collect();
    let declared: Vec<String> = FopdtImcMdob::variables(&())
        .into_iter()
        .map(|v| v.name)
        .collect();
    assert_eq!(names, declared);
    let cs = c.description.co_simulation.as_ref().unwrap();
    assert!(
        cs.can_handle_variable_communication_step_size
            && cs.can_get_and_set_fmu_state
            && cs.can_serialize_fmu_state
    );
    assert!(!cs.provides_directional_derivative);
    assert!(cs.can_interpolate_inputs && cs.max_output_derivative_order == 1);
}

#[test]
fn the_guid_is_derived_from_the_content() {
    assert_eq!(guid::<FopdtImcMdob>(&()), guid::<FopdtImcMdob>(&()));
    assert_ne!(guid::<FopdtImcMdob>(&()), guid::<FopdtPlantFmu>(&()));
    assert_eq!(controller().description.guid, guid::<FopdtImcMdob>(&()));
    assert!(guid::<FopdtImcMdob>(&()).starts_with('{') && guid::<FopdtImcMdob>(&()).len() == 38);
}

#[test]
fn documentation_names_the_thesis_section_and_every_variable() {
    let html = read_entry("FopdtImcMdob.fmu", "documentation/index.html");
    assert!(html.contains("§4.3"));
    for v in FopdtImcMdob::variables(&()) {
        assert!(
            html.contains(&format!("<code>{}</code>", v.name)),
            "{}",
            v.name
        );
    }
}
