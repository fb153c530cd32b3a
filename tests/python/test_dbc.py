"""protocol/ehps.dbc loads in cantools and decodes every golden frame to the Rust decoder's values."""
import json
import math
import pathlib

import cantools
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
DBC = ROOT / "protocol" / "ehps.dbc"
VECTORS = json.loads((ROOT / "protocol" / "tests" / "golden" / "vectors.json").read_text())


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(DBC))


def test_every_message_is_present(db):
    names = {m.name for m in db.messages}
    for required in ["Sensors", "PumpCommand", "Status_Plant", "Status_Controller", "ControllerDiag",
                     "ControllerDiagOuterGains", "ControllerDiagInnerGains", "Sync", "RigCommand"]:
        assert required in names
    assert db.get_message_by_name("Sensors").get_signal_by_name("Position").unit == "m"
    assert db.get_message_by_name("PumpCommand").get_signal_by_name("Speed").is_signed


def test_rig_command_and_the_status_tables(db):
    rig = db.get_message_by_name("RigCommand")
    assert rig.frame_id < db.get_message_by_name("PumpCommand").frame_id, "wins arbitration"
    assert (rig.length, rig.senders) == (3, ["Operator"])
    assert not rig.cycle_time, "event-driven: GenMsgCycleTime 0"
    assert {"Operator"} <= {n.name for n in db.nodes}
    assert {int(k): str(v) for k, v in rig.get_signal_by_name("Command").choices.items()} == \
        {1: "arm", 2: "disarm", 3: "reset"}
    assert rig.encode({"CRC": 0, "Counter": 15, "Command": "reset"}) == bytes([0x00, 0x0F, 0x03])
    for name in ["Status_Plant", "Status_Controller"]:
        status = db.get_message_by_name(name)
        assert status.length == 4
        states = {int(k): str(v) for k, v in status.get_signal_by_name("State").choices.items()}
        assert states == {0: "init", 1: "running", 2: "safe_stop", 3: "fault", 4: "disabled", 5: "holding"}
        trip = status.get_signal_by_name("TripCause")
        assert (trip.start, trip.length) == (12, 4)
        causes = [str(trip.choices[k]) for k in sorted(trip.choices)]
        assert causes == ["none", "sensors_timeout", "command_timeout", "over_pressure_p1", "over_pressure_p2",
                          "out_of_stroke", "position_jump", "wrong_sequence", "plant_fault", "algorithm_fault",
                          "encode_failure", "speed_limit", "drive_heartbeat_lost", "drive_emergency",
                          "drive_fault", "drive_rebooted"]


@pytest.mark.parametrize("vector", VECTORS, ids=[f"{v['message']}-{i}" for i, v in enumerate(VECTORS)])
def test_cantools_decodes_like_rust(db, vector):
    message = db.get_message_by_frame_id(vector["id"])
    assert message.name == vector["message"]
    data = bytes.fromhex(vector["data"])
    assert len(data) == message.length
    decoded = message.decode(data, decode_choices=False, scaling=True)
    assert set(decoded) == set(vector["signals"])
    for name, rust_value in vector["signals"].items():
        assert math.isclose(decoded[name], rust_value, rel_tol=1e-9, abs_tol=1e-9), (name, decoded[name], rust_value)


def test_cantools_encoding_round_trips_to_the_same_bytes(db):
    """cantools re-encodes the decoded values to the very bytes Rust produced (layout agrees both ways)."""
    for vector in VECTORS:
        message = db.get_message_by_frame_id(vector["id"])
        data = bytes.fromhex(vector["data"])
        decoded = message.decode(data, decode_choices=False)
        assert message.encode(decoded, strict=False) == data
