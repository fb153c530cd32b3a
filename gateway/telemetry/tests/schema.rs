//! The JSON Schema of every key, checked in under `gateway/telemetry/schema/<key>.json` (`/` in a
//! key as `-`), is generated from the payload structs of [`ehps_telemetry::schema`]; this test fails
//! when a checked-in file differs from what the structs generate, or when a file there belongs to
//! no key. Regenerate with `UPDATE_GOLDEN=1 cargo test -p ehps-telemetry --test schema`.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use ehps_telemetry::schema::Key;

const REGENERATE: &str = "UPDATE_GOLDEN=1 cargo test -p ehps-telemetry --test schema";

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("schema")
}

fn generated(key: Key) -> String {
    serde_json::to_string_pretty(&key.json_schema()).unwrap() + "\n"
}

#[test]
fn checked_in_schemas_match_the_structs() {
    let dir = dir();
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::create_dir_all(&dir).unwrap();
        for key in Key::ALL {
            std::fs::write(dir.join(key.schema_file()), generated(key)).unwrap();
        }
        return;
    }
    let stale: Vec<String> = Key::ALL
        .into_iter()
        .filter(|key| std::fs::read_to_string(dir.join(key.schema_file())).unwrap_or_default() != generated(*key))
        .map(|key| key.schema_file())
        .collect();
    assert!(
        stale.is_empty(),
        "{} in {} do not match what the payload structs generate; run {REGENERATE}",
        stale.join(", "),
        dir.display()
    );
}

#[test]
fn every_schema_file_belongs_to_a_key() {
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        return; // the other test is writing them
    }
    let known: Vec<String> = Key::ALL.map(Key::schema_file).to_vec();
    let strays: Vec<String> = std::fs::read_dir(dir())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|name| !known.contains(name))
        .collect();
    assert!(strays.is_empty(), "{strays:?} in {} belong to no key: remove them", dir().display());
}

/// The schemas are strict enough to catch something: every field required, closed objects closed.
#[test]
fn schemas_require_every_field_and_close_their_objects() {
    for key in Key::ALL {
        let schema = serde_json::to_value(key.json_schema()).unwrap();
        if key == Key::Raw {
            assert_eq!(schema["type"], "string");
            assert!(schema["pattern"].is_string(), "{schema}");
            continue;
        }
        let mut objects = vec![schema.clone()];
        if let Some(defs) = schema["$defs"].as_object() {
            objects.extend(defs.values().cloned());
        }
        for object in objects {
            let properties = object["properties"].as_object().unwrap();
            let mut required: Vec<&str> =
                object["required"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
            let mut names: Vec<&str> = properties.keys().map(String::as_str).collect();
            required.sort_unstable();
            names.sort_unstable();
            assert_eq!(required, names, "{key:?}: every field required");
            assert_eq!(object["additionalProperties"], false, "{key:?}: {object}");
            for (name, property) in properties {
                assert!(property["description"].is_string(), "{key:?}.{name} is documented");
            }
        }
    }
}
