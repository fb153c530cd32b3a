//! Every way a map can be wrong is one `SensorMapError` whose message names the thing to fix.
#![allow(clippy::unwrap_used)]

use ehps_sensor_map::{SensorMap, SensorMapError};

const MESSAGES: &str = r#"
BO_ 2566868994 P: 8 S
 SG_ CRC : 0|8@1+ (1,0) [0|255] "" S
 SG_ Counter : 8|4@1+ (1,0) [0|15] "" S
 SG_ Hi : 12|4@1+ (1,0) [0|15] "" S
 SG_ Byte1 : 8|8@1+ (1,0) [0|255] "" S
 SG_ Scaled : 0|8@1+ (2,0) [0|255] "" S
 SG_ CrcM : 7|8@0+ (1,0) [0|255] "" S
 SG_ X : 16|16@1+ (1,0) [0|0] "um" S
 SG_ A : 32|16@1+ (0.01,0) [0|400] "bar" S
 SG_ B : 48|16@1+ (0.01,0) [0|400] "bar" S
 SG_ Over : 4|16@1+ (1,0) [0|0] "bar" S

BO_ 2566868995 Mux: 8 S
 SG_ Sel M : 0|8@1+ (1,0) [0|0] "" S
 SG_ Q m0 : 8|16@1+ (1,0) [0|0] "bar" S
 SG_ Plain : 24|16@1+ (1,0) [0|0] "bar" S

BO_ 2566868996 Wide: 16 S
 SG_ W : 0|16@1+ (1,0) [0|0] "bar" S

BO_ 2566868997 Short: 2 S
 SG_ Long : 0|32@1+ (1,0) [0|0] "bar" S
 SG_ Half : 0|16@1- (1,0) [0|0] "bar" S
 SG_ Zero : 0|16@1- (0,0) [0|0] "bar" S

BO_ 2566868998 Other: 8 S
 SG_ Y : 0|16@1+ (1,0) [0|0] "bar" S
 SG_ Z : 16|16@1+ (1,0) [0|0] "bar" S
"#;

const ATTRIBUTES: &str = r#"
BA_DEF_ BO_ "E2EDataIDList" STRING ;
BA_DEF_DEF_ "E2EDataIDList" "";
BA_ "E2EDataIDList" BO_ 2566868994 "00 01 02 03 04 05 06 07 08 09 0A 0B 0C 0D 0E 0F";
BA_ "E2EDataIDList" BO_ 2566868998 "00 01 02 03 04 05 06 07 08 09 0A 0B 0C 0D 0E";
SIG_VALTYPE_ 2566868997 Half : 1;
"#;

fn dbc_with(extra: &str) -> String {
    format!("VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: S\n{MESSAGES}{extra}\n{ATTRIBUTES}")
}

const MAP: &str = r#"dbc = "errors.dbc"
[position]
message = "P"
signal = "X"
[p1]
message = "P"
signal = "A"
[p2]
message = "P"
signal = "B"
[messages.P]
timeout_s = 0.01
[messages.P.e2e]
profile = "autosar_p02"
crc_signal = "CRC"
counter_signal = "Counter"
"#;

fn parse(map: &str, dbc: &str) -> Result<SensorMap, SensorMapError> {
    SensorMap::parse(map, dbc, "test-map.toml")
}

/// The error for `map` over the base DBC plus `extra`, with its message.
fn err_with(map: &str, extra: &str) -> (SensorMapError, String) {
    let e = parse(map, &dbc_with(extra)).expect_err("the map must be refused");
    let text = e.to_string();
    (e, text)
}

fn err(map: &str) -> (SensorMapError, String) {
    err_with(map, "")
}

fn contains_all(text: &str, parts: &[&str]) {
    for p in parts {
        assert!(text.contains(p), "{text:?} does not name {p:?}");
    }
}

#[test]
fn the_base_map_is_fine() {
    let map = parse(MAP, &dbc_with("")).unwrap();
    assert_eq!(map.messages().count(), 1);
    assert_eq!(map.origin(), "test-map.toml");
    assert_eq!(map.dbc(), "errors.dbc");
}

#[test]
fn toml_syntax_unknown_keys_and_missing_keys() {
    for (map, parts) in [
        (MAP.replace("[p2]", "[p2"), vec!["test-map.toml", "line"]),
        (format!("colour = \"red\"\n{MAP}"), vec!["test-map.toml", "unknown field `colour`", "expected one of `dbc`"]),
        (MAP.replace("signal = \"B\"", "signal = \"B\"\nunits = \"bar\""), vec!["unknown field `units`"]),
        (MAP.replace("timeout_s", "timeout"), vec!["unknown field `timeout`"]),
        (MAP.replace("counter_signal", "counter"), vec!["unknown field `counter`"]),
        (MAP.replace("[p2]\nmessage = \"P\"\nsignal = \"B\"\n", ""), vec!["missing field `p2`"]),
        (MAP.replace("timeout_s = 0.01", "timeout_s = \"fast\""), vec!["timeout_s"]),
    ] {
        let (e, text) = err(&map);
        assert!(matches!(e, SensorMapError::MapSyntax { .. }), "{e:?}");
        contains_all(&text, &parts);
    }
}

#[test]
fn a_dbc_that_does_not_parse_is_named() {
    let e = parse(MAP, "VERSION \"\"\nBO_ nonsense\n").unwrap_err();
    assert!(matches!(e, SensorMapError::DbcSyntax { .. }), "{e:?}");
    contains_all(&e.to_string(), &["DBC errors.dbc does not parse"]);
}

#[test]
fn unknown_and_ambiguous_messages() {
    let (e, text) = err(&MAP.replace("message = \"P\"\nsignal = \"A\"", "message = \"Nope\"\nsignal = \"A\""));
    assert!(matches!(e, SensorMapError::UnknownMessage { .. }));
    contains_all(&text, &["p1", "\"Nope\"", "errors.dbc"]);
    let (e, text) = err(&format!("{MAP}[messages.Ghost]\ntimeout_s = 1\n"));
    assert!(matches!(e, SensorMapError::UnknownMessage { .. }));
    contains_all(&text, &["messages.Ghost", "\"Ghost\""]);
    let (e, text) = err_with(
        &MAP.replace("message = \"P\"\nsignal = \"B\"", "message = \"Other\"\nsignal = \"Y\""),
        "\nBO_ 2566869000 Other: 2 S\n SG_ Y : 0|16@1+ (1,0) [0|0] \"bar\" S\n",
    );
    assert!(matches!(e, SensorMapError::AmbiguousMessage { .. }), "{e:?}");
    contains_all(&text, &["\"Other\"", "more than once"]);
}

#[test]
fn unknown_signals() {
    let (e, text) = err(&MAP.replace("signal = \"X\"", "signal = \"Stroke\""));
    assert!(matches!(e, SensorMapError::UnknownSignal { .. }));
    contains_all(&text, &["position", "\"Stroke\"", "message P", "errors.dbc"]);
    let (e, text) = err(&MAP.replace("crc_signal = \"CRC\"", "crc_signal = \"Checksum\""));
    assert!(matches!(e, SensorMapError::UnknownSignal { .. }));
    contains_all(&text, &["messages.P.e2e.crc_signal", "\"Checksum\""]);
}

fn roles_in(message: &str, position: &str, p1: &str, p2: &str) -> String {
    format!(
        "dbc = \"errors.dbc\"\n[position]\nmessage = \"{message}\"\nsignal = \"{position}\"\n\
         [p1]\nmessage = \"{message}\"\nsignal = \"{p1}\"\n[p2]\nmessage = \"P\"\nsignal = \"{p2}\"\n"
    )
}

#[test]
fn multiplexed_signals_are_refused() {
    let (e, text) =
        err(&roles_in("Mux", "Plain", "Q", "B").replace("signal = \"Plain\"", "signal = \"Plain\"\nscale = 1.0"));
    assert!(matches!(e, SensorMapError::Multiplexed { .. }), "{e:?}");
    contains_all(&text, &["p1", "Mux.Q", "m0", "not supported"]);
    let (e, text) = err(&roles_in("Mux", "Sel", "Plain", "B"));
    assert!(matches!(e, SensorMapError::Multiplexed { .. }), "{e:?}");
    contains_all(&text, &["position", "Mux.Sel", "multiplexor"]);
    // a plain signal of a multiplexed message is fine
    let ok =
        roles_in("Mux", "Plain", "Plain", "B").replacen("signal = \"Plain\"", "signal = \"Plain\"\nscale = 1.0", 1);
    assert!(matches!(err(&ok).0, SensorMapError::DuplicateSignal { .. }), "only the duplicate is wrong");
}

#[test]
fn signals_and_messages_that_cannot_be_read() {
    let (e, text) =
        err(&roles_in("Short", "Long", "A", "B").replace("signal = \"Long\"", "signal = \"Long\"\nscale = 1.0"));
    assert!(matches!(e, SensorMapError::UnsupportedSignal { .. }), "{e:?}");
    contains_all(&text, &["position", "Short.Long", "runs past the message's 2 bytes"]);
    let (e, text) =
        err(&roles_in("Short", "Half", "A", "B").replace("signal = \"Half\"", "signal = \"Half\"\nscale = 1.0"));
    assert!(matches!(e, SensorMapError::UnsupportedSignal { .. }), "{e:?}");
    contains_all(&text, &["Short.Half", "float32", "32 bits, not 16"]);
    let (e, text) =
        err(&roles_in("Short", "Zero", "A", "B").replace("signal = \"Zero\"", "signal = \"Zero\"\nscale = 1.0"));
    assert!(matches!(e, SensorMapError::UnsupportedSignal { .. }), "{e:?}");
    contains_all(&text, &["Short.Zero", "factor"]);
    let (e, text) = err(&roles_in("Wide", "W", "A", "B").replace("signal = \"W\"", "signal = \"W\"\nscale = 1.0"));
    assert!(matches!(e, SensorMapError::UnsupportedMessage { .. }), "{e:?}");
    contains_all(&text, &["message Wide", "16 bytes", "at most 8"]);
}

#[test]
fn bad_identifiers() {
    let (e, text) = err_with(
        &roles_in("Big", "V", "A", "B").replace("signal = \"V\"", "signal = \"V\"\nscale = 1.0"),
        "\nBO_ 4096 Big: 2 S\n SG_ V : 0|16@1+ (1,0) [0|0] \"\" S\n",
    );
    assert!(matches!(e, SensorMapError::BadId { .. }), "{e:?}");
    contains_all(&text, &["message Big", "4096 (0x1000)", "above 0x7FF", "bit 31", "2147487744"]);
    let (e, text) = err_with(
        &MAP.replacen("message = \"P\"\nsignal = \"X\"", "message = \"Twin\"\nsignal = \"V\"\nscale = 1.0", 1),
        "\nBO_ 2566868994 Twin: 2 S\n SG_ V : 0|16@1+ (1,0) [0|0] \"\" S\n",
    );
    assert!(matches!(e, SensorMapError::BadId { .. }), "{e:?}");
    contains_all(&text, &["message P", "0x18FF5002", "also message Twin's"]);
    let e = SensorMap::native_at(0x800).unwrap_err();
    contains_all(&e.to_string(), &["message Sensors", "0x800", "11 bits"]);
    let e = SensorMap::native().with_message_id("Sensors", 0x2000_0000, true).unwrap_err();
    contains_all(&e.to_string(), &["29 bits"]);
    let e = SensorMap::native().with_message_id("Nope", 1, false).unwrap_err();
    assert!(matches!(e, SensorMapError::UnknownMessage { .. }));
}

#[test]
fn units_that_do_not_convert_name_role_message_signal_and_unit() {
    // p1 on the position signal: a duplicate too, but its unit is found first
    let (e, text) = err(&MAP.replace("signal = \"A\"", "signal = \"X\""));
    assert!(matches!(e, SensorMapError::UnitNotConvertible { .. }), "{e:?}");
    contains_all(&text, &["p1 (P.X)", "unit \"um\"", "not a pressure unit", "bar", "psi", "`scale`"]);
    let (e, text) = err(&roles_in("Other", "Y", "Z", "B"));
    assert!(matches!(e, SensorMapError::UnitNotConvertible { .. }), "{e:?}");
    contains_all(&text, &["position (Other.Y)", "unit \"bar\"", "not a length unit", "mm"]);
    let (e, text) = err(&roles_in("P", "Hi", "A", "B"));
    contains_all(&text, &["position (P.Hi)", "unit \"\""]);
    assert!(matches!(e, SensorMapError::UnitNotConvertible { .. }), "{e:?}");
}

#[test]
fn bad_scale_and_offset() {
    for (replace, parts) in [
        ("scale = 0.0", vec!["p2", "scale = 0", "other than 0"]),
        ("scale = inf", vec!["p2", "scale = inf"]),
        ("offset = nan", vec!["p2", "offset = NaN"]),
    ] {
        let (e, text) = err(&MAP.replace("signal = \"B\"", &format!("signal = \"B\"\n{replace}")));
        assert!(matches!(e, SensorMapError::BadScale { .. }), "{e:?}");
        contains_all(&text, &parts);
    }
}

#[test]
fn a_signal_used_twice() {
    let (e, text) = err(&MAP.replace("signal = \"B\"", "signal = \"A\""));
    assert!(matches!(e, SensorMapError::DuplicateSignal { .. }), "{e:?}");
    contains_all(&text, &["P.A", "by p1 and by p2"]);
    let (e, text) = err(&MAP.replace("counter_signal = \"Counter\"", "counter_signal = \"CRC\""));
    assert!(matches!(e, SensorMapError::DuplicateSignal { .. }), "{e:?}");
    contains_all(&text, &["P.CRC", "crc_signal", "counter_signal"]);
    let (e, text) = err(&MAP.replace("signal = \"A\"", "signal = \"Over\""));
    assert!(matches!(e, SensorMapError::E2eLayout { .. }), "{e:?}");
    contains_all(&text, &["[messages.P.e2e]", "p1 signal \"Over\" overlaps the CRC"]);
}

#[test]
fn settings_for_a_message_no_role_uses() {
    let (e, text) = err(&format!("{MAP}[messages.Other]\ntimeout_s = 1\n"));
    assert!(matches!(e, SensorMapError::UnusedMessage { .. }), "{e:?}");
    contains_all(&text, &["[messages.Other]", "no role"]);
}

#[test]
fn e2e_profile_and_layout() {
    let (e, text) = err(&MAP.replace("autosar_p02", "autosar_p05"));
    assert!(matches!(e, SensorMapError::UnknownE2eProfile { .. }), "{e:?}");
    contains_all(&text, &["[messages.P.e2e]", "\"autosar_p05\"", "autosar_p02"]);
    for (key, signal, parts) in [
        ("crc_signal", "Hi", vec!["crc_signal \"Hi\"", "byte 0"]),
        ("crc_signal", "Scaled", vec!["crc_signal \"Scaled\"", "factor 1"]),
        ("counter_signal", "Hi", vec!["counter_signal \"Hi\"", "low nibble of byte 1"]),
        ("counter_signal", "Byte1", vec!["counter_signal \"Byte1\"", "4 bits"]),
    ] {
        let map = MAP.replace(
            &format!("{key} = \"{}\"", if key == "crc_signal" { "CRC" } else { "Counter" }),
            &format!("{key} = \"{signal}\""),
        );
        let (e, text) = err(&map);
        assert!(matches!(e, SensorMapError::E2eLayout { .. }), "{key} {signal}: {e:?}");
        contains_all(&text, &parts);
        contains_all(&text, &["[messages.P.e2e]", "profile 2"]);
    }
    // the CRC byte written in Motorola order is the same byte: fine
    let map = MAP.replace("crc_signal = \"CRC\"", "crc_signal = \"CrcM\"");
    assert!(parse(&map, &dbc_with("")).is_ok());
}

#[test]
fn bad_data_id_lists() {
    let with =
        |list: &str| MAP.replace("counter_signal = \"Counter\"", &format!("counter_signal = \"Counter\"\n{list}"));
    for (map, parts) in [
        (with("data_id_list = [1, 2, 3]"), vec!["data_id_list has 3 entries", "16"]),
        (with(&format!("data_id_list = [{}256]", "1, ".repeat(15))), vec!["data_id_list[15] = 256", "not a byte"]),
        (with(&format!("data_id_list = [{}-1]", "1, ".repeat(15))), vec!["data_id_list[15] = -1"]),
    ] {
        let (e, text) = err(&map);
        assert!(matches!(e, SensorMapError::BadDataIdList { .. }), "{e:?}");
        contains_all(&text, &["[messages.P.e2e]", "bad data ID list"]);
        contains_all(&text, &parts);
    }
    // an explicit list replaces the DBC's
    let ok = with(&format!("data_id_list = [{}0xFF]", "0x10, ".repeat(15)));
    let map = parse(&ok, &dbc_with("")).unwrap();
    assert_eq!(map.messages().next().unwrap().e2e.unwrap().data_id_list[15], 0xFF);
    // none in the DBC, or a bad one there
    let e2e_on = |name: &str| {
        format!(
            "{}[messages.{name}.e2e]\nprofile = \"autosar_p02\"\ncrc_signal = \"CRC\"\ncounter_signal = \"Counter\"\n",
            roles_in(name, "X", "A", "B").replace("message = \"P\"", &format!("message = \"{name}\""))
        )
    };
    let copy = |name: &str, id: u32| {
        MESSAGES.split("\nBO_ 2566868995").next().unwrap().replace("BO_ 2566868994 P:", &format!("BO_ {id} {name}:"))
    };
    let (e, text) = err_with(&e2e_on("Bare"), &copy("Bare", 2_566_869_100));
    assert!(matches!(e, SensorMapError::BadDataIdList { .. }), "{e:?}");
    contains_all(&text, &["[messages.Bare.e2e]", "no data_id_list in the map", "E2EDataIDList", "BO_ 2566869100"]);
    let e = parse(&e2e_on("P"), &dbc_with("").replace("0E 0F\"", "0E 0G\"")).unwrap_err();
    contains_all(&e.to_string(), &["[messages.P.e2e]", "\"0G\" is not a hex byte"]);
    let e = parse(&e2e_on("P"), &dbc_with("").replace("0E 0F\"", "0E\"")).unwrap_err();
    contains_all(&e.to_string(), &["E2EDataIDList", "has 15 entries"]);
}

#[test]
fn bad_max_delta_counter() {
    for v in ["0", "16", "-3"] {
        let (e, text) = err(&MAP.replace(
            "counter_signal = \"Counter\"",
            &format!("counter_signal = \"Counter\"\nmax_delta_counter = {v}"),
        ));
        assert!(matches!(e, SensorMapError::BadMaxDeltaCounter { .. }), "{e:?}");
        contains_all(&text, &["[messages.P.e2e]", &format!("max_delta_counter = {v}"), "1..=15"]);
    }
    let ok = MAP.replace("counter_signal = \"Counter\"", "counter_signal = \"Counter\"\nmax_delta_counter = 15");
    assert_eq!(parse(&ok, &dbc_with("")).unwrap().messages().next().unwrap().e2e.unwrap().max_delta_counter, 15);
}

#[test]
fn bad_timeouts() {
    for v in ["0", "-0.5", "nan", "inf", "1e-9", "7200"] {
        let (e, text) = err(&MAP.replace("timeout_s = 0.01", &format!("timeout_s = {v}")));
        assert!(matches!(e, SensorMapError::BadTimeout { .. }), "{v}: {e:?}");
        contains_all(&text, &["[messages.P]", "timeout_s"]);
    }
    let ok = MAP.replace("timeout_s = 0.01", "timeout_s = 2");
    assert_eq!(parse(&ok, &dbc_with("")).unwrap().messages().next().unwrap().timeout_us, Some(2_000_000));
}

#[test]
fn files_that_cannot_be_read_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.toml");
    let e = SensorMap::load(&missing).unwrap_err();
    assert!(matches!(e, SensorMapError::Io { .. }));
    contains_all(&e.to_string(), &["cannot read", "nope.toml"]);
    std::fs::write(dir.path().join("map.toml"), MAP).unwrap();
    let e = SensorMap::load(&dir.path().join("map.toml")).unwrap_err();
    contains_all(&e.to_string(), &["cannot read", "errors.dbc"]);
    std::fs::write(dir.path().join("errors.dbc"), dbc_with("")).unwrap();
    assert!(SensorMap::load(&dir.path().join("map.toml")).is_ok());
    std::fs::write(dir.path().join("map.toml"), MAP.replace("[p2]", "[p2")).unwrap();
    let e = SensorMap::load(&dir.path().join("map.toml")).unwrap_err();
    contains_all(&e.to_string(), &["sensor map", "map.toml"]);
}
