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
                     "ControllerDiagOuterGains", "ControllerDiagInnerGains", "Sync"]:
        assert required in names
    assert db.get_message_by_name("Sensors").get_signal_by_name("Position").unit == "m"
    assert db.get_message_by_name("PumpCommand").get_signal_by_name("Speed").is_signed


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
