"""`gateway record` writes the telemetry of `gateway demo` into an MCAP file that the `mcap`
Python package reads back: one channel per key (JSON messages, the key's JSON Schema, which
validates every message), per-channel sequences that increase, plausible values, and the raw CAN
frames as JSON of their own that name the protocol's identifiers (protocol/ehps.dbc).

Everything on 127.0.0.1: the demo listens there (peer, scouting off), the recorder is a client
of it, and the Python subscriber that watches the low-rate keys for comparison is a peer with
multicast and gossip scouting off that listens nowhere."""
import json
import os
import pathlib
import re
import socket
import subprocess
import time

import jsonschema
import zenoh
from mcap.reader import make_reader

ROOT = pathlib.Path(__file__).resolve().parents[2]
GATEWAY = pathlib.Path(os.environ.get("EHPS_GATEWAY", ROOT / "target" / "release" / "gateway"))
SCHEMAS = ROOT / "gateway" / "telemetry" / "schema"
RIG = "pytest"
# the demo runs the native rig: no CiA 402 drive, so no `drive`
LIVE_KEYS = ["sensors", "command", "controller", "status/plant", "status/controller", "bus", "raw"]
# what the Python subscriber watches beside the recorder: the keys of a few samples a second
COMPARED = ["status/plant", "status/controller", "bus"]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def dbc_ids():
    """The identifiers of the protocol's messages (BO_ lines of protocol/ehps.dbc)."""
    text = (ROOT / "protocol" / "ehps.dbc").read_text()
    return {int(m.group(1)) for m in re.finditer(r"^BO_ (\d+) \w+:", text, re.MULTILINE)}


def wait_for_port(port, process, timeout_s=30):
    """Until the demo's session accepts connections (the recorder, a client, fails at once
    otherwise)."""
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        assert process.poll() is None, process.communicate()
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.05)
    raise AssertionError(f"the demo never listened on 127.0.0.1:{port}")


def read_mcap(path):
    """(summary, {topic: [(schema, channel, message, decoded JSON)]})."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        by_topic = {}
        for schema, channel, message in reader.iter_messages():
            by_topic.setdefault(channel.topic, []).append((schema, channel, message, json.loads(message.data)))
    return summary, by_topic


def test_record_writes_every_key_with_its_schema(tmp_path):
    t_start = time.time()
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    env = {**os.environ, "RUST_LOG": "warn"}
    demo = subprocess.Popen(
        [str(GATEWAY), "demo", "--duration", "5", "--rig", RIG, "--listen", endpoint, "--out", str(tmp_path / "demo")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )
    out = tmp_path / "run.mcap"
    try:
        wait_for_port(port, demo)
        record = subprocess.Popen(
            [str(GATEWAY), "record", "--connect", endpoint, "--rig", RIG, "--out", str(out), "--duration", "4"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "RUST_LOG": "info"},
        )
        conf = zenoh.Config.from_json5(json.dumps({
            "mode": "peer", "connect": {"endpoints": [endpoint]}, "listen": {"endpoints": []},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        }))
        python_seen = {}  # key -> sequence numbers the Python subscriber saw
        with zenoh.open(conf) as session:
            subscribers = [session.declare_subscriber(f"ehps/{RIG}/{k}") for k in COMPARED]
            deadline = time.time() + 50
            while time.time() < deadline and record.poll() is None:
                idle = True
                for s in subscribers:
                    sample = s.try_recv()
                    if sample is not None:
                        idle = False
                        key = str(sample.key_expr).removeprefix(f"ehps/{RIG}/")
                        seq = int.from_bytes(sample.attachment.to_bytes(), "little")
                        python_seen.setdefault(key, []).append(seq)
                if idle:
                    time.sleep(0.005)
        if record.poll() is None:
            record.kill()
        rec_out, rec_err = record.communicate(timeout=30)
    finally:
        if demo.poll() is None:
            demo.wait(timeout=30)
        if demo.poll() is None:
            demo.kill()
    demo_out, demo_err = demo.communicate(timeout=30)
    assert record.returncode == 0, rec_err
    assert demo.returncode == 0, demo_err
    # finished and renamed: no .part left, a summary, progress on stderr, a summary on stdout
    assert out.exists() and not (tmp_path / "run.mcap.part").exists()
    assert "record " in rec_err and "messages" in rec_err, rec_err
    assert f"ehps/{RIG}/sensors" in rec_out and "MB" in rec_out, rec_out

    summary, by_topic = read_mcap(out)
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == sum(len(v) for v in by_topic.values())
    assert sorted(by_topic) == sorted(f"ehps/{RIG}/{k}" for k in LIVE_KEYS), sorted(by_topic)

    for key in LIVE_KEYS:
        topic = f"ehps/{RIG}/{key}"
        rows = by_topic[topic]
        schema, channel = rows[0][0], rows[0][1]
        assert channel.message_encoding == "json"
        assert schema.encoding == "jsonschema"
        assert schema.name == ("ehps.can_frame" if key == "raw" else "ehps." + key.replace("/", "."))
        assert channel.metadata == {"rig": RIG, "key": key}
        schema_json = json.loads(schema.data)
        if key != "raw":
            # the key's own schema, as checked in
            assert schema_json == json.loads((SCHEMAS / (key.replace("/", "-") + ".json")).read_text())
        cls = jsonschema.validators.validator_for(schema_json)
        cls.check_schema(schema_json)
        validator = cls(schema_json)
        bad = [(i, e.message) for i, row in enumerate(rows) for e in validator.iter_errors(row[3])]
        assert not bad, (key, len(bad), bad[:3])
        # sequences (the gateway's per-key numbers) increase; log time (receive) never goes back
        seqs = [row[2].sequence for row in rows]
        assert all(b > a for a, b in zip(seqs, seqs[1:])), (key, seqs[:20])
        logs = [row[2].log_time for row in rows]
        assert all(b >= a for a, b in zip(logs, logs[1:])), key
        # publish time = the payload's t_s (the gateway's clock), received a little later
        for _, _, m, d in rows:
            assert abs(m.publish_time - d["t_s"] * 1e9) < 2_000, (key, m.publish_time, d["t_s"])
            assert -0.1e9 < m.log_time - m.publish_time < 5e9, (key, m.log_time, m.publish_time)

    # most of the samples of the window are in it (the demo's publisher drops under congestion)
    for key in ["sensors", "command", "raw"]:
        seqs = [row[2].sequence for row in by_topic[f"ehps/{RIG}/{key}"]]
        assert len(seqs) >= 0.8 * (seqs[-1] - seqs[0] + 1), (key, len(seqs), seqs[0], seqs[-1])

    values = lambda key: [row[3] for row in by_topic[f"ehps/{RIG}/{key}"]]  # noqa: E731
    sensors = values("sensors")
    assert len(sensors) > 500, len(sensors)
    assert all(0.0 <= s["x_m"] <= 0.5 and s["p1_pa"] > 0 and s["p2_pa"] > 0 for s in sensors)
    # the recorder may join before the controller has armed (it arms after 10 valid frames): the
    # rig is judged from the controller's first `running` status on
    armed_at = min((s["t_s"] for s in values("status/controller") if s["state"] == "running"), default=None)
    assert armed_at is not None, values("status/controller")[:3]
    commands = [c for c in values("command") if c["t_s"] > armed_at + 0.1]
    assert commands and all(c["enable"] for c in commands)
    assert all(abs(c["speed_rad_s"]) <= 100 * 3.1416 + 1e-6 for c in values("command"))
    assert {c["algorithm"] for c in values("controller")} == {"proposed"}
    for node in ["plant", "controller"]:
        status = [s for s in values(f"status/{node}") if s["t_s"] > armed_at + 0.1]
        assert status and all(s["state"] == "running" and s["node"] == node for s in status), status[:3]
    assert all(0.1 < b["bus_load"] < 0.35 for b in values("bus"))

    # the raw frames: the protocol's identifiers, classic 11-bit, bytes and hex alike
    frames = values("raw")
    ids = {f["id"] for f in frames}
    assert {0x100, 0x101, 0x200, 0x701, 0x702} <= ids, sorted(map(hex, ids))
    assert ids <= dbc_ids(), sorted(map(hex, ids - dbc_ids()))
    assert all(f["interface"] == "inproc" and not f["extended"] for f in frames)
    assert all(f["dlc"] == len(f["data"]) and bytes(f["data"]).hex().upper() == f["hex"] for f in frames)
    # each sensors sample came from a Sensors frame (0x101) of the same stamp, to the µs
    stamps = {round(f["t_s"] * 1e6) for f in frames if f["id"] == 0x101}
    matched = sum(round(s["t_s"] * 1e6) in stamps for s in sensors)
    assert matched >= 0.8 * len(sensors), (matched, len(sensors))

    # the Python subscriber's low-rate samples within the recording's window are in it
    for key in COMPARED:
        recorded = {row[2].sequence for row in by_topic[f"ehps/{RIG}/{key}"]}
        window = [s for s in python_seen.get(key, []) if min(recorded) <= s <= max(recorded)]
        assert window, (key, python_seen.get(key), sorted(recorded))
        missing = [s for s in window if s not in recorded]
        assert len(missing) <= 0.2 * len(window), (key, missing, sorted(recorded))
    assert time.time() - t_start < 60


def test_bad_arguments_exit_2_with_what_to_fix(tmp_path):
    port = free_port()
    cases = [
        (["--duration", "0", "--out", str(tmp_path / "a.mcap")], "--duration"),
        (["--duration=-3", "--out", str(tmp_path / "a.mcap")], "--duration"),
        (["--duration", "1", "--out", str(tmp_path / "missing" / "a.mcap")], "does not exist"),
        (["--duration", "1", "--out", str(tmp_path)], "not a file name"),
        # nothing listens there: fails at once, and leaves no file
        (["--duration", "1", "--out", str(tmp_path / "b.mcap")], "127.0.0.1"),
    ]
    for extra, expect in cases:
        t = time.time()
        p = subprocess.run([str(GATEWAY), "record", "--connect", f"tcp/127.0.0.1:{port}", *extra],
                           capture_output=True, text=True, timeout=30, env={**os.environ, "RUST_LOG": "warn"})
        assert p.returncode == 2, (extra, p.returncode, p.stderr)
        assert expect in p.stderr, (extra, p.stderr)
        assert time.time() - t < 20
    assert sorted(os.listdir(tmp_path)) == []
