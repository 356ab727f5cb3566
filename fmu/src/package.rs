//! The layout of an FMU package, for `ci/fmu` (through `deckland-fmu-files`) and the tests:
//! `modelDescription.xml` generated from the resources, the library under the kind's model
//! identifier, the resource file, and the documentation. Zipping the staged tree makes the FMU.

use std::path::{Path, PathBuf};

use crate::kind::FmuKind;

/// The platform folder under `binaries/`.
pub fn platform(fmi3: bool) -> &'static str {
    if fmi3 { "x86_64-linux" } else { "linux64" }
}

/// The package's file name: `deckland.fmu`, `deckland-ship-fmi3.fmu`, …
pub fn file_name(kind: FmuKind, fmi3: bool) -> String {
    let base = match kind {
        FmuKind::Flight => "deckland".to_string(),
        k => format!("deckland-{}", k.name()),
    };
    format!("{base}{}.fmu", if fmi3 { "-fmi3" } else { "" })
}

/// Stages the package of `kind` in `dir` (emptied first): `resource` becomes
/// `resources/<kind's file>`, the model description is generated from it, `library` is copied
/// as `binaries/<platform>/<identifier>.so`, `readme` (if any) as `documentation/README.md`.
pub fn stage(
    kind: FmuKind,
    fmi3: bool,
    resource: &Path,
    library: &Path,
    readme: Option<&Path>,
    dir: &Path,
) -> Result<(), String> {
    let io = |p: &Path, e: std::io::Error| format!("{}: {e}", p.display());
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|e| io(dir, e))?;
    }
    let bin: PathBuf = dir.join("binaries").join(platform(fmi3));
    let res = dir.join("resources");
    for d in [&bin, &res] {
        std::fs::create_dir_all(d).map_err(|e| io(d, e))?;
    }
    let res_file = res.join(kind.resource_file());
    std::fs::copy(resource, &res_file).map_err(|e| io(resource, e))?;
    let table = kind.table(&res)?;
    let xml = if fmi3 {
        crate::xml::model_description_fmi3(kind, &table)
    } else {
        crate::xml::model_description(kind, &table)
    };
    let md = dir.join("modelDescription.xml");
    std::fs::write(&md, xml).map_err(|e| io(&md, e))?;
    let so = bin.join(format!("{}.so", kind.identifier()));
    std::fs::copy(library, &so).map_err(|e| io(library, e))?;
    if let Some(r) = readme {
        let doc = dir.join("documentation");
        std::fs::create_dir_all(&doc).map_err(|e| io(&doc, e))?;
        std::fs::copy(r, doc.join("README.md")).map_err(|e| io(r, e))?;
    }
    Ok(())
}
