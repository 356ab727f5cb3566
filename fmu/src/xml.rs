//! `modelDescription.xml` (FMI 2.0 and 3.0 co-simulation) of each FMU, generated from its
//! variable table.

use std::fmt::Write;

use crate::kind::FmuKind;
use crate::vars::{Causality, Kind, Table};

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The log categories and the default experiment, the same in both versions.
fn log_categories_and_experiment(x: &mut String) {
    let _ = writeln!(x, "  <LogCategories>");
    for (c, d) in [
        ("logStatusError", "errors, call-order violations"),
        ("logStatusWarning", "rejected inputs"),
        ("logEvents", "phase changes"),
    ] {
        let _ = writeln!(x, r#"    <Category name="{c}" description="{d}"/>"#);
    }
    let _ = writeln!(x, "  </LogCategories>");
    let _ = writeln!(
        x,
        r#"  <DefaultExperiment startTime="0" stopTime="30" stepSize="0.005"/>"#
    );
}

/// Causality, variability and `initial` of a table variable (the same in both versions).
fn attributes(v: &crate::vars::Var) -> (&'static str, &'static str, Option<&'static str>) {
    match (v.causality, v.kind) {
        (Causality::Parameter, _) => ("parameter", "fixed", Some("exact")),
        (Causality::Input, Kind::Real) => ("input", "continuous", None),
        (Causality::Input, _) => ("input", "discrete", None),
        (Causality::Output, Kind::Real) => ("output", "continuous", Some("calculated")),
        (Causality::Output, _) => ("output", "discrete", Some("calculated")),
    }
}

/// The FMI 2.0 `modelDescription.xml` of `kind` with table `t`.
pub fn model_description(kind: FmuKind, t: &Table) -> String {
    let (guid, id, what) = (kind.guid(), kind.identifier(), esc(kind.description()));
    let mut x = String::new();
    let _ = writeln!(x, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        x,
        r#"<fmiModelDescription fmiVersion="2.0" modelName="{id}" guid="{guid}" description="{what}" generationTool="deckland-fmu {}" variableNamingConvention="structured" numberOfEventIndicators="0">"#,
        env!("CARGO_PKG_VERSION")
    );
    let _ = writeln!(
        x,
        r#"  <CoSimulation modelIdentifier="{id}" canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false" canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="true" canSerializeFMUstate="false" providesDirectionalDerivative="false"/>"#
    );
    log_categories_and_experiment(&mut x);
    let _ = writeln!(x, "  <ModelVariables>");
    let mut outputs = Vec::new();
    for (i, v) in t.vars.iter().enumerate() {
        let (causality, variability, initial) = attributes(v);
        if v.causality == Causality::Output {
            outputs.push(i + 1);
        }
        let initial = initial.map_or(String::new(), |s| format!(r#" initial="{s}""#));
        let _ = writeln!(
            x,
            r#"    <ScalarVariable name="{}" valueReference="{}" causality="{causality}" variability="{variability}"{initial} description="{}">"#,
            esc(&v.name),
            v.vr,
            esc(&v.description)
        );
        let start = v.start.map(|s| match v.kind {
            Kind::Real => format!(r#" start="{s:?}""#),
            Kind::Integer => format!(r#" start="{}""#, s as i64),
            Kind::Boolean => format!(r#" start="{}""#, s != 0.0),
        });
        let tag = match v.kind {
            Kind::Real => "Real",
            Kind::Integer => "Integer",
            Kind::Boolean => "Boolean",
        };
        let _ = writeln!(x, "      <{tag}{}/>", start.unwrap_or_default());
        let _ = writeln!(x, "    </ScalarVariable>");
    }
    let _ = writeln!(x, "  </ModelVariables>");
    let _ = writeln!(x, "  <ModelStructure>");
    let _ = writeln!(x, "    <Outputs>");
    for i in &outputs {
        let _ = writeln!(x, r#"      <Unknown index="{i}"/>"#);
    }
    let _ = writeln!(x, "    </Outputs>");
    let _ = writeln!(x, "    <InitialUnknowns>");
    for i in &outputs {
        let _ = writeln!(x, r#"      <Unknown index="{i}"/>"#);
    }
    let _ = writeln!(x, "    </InitialUnknowns>");
    let _ = writeln!(x, "  </ModelStructure>");
    let _ = writeln!(x, "</fmiModelDescription>");
    x
}

/// `modelDescription.xml` of the FMI 3.0 co-simulation artifact (value references as
/// [`crate::vars::vr3`] maps them; `time` is the independent variable, 0).
pub fn model_description_fmi3(kind: FmuKind, t: &Table) -> String {
    use crate::vars::vr3;
    let (guid, id, what) = (kind.guid(), kind.identifier(), esc(kind.description()));
    let mut x = String::new();
    let _ = writeln!(x, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        x,
        r#"<fmiModelDescription fmiVersion="3.0" modelName="{id}" instantiationToken="{guid}" description="{what}" generationTool="deckland-fmu {}" variableNamingConvention="structured">"#,
        env!("CARGO_PKG_VERSION")
    );
    let _ = writeln!(
        x,
        r#"  <CoSimulation modelIdentifier="{id}" canHandleVariableCommunicationStepSize="true" canGetAndSetFMUState="true" canSerializeFMUState="false" providesDirectionalDerivatives="false" providesAdjointDerivatives="false" canReturnEarlyAfterIntermediateUpdate="false" hasEventMode="false" providesIntermediateUpdate="false"/>"#
    );
    log_categories_and_experiment(&mut x);
    let _ = writeln!(x, "  <ModelVariables>");
    let _ = writeln!(
        x,
        r#"    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" description="simulation time, s"/>"#
    );
    let mut outputs = Vec::new();
    for v in &t.vars {
        let vr = vr3(v.kind, v.vr);
        let (causality, variability, initial) = attributes(v);
        if v.causality == Causality::Output {
            outputs.push(vr);
        }
        let initial = initial.map_or(String::new(), |s| format!(r#" initial="{s}""#));
        let (tag, start) = match v.kind {
            Kind::Real => ("Float64", v.start.map(|s| format!(r#" start="{s:?}""#))),
            Kind::Integer => (
                "Int32",
                v.start.map(|s| format!(r#" start="{}""#, s as i64)),
            ),
            Kind::Boolean => (
                "Boolean",
                v.start.map(|s| format!(r#" start="{}""#, s != 0.0)),
            ),
        };
        let _ = writeln!(
            x,
            r#"    <{tag} name="{}" valueReference="{vr}" causality="{causality}" variability="{variability}"{initial}{} description="{}"/>"#,
            esc(&v.name),
            start.unwrap_or_default(),
            esc(&v.description)
        );
    }
    let _ = writeln!(x, "  </ModelVariables>");
    let _ = writeln!(x, "  <ModelStructure>");
    for vr in &outputs {
        let _ = writeln!(x, r#"    <Output valueReference="{vr}"/>"#);
    }
    for vr in &outputs {
        let _ = writeln!(x, r#"    <InitialUnknown valueReference="{vr}"/>"#);
    }
    let _ = writeln!(x, "  </ModelStructure>");
    let _ = writeln!(x, "</fmiModelDescription>");
    x
}
