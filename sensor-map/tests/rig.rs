//! The example rig map (two 29-bit messages, Intel and Motorola, E2E on the pressures, timeouts),
//! sample assembly, timeouts, identifier formats and unit conversion.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use ehps_protocol::e2e::p02_crc;
use ehps_protocol::{CanFrame, FrameClass, Sensors};
use ehps_sensor_map::{Role, Roles, SensorMap};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn rig() -> SensorMap {
    SensorMap::load(&root().join("config/sensor-map-rig.toml")).unwrap()
}

const RIG_IDS: [u8; 16] =
    [0xC0, 0xC6, 0xC5, 0xC3, 0xCA, 0xCC, 0xCF, 0xC9, 0xE1, 0xE7, 0xE4, 0xE2, 0xEB, 0xED, 0xEE, 0xE8];

fn s(x_m: f64, p1_pa: f64, p2_pa: f64) -> Sensors {
    Sensors { x_m, p1_pa, p2_pa }
}

fn frames(encoder: &mut ehps_sensor_map::SensorEncoder, sensors: Sensors) -> Vec<CanFrame> {
    let mut out = Vec::new();
    encoder.encode(&sensors, &mut out).unwrap();
    out
}

#[test]
fn the_rig_map_lists_two_extended_messages_with_timeouts_and_e2e() {
    let map = rig();
    let m: Vec<_> = map.messages().collect();
    assert_eq!(m.len(), 2);
    assert_eq!((&*m[0].name, m[0].id, m[0].extended, m[0].size), ("RigPosition", 0x18FF_5001, true, 8));
    assert_eq!((&*m[1].name, m[1].id, m[1].extended, m[1].size), ("RigPressures", 0x18FF_5002, true, 8));
    assert_eq!((m[0].timeout_us, m[1].timeout_us), (Some(10_000), Some(10_000)));
    assert!(m[0].e2e.is_none());
    let e2e = m[1].e2e.unwrap();
    assert_eq!((e2e.data_id_list, e2e.max_delta_counter), (RIG_IDS, 3));
    for info in &m {
        assert!(info.id > 0x7FF, "the rig avoids the 11-bit range entirely");
    }
    let b = map.binding(Role::Position);
    assert_eq!(
        (&*b.message, b.signal.as_str(), b.unit.as_str(), b.scale, b.offset),
        ("RigPosition", "CylPosition", "um", 1e-6, 0.0)
    );
    assert_eq!(map.binding(Role::P2).scale, 1e5);
}

#[test]
fn rig_frames_have_the_vendor_layout() {
    let map = rig();
    let mut encoder = map.encoder();
    let f = frames(&mut encoder, s(0.123_456, 12.34e5, 56.78e5));
    // position: 123456 µm, 32-bit Intel
    assert_eq!(f[0].data(), &[0x40, 0xE2, 0x01, 0x00, 0, 0, 0, 0]);
    // pressures: Motorola, 1234 = 0x04D2 in bytes 2..4, 5678 = 0x162E in bytes 4..6, counter 0
    let p = f[1].data();
    assert_eq!(&p[1..], &[0x00, 0x04, 0xD2, 0x16, 0x2E, 0x00, 0x00]);
    assert_eq!(p[0], p02_crc(&RIG_IDS, p));
    // the counter runs on, the CRC follows
    let f2 = frames(&mut encoder, s(0.123_456, 12.34e5, 56.78e5));
    assert_eq!(f2[1].data()[1], 0x01);
    assert_eq!(f2[1].data()[0], p02_crc(&RIG_IDS, f2[1].data()));
    // negative positions are two's complement
    let f3 = frames(&mut encoder, s(-0.000_002, 1e5, 1e5));
    assert_eq!(&f3[0].data()[..4], &[0xFE, 0xFF, 0xFF, 0xFF]);
}

#[test]
fn position_and_pressures_in_two_messages_make_one_sample() {
    let map = rig();
    let mut encoder = map.encoder();
    let mut decoder = map.decoder();
    let f = frames(&mut encoder, s(0.25, 1.5e5, 2.5e5));
    let u = decoder.on_frame(100, &f[0]).unwrap().unwrap();
    assert_eq!(
        (&*u.message, u.roles, u.class()),
        ("RigPosition", Roles { position: true, p1: false, p2: false }, FrameClass::Ok)
    );
    assert!(decoder.take_sample().is_none(), "pressures missing");
    let u = decoder.on_frame(250, &f[1]).unwrap().unwrap();
    assert_eq!(u.roles, Roles { position: false, p1: true, p2: true });
    let sample = decoder.take_sample().unwrap();
    assert_eq!(sample.t_us, 250);
    assert_eq!(sample.lost_frames, 0);
    assert!((sample.sensors.x_m - 0.25).abs() < 1e-12);
    assert!((sample.sensors.p1_pa - 1.5e5).abs() < 1e-6 && (sample.sensors.p2_pa - 2.5e5).abs() < 1e-6);
    assert!(decoder.take_sample().is_none(), "taken");
    // the next: pressures first, then the position; a second pressure frame before the position
    // updates the values
    let g = frames(&mut encoder, s(0.26, 1.6e5, 2.6e5));
    let h = frames(&mut encoder, s(0.27, 1.7e5, 2.7e5));
    decoder.on_frame(1_000, &g[1]).unwrap().unwrap();
    decoder.on_frame(1_100, &h[1]).unwrap().unwrap();
    assert!(decoder.take_sample().is_none());
    decoder.on_frame(1_200, &g[0]).unwrap().unwrap();
    let sample = decoder.take_sample().unwrap();
    assert_eq!(sample.t_us, 1_200);
    assert!((sample.sensors.x_m - 0.26).abs() < 1e-12 && (sample.sensors.p1_pa - 1.7e5).abs() < 1e-6);
}

#[test]
fn lost_frames_are_the_most_over_the_messages_of_a_sample() {
    let map = rig();
    let mut encoder = map.encoder();
    let mut decoder = map.decoder();
    let first = frames(&mut encoder, s(0.1, 2e5, 2e5));
    decoder.on_frame(0, &first[0]).unwrap().unwrap();
    decoder.on_frame(0, &first[1]).unwrap().unwrap();
    decoder.take_sample().unwrap();
    frames(&mut encoder, s(0.1, 2e5, 2e5)); // lost
    frames(&mut encoder, s(0.1, 2e5, 2e5)); // lost
    let f = frames(&mut encoder, s(0.1, 2e5, 2e5));
    let u = decoder.on_frame(10, &f[1]).unwrap().unwrap();
    assert_eq!((u.lost_frames, u.class()), (2, FrameClass::LostFrames));
    decoder.on_frame(11, &f[0]).unwrap().unwrap(); // the position message has no counter
    assert_eq!(decoder.take_sample().unwrap().lost_frames, 2);
    // a repeated pressure frame is rejected and does not count as fresh
    let r = decoder.on_frame(12, &f[1]).unwrap().unwrap_err();
    assert_eq!(r.class, FrameClass::RepeatedCounter);
    assert!(r.to_string().starts_with("RigPressures: counter 3 repeated"), "{r}");
    decoder.on_frame(13, &f[0]).unwrap().unwrap();
    assert!(decoder.take_sample().is_none());
}

#[test]
fn rig_frames_are_checked_for_length_crc_and_range() {
    let map = rig();
    let mut encoder = map.encoder();
    let mut decoder = map.decoder();
    let f = frames(&mut encoder, s(0.1, 2e5, 2e5));
    let short = f[0].with_data(&f[0].data()[..7]).unwrap();
    assert_eq!(decoder.on_frame(0, &short).unwrap().unwrap_err().class, FrameClass::WrongLength);
    let mut data = *f[1].padded();
    data[3] ^= 0x10;
    let bad = f[1].with_data(&data).unwrap();
    let r = decoder.on_frame(0, &bad).unwrap().unwrap_err();
    assert_eq!(r.class, FrameClass::BadCrc);
    // 500 bar under a valid CRC: outside the DBC's [0, 400]
    let mut data = *f[1].padded();
    data[2..4].copy_from_slice(&50_000u16.to_be_bytes());
    data[0] = p02_crc(&RIG_IDS, &data);
    let r = decoder.on_frame(0, &f[1].with_data(&data).unwrap()).unwrap().unwrap_err();
    assert_eq!(r.class, FrameClass::OutOfRange);
    assert!(r.reason.contains("PressureA = 500 is outside [0, 400]"), "{}", r.reason);
    // a position beyond the DBC's range
    let mut data = *f[0].padded();
    data[..4].copy_from_slice(&2_000_000i32.to_le_bytes());
    let r = decoder.on_frame(0, &f[0].with_data(&data).unwrap()).unwrap().unwrap_err();
    assert_eq!(r.class, FrameClass::OutOfRange);
    // the same identifier as an 11-bit frame does not exist; as another 29-bit one it is not ours
    assert!(decoder.on_frame(0, &CanFrame::new_extended(0x18FF_5003, f[0].data()).unwrap()).is_none());
    // nothing of that was used
    assert!(decoder.on_frame(0, &f[0]).unwrap().is_ok() && decoder.on_frame(0, &f[1]).unwrap().is_ok());
    assert!(decoder.take_sample().is_some());
}

#[test]
fn the_encoder_saturates_instead_of_failing() {
    let map = rig();
    let mut encoder = map.encoder();
    let mut decoder = map.decoder();
    for (input, want) in [
        (s(5.0, 1e9, -1e9), s(1.1, 400e5, 0.0)),
        (s(-5.0, f64::NAN, f64::INFINITY), s(-0.1, 0.0, 400e5)),
        (s(f64::NAN, 1e5, 1e5), s(0.0, 1e5, 1e5)),
    ] {
        for f in frames(&mut encoder, input) {
            assert!(decoder.on_frame(0, &f).unwrap().is_ok());
        }
        let got = decoder.take_sample().unwrap().sensors;
        assert!((got.x_m - want.x_m).abs() < 1e-12, "{got:?} vs {want:?}");
        assert!((got.p1_pa - want.p1_pa).abs() < 1e-6 && (got.p2_pa - want.p2_pa).abs() < 1e-6, "{got:?}");
    }
}

#[test]
fn timeouts_are_reported_once_per_lapse_and_end_with_the_next_frame() {
    let map = rig();
    let mut encoder = map.encoder();
    let mut decoder = map.decoder();
    assert_eq!(decoder.poll(1_000_000), None, "the clock starts at the first poll");
    assert_eq!(decoder.poll(1_010_000), None, "10 ms is not yet more than 10 ms");
    let t = decoder.poll(1_010_001).unwrap();
    assert_eq!((&*t.message, t.timeout_us, t.silent_us), ("RigPosition", 10_000, 10_001));
    assert_eq!(&*decoder.poll(1_010_001).unwrap().message, "RigPressures");
    assert_eq!(decoder.poll(1_020_000), None, "once per lapse");
    let f = frames(&mut encoder, s(0.1, 2e5, 2e5));
    decoder.on_frame(1_030_000, &f[0]).unwrap().unwrap();
    assert_eq!(decoder.poll(1_035_000), None, "the position lapse ended, the pressures' is reported");
    assert_eq!(decoder.poll(1_040_000), None);
    assert_eq!(&*decoder.poll(1_040_001).unwrap().message, "RigPosition");
    // a rejected frame does not end a lapse
    decoder.on_frame(1_041_000, &f[0].with_data(&[0; 3]).unwrap()).unwrap().unwrap_err();
    assert_eq!(decoder.poll(1_060_000), None);
    // reset: all over again
    decoder.reset();
    assert_eq!(decoder.poll(2_000_000), None);
    assert!(decoder.poll(2_010_001).is_some());
    // the native map has no timeouts
    let mut native = SensorMap::native().decoder();
    assert_eq!(native.poll(0), None);
    assert_eq!(native.poll(u64::MAX), None);
}

const TWO_FORMATS_DBC: &str = r#"VERSION ""

NS_ :

BS_:

BU_: S

BO_ 257 Std: 2 S
 SG_ X : 0|16@1+ (1,0) [0|0] "um" S

BO_ 2147483905 Ext: 4 S
 SG_ A : 0|16@1+ (1,0) [0|0] "mbar" S
 SG_ B : 16|16@1+ (1,0) [0|0] "mbar" S
"#;

const TWO_FORMATS_MAP: &str = r#"
dbc = "two.dbc"
[position]
message = "Std"
signal = "X"
[p1]
message = "Ext"
signal = "A"
[p2]
message = "Ext"
signal = "B"
"#;

#[test]
fn a_standard_and_an_extended_frame_of_one_number_are_different_messages() {
    let map = SensorMap::parse(TWO_FORMATS_MAP, TWO_FORMATS_DBC, "two").unwrap();
    let ids: Vec<(u32, bool)> = map.messages().map(|m| (m.id, m.extended)).collect();
    assert_eq!(ids, [(0x101, false), (0x101, true)]);
    let mut encoder = map.encoder();
    let f = frames(&mut encoder, s(0.000_5, 1_000.0, 2_000.0));
    assert_eq!((f[0].is_extended(), f[0].data()), (false, &[0xF4, 0x01][..]));
    assert_eq!((f[1].is_extended(), f[1].data()), (true, &[10, 0, 20, 0][..]));
    let mut decoder = map.decoder();
    assert!(map.is_mine(&f[0]) && map.is_mine(&f[1]));
    assert_eq!(decoder.on_frame(0, &f[1]).unwrap().unwrap().roles, Roles { position: false, p1: true, p2: true });
    assert_eq!(decoder.on_frame(0, &f[0]).unwrap().unwrap().roles, Roles { position: true, p1: false, p2: false });
    assert_eq!(decoder.take_sample().unwrap().sensors, s(0.000_5, 1_000.0, 2_000.0));
    // the 2-byte standard payload under the extended identifier is a wrong length for `Ext`
    let swapped = CanFrame::new_extended(0x101, f[0].data()).unwrap();
    assert_eq!(decoder.on_frame(0, &swapped).unwrap().unwrap_err().class, FrameClass::WrongLength);
    // the native map (standard 0x101) ignores the extended one
    assert!(SensorMap::native().decoder().on_frame(0, &f[1]).is_none());
    // an unprotected frame longer than the DBC's size is read as far as the size
    let long = CanFrame::new(0x101, &[0xF4, 0x01, 0xAA]).unwrap();
    assert!(decoder.on_frame(0, &long).unwrap().is_ok());
    // moving a message onto the other's identifier is refused
    assert!(map.with_message_id("Std", 0x101, true).unwrap_err().to_string().contains("also message Ext's"));
    let moved = map.with_message_id("Std", 0x1234_5678, true).unwrap();
    assert_eq!(moved.messages().next().unwrap().id, 0x1234_5678);
}

fn units_dbc(position_unit: &str, pressure_unit: &str) -> String {
    format!(
        "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: S\n\nBO_ 2566868992 U: 8 S\n \
         SG_ X : 0|32@1- (0.5,0) [0|0] \"{position_unit}\" S\n \
         SG_ A : 32|16@1+ (0.5,0) [0|0] \"{pressure_unit}\" S\n \
         SG_ B : 48|16@1+ (0.5,0) [0|0] \"{pressure_unit}\" S\n"
    )
}

const UNITS_MAP: &str = "dbc = \"u.dbc\"\n[position]\nmessage = \"U\"\nsignal = \"X\"\n\
    [p1]\nmessage = \"U\"\nsignal = \"A\"\n[p2]\nmessage = \"U\"\nsignal = \"B\"\n";

/// Decodes raw 1000 (physical 500 in the DBC unit) in every signal.
fn decode_units(map_text: &str, dbc: &str) -> Sensors {
    let map = SensorMap::parse(map_text, dbc, "units").unwrap();
    let mut data = [0u8; 8];
    data[..4].copy_from_slice(&1000i32.to_le_bytes());
    data[4..6].copy_from_slice(&1000u16.to_le_bytes());
    data[6..8].copy_from_slice(&1000u16.to_le_bytes());
    let mut decoder = map.decoder();
    decoder.on_frame(0, &CanFrame::new_extended(0x18FF_5000, &data).unwrap()).unwrap().unwrap();
    decoder.take_sample().unwrap().sensors
}

#[test]
fn units_convert_to_si() {
    for (unit, metres) in [("m", 500.0), ("mm", 0.5), ("um", 500e-6), ("µm", 500e-6), ("μm", 500e-6)] {
        let got = decode_units(UNITS_MAP, &units_dbc(unit, "bar")).x_m;
        assert!((got - metres).abs() <= 1e-15 * metres.abs().max(1.0), "{unit}: {got}");
    }
    for (unit, pa) in [
        ("Pa", 500.0),
        ("kPa", 500e3),
        ("MPa", 500e6),
        ("bar", 500e5),
        ("mbar", 500e2),
        ("psi", 500.0 * 6_894.757_293_168_361),
    ] {
        let got = decode_units(UNITS_MAP, &units_dbc("mm", unit));
        assert!((got.p1_pa - pa).abs() <= 1e-9 * pa && (got.p2_pa - pa).abs() <= 1e-9 * pa, "{unit}: {got:?}");
    }
    // a gauge sensor: offset makes it absolute; a DBC without units: scale
    let gauge = UNITS_MAP.replace("signal = \"A\"\n", "signal = \"A\"\noffset = 1.01325e5\n");
    let got = decode_units(&gauge, &units_dbc("mm", "bar"));
    assert_eq!((got.p1_pa, got.p2_pa), (500e5 + 1.01325e5, 500e5));
    let scaled = UNITS_MAP
        .replace("signal = \"X\"\n", "signal = \"X\"\nscale = 0.001\noffset = 0.01\n")
        .replace("signal = \"A\"\n", "signal = \"A\"\nscale = 1.0\n")
        .replace("signal = \"B\"\n", "signal = \"B\"\nscale = 2.0\n");
    let got = decode_units(&scaled, &units_dbc("", ""));
    assert!((got.x_m - 0.51).abs() < 1e-15, "{got:?}");
    assert_eq!((got.p1_pa, got.p2_pa), (500.0, 1000.0));
    // the encoder inverts the same conversion
    let map = SensorMap::parse(&gauge, &units_dbc("mm", "bar"), "gauge").unwrap();
    let mut out = Vec::new();
    map.encoder().encode(&s(0.5, 500e5 + 1.01325e5, 500e5), &mut out).unwrap();
    assert_eq!(out[0].data(), &[0xE8, 0x03, 0, 0, 0xE8, 0x03, 0xE8, 0x03]);
}

#[test]
fn float_signals_decode_and_nan_is_out_of_range() {
    let dbc = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: S\n\nBO_ 2566868992 F: 8 S\n \
        SG_ X : 0|32@1- (1,0) [0|0] \"m\" S\n SG_ A : 32|32@1- (1,0) [0|0] \"bar\" S\n\n\
        BO_ 2566868993 G: 8 S\n SG_ B : 7|64@0- (1,0) [0|100] \"MPa\" S\n\n\
        SIG_VALTYPE_ 2566868992 X : 1;\nSIG_VALTYPE_ 2566868992 A : 1;\nSIG_VALTYPE_ 2566868993 B : 2;\n";
    let map_text = "dbc = \"f.dbc\"\n[position]\nmessage = \"F\"\nsignal = \"X\"\n\
        [p1]\nmessage = \"F\"\nsignal = \"A\"\n[p2]\nmessage = \"G\"\nsignal = \"B\"\n";
    let map = SensorMap::parse(map_text, dbc, "floats").unwrap();
    let mut data = [0u8; 8];
    data[..4].copy_from_slice(&0.375f32.to_le_bytes());
    data[4..].copy_from_slice(&12.5f32.to_le_bytes());
    let mut decoder = map.decoder();
    decoder.on_frame(0, &CanFrame::new_extended(0x18FF_5000, &data).unwrap()).unwrap().unwrap();
    let g = CanFrame::new_extended(0x18FF_5001, &1.25f64.to_be_bytes()).unwrap();
    decoder.on_frame(0, &g).unwrap().unwrap();
    assert_eq!(decoder.take_sample().unwrap().sensors, s(0.375, 12.5e5, 1.25e6));
    let nan = CanFrame::new_extended(0x18FF_5001, &f64::NAN.to_be_bytes()).unwrap();
    assert_eq!(decoder.on_frame(0, &nan).unwrap().unwrap_err().class, FrameClass::OutOfRange);
    let big = CanFrame::new_extended(0x18FF_5001, &101.0f64.to_be_bytes()).unwrap();
    assert_eq!(decoder.on_frame(0, &big).unwrap().unwrap_err().class, FrameClass::OutOfRange);
    // encode saturates the float64 to its DBC range, the float32 to f32
    let mut out = Vec::new();
    map.encoder().encode(&s(1e300, 2e5, 1e12), &mut out).unwrap();
    assert_eq!(f32::from_le_bytes(out[0].data()[..4].try_into().unwrap()), f32::MAX);
    assert_eq!(f64::from_be_bytes(out[1].data().try_into().unwrap()), 100.0);
}

#[test]
fn load_resolves_the_dbc_next_to_the_map_and_reads_cp1252() {
    let dir = tempfile::tempdir().unwrap();
    let dbc = units_dbc("\u{b5}m", "bar").replace('\u{b5}', "\u{fffd}");
    // write the DBC as cp1252 (µ = 0xB5), as DBC tools do
    let bytes: Vec<u8> = dbc.chars().map(|c| if c == '\u{fffd}' { 0xB5 } else { c as u8 }).collect();
    std::fs::create_dir(dir.path().join("dbc")).unwrap();
    std::fs::write(dir.path().join("dbc/u.dbc"), bytes).unwrap();
    std::fs::write(dir.path().join("map.toml"), UNITS_MAP.replace("u.dbc", "dbc/u.dbc")).unwrap();
    let map = SensorMap::load(&dir.path().join("map.toml")).unwrap();
    assert_eq!(map.binding(Role::Position).unit, "µm");
    assert_eq!(map.binding(Role::Position).scale, 1e-6);
    assert!(map.dbc().ends_with("u.dbc"));
}
