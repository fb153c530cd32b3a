"""A Python eclipse-zenoh subscriber reads the telemetry of `gateway demo` (peer mode, 127.0.0.1,
scouting off), as the README tells a user to."""
import json
import os
import pathlib
import socket
import subprocess
import time

import zenoh

ROOT = pathlib.Path(__file__).resolve().parents[2]
GATEWAY = ROOT / "target" / "release" / "gateway"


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
    seen = {}
    with zenoh.open(conf) as session:
        subscriber = session.declare_subscriber("ehps/pytest/**")
        deadline = time.time() + 15
        while time.time() < deadline and demo.poll() is None:
            sample = subscriber.try_recv()
            if sample is None:
                time.sleep(0.001)
                continue
            key = str(sample.key_expr)
            text = sample.payload.to_string()
            seen.setdefault(key, []).append(text if key.endswith("/raw") else json.loads(text))
    out, err = demo.communicate(timeout=30)
    assert demo.returncode == 0, err
    for key in ["sensors", "command", "controller", "status/plant", "status/controller", "bus", "raw"]:
        assert f"ehps/pytest/{key}" in seen, (key, sorted(seen))
    sensors = seen["ehps/pytest/sensors"]
    assert len(sensors) > 100
    assert all(0.0 <= s["x_m"] <= 0.5 and s["p1_pa"] > 0 for s in sensors)
    assert all(abs(c["speed_rad_s"]) <= 100 * 3.1416 + 1e-6 for c in seen["ehps/pytest/command"])
    assert all(abs(d["error_m"]) < 0.01 for d in seen["ehps/pytest/controller"])
    assert 0.1 < seen["ehps/pytest/bus"][-1]["bus_load"] < 0.35
    assert seen["ehps/pytest/raw"][0].split()[1] == "inproc"
    assert (tmp_path / "tracking.png").exists() and (tmp_path / "metrics.json").exists()
