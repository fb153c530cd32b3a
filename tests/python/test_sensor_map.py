"""The sensor map's bit layout, byte order, unit conversion and E2E agree with independent tools.

sensor-map/tests/golden/*.json hold frames the Rust encoder (ehps-sensor-map) made for a few
Sensors values under each map (the example rig of config/sensor-map-rig.toml over
config/rig-sensors.dbc, the native protocol, and two test layouts covering Intel and Motorola,
signed, float32 and float64 signals), with the physical value of each signal and the SI values the
Rust decoder made of the frames. Here cantools decodes the same frames with the same DBC to the
same physical values (and re-encodes them to the same bytes), the SI values are recomputed from
the DBC's units and the map's scale/offset with a unit table of this file's own, and PyPI's
autosar-e2e accepts every E2E-protected frame under the data ID list the map uses."""
import json
import math
import pathlib
import tomllib

import cantools
import pytest
from e2e.p02 import e2e_p02_check

ROOT = pathlib.Path(__file__).resolve().parents[2]
GOLDEN = sorted((ROOT / "sensor-map" / "tests" / "golden").glob("*.json"))

# SI per DBC unit, written out independently of the Rust table
METRES = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "\u00b5m": 1e-6, "\u03bcm": 1e-6}
PASCAL = {"Pa": 1.0, "pa": 1.0, "kPa": 1e3, "kpa": 1e3, "MPa": 1e6, "bar": 1e5, "mbar": 1e2,
          "psi": 0.45359237 * 9.80665 / 0.0254 ** 2, "PSI": 0.45359237 * 9.80665 / 0.0254 ** 2}
ROLES = {"position": ("x_m", METRES), "p1": ("p1_pa", PASCAL), "p2": ("p2_pa", PASCAL)}


def load(golden_path):
    doc = json.loads(golden_path.read_text())
    db = cantools.database.load_file(str(ROOT / doc["dbc"]))
    map_path = ROOT / doc["map"]
    sensor_map = tomllib.loads(map_path.read_text())
    assert (map_path.parent / sensor_map["dbc"]).resolve() == (ROOT / doc["dbc"]).resolve()
    return doc, db, sensor_map


def test_there_are_golden_files_for_the_rig_the_native_map_and_both_byte_orders():
    names = {p.name for p in GOLDEN}
    assert {"rig-frames.json", "native-frames.json", "layouts-intel-frames.json",
            "layouts-motorola-frames.json"} <= names


@pytest.mark.parametrize("golden", GOLDEN, ids=[p.stem for p in GOLDEN])
def test_cantools_decodes_the_golden_frames_to_the_same_physical_values(golden):
    doc, db, _ = load(golden)
    assert doc["cases"]
    for case in doc["cases"]:
        for frame in case["frames"]:
            message = db.get_message_by_frame_id(frame["id"])
            assert message.name == frame["message"]
            assert message.is_extended_frame == frame["extended"]
            data = bytes.fromhex(frame["data"])
            assert len(data) == message.length
            decoded = message.decode(data, decode_choices=False, scaling=True)
            for name, rust_value in frame["signals"].items():
                assert math.isclose(decoded[name], rust_value, rel_tol=1e-12, abs_tol=1e-12), \
                    (golden.name, frame["message"], name, decoded[name], rust_value)
            # the layout agrees both ways: cantools re-encodes to the very bytes Rust sent
            assert message.encode(decoded, strict=False) == data, (golden.name, frame)


@pytest.mark.parametrize("golden", GOLDEN, ids=[p.stem for p in GOLDEN])
def test_si_values_follow_from_the_dbc_units_and_the_maps_scale_and_offset(golden):
    doc, db, sensor_map = load(golden)
    for case in doc["cases"]:
        physical = {}
        for frame in case["frames"]:
            message = db.get_message_by_frame_id(frame["id"])
            physical[message.name] = message.decode(bytes.fromhex(frame["data"]), decode_choices=False)
        for role, (field, units) in ROLES.items():
            binding = sensor_map[role]
            signal = db.get_message_by_name(binding["message"]).get_signal_by_name(binding["signal"])
            scale = binding.get("scale", units.get((signal.unit or "").strip()))
            assert scale is not None, (golden.name, role, signal.unit)
            si = physical[binding["message"]][binding["signal"]] * scale + binding.get("offset", 0.0)
            assert math.isclose(si, case["decoded"][field], rel_tol=1e-12, abs_tol=1e-12), \
                (golden.name, role, si, case["decoded"][field])


@pytest.mark.parametrize("golden", GOLDEN, ids=[p.stem for p in GOLDEN])
def test_saturated_values_stay_within_the_dbc_ranges(golden):
    doc, db, sensor_map = load(golden)
    for case in doc["cases"]:
        for frame in case["frames"]:
            message = db.get_message_by_frame_id(frame["id"])
            decoded = message.decode(bytes.fromhex(frame["data"]), decode_choices=False)
            for role in ROLES:
                binding = sensor_map[role]
                if binding["message"] != message.name:
                    continue
                signal = message.get_signal_by_name(binding["signal"])
                if signal.minimum is not None and signal.maximum is not None and signal.minimum < signal.maximum:
                    assert signal.minimum <= decoded[signal.name] <= signal.maximum, (golden.name, role)


def data_id_list(db, sensor_map, name):
    e2e = sensor_map["messages"][name]["e2e"]
    if "data_id_list" in e2e:
        return bytes(e2e["data_id_list"])
    text = db.get_message_by_name(name).dbc.attributes["E2EDataIDList"].value
    ids = bytes(int(b, 16) for b in text.split())
    assert len(ids) == 16
    return ids


@pytest.mark.parametrize("golden", GOLDEN, ids=[p.stem for p in GOLDEN])
def test_autosar_e2e_accepts_every_protected_frame(golden):
    doc, db, sensor_map = load(golden)
    protected = {n for n, m in sensor_map.get("messages", {}).items() if "e2e" in m}
    if golden.name in ("rig-frames.json", "native-frames.json"):
        assert protected, "the rig and the native map protect their pressures"
    counters = {}
    for case in doc["cases"]:
        for frame in case["frames"]:
            if frame["message"] not in protected:
                continue
            data = bytes.fromhex(frame["data"])
            ids = data_id_list(db, sensor_map, frame["message"])
            assert e2e_p02_check(data, ids, length=len(data)), (golden.name, frame)
            flipped = bytearray(data)
            flipped[-1] ^= 0x01
            assert not e2e_p02_check(bytes(flipped), ids, length=len(data))
            counters.setdefault(frame["message"], []).append(data[1] & 0x0F)
    for name, seen in counters.items():
        assert seen == [i % 16 for i in range(len(seen))], (name, seen)


def test_the_rig_layout_is_the_documented_vendor_layout():
    db = cantools.database.load_file(str(ROOT / "config" / "rig-sensors.dbc"))
    position = db.get_message_by_name("RigPosition")
    pressures = db.get_message_by_name("RigPressures")
    assert (position.frame_id, pressures.frame_id) == (0x18FF5001, 0x18FF5002)
    for m in db.messages:
        assert m.is_extended_frame and m.frame_id > 0x7FF, "clear of CANopen and the native protocol"
    cyl = position.get_signal_by_name("CylPosition")
    assert (cyl.length, cyl.is_signed, cyl.byte_order, cyl.unit, cyl.scale) == (32, True, "little_endian", "um", 1)
    for name in ("PressureA", "PressureB"):
        p = pressures.get_signal_by_name(name)
        assert (p.length, p.is_signed, p.byte_order, p.unit, p.scale) == (16, False, "big_endian", "bar", 0.01)
    crc, counter = pressures.get_signal_by_name("CRC"), pressures.get_signal_by_name("Counter")
    # profile 2: CRC = byte 0, counter = low nibble of byte 1 (Motorola start bits 7 and 11)
    assert pressures.encode({s.name: 0 for s in pressures.signals} | {"CRC": 0xAB, "Counter": 0x5}) \
        == bytes([0xAB, 0x05, 0, 0, 0, 0, 0, 0])
    assert (crc.length, counter.length) == (8, 4)
    rig_map = tomllib.loads((ROOT / "config" / "sensor-map-rig.toml").read_text())
    native_ids = {bytes(int(b, 16) for b in m.dbc.attributes["E2EDataIDList"].value.split())
                  for m in cantools.database.load_file(str(ROOT / "protocol" / "ehps.dbc")).messages
                  if "E2EDataIDList" in m.dbc.attributes}
    assert data_id_list(db, rig_map, "RigPressures") not in native_ids, "its own data ID list"
