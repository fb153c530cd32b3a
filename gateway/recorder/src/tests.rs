//! The recorder into a `Cursor<Vec<u8>>`, read back with the `mcap` crate's reader.

use std::io::Cursor;

use ehps_telemetry::gateway::sequence_attachment;
use ehps_telemetry::schema::{CommandPayload, Payload, SensorsPayload};

use super::*;

const T0_NS: u64 = 1_797_226_637_000_000_000;

fn sensors(t_s: f64, x_m: f64) -> String {
    Payload::Sensors(SensorsPayload { t_s, counter: Some(3), x_m, p1_pa: 2.0e6, p2_pa: 1.5e6, lost_frames: 0 })
        .to_text()
}

fn command(t_s: f64) -> String {
    Payload::Command(CommandPayload { t_s, counter: 1, speed_rad_s: 12.5, enable: true, lost_frames: 0 }).to_text()
}

fn status(t_s: f64) -> String {
    format!(r#"{{"t_s":{t_s},"node":"plant","state":"running","trip_cause":"none","fault_code":0,"faults":[]}}"#)
}

/// Feeds (key expression, payload, sequence) samples 1 ms apart and returns the finished file.
fn record(samples: &[(&str, String, Option<u64>)]) -> (Vec<u8>, Stats, Vec<Outcome>) {
    let mut recorder = Recorder::new(Cursor::new(Vec::new())).unwrap();
    let mut outcomes = Vec::new();
    for (i, (key_expr, payload, seq)) in samples.iter().enumerate() {
        let attachment = seq.map(sequence_attachment);
        let incoming = Incoming {
            key_expr,
            payload: payload.as_bytes(),
            attachment: attachment.as_ref().map(|a| &a[..]),
            receive_time_ns: T0_NS + i as u64 * 1_000_000,
            zenoh_time_ns: None,
        };
        outcomes.push(recorder.record(&incoming).unwrap());
    }
    let (cursor, stats) = recorder.finish().unwrap();
    (cursor.into_inner(), stats, outcomes)
}

fn messages(file: &[u8]) -> Vec<mcap::Message<'static>> {
    mcap::MessageStream::new(file).unwrap().map(|m| m.unwrap().into_owned()).collect()
}

trait IntoOwned {
    fn into_owned(self) -> mcap::Message<'static>;
}

impl IntoOwned for mcap::Message<'_> {
    fn into_owned(self) -> mcap::Message<'static> {
        let channel = &*self.channel;
        let schema = channel.schema.as_ref().map(|s| {
            std::sync::Arc::new(mcap::Schema {
                id: s.id,
                name: s.name.clone(),
                encoding: s.encoding.clone(),
                data: std::borrow::Cow::Owned(s.data.to_vec()),
            })
        });
        mcap::Message {
            channel: std::sync::Arc::new(mcap::Channel {
                id: channel.id,
                topic: channel.topic.clone(),
                schema,
                message_encoding: channel.message_encoding.clone(),
                metadata: channel.metadata.clone(),
            }),
            sequence: self.sequence,
            log_time: self.log_time,
            publish_time: self.publish_time,
            data: std::borrow::Cow::Owned(self.data.into_owned()),
        }
    }
}

fn scripted() -> Vec<(&'static str, String, Option<u64>)> {
    vec![
        ("ehps/rig/sensors", sensors(1_797_226_637.5, 0.25), Some(7)),
        ("ehps/rig/command", command(1_797_226_637.5), Some(0)),
        ("ehps/rig/raw", "(1797226637.307213) vcan0 101#0011223344556677".into(), Some(41)),
        ("ehps/rig/alive/gateway", String::new(), None),
        ("ehps/rig/sensors", sensors(1_797_226_637.501, 0.2501), Some(8)),
        ("ehps/rig/status/plant", status(1_797_226_637.6), Some(2)),
        ("ehps/rig/sensors", sensors(1_797_226_637.504, 0.2504), Some(11)),
        ("ehps/other/sensors", sensors(1_797_226_637.7, 0.1), Some(0)),
        ("ehps/rig/sensors", "not json".into(), Some(12)),
        ("ehps/rig/raw", "(1797226637.308000) vcan0 100#R".into(), Some(42)),
        ("ehps/rig/raw", "(1797226637.309000) vcan0 12345678#AB".into(), Some(43)),
        ("elsewhere/rig/sensors", sensors(1.0, 0.1), Some(0)),
        ("ehps/rig/command", command(1_797_226_637.6), None),
    ]
}

#[test]
fn channels_schemas_and_counts_read_back() {
    let (file, stats, outcomes) = record(&scripted());
    let summary = mcap::Summary::read(&file).unwrap().expect("a summary section");
    let mut topics: Vec<(String, String, String, String)> = summary
        .channels
        .values()
        .map(|c| {
            let s = c.schema.as_ref().expect("every channel has a schema");
            (c.topic.clone(), c.message_encoding.clone(), s.name.clone(), s.encoding.clone())
        })
        .collect();
    topics.sort();
    let expect = |t: &str, s: &str| (t.to_string(), "json".to_string(), s.to_string(), "jsonschema".to_string());
    assert_eq!(
        topics,
        [
            expect("ehps/other/sensors", "ehps.sensors"),
            expect("ehps/rig/command", "ehps.command"),
            expect("ehps/rig/raw", "ehps.can_frame"),
            expect("ehps/rig/sensors", "ehps.sensors"),
            expect("ehps/rig/status/plant", "ehps.status.plant"),
        ]
    );
    // one schema record per key, shared by the rigs' channels
    assert_eq!(summary.schemas.len(), 4);
    let stats_record = summary.stats.expect("statistics");
    assert_eq!((stats_record.message_count, stats_record.channel_count, stats_record.schema_count), (9, 5, 4));
    assert!(!summary.chunk_indexes.is_empty(), "indexed, so a viewer can seek");
    assert_eq!(stats.messages(), 9);
    assert_eq!(stats.skipped.get(&Skipped::UnknownKey), Some(&2));
    assert_eq!(stats.skipped.get(&Skipped::BadJson), Some(&1));
    assert_eq!(stats.skipped.get(&Skipped::BadCandump), Some(&1));
    let sensors = &stats.topics["ehps/rig/sensors"];
    assert_eq!((sensors.messages, sensors.lost, sensors.last_sequence), (3, 2, Some(11)));
    assert_eq!(stats.topics["ehps/rig/command"].without_sequence, 1);
    assert!(matches!(outcomes[3], Outcome::Skipped(Skipped::UnknownKey)));
    assert!(matches!(outcomes[0], Outcome::Written { key: Key::Sensors, sequence: 7, .. }));
}

#[test]
fn messages_carry_sequence_times_and_the_payload() {
    let (file, _, _) = record(&scripted());
    let messages = messages(&file);
    let on = |topic: &str| messages.iter().filter(|m| m.channel.topic == topic).collect::<Vec<_>>();
    let sensor_msgs = on("ehps/rig/sensors");
    assert_eq!(sensor_msgs.iter().map(|m| m.sequence).collect::<Vec<_>>(), [7, 8, 11]);
    // log time = receive time; publish time = the payload's t_s
    assert_eq!(sensor_msgs[0].log_time, T0_NS);
    assert_eq!(sensor_msgs[0].publish_time, 1_797_226_637_500_000_000);
    assert!(sensor_msgs[1].publish_time.abs_diff(1_797_226_637_501_000_000) < 1_000);
    // the payload as received
    assert_eq!(&*sensor_msgs[0].data, sensors(1_797_226_637.5, 0.25).as_bytes());
    let decoded = Payload::decode(Key::Sensors, &sensor_msgs[2].data).unwrap();
    assert!(matches!(decoded, Payload::Sensors(SensorsPayload { x_m, .. }) if x_m == 0.2504));
    // without an attachment: the channel's own count (one command before it)
    let commands = on("ehps/rig/command");
    assert_eq!(commands.iter().map(|m| m.sequence).collect::<Vec<_>>(), [0, 1]);
    // the raw frames as JSON, their stamp exact
    let raw = on("ehps/rig/raw");
    assert_eq!(raw.iter().map(|m| m.sequence).collect::<Vec<_>>(), [41, 43]);
    assert_eq!(raw[0].publish_time, 1_797_226_637_307_213_000);
    let frame: CanFrame = serde_json::from_slice(&raw[0].data).unwrap();
    assert_eq!((frame.id, frame.extended, frame.dlc, frame.interface.as_str()), (0x101, false, 8, "vcan0"));
    assert_eq!(frame.data, [0x00, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77]);
    let frame: CanFrame = serde_json::from_slice(&raw[1].data).unwrap();
    assert_eq!((frame.id, frame.extended, frame.hex.as_str()), (0x1234_5678, true, "AB"));
    // the schema is the key's own, byte for byte what serde_json writes
    let schema = sensor_msgs[0].channel.schema.as_ref().unwrap();
    assert_eq!(&*schema.data, serde_json::to_vec(&Key::Sensors.json_schema()).unwrap().as_slice());
    let schema: serde_json::Value = serde_json::from_slice(&raw[0].channel.schema.as_ref().unwrap().data).unwrap();
    assert_eq!(schema["title"], "CanFrame");
    assert_eq!(schema["additionalProperties"], false);
    // channel metadata
    assert_eq!(sensor_msgs[0].channel.metadata.get("rig").map(String::as_str), Some("rig"));
    assert_eq!(on("ehps/rig/status/plant")[0].channel.metadata.get("key").map(String::as_str), Some("status/plant"));
}

#[test]
fn every_key_has_a_schema_and_the_zenoh_stamp_is_the_fallback() {
    let mut recorder =
        Recorder::with_options(Cursor::new(Vec::new()), RecorderOptions { compress: false, chunk_size: 256 }).unwrap();
    for (i, key) in Key::ALL.into_iter().enumerate() {
        let payload = if key == Key::Raw { "(5.000001) can0 7FF#".to_string() } else { r#"{"x":1}"#.to_string() };
        let seq = sequence_attachment(u64::from(u32::MAX) + 1 + i as u64);
        let incoming = Incoming {
            key_expr: &format!("ehps/r1/{}", key.suffix()),
            payload: payload.as_bytes(),
            attachment: Some(&seq),
            receive_time_ns: 10,
            zenoh_time_ns: Some(7),
        };
        assert!(matches!(recorder.record(&incoming).unwrap(), Outcome::Written { .. }), "{key:?}");
    }
    recorder.write_metadata("ehps", BTreeMap::from([("rig".to_string(), "r1".to_string())])).unwrap();
    let (cursor, stats) = recorder.finish().unwrap();
    let file = cursor.into_inner();
    assert_eq!(stats.topics.len(), Key::COUNT);
    let summary = mcap::Summary::read(&file).unwrap().unwrap();
    let mut names: Vec<String> = summary.schemas.values().map(|s| s.name.clone()).collect();
    names.sort();
    assert_eq!(
        names,
        [
            "ehps.bus",
            "ehps.can_frame",
            "ehps.command",
            "ehps.controller",
            "ehps.drive",
            "ehps.sensors",
            "ehps.status.controller",
            "ehps.status.plant"
        ]
    );
    assert_eq!(summary.metadata_indexes.len(), 1);
    for (i, m) in messages(&file).iter().enumerate() {
        // the sequence modulo 2^32; no t_s: the Zenoh stamp, except raw's own stamp
        assert_eq!(m.sequence, i as u32);
        let expect = if m.channel.topic.ends_with("/raw") { 5_000_001_000 } else { 7 };
        assert_eq!((m.log_time, m.publish_time), (10, expect), "{}", m.channel.topic);
    }
}

#[test]
fn a_finished_recorder_refuses_more_and_dropping_one_still_ends_the_file() {
    let payload = sensors(1.0, 0.1);
    let incoming = Incoming {
        key_expr: "ehps/rig/sensors",
        payload: payload.as_bytes(),
        attachment: None,
        receive_time_ns: 1,
        zenoh_time_ns: None,
    };
    let mut out = Cursor::new(Vec::new());
    let mut recorder = Recorder::new(&mut out).unwrap();
    recorder.record(&incoming).unwrap();
    let mut finished = Recorder { writer: None, ..Recorder::new(Cursor::new(Vec::new())).unwrap() };
    assert!(matches!(finished.record(&incoming), Err(RecordError::Finished)));
    // dropped without finish (a panic, an early return): mcap's writer ends the file itself
    drop(recorder);
    let file = out.into_inner();
    assert_eq!(&file[file.len() - 8..], mcap::MAGIC, "ends with the magic");
    assert!(mcap::Summary::read(&file).unwrap().is_some());
    assert_eq!(messages(&file).len(), 1);
}

#[test]
fn key_expressions() {
    assert_eq!(parse_key_expr("ehps/rig/status/plant"), Some(("rig", Key::StatusPlant)));
    assert_eq!(parse_key_expr("ehps/pytest/raw"), Some(("pytest", Key::Raw)));
    for k in
        ["ehps/rig/alive/gateway", "ehps//sensors", "ehps/rig", "ehps/*/sensors", "ehps/rig/sensors/x", "x/rig/sensors"]
    {
        assert_eq!(parse_key_expr(k), None, "{k}");
    }
    assert_eq!(schema_name(Key::StatusController), "ehps.status.controller");
}

/// The raw frames' schema is checked in beside the telemetry's (`UPDATE_GOLDEN=1` rewrites it).
#[test]
fn the_can_frame_schema_is_the_checked_in_one() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("schema/can_frame.json");
    let generated = serde_json::to_string_pretty(&CanFrame::json_schema()).unwrap() + "\n";
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::write(&path, &generated).unwrap();
    }
    let checked_in = std::fs::read_to_string(&path).unwrap_or_default();
    assert_eq!(checked_in, generated, "{} differs: UPDATE_GOLDEN=1 cargo test -p ehps-recorder", path.display());
}
