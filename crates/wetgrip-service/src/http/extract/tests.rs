use super::*;

#[derive(Debug, Deserialize, PartialEq)]
struct Q {
    #[serde(default, deserialize_with = "finite")]
    x_mm: Option<f64>,
    name: Option<String>,
}

#[test]
fn decodes_percent_escapes_and_plus() {
    let q: Q = parse_query("name=a%20b+c&x_mm=1.5&other=ignored").unwrap();
    assert_eq!(
        q,
        Q {
            x_mm: Some(1.5),
            name: Some("a b c".into())
        }
    );
    let q: Q = parse_query("").unwrap();
    assert_eq!(
        q,
        Q {
            x_mm: None,
            name: None
        }
    );
}

#[test]
fn a_bad_number_names_its_parameter() {
    for bad in ["abc", "inf", "NaN", ""] {
        match parse_query::<Q>(&format!("x_mm={bad}")) {
            Err(AppError::Invalid { field, detail }) => {
                assert_eq!(field, "x_mm");
                assert!(detail.contains("not a finite number"), "{detail}");
                assert!(detail.contains(&format!("'{bad}'")), "{detail}");
            }
            other => panic!("{bad}: {other:?}"),
        }
    }
}
