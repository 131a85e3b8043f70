use super::*;

const BEGIN: &str = "    # BEGIN ExecuteInputs";
const END: &str = "    # END ExecuteInputs";

fn openapi_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../openapi.yaml")
}

/// The committed block, as (text before, the schema, text after).
fn split(yaml: &str) -> (&str, Value, &str) {
    let start = yaml
        .find(BEGIN)
        .expect("openapi.yaml marks its ExecuteInputs block");
    let body_start = start + yaml[start..].find('\n').expect("a marker line") + 1;
    let end = yaml
        .find(END)
        .expect("openapi.yaml ends its ExecuteInputs block");
    let body = &yaml[body_start..end];
    let json = body
        .trim_start()
        .strip_prefix("ExecuteInputs:")
        .expect("the block defines ExecuteInputs");
    let schema = serde_json::from_str(json).expect("the block is JSON (a YAML flow node)");
    (&yaml[..body_start], schema, &yaml[end..])
}

/// openapi.yaml's `ExecuteInputs` is the schema derived from `JobInputs`;
/// `UPDATE_OPENAPI=1 cargo test -p wetgrip-service openapi` rewrites it.
#[test]
fn openapi_yaml_carries_the_derived_inputs_schema() {
    let path = openapi_path();
    let yaml = std::fs::read_to_string(&path).expect("openapi.yaml is in the repository");
    let (before, committed, after) = split(&yaml);
    let derived = execute_inputs_schema();
    if committed != derived && std::env::var_os("UPDATE_OPENAPI").is_some() {
        let pretty = serde_json::to_string_pretty(&derived).expect("JSON");
        let indented: String = pretty.lines().map(|l| format!("      {l}\n")).collect();
        std::fs::write(
            &path,
            format!("{before}    ExecuteInputs:\n{indented}{after}"),
        )
        .expect("openapi.yaml is writable");
        return;
    }
    assert_eq!(
        committed, derived,
        "openapi.yaml's ExecuteInputs differs from JobInputs; run UPDATE_OPENAPI=1 cargo test -p wetgrip-service openapi"
    );
    // The served document is the committed one.
    assert_eq!(OPENAPI, yaml);
}

#[test]
fn the_process_description_has_every_input_with_its_default() {
    let inputs = input_descriptions();
    let inputs = inputs.as_object().unwrap();
    let defaults = serde_json::to_value(wetgrip_core::JobInputs::default()).unwrap();
    for (name, default) in defaults.as_object().unwrap() {
        let d = &inputs[name];
        assert_eq!(&d["schema"]["default"], default, "{name}");
        assert_eq!(d["minOccurs"], 0, "{name}");
        assert!(d["title"].as_str().is_some_and(|t| !t.is_empty()), "{name}");
    }
    assert_eq!(inputs["profile"]["minOccurs"], 1);
    assert_eq!(inputs["material"]["schema"]["default"], BUILTIN_MATERIAL);
    assert_eq!(inputs.len(), defaults.as_object().unwrap().len() + 2);
}
