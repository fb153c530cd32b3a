"""Checks of the vcan0 scenarios (tests/vm/guest-tests.sh, run by tests/vm/run): the lock-step loop
tracks, the captures decode with protocol/ehps.dbc in cantools, injected frames are counted while
the loop keeps running, and the watchdogs act within three periods (seen in the captures)."""
import os
import pathlib
import re

import cantools
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
OUT = os.environ.get("EHPS_VCAN_OUT")
pytestmark = pytest.mark.skipif(OUT is None, reason="run through tests/vm/run, which sets EHPS_VCAN_OUT")

SENSORS, COMMAND, STATUS_PLANT, DIAG = 0x101, 0x100, 0x701, 0x200
# the kill scenarios run at 20 Hz
PERIOD = 0.050
# the VM stalls for tens of milliseconds at times (up to 85 ms seen): a watchdog that fires at three
# periods shows in the capture up to this much later. The exact three periods are unit-tested on a
# virtual clock (plant-emulator/src/node.rs, controller/src/node.rs).
STALL_ALLOWANCE = 0.100


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(ROOT / "protocol" / "ehps.dbc"))


def out(name):
    return pathlib.Path(OUT) / name


def frames(name):
    """(t, id, data) of a candump -L log."""
    rows = []
    for line in out(name).read_text().splitlines():
        m = re.match(r"\((\d+\.\d+)\) \S+ ([0-9A-F]{3})#([0-9A-F]*)$", line.strip())
        assert m, f"{name}: not candump -L: {line!r}"
        rows.append((float(m.group(1)), int(m.group(2), 16), bytes.fromhex(m.group(3))))
    return rows


def counts(name):
    """Frame classes from a node's closing log line."""
    text = out(name).read_text()
    found = dict((k, int(v)) for k, v in re.findall(r"\b(ok|lost_frames|wrong_length|bad_crc|repeated_counter|out_of_range|unknown_id)=(\d+)", text))
    assert found, f"{name} has no closing counts:\n{text}"
    return found, text


def test_every_scenario_exited_cleanly():
    for rc in ["lockstep-ctrl.rc", "lockstep-plant.rc", "inject-ctrl.rc", "kill-plant-ctrl.rc", "kill-ctrl-plant.rc"]:
        assert out(rc).read_text().strip() == "0", rc


def test_lockstep_loop_tracks_within_the_offline_1khz_bounds(db):
    c, text = counts("lockstep-ctrl.txt")
    assert "steps=6000" in text and c["ok"] == 6000, text
    diag = [db.decode_message(DIAG, d) for _, i, d in frames("lockstep-ctrl.log") if i == DIAG]
    assert len(diag) == 300, len(diag)  # one every 20 steps
    # diagnostic k is sent at control step 20·k + 1
    errors = [(20 * k * 1e-3, abs(m["TrackingError"])) for k, m in enumerate(diag)]
    assert max(e for _, e in errors) <= 3.0e-3
    steady = max(e for t, e in errors if t >= 2.0)
    assert steady <= 0.5e-3, f"max |e| after 2 s = {steady * 1e3:.3f} mm"


def test_candump_capture_decodes_with_the_dbc(db):
    rows = frames("lockstep.candump")
    by_id = {}
    for _, i, d in rows:
        m = db.get_message_by_frame_id(i)
        values = m.decode(d)
        by_id.setdefault(m.name, 0)
        by_id[m.name] += 1
        if m.name == "Sensors":
            assert 0.0 <= values["Position"] <= 0.5 and 0.0 < values["P1"] < 400.0
    assert by_id.get("Sensors", 0) > 1000 and by_id.get("PumpCommand", 0) > 1000, by_id
    assert {"Sync", "ControllerDiag", "Status_Plant", "Status_Controller"} <= set(by_id), by_id


def test_injected_frames_are_counted_and_the_loop_keeps_running():
    c, text = counts("inject-ctrl.txt")
    for kind in ["unknown_id", "wrong_length", "bad_crc", "repeated_counter"]:
        assert c[kind] >= 1, f"{kind}: {text}"
    assert "steps=400" in text, "4 s at 100 Hz, to the end despite the injection"


def test_killing_the_plant_puts_the_controller_in_its_safe_state_within_three_periods(db):
    rows = frames("kill-plant.candump")
    last_sensors = max(t for t, i, _ in rows if i == SENSORS)
    stops = [t for t, i, d in rows if i == COMMAND and t > last_sensors and db.decode_message(i, d, decode_choices=False)["Enable"] == 0]
    assert stops, "no zero command after the plant died"
    delay = stops[0] - last_sensors
    print(f"controller safe state {delay * 1e3:.1f} ms after the last Sensors frame")
    (out("kill-plant.delay")).write_text(f"{delay:.4f}\n")
    assert 2.5 * PERIOD <= delay <= 3 * PERIOD + STALL_ALLOWANCE, "waits three periods, not fewer, not many more"
    assert db.decode_message(COMMAND, [d for t, i, d in rows if t == stops[0] and i == COMMAND][0])["Speed"] == 0


def test_killing_the_controller_stops_the_pump_within_three_periods(db):
    rows = frames("kill-ctrl.candump")
    last_command = max(t for t, i, d in rows if i == COMMAND and db.decode_message(i, d, decode_choices=False)["Enable"] == 1)
    stops = [
        t
        for t, i, d in rows
        if i == STATUS_PLANT and t > last_command and db.decode_message(i, d, decode_choices=False)["State"] == 2
    ]
    assert stops, "the plant reported no safe stop after the controller died"
    delay = stops[0] - last_command
    print(f"plant safe stop {delay * 1e3:.1f} ms after the last command")
    (out("kill-ctrl.delay")).write_text(f"{delay:.4f}\n")
    assert 2.5 * PERIOD <= delay <= 3 * PERIOD + STALL_ALLOWANCE, "waits three periods, not fewer, not many more"
    # and it keeps measuring while the pump ramps down
    assert any(i == SENSORS and t > stops[0] for t, i, _ in rows)


def test_the_nodes_recover_when_the_interface_goes_down_and_up_again():
    assert out("bus-down-ctrl.rc").read_text().strip() == "0"
    assert out("bus-down-plant.rc").read_text().strip() == "0"
    c, text = counts("bus-down-ctrl.txt")
    assert "steps=400" in text, f"4 s at 100 Hz despite half a second without a bus: {text}"
    errors = int(re.search(r"bus_errors=(\d+)", text).group(1))
    plant_text = out("bus-down-plant.txt").read_text()
    plant_errors = int(re.search(r"bus_errors=(\d+)", plant_text).group(1))
    assert errors + plant_errors > 0, "the outage was not noticed"
