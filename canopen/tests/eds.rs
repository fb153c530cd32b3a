//! `canopen/ehps-drive.eds` describes exactly the emulated drive's object dictionary: every object
//! and sub-index of `drive::od::OBJECTS` is in the EDS with the same name, object type, data
//! type, access, PDO mapping and default (as a fresh `DriveOd` reads it), and every object of
//! the EDS is in the dictionary.
#![allow(clippy::unwrap_used)]

use std::collections::{BTreeMap, BTreeSet};

use ehps_canopen::drive::od::{self, DriveOd, ObjectKind, SubDef, OBJECTS};
use ehps_canopen::sdo::ObjectDictionary;

const EDS: &str = include_str!("../ehps-drive.eds");

type Ini = BTreeMap<String, BTreeMap<String, String>>;

/// INI as CiA 306 writes it: `[section]`, `key=value`, `;` comments.
fn parse(text: &str) -> Ini {
    let mut ini = Ini::new();
    let mut section = None;
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with(';') {
            continue;
        }
        if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            assert!(ini.insert(name.to_string(), BTreeMap::new()).is_none(), "section [{name}] twice");
            section = Some(name.to_string());
            continue;
        }
        let (k, v) = line.split_once('=').unwrap_or_else(|| panic!("line {}: {line:?}", n + 1));
        let s = section.as_ref().unwrap_or_else(|| panic!("line {}: key outside a section", n + 1));
        let old = ini.get_mut(s).unwrap().insert(k.trim().to_string(), v.trim().to_string());
        assert!(old.is_none(), "[{s}] {k} twice");
    }
    ini
}

fn int(v: &str) -> i64 {
    let (neg, v) = v.strip_prefix('-').map_or((false, v), |r| (true, r));
    let x = match v.strip_prefix("0x").or_else(|| v.strip_prefix("0X")) {
        Some(h) => i64::from_str_radix(h, 16).unwrap(),
        None => v.parse().unwrap(),
    };
    if neg {
        -x
    } else {
        x
    }
}

/// An EDS default for `node_id`: `$NODEID+0x180` adds the node-id (CiA 306 §4.6.3.2).
fn eds_default(v: &str, node_id: u8) -> i64 {
    match v.strip_prefix("$NODEID+") {
        Some(rest) => int(rest) + i64::from(node_id),
        None => int(v),
    }
}

fn od_value(od: &DriveOd, index: u16, def: &SubDef) -> i64 {
    let bytes = od.read(index, def.sub).unwrap();
    let raw = bytes.iter().rev().fold(0u64, |acc, b| (acc << 8) | u64::from(*b));
    let bits = bytes.len() * 8;
    if def.data_type.is_signed() {
        ((raw << (64 - bits)) as i64) >> (64 - bits)
    } else {
        raw as i64
    }
}

fn check_entry(section: &BTreeMap<String, String>, name: &str, index: u16, def: &SubDef, node_id: u8) {
    let at = format!("0x{index:04X}:{:02X}", def.sub);
    assert_eq!(section["ParameterName"], def.name, "{at}");
    assert_eq!(int(&section["ObjectType"]), 0x7, "{at}");
    assert_eq!(int(&section["DataType"]), def.data_type as i64, "{at}");
    assert_eq!(section["AccessType"], def.access.eds(), "{at}");
    assert_eq!(section["PDOMapping"] == "1", def.pdo_mappable, "{at}");
    let od = DriveOd::new(node_id);
    let default = &section["DefaultValue"];
    if def.data_type == od::DataType::VisibleString {
        assert_eq!(od.read(index, def.sub).unwrap(), default.as_bytes(), "{at}");
    } else {
        assert_eq!(eds_default(default, node_id), od_value(&od, index, def), "{at} {name} default {default}");
    }
}

#[test]
fn every_object_of_the_dictionary_is_in_the_eds_as_it_is() {
    let ini = parse(EDS);
    for node_id in [4, 0x7F] {
        for o in OBJECTS {
            let key = format!("{:04X}", o.index);
            let section = ini.get(&key).unwrap_or_else(|| panic!("[{key}] missing"));
            assert_eq!(section["ParameterName"], o.name, "0x{key}");
            assert_eq!(int(&section["ObjectType"]), o.kind as i64, "0x{key}");
            if o.kind == ObjectKind::Var {
                check_entry(section, o.name, o.index, &o.subs[0], node_id);
                continue;
            }
            assert_eq!(int(&section["SubNumber"]), o.subs.len() as i64, "0x{key}");
            for s in o.subs {
                let sub_key = format!("{key}sub{:X}", s.sub);
                let section = ini.get(&sub_key).unwrap_or_else(|| panic!("[{sub_key}] missing"));
                check_entry(section, o.name, o.index, s, node_id);
            }
        }
    }
}

#[test]
fn every_object_of_the_eds_is_in_the_dictionary() {
    let ini = parse(EDS);
    let mut listed = BTreeSet::new();
    for name in ["MandatoryObjects", "OptionalObjects", "ManufacturerObjects"] {
        let s = &ini[name];
        let n = int(&s["SupportedObjects"]);
        assert_eq!(s.len() as i64, n + 1, "[{name}] SupportedObjects");
        for i in 1..=n {
            assert!(listed.insert(int(&s[&i.to_string()]) as u16), "listed twice");
        }
    }
    let indexes: BTreeSet<u16> = OBJECTS.iter().map(|o| o.index).collect();
    assert_eq!(listed, indexes, "the object lists");
    assert_eq!(ini["MandatoryObjects"].len(), 4, "0x1000, 0x1001, 0x1018");
    for section in ini.keys() {
        let (index, sub) = match section.split_once("sub") {
            Some((i, s)) => (i, Some(s)),
            None => (section.as_str(), None),
        };
        if index.len() != 4 || !index.chars().all(|c| c.is_ascii_hexdigit()) {
            continue;
        }
        let index = u16::from_str_radix(index, 16).unwrap();
        let o =
            OBJECTS.iter().find(|o| o.index == index).unwrap_or_else(|| panic!("[{section}] not in the dictionary"));
        if let Some(sub) = sub {
            let sub = u8::from_str_radix(sub, 16).unwrap();
            assert!(o.kind != ObjectKind::Var, "[{section}]: a VAR has no sub sections");
            assert!(o.subs.iter().any(|s| s.sub == sub), "[{section}] not in the dictionary");
        }
    }
}

#[test]
fn device_info_matches_the_identity_and_the_pdos() {
    let ini = parse(EDS);
    let info = &ini["DeviceInfo"];
    assert_eq!(int(&info["VendorNumber"]), i64::from(od::VENDOR_ID));
    assert_eq!(int(&info["ProductNumber"]), i64::from(od::PRODUCT_CODE));
    assert_eq!(int(&info["RevisionNumber"]), i64::from(od::REVISION));
    assert_eq!(info["ProductName"], od::DEVICE_NAME);
    assert_eq!(info["Granularity"], "8", "whole bytes, as PdoMapping enforces");
    let rx = od::PDOS.iter().filter(|k| matches!(k, ehps_canopen::pdo::PdoKind::Rpdo(_))).count();
    assert_eq!(int(&info["NrOfRXPDO"]), rx as i64);
    assert_eq!(int(&info["NrOfTXPDO"]), (od::PDOS.len() - rx) as i64);
    assert_eq!(int(&ini["Comments"]["Lines"]), 2);
}
