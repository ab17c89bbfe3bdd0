//! The tags of the files' internally tagged enums (`kind`, `mode`) must be names: serde
//! also reads a variant's index there (`"kind": 0` as the first kind), which neither the
//! files' formats nor their JSON Schemas allow.

use serde_json::Value;

/// The path (e.g. `controller.shaper.mode`, serde_path_to_error's form) and the value of
/// the first member of the JSON `text` named one of `tags` whose value is not a string.
pub(crate) fn numeric_tag(text: &str, tags: &[&str]) -> Option<(String, String)> {
    let value: Value = serde_json::from_str(text).ok()?;
    find(&value, tags, "")
}

fn find(v: &Value, tags: &[&str], path: &str) -> Option<(String, String)> {
    match v {
        Value::Object(members) => members.iter().find_map(|(key, x)| {
            let here = if path.is_empty() {
                key.clone()
            } else {
                format!("{path}.{key}")
            };
            if tags.contains(&key.as_str()) && !x.is_string() {
                return Some((here, x.to_string()));
            }
            find(x, tags, &here)
        }),
        Value::Array(items) => items
            .iter()
            .enumerate()
            .find_map(|(i, x)| find(x, tags, &format!("{path}[{i}]"))),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_numeric_tag_is_found_with_its_path_and_names_pass() {
        let text =
            r#"{"controller": {"kind": "pi", "shaper": {"mode": 0}}, "list": [{"kind": 1}]}"#;
        assert_eq!(
            numeric_tag(text, &["kind", "mode"]),
            Some(("controller.shaper.mode".to_owned(), "0".to_owned()))
        );
        assert_eq!(
            numeric_tag(r#"{"list": [{"kind": "a"}, {"kind": 1}]}"#, &["kind"]),
            Some(("list[1].kind".to_owned(), "1".to_owned()))
        );
        assert_eq!(
            numeric_tag(r#"{"kind": "mpc", "mode": "x"}"#, &["kind", "mode"]),
            None
        );
    }
}
