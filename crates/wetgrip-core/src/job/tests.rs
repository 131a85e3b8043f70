use super::*;

#[test]
fn defaults_match_the_chain_settings() {
    // The API-unit defaults convert to the SI defaults (to the last bit
    // or two: 3.3 um / 1e6 is one ulp from the literal 3.3e-6 m).
    let a = serde_json::to_value(JobInputs::default().chain_settings()).unwrap();
    let b = serde_json::to_value(ChainSettings::default()).unwrap();
    let (a, b) = (a.as_object().unwrap(), b.as_object().unwrap());
    assert_eq!(a.len(), b.len());
    for (k, va) in a {
        let vb = &b[k];
        match (va.as_f64(), vb.as_f64()) {
            (Some(x), Some(y)) => assert!((x - y).abs() <= 1e-15 * y.abs(), "{k}: {x} vs {y}"),
            _ => assert_eq!(va, vb, "{k}"),
        }
    }
}

#[test]
fn the_inputs_schema_lists_every_input_with_its_default_and_range() {
    let schema = job_inputs_schema();
    let props = schema["properties"].as_object().unwrap();
    let defaults = serde_json::to_value(JobInputs::default()).unwrap();
    let defaults = defaults.as_object().unwrap();
    assert_eq!(
        props.keys().collect::<Vec<_>>(),
        defaults.keys().collect::<Vec<_>>(),
        "one schema property per input"
    );
    for (name, p) in props {
        assert_eq!(p["default"], defaults[name], "{name}: default");
        assert!(
            p["description"].as_str().is_some_and(|d| !d.is_empty()),
            "{name}: described"
        );
    }
    assert_eq!(schema["additionalProperties"], false);
    // Formats OpenAPI 3.0 does not define are dropped (clients choke on them).
    assert!(props
        .values()
        .all(|p| p.get("format").is_none_or(|f| f == "double")));
    assert_eq!(props["elements"]["maximum"], 10_000_000);
    assert_eq!(props["velocities_m_s"]["maxItems"], 100);
    assert_eq!(props["loading_time_s"]["nullable"], true);
    let rim: Vec<&str> = props["rim"]["oneOf"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["enum"][0].as_str().unwrap())
        .collect();
    assert_eq!(rim, ["load", "displacement"]);
}
