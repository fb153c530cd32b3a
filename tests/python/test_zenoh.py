"""A Python eclipse-zenoh subscriber reads the telemetry of `gateway demo` (peer mode, 127.0.0.1,
scouting off), as the README tells a user to, and validates every sample against the checked-in
JSON Schema of its key (gateway/telemetry/schema/<key>.json, `/` as `-`; generated from the
gateway's payload structs, and diffed against them by `cargo test -p ehps-telemetry --test schema`)."""
import json
import os
import pathlib
import socket
import subprocess
import time

import jsonschema
import zenoh

ROOT = pathlib.Path(__file__).resolve().parents[2]
GATEWAY = ROOT / "target" / "release" / "gateway"
SCHEMAS = ROOT / "gateway" / "telemetry" / "schema"
KEYS = ["sensors", "command", "controller", "status/plant", "status/controller", "drive", "bus", "raw"]
# The demo runs the native rig: no CiA 402 drive, so no `drive` samples live (the golden samples
# pin that key's shape instead).
LIVE_KEYS = [k for k in KEYS if k != "drive"]


def validator(key):
    """A validator for the key's checked-in schema, itself checked against its metaschema."""
    schema = json.loads((SCHEMAS / (key.replace("/", "-") + ".json")).read_text())
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


def schema_violations(seen, prefix):
    """(key, index, message) for every sample that its key's schema rejects."""
    violations = []
    for name, samples in sorted(seen.items()):
        key = name.removeprefix(prefix)
        assert key in KEYS, f"{name} is not a telemetry key"
        v = validator(key)
        for i, sample in enumerate(samples):
            violations.extend((key, i, e.message) for e in v.iter_errors(sample))
    return violations


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_python_subscriber_reads_every_key(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    demo = subprocess.Popen(
        [str(GATEWAY), "demo", "--duration", "4", "--rig", "pytest", "--listen", endpoint, "--out", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "RUST_LOG": "warn"},
    )
    conf = zenoh.Config.from_json5(
        json.dumps({"mode": "peer", "connect": {"endpoints": [endpoint]}, "listen": {"endpoints": []},
                    "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}})
    )
    received = []
    with zenoh.open(conf) as session:
        # read until the demo ends, however long a busy machine makes it take; decode afterwards
        # so that reading keeps up
        subscriber = session.declare_subscriber("ehps/pytest/**")
        deadline = time.time() + 120
        while time.time() < deadline and demo.poll() is None:
            sample = subscriber.try_recv()
            if sample is None:
                time.sleep(0.001)
                continue
            attachment = sample.attachment
            seq = int.from_bytes(attachment.to_bytes(), "little") if attachment is not None else None
            received.append((str(sample.key_expr), sample.payload.to_string(), seq))
        if demo.poll() is None:
            demo.kill()
    out, err = demo.communicate(timeout=30)
    assert demo.returncode == 0, err
    seen, seqs = {}, {}
    for key, text, seq in received:
        seen.setdefault(key, []).append(text if key.endswith("/raw") else json.loads(text))
        seqs.setdefault(key, []).append(seq)
    # every sample carries its key's sequence number: increasing, so a subscriber counts its losses
    for key, numbers in seqs.items():
        assert None not in numbers, key
        assert all(b > a for a, b in zip(numbers, numbers[1:])), key
        lost = numbers[-1] - numbers[0] + 1 - len(numbers)
        print(f"{key}: {len(numbers)} samples, {lost} lost by sequence number")
    for key in LIVE_KEYS:
        assert f"ehps/pytest/{key}" in seen, (key, sorted(seen))
    violations = schema_violations(seen, "ehps/pytest/")
    assert not violations, f"{len(violations)} samples do not fit their schema, first: {violations[:5]}"
    sensors = seen["ehps/pytest/sensors"]
    assert len(sensors) > 100
    assert all(0.0 <= s["x_m"] <= 0.5 and s["p1_pa"] > 0 for s in sensors)
    commands = seen["ehps/pytest/command"]
    assert all(abs(c["speed_rad_s"]) <= 100 * 3.1416 + 1e-6 for c in commands)
    # no kick: the disturbance observer once switched schemes on a period measured either side of
    # its held range (a busy host), and the command went full reverse for one period, about
    # 600 rad/s from one frame to the next, and chamber 1 to 0 bar; a healthy run's largest step
    # between enabled commands is 20-40 rad/s, and 80-90 with two busy loops beside the demo,
    # whose stalls the plant emulator catches up on, a lost frame each (2026-12-21)
    # (consecutive by the telemetry's sequence number, which does not wrap as the 4-bit counter does)
    numbered = list(zip(seqs["ehps/pytest/command"], commands))
    steps = [abs(b["speed_rad_s"] - a["speed_rad_s"]) for (i, a), (j, b) in zip(numbered, numbered[1:])
             if j == i + 1 and a["enable"] and b["enable"]]
    assert len(steps) > 100 and max(steps) < 250, (len(steps), sorted(steps)[-5:])
    # the loop tracks (the deterministic bounds are the Rust tests'): this demo runs in real time
    # on a 2-vCPU VM whose stalls of tens of ms can kick one sample, so the median and the 99th
    # percentile are judged, and the metrics are shown when they fail
    errors = sorted(abs(d["error_m"]) for d in seen["ehps/pytest/controller"])
    metrics = (tmp_path / "metrics.json").read_text() if (tmp_path / "metrics.json").exists() else "no metrics.json"
    assert errors[len(errors) // 2] < 1e-3 and errors[int(len(errors) * 0.99)] < 5e-3, (errors[-5:], metrics)
    assert 0.1 < seen["ehps/pytest/bus"][-1]["bus_load"] < 0.35
    assert seen["ehps/pytest/raw"][0].split()[1] == "inproc"
    assert (tmp_path / "tracking.png").exists() and (tmp_path / "metrics.json").exists()


def test_a_late_joiner_gets_the_recent_past_with_a_plain_get(tmp_path):
    """A session that joins 3 s into a run asks `ehps/<rig>/history/...` with Zenoh's `_time`
    selector, as the README shows, and gets the samples of that window, each on its numbered key."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    demo = subprocess.Popen(
        [str(GATEWAY), "demo", "--duration", "6", "--rig", "late", "--listen", endpoint, "--out", str(tmp_path)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "RUST_LOG": "warn"},
    )
    conf = zenoh.Config.from_json5(
        json.dumps({"mode": "client", "connect": {"endpoints": [endpoint]},
                    "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}})
    )
    try:
        deadline = time.time() + 60
        assert _wait_for_port(port, deadline), "the demo never listened"
        with zenoh.open(conf) as session:
            # wait until the controller publishes, then 2 s more
            while time.time() < deadline:
                if list(session.get("ehps/late/history/controller")):
                    break
                time.sleep(0.2)
            time.sleep(2.0)
            asked = time.time()
            replies = list(session.get("ehps/late/history/sensors/**?_time=[now(-1s)..]"))
            samples = [r.ok for r in replies if r.ok is not None]
            latest_status = [r.ok for r in session.get("ehps/late/history/status/plant") if r.ok is not None]
    finally:
        _, err = demo.communicate(timeout=120)
    assert demo.returncode == 0, err
    # 1 s of a 1 kHz loop (the machine may stall; at least half of it is there)
    assert 500 <= len(samples) <= 1100, len(samples)
    seqs = sorted(int.from_bytes(s.attachment.to_bytes(), "little") for s in samples)
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "consecutive: nothing missing in the window"
    for s in samples:
        seq = int.from_bytes(s.attachment.to_bytes(), "little")
        assert str(s.key_expr) == f"ehps/late/history/sensors/{seq}"
        payload = json.loads(s.payload.to_string())
        assert asked - 1.5 <= payload["t_s"] <= asked + 0.5, (payload["t_s"], asked)
    validator("sensors").validate(json.loads(samples[0].payload.to_string()))
    assert len(latest_status) == 1 and json.loads(latest_status[0].payload.to_string())["node"] == "plant"


def _wait_for_port(port, deadline):
    while time.time() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return True
        except OSError:
            time.sleep(0.1)
    return False


def golden_samples():
    """The samples the Rust translator makes for its scripted frames (pinned by
    gateway/telemetry/tests/samples.rs), grouped by key."""
    rows = json.loads((ROOT / "gateway" / "telemetry" / "tests" / "golden" / "samples.json").read_text())
    seen = {}
    for row in rows:
        seen.setdefault(row["key"], []).append(row["payload"])
    return seen


def test_the_schemas_accept_every_pinned_sample():
    seen = golden_samples()
    assert sorted(seen) == sorted(KEYS)
    assert schema_violations(seen, "") == []
    # both shapes of the nullable fields are among them
    assert {s["counter"] is None for s in seen["sensors"]} == {True, False}
    drive = seen["drive"]
    assert any(d["nmt_state"] == "boot_up" and d["statusword"] is None for d in drive)
    assert any(d["state"] == "operation_enabled" and d["velocity_actual_rad_s"] < 0 for d in drive)
    assert any(d["last_emcy"] is not None and d["last_emcy"]["code"] == 0x3210 for d in drive)


def test_the_schemas_reject_what_does_not_fit():
    seen = golden_samples()
    sensors, controller, status, bus = (seen[k][0] for k in ["sensors", "controller", "status/plant", "bus"])
    drive = next(d for d in seen["drive"] if d["last_emcy"] is not None and d["statusword"] is not None)
    wrong = {
        "sensors": [
            {k: v for k, v in sensors.items() if k != "x_m"},  # a field missing
            {**sensors, "x_mm": 250.0},  # a field unknown
            {**sensors, "x_m": "0.25"},  # a number as text
            {**sensors, "counter": 16},  # out of the counter's range
            {k: v for k, v in sensors.items() if k != "counter"},  # nullable, but required
        ],
        "controller": [
            {**controller, "algorithm": "lqr"},
            {**controller, "outer_gains": {"k": 1.0}},
        ],
        "status/plant": [{**status, "faults": ["on_fire"]}, {**status, "state": "Running"}],
        "drive": [
            {k: v for k, v in drive.items() if k != "nmt_state"},  # a null field is still required
            {**drive, "velocity_rpm": 0.0},  # a field unknown
            {**drive, "state": "Operation Enabled"},  # not the snake-case name
            {**drive, "nmt_state": "running"},  # not an NMT state
            {**drive, "statusword": 0x10000},  # wider than 16 bits
            {**drive, "node_id": 0},  # not a node-id
            {**drive, "last_emcy": {k: v for k, v in drive["last_emcy"].items() if k != "code"}},
            {**drive, "last_emcy": {**drive["last_emcy"], "code": "0x3210"}},
        ],
        "bus": [{**bus, "frames_per_s": {"257": 1.0}}, {**bus, "frames_by_class": {"ok": 1}}],
        "raw": ["(1700000000.5) vcan0 101#00", "101#00"],
    }
    for key, samples in wrong.items():
        v = validator(key)
        for sample in samples:
            assert not v.is_valid(sample), (key, sample)
