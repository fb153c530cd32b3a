//! The bundled node configurations list every key at its default: parsed, they are the defaults,
//! and no key of the defaults is missing from them (a user reads them as the reference).
#![allow(clippy::unwrap_used)]

use ehps_integration_tests::repo_root;

/// Every dotted key path of a TOML table.
fn keys(value: &toml::Value, prefix: &str, out: &mut Vec<String>) {
    if let toml::Value::Table(t) = value {
        for (k, v) in t {
            let path = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            keys(v, &path, out);
            out.push(path);
        }
    }
}

fn check<T: serde::de::DeserializeOwned + serde::Serialize + Default + PartialEq + std::fmt::Debug>(file: &str) {
    let text = std::fs::read_to_string(repo_root().join(file)).unwrap();
    let parsed: T = toml::from_str(&text).unwrap_or_else(|e| panic!("{file}: {e}"));
    assert_eq!(parsed, T::default(), "{file} differs from the defaults");
    let (mut listed, mut all) = (Vec::new(), Vec::new());
    keys(&toml::from_str::<toml::Value>(&text).unwrap(), "", &mut listed);
    keys(&toml::Value::try_from(T::default()).unwrap(), "", &mut all);
    let missing: Vec<&String> = all.iter().filter(|k| !listed.contains(k)).collect();
    assert!(missing.is_empty(), "{file} does not list {missing:?}");
}

#[test]
fn the_controller_configuration_lists_every_key_at_its_default() {
    check::<ehps_algorithms::node::ControllerNodeConfig>("config/controller-node.toml");
}

#[test]
fn the_plant_configuration_lists_every_key_at_its_default() {
    check::<ehps_plant_model::node::PlantNodeConfig>("config/plant-node.toml");
}

#[test]
fn the_fault_configuration_parses() {
    let text = std::fs::read_to_string(repo_root().join("config/faults.toml")).unwrap();
    let faults: ehps_bus::FaultConfig = toml::from_str(&text).unwrap();
    faults.validate().unwrap();
}

#[test]
fn the_drive_configuration_lists_every_key_at_its_default() {
    check::<ehps_canopen::config::DriveConfig>("config/drive-cia402.toml");
}

#[test]
fn the_shipped_sensor_maps_load() {
    let native = ehps_sensor_map::SensorMap::load(&repo_root().join("config/sensor-map-native.toml")).unwrap();
    assert_eq!(native.messages().map(|m| m.id).collect::<Vec<_>>(), [0x101]);
    let rig = ehps_sensor_map::SensorMap::load(&repo_root().join("config/sensor-map-rig.toml")).unwrap();
    assert!(rig.messages().all(|m| m.extended), "the rig's sensors are 29-bit, off CANopen's identifiers");
}
