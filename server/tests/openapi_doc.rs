//! The OpenAPI document (`GET /api/openapi.json`) against the router and the
//! OpenAPI 3.1 specification: every endpoint the server routes is described, every
//! path parameter is declared, every operation lists its error answers with the error
//! body, the access rule is the one the server applies, and `openapi-spec-validator`
//! (PyPI, installed by scripts/setup.sh) accepts the document.

use std::collections::BTreeSet;

use serde_json::Value;
use server::serve::openapi::document_json;
use server::serve::{endpoints, guard};

/// The methods an OpenAPI path item can hold.
const METHODS: [&str; 8] = [
    "get", "put", "post", "delete", "options", "head", "patch", "trace",
];

/// Every (method, path) of the document's operations.
fn operations(doc: &Value) -> Vec<(String, String, &Value)> {
    let paths = doc["paths"].as_object().expect("the document has paths");
    let mut out = Vec::new();
    for (path, item) in paths {
        for method in METHODS {
            if let Some(op) = item.get(method) {
                out.push((method.to_owned(), path.clone(), op));
            }
        }
    }
    out
}

#[test]
fn the_document_describes_exactly_the_routed_endpoints() {
    let doc = document_json();
    let routed: BTreeSet<(String, String)> = endpoints()
        .iter()
        .map(|e| (e.verb.name().to_owned(), e.full_path()))
        .collect();
    let described: BTreeSet<(String, String)> = operations(&doc)
        .into_iter()
        .map(|(m, p, _)| (m, p))
        .collect();
    let undescribed: Vec<_> = routed.difference(&described).collect();
    assert!(
        undescribed.is_empty(),
        "routed but not in the document: {undescribed:?}"
    );
    let unrouted: Vec<_> = described.difference(&routed).collect();
    assert!(
        unrouted.is_empty(),
        "in the document but not routed: {unrouted:?}"
    );
    assert_eq!(
        routed.len(),
        endpoints().len(),
        "an endpoint is listed twice"
    );
}

/// The `{name}` segments of a templated path.
fn template_names(path: &str) -> Vec<&str> {
    path.split('/')
        .filter_map(|seg| seg.strip_prefix('{').and_then(|s| s.strip_suffix('}')))
        .collect()
}

#[test]
fn every_path_parameter_is_declared_with_a_type_and_a_description() {
    let doc = document_json();
    for (method, path, op) in operations(&doc) {
        let declared: Vec<&Value> = op["parameters"]
            .as_array()
            .map(|p| p.iter().filter(|p| p["in"] == "path").collect())
            .unwrap_or_default();
        let names: BTreeSet<&str> = declared.iter().filter_map(|p| p["name"].as_str()).collect();
        let wanted: BTreeSet<&str> = template_names(&path).into_iter().collect();
        assert_eq!(names, wanted, "{method} {path}: path parameters");
        for p in declared {
            assert_eq!(p["required"], true, "{method} {path}: {p}");
            assert!(p["schema"]["type"].is_string(), "{method} {path}: {p}");
            assert!(p["description"].is_string(), "{method} {path}: {p}");
        }
    }
}

#[test]
fn every_operation_lists_the_refusals_it_can_meet_with_the_error_body() {
    let doc = document_json();
    assert!(doc["components"]["schemas"]["ErrorBody"].is_object());
    for (method, path, op) in operations(&doc) {
        let responses = op["responses"].as_object().expect("responses");
        let mut wanted = vec!["403", "408", "421"];
        if !path.starts_with("/api/share/") && path != "/api/status" && path != "/api/openapi.json"
        {
            wanted.push("401");
        }
        if path.contains('{') {
            wanted.extend(["400", "404"]);
        }
        if op.get("requestBody").is_some() {
            wanted.extend(["400", "413"]);
            if guard::needs_json(&path) {
                wanted.push("415");
            }
        }
        for status in wanted {
            assert!(
                responses.contains_key(status),
                "{method} {path}: no {status}"
            );
        }
        for (status, r) in responses {
            let refusal = status.starts_with('4') || status.starts_with('5');
            if refusal {
                assert_eq!(
                    r["content"]["application/json"]["schema"]["$ref"],
                    "#/components/schemas/ErrorBody",
                    "{method} {path} {status}"
                );
            }
        }
    }
    let status_of = |method: &str, path: &str| -> Vec<String> {
        doc["paths"][path][method]["responses"]
            .as_object()
            .map(|r| r.keys().cloned().collect())
            .unwrap_or_default()
    };
    // The answers of the handlers themselves (not the middleware's).
    for (method, path, status) in [
        ("post", "/api/runs", "409"),
        ("post", "/api/runs", "422"),
        ("post", "/api/runs", "429"),
        ("post", "/api/jobs", "409"),
        ("post", "/api/jobs", "429"),
        ("post", "/api/runs/{id}/stop", "409"),
        ("post", "/api/runs/{id}/estop", "503"),
        ("post", "/api/stages", "409"),
        ("post", "/api/stages", "422"),
        ("get", "/api/comparison", "409"),
    ] {
        assert!(
            status_of(method, path).iter().any(|s| s == status),
            "{method} {path}: no {status}"
        );
    }
}

#[test]
fn the_token_is_optional_on_loopback_and_never_asked_on_the_public_paths() {
    let doc = document_json();
    assert_eq!(doc["security"], serde_json::json!([{}, {"bearer": []}]));
    let scheme = &doc["components"]["securitySchemes"]["bearer"];
    assert_eq!(scheme["scheme"], "bearer");
    let rule = scheme["description"].as_str().expect("a description");
    assert!(
        rule.contains("loopback") && rule.contains("--require-token"),
        "{rule}"
    );
    for (method, path, op) in operations(&doc) {
        let public =
            path == "/api/status" || path == "/api/openapi.json" || path.starts_with("/api/share/");
        if public {
            assert_eq!(op["security"], serde_json::json!([{}]), "{method} {path}");
        } else {
            assert!(op.get("security").is_none(), "{method} {path}");
        }
    }
}

#[test]
fn the_bodies_carry_the_bounds_the_server_enforces() {
    let doc = document_json();
    let schemas = &doc["components"]["schemas"];
    for body in ["StageIn", "ModelIn", "ConfigIn", "AcceptIn"] {
        let name = &schemas[body]["properties"]["name"];
        assert_eq!(name["minLength"], 1, "{body}: {name}");
        assert_eq!(name["maxLength"], 100, "{body}: {name}");
        assert!(name["pattern"].is_string(), "{body}: {name}");
        assert_eq!(
            schemas[body]["additionalProperties"], false,
            "{body} refuses unknown fields"
        );
    }
    let run = &schemas["RunIn"]["properties"]["duration_s"];
    assert_eq!(run["exclusiveMinimum"], 0.0, "{run}");
    assert_eq!(run["maximum"], 3600.0, "{run}");
    assert_eq!(
        schemas["ModelIn"]["properties"]["model"]["$ref"],
        "#/components/schemas/ModelDocument"
    );
    assert_eq!(
        schemas["ConfigIn"]["properties"]["config"]["$ref"],
        "#/components/schemas/ControllerDocument"
    );
    assert_eq!(
        schemas["ModelDocument"]["properties"]["format"]["const"],
        "piezolab.model/1"
    );
    // The documents' own references point at components that exist.
    let text = doc.to_string();
    for r in text.split("\"$ref\":\"").skip(1) {
        let target = &r[..r.find('"').expect("a closing quote")];
        let name = target
            .strip_prefix("#/components/schemas/")
            .unwrap_or_else(|| panic!("a reference outside the components: {target}"));
        assert!(schemas[name].is_object(), "{target} is not in the document");
    }
}

#[test]
fn openapi_spec_validator_accepts_the_document() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let file = dir.path().join("openapi.json");
    std::fs::write(&file, document_json().to_string()).expect("writing the document");
    let out = std::process::Command::new("python3")
        .args(["-m", "openapi_spec_validator"])
        .arg(&file)
        .output()
        .expect("python3 runs (scripts/setup.sh installs openapi-spec-validator)");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    // Its message quotes the whole document after the error: the head is enough.
    let head: String = text.chars().take(1500).collect();
    assert!(
        out.status.success(),
        "openapi-spec-validator refuses the document (is it installed? scripts/setup.sh):\n{head}"
    );
    assert!(text.contains("OK"), "{text}");
}
