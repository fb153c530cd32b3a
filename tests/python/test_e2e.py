"""The E2E protection is AUTOSAR profile 2 byte for byte, as an independent implementation computes
it: PyPI's autosar-e2e (`e2e.p02`) accepts every protected frame of the golden vectors
(protocol/tests/golden/vectors.json) and of a fresh capture of what the Rust code sends (the
`e2e_frames` example, run here through cargo: consecutive frames of each protected message from one
sender), re-protects each to the same bytes, and rejects a frame with a flipped bit or under another
message's data ID list.

The data ID lists are defined once in protocol/src/spec.rs, which writes them into the DBC
(attribute `E2EDataIDList`); DATA_ID_LISTS below is the README's copy, which the DBC must match."""
import json
import os
import pathlib
import re
import subprocess

import cantools
import pytest
from e2e.crc import calculate_crc8_h2f
from e2e.p02 import e2e_p02_check, e2e_p02_protect

ROOT = pathlib.Path(__file__).resolve().parents[2]
DBC = ROOT / "protocol" / "ehps.dbc"
VECTORS = json.loads((ROOT / "protocol" / "tests" / "golden" / "vectors.json").read_text())
FRAMES_PER_MESSAGE = 300

DATA_ID_LISTS = {
    "PumpCommand": bytes.fromhex("10 16 15 13 1A 1C 1F 19 31 37 34 32 3B 3D 3E 38"),
    "Sensors": bytes.fromhex("40 46 45 43 4A 4C 4F 49 61 67 64 62 6B 6D 6E 68"),
    "RigCommand": bytes.fromhex("80 86 85 83 8A 8C 8F 89 A1 A7 A4 A2 AB AD AE A8"),
}


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(DBC))


def protected(db):
    """Name -> message of every E2E-protected message (those with a CRC signal)."""
    return {m.name: m for m in db.messages if "CRC" in [s.name for s in m.signals]}


def data_id_list(message):
    """The message's DataIDList from the DBC attribute, 16 bytes, DataIDList[0] first."""
    return bytes.fromhex(message.dbc.attributes["E2EDataIDList"].value)


def check(frame, ids):
    return e2e_p02_check(frame, ids, length=len(frame))


def reprotect(frame, ids):
    """The frame with its CRC byte recomputed by autosar-e2e, counter as it is."""
    data = bytearray(frame)
    data[0] = 0
    e2e_p02_protect(data, ids, length=len(data), increment_counter=False)
    return bytes(data)


@pytest.fixture(scope="module")
def capture(db):
    """(message name, frame bytes) of what the Rust sender sends, in order, fresh from the code."""
    cargo = os.environ.get("CARGO", "cargo")
    run = subprocess.run(
        [cargo, "run", "--release", "--quiet", "-p", "ehps-protocol", "--example", "e2e_frames", "--",
         str(FRAMES_PER_MESSAGE)],
        cwd=ROOT, capture_output=True, text=True, timeout=900, check=False,
    )
    assert run.returncode == 0, run.stderr
    frames = []
    for line in run.stdout.splitlines():
        m = re.fullmatch(r"\(\d+\.\d{6}\) vcan0 ([0-9A-F]{3})#([0-9A-F]*)", line)
        assert m, line
        frames.append((db.get_message_by_frame_id(int(m.group(1), 16)).name, bytes.fromhex(m.group(2))))
    return frames


def test_the_library_computes_the_crc_the_protocol_names():
    # CRC-8H2F (AUTOSAR): poly 0x2F, init 0xFF, xorout 0xFF; catalogue check value 0xDF
    assert calculate_crc8_h2f(b"123456789") == 0xDF
    # profile 2 = CRC-8H2F over bytes 1..len, then DataIDList[counter]
    ids = bytes(range(0xA0, 0xB0))
    frame = bytearray(b"\x00\x73\x10\x20")
    e2e_p02_protect(frame, ids, length=len(frame), increment_counter=False)
    assert frame[0] == calculate_crc8_h2f(bytes(frame[1:]) + bytes([ids[3]]))


def test_the_dbc_carries_the_documented_data_id_lists(db):
    messages = protected(db)
    assert sorted(messages) == sorted(DATA_ID_LISTS)
    for name, message in messages.items():
        assert data_id_list(message) == DATA_ID_LISTS[name], name
        assert [s.name for s in message.signals][:2] == ["CRC", "Counter"]
        counter = message.get_signal_by_name("Counter")
        assert (counter.start, counter.length, counter.maximum) == (8, 4, 15), "profile 2: 0..15 in byte 1's low nibble"
    lists = list(DATA_ID_LISTS.values())
    assert len(set(b"".join(lists))) == 16 * len(lists), "no data ID used twice"


def test_autosar_e2e_accepts_every_protected_golden_vector(db):
    seen = set()
    for vector in VECTORS:
        if "CRC" not in vector["signals"]:
            continue
        message = db.get_message_by_frame_id(vector["id"])
        ids = data_id_list(message)
        frame = bytes.fromhex(vector["data"])
        assert check(frame, ids), vector
        assert reprotect(frame, ids) == frame, vector
        assert frame[1] & 0x0F == vector["signals"]["Counter"]
        seen.add(message.name)
    assert seen == set(DATA_ID_LISTS)


def test_autosar_e2e_accepts_every_frame_the_rust_sender_sends(capture):
    by_message = {}
    for name, frame in capture:
        by_message.setdefault(name, []).append(frame)
    assert sorted(by_message) == sorted(DATA_ID_LISTS)
    for name, frames in by_message.items():
        ids = DATA_ID_LISTS[name]
        assert len(frames) == FRAMES_PER_MESSAGE, name
        counters = [f[1] & 0x0F for f in frames]
        assert counters == [k % 16 for k in range(len(frames))], f"{name}: consecutive counters 0..15"
        rejected = [f.hex() for f in frames if not check(f, ids)]
        assert rejected == [], f"{name}: autosar-e2e rejects {len(rejected)}: {rejected[:5]}"
        differ = [f.hex() for f in frames if reprotect(f, ids) != f]
        assert differ == [], f"{name}: autosar-e2e protects to other bytes: {differ[:5]}"
        # protect with increment_counter=True from the previous frame's counter: the same frame
        for previous, frame in zip(frames, frames[1:]):
            data = bytearray(frame)
            data[1] = (data[1] & 0xF0) | (previous[1] & 0x0F)
            e2e_p02_protect(data, ids, length=len(data), increment_counter=True)
            assert bytes(data) == frame, name


def test_autosar_e2e_rejects_a_flipped_bit_and_another_messages_list(capture):
    for k, (name, frame) in enumerate(capture):
        ids = DATA_ID_LISTS[name]
        bits = range(len(frame) * 8) if k < 3 * 48 else [k % (len(frame) * 8)]
        for bit in bits:
            corrupted = bytearray(frame)
            corrupted[bit // 8] ^= 1 << (bit % 8)
            assert not check(bytes(corrupted), ids), (name, frame.hex(), bit)
        for other, other_ids in DATA_ID_LISTS.items():
            if other != name:
                assert not check(frame, other_ids), (name, other, frame.hex())
