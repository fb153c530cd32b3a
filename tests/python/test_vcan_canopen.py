"""Checks of the CANopen CiA 402 scenarios on vcan0 (tests/vm/guest-canopen.sh, run by tests/vm/run):
the controller as master of the emulated drive (the CANopen services in the capture, the rig's
DBC-mapped sensors, the tracking against the offline study), either process killed under the
armed loop (the controller's trip, the drive's heartbeat consumer), and the independent peers of
tests/vm/canopen_peer.py: python `canopen`'s BaseNode402 as the master of the emulator's drive,
and a python `canopen` LocalNode as the controller's drive. Captures are decoded with cantools
from protocol/ehps.dbc and config/rig-sensors.dbc, CANopen frames by hand from CiA 301/402."""
import bisect
import collections
import json
import math
import os
import pathlib
import re
import statistics
import struct
import tomllib

import cantools
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
OUT = os.environ.get("EHPS_VCAN_OUT")
RUN = "tests/vm/run (the CANopen scenarios alone: EHPS_GUEST_SCRIPT=$PWD/tests/vm/guest-canopen.sh tests/vm/run)"

NODE, MASTER = 4, 100
NMT, SYNC, EMCY, TPDO1, RPDO1 = 0x000, 0x080, 0x080 + NODE, 0x180 + NODE, 0x200 + NODE
SDO_RX, SDO_TX, HEARTBEAT, MASTER_HEARTBEAT = 0x600 + NODE, 0x580 + NODE, 0x700 + NODE, 0x700 + MASTER
DIAG, STATUS_CONTROLLER, SENSORS = 0x200, 0x702, 0x101
RIG_POSITION, RIG_PRESSURES = 0x18FF5001, 0x18FF5002
PRE_OPERATIONAL, OPERATIONAL = 0x7F, 0x05
# what each side sends in the kill scenarios (the rig: drive and sensors; the controller: master
# and its own diagnostics and status)
RIG_IDS = {EMCY, TPDO1, SDO_TX, HEARTBEAT, RIG_POSITION, RIG_PRESSURES}
CONTROLLER_IDS = {NMT, SYNC, RPDO1, SDO_RX, MASTER_HEARTBEAT, DIAG, 0x201, 0x202, STATUS_CONTROLLER}

# tests/vm/frames.py's vm-drive.toml and vm-sensor-map.toml
HEARTBEAT_S = 0.2  # both heartbeats' period
DRIVE_CONSUMER_S = 1.0  # heartbeat_timeout_s: the drive's 0x1016:01
SENSOR_TIMEOUT_S = 0.5  # the rig map's message timeout
KILL_PERIOD = 0.050  # the kill scenarios and the peers run at 20 Hz
# The VM stalls for tens of milliseconds at times, and now and then for more (170 ms seen,
# tests/python/test_vcan.py): a timeout that fires on time shows in a capture up to this much
# later. The exact timeouts are tested on a virtual clock (canopen/src, tests/tests/canopen_rig.rs).
STALL_ALLOWANCE = 0.250
# `controller simulate --scenario <scenarios/paper-1khz-bus.toml with rate_hz = 50, duration_s =
# 8> --algorithm pid`: the offline study of the 50 Hz PID loop. The loop runs at 50 Hz in the VM:
# at 100 Hz the plant, the controller and candump kept this VM's one CPU busy all the time (top:
# 0 % idle), and a loaded host made it miss whole heartbeat periods.
OFFLINE_RMS_M, OFFLINE_MAX_M = 7.6093e-3, 11.9794e-3
# On vcan the loop has what the offline study has not: the SYNC → sensors → step → RPDO chain's
# latency (about 1 ms here) and the VM's stalls of tens of ms, each of which holds a target for
# several periods. The RMS, over 400 samples, moves little (×1.06 and ×1.07 measured in two runs);
# the maximum is the one sample a stall hit worst (×1.18 and ×1.08 on an idle host, ×1.43 with the
# host's two CPUs busy beside the VM), so it gets more room. A wrong scale, sign or a loop that
# lost samples is far outside both.
RMS_MARGIN, MAX_MARGIN = 1.2, 1.5
# 8 s at 50 Hz is 400 periods; the controller's SYNC is drift-free and skips the ticks a VM stall
# swallowed rather than sending a burst (at 100 Hz: 788 of 800 steps on an idle host, 762 on a busy
# one)
MIN_PERIODS = 360


def out(name, written=False):
    """A result file of the scenarios (`written`: one these checks write, e.g. a measured delay)."""
    assert OUT, f"EHPS_VCAN_OUT is not set: run {RUN}"
    path = pathlib.Path(OUT) / name
    assert written or path.exists(), f"{path} is missing: run {RUN}, and see guest.log there"
    return path


def text(name):
    return out(name).read_text()


def rc(name):
    return text(name).strip()


def frames(name):
    """(t, id, data, extended) of a candump -L log, remote frames left out."""
    rows = []
    for line in text(name).splitlines():
        m = re.match(r"\((\d+\.\d+)\) \S+ ([0-9A-F]{3}|[0-9A-F]{8})#(R\d?|[0-9A-F]*)$", line.strip())
        assert m, f"{name}: not candump -L: {line!r}"
        if m.group(3).startswith("R"):
            continue
        rows.append((float(m.group(1)), int(m.group(2), 16), bytes.fromhex(m.group(3)), len(m.group(2)) == 8))
    return rows


def std(rows, can_id):
    """(t, data) of the 11-bit frames with this identifier."""
    return [(t, d) for t, i, d, ext in rows if i == can_id and not ext]


def result(name):
    return json.loads(text(name))


def log_value(txt, key):
    m = re.search(rf"\b{key}=(\d+)", txt)
    assert m, f"no {key}= in:\n{txt[-2000:]}"
    return int(m.group(1))


def rpdo(data):
    """Controlword and target velocity of the RPDO the controller maps (0x6040, 0x60FF)."""
    assert len(data) == 6, data.hex()
    return struct.unpack("<Hi", data)


def tpdo(data):
    """Statusword and velocity actual of the TPDO (0x6041, 0x606C)."""
    assert len(data) == 6, data.hex()
    return struct.unpack("<Hi", data)


def emcy_code(data):
    assert len(data) == 8, data.hex()
    return struct.unpack_from("<H", data)[0]


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(ROOT / "protocol" / "ehps.dbc"))


@pytest.fixture(scope="module")
def rig_db():
    return cantools.database.load_file(str(ROOT / "config" / "rig-sensors.dbc"))


def status_timeline(db, rows):
    """(t, state, trip cause) of every Status_Controller frame."""
    out_ = []
    for t, d in std(rows, STATUS_CONTROLLER):
        m = db.decode_message(STATUS_CONTROLLER, d)
        out_.append((t, str(m["State"]), str(m["TripCause"])))
    return out_


# ---------------------------------------------------------------------------------------------
# cia402: the controller as master of the emulated drive, PID at 50 Hz, 8 s, the rig's sensors


def test_cia402_loop_ran_to_the_end():
    assert rc("cia402-ctrl.rc") == "0", text("cia402-ctrl.txt")[-3000:]
    assert rc("cia402-plant.rc") == "0", text("cia402-plant.txt")[-3000:]
    txt = text("cia402-ctrl.txt")
    assert "state disabled -> running" in txt, txt[-3000:]
    # 8 s of control time at 50 Hz: 400 steps, less those a VM stall swallowed
    assert log_value(txt, "steps") >= MIN_PERIODS and log_value(txt, "trips") == 0, txt[-1500:]


def test_cia402_capture_shows_the_start_up_nmt_and_sdo():
    rows = frames("cia402.candump")
    nmt = [d for _, d in std(rows, NMT)]
    # reset communication, start, and the stop at the end of the run (nmt_on_stop = "stop")
    assert nmt[:2] == [b"\x82\x04", b"\x01\x04"], [d.hex() for d in nmt]
    assert nmt[2:] == [b"\x02\x04"], [d.hex() for d in nmt]
    t_reset = next(t for t, d in std(rows, NMT) if d == b"\x82\x04")
    t_start = next(t for t, d in std(rows, NMT) if d == b"\x01\x04")
    assert any(t_reset < t < t_start and d == b"\x00" for t, d in std(rows, HEARTBEAT)), "no boot-up after the reset"
    requests, responses = std(rows, SDO_RX), std(rows, SDO_TX)
    # config/drive-cia402.toml's start-up: 2 reads, 6 writes, 7 + 7 for the remaps, 0x6060,
    # 0x6061, 0x60FF: 25 expedited transfers, all between the boot-up and NMT start
    assert len(requests) == len(responses) == 25, (len(requests), len(responses))
    assert all(t_reset < t < t_start for t, _ in requests + responses)
    for (_, q), (_, a) in zip(requests, responses):
        assert a[0] != 0x80, f"SDO abort 0x{struct.unpack_from('<I', a, 4)[0]:08X} for {q.hex()}"
        assert a[1:4] == q[1:4], f"response {a.hex()} to {q.hex()}"


def test_cia402_capture_has_sync_pdos_and_heartbeats_at_their_rates():
    rows = frames("cia402.candump")
    nmt = std(rows, NMT)
    t_start = next(t for t, d in nmt if d == b"\x01\x04")
    t_stop = next(t for t, d in nmt if d == b"\x02\x04")
    syncs = std(rows, SYNC)
    assert all(d == b"" for _, d in syncs), "SYNC without a counter: DLC 0"
    running = [t for t, _ in syncs if t_start < t < t_stop]
    assert len(running) >= MIN_PERIODS, len(running)
    # once per SYNC: the drive's TPDO (type 1) after each, the controller's RPDO after each step
    # (more while walking the state machine and staging the stop). A VM stall delays answers
    # into later periods, 0 in one and 2 or more in the next: 14 % of the periods in one run,
    # with SYNC gaps up to 92 ms, and every SYNC still answered (390 TPDOs in 390 periods). So
    # the count over the run is judged closely, and the periods with exactly one loosely.
    periods = len(running) - 1
    for can_id, name, extra in [(TPDO1, "TPDO", 0), (RPDO1, "RPDO", periods // 4)]:
        ts = [t for t, _ in std(rows, can_id)]
        counts = [bisect.bisect_left(ts, b) - bisect.bisect_left(ts, a) for a, b in zip(running, running[1:])]
        per = collections.Counter(counts)
        assert periods - 5 <= sum(counts) <= periods + extra, f"{sum(counts)} {name}s in {periods} SYNC periods: {dict(per)}"
        assert per[1] >= 0.8 * periods, f"{name}s per SYNC period: {dict(per)}"
    # the end of the run: target 0, then disable operation (repeated each SYNC until the
    # statusword confirms, when the stop is staged), then NMT stop
    tail = stop_tail([rpdo(d) for t, d in std(rows, RPDO1) if t < t_stop])
    assert tail[0] == (0x000F, 0) and len(tail) >= 2 and set(tail[1:]) == {(0x0007, 0)}, tail
    enabled = [rpdo(d) for t, d in std(rows, RPDO1) if rpdo(d)[0] == 0x000F]
    assert len(enabled) >= MIN_PERIODS and any(v != 0 for _, v in enabled), "controlword 0x000F with the loop's targets"
    # the drive's heartbeat per 0x1017 (written 200 ms), the master's per master_heartbeat_s
    for can_id in (HEARTBEAT, MASTER_HEARTBEAT):
        ts = [t for t, _ in std(rows, can_id) if t > t_start]
        gaps = [b - a for a, b in zip(ts, ts[1:])]
        assert len(ts) >= 0.9 * (t_stop - t_start) / HEARTBEAT_S, (hex(can_id), len(ts))
        assert abs(statistics.median(gaps) - HEARTBEAT_S) < 0.02 and max(gaps) < HEARTBEAT_S + STALL_ALLOWANCE, (hex(can_id), max(gaps))
    assert all(d == bytes([OPERATIONAL]) for t, d in std(rows, HEARTBEAT) if t_start + 0.1 < t < t_stop)


def test_cia402_rig_sensors_decode_with_the_rig_dbc(rig_db):
    rows = frames("cia402.candump")
    n_sync = len(std(rows, SYNC))
    for can_id in (RIG_POSITION, RIG_PRESSURES):
        msgs = [rig_db.decode_message(can_id, d) for t, i, d, ext in rows if i == can_id and ext]
        # one of each per SYNC (a frame in flight at the end of the capture aside)
        assert n_sync - 3 <= len(msgs) <= n_sync, (hex(can_id), len(msgs), n_sync)
        for m in msgs:
            if can_id == RIG_POSITION:
                assert 0.0 <= m["CylPosition"] * 1e-6 <= 0.5, m
            else:
                # absolute pressures, bar: above vacuum, below the relief valve's 101 bar + margin
                assert 0.5 < m["PressureA"] < 150.0 and 0.5 < m["PressureB"] < 150.0, m
    counters = [rig_db.decode_message(RIG_PRESSURES, d)["Counter"] for t, i, d, ext in rows if i == RIG_PRESSURES and ext]
    assert all((b - a) % 16 == 1 for a, b in zip(counters, counters[1:])), "E2E counter steps by one"


def test_cia402_tracking_is_within_the_offline_50hz_bounds(db):
    diag = [db.decode_message(DIAG, d)["TrackingError"] for _, d in std(frames("cia402.candump"), DIAG)]
    assert len(diag) >= MIN_PERIODS, len(diag)  # ControllerDiag at 50 Hz: one every step
    rms = math.sqrt(sum(e * e for e in diag) / len(diag))
    peak = max(abs(e) for e in diag)
    report = f"RMS e {rms * 1e3:.2f} mm (offline {OFFLINE_RMS_M * 1e3:.2f}), max |e| {peak * 1e3:.2f} mm (offline {OFFLINE_MAX_M * 1e3:.2f})"
    print(report)
    out("cia402.tracking", written=True).write_text(report + "\n")
    assert rms <= RMS_MARGIN * OFFLINE_RMS_M, report
    assert peak <= MAX_MARGIN * OFFLINE_MAX_M, report


# ---------------------------------------------------------------------------------------------
# cia402-kill-rig / cia402-kill-ctrl: either process SIGKILLed under the armed loop, 20 Hz


def test_killing_the_rig_trips_the_controller_within_the_sensor_timeout(db):
    rows = frames("cia402-kill-rig.candump")
    last_rig = max(t for t, i, _, ext in rows if i in RIG_IDS and (ext == (i > 0x7FF)))
    timeline = status_timeline(db, rows)
    assert any(s == "running" for t, s, _ in timeline if t < last_rig), "never armed before the kill"
    faults = [(t, c) for t, s, c in timeline if s == "fault"]
    assert faults, f"no trip after the rig died: {timeline[-5:]}"
    t_trip, cause = faults[0]
    assert cause in ("sensors_timeout", "drive_heartbeat_lost"), faults[0]
    delay = t_trip - last_rig
    print(f"controller tripped ({cause}) {delay * 1e3:.0f} ms after the rig's last frame")
    out("cia402-kill-rig.delay", written=True).write_text(f"{delay:.4f}\n")
    # the map's timeout counts from the last sensor message (the rig's last frames, within a ms),
    # checked once a period
    assert SENSOR_TIMEOUT_S - KILL_PERIOD <= delay <= SENSOR_TIMEOUT_S + KILL_PERIOD + STALL_ALLOWANCE, delay
    # latched until the run is stopped (SIGTERM 3 s after the kill; then safe_stop)
    held = [s for t, s, _ in timeline if t_trip <= t <= last_rig + 2.5]
    assert len(held) >= 15 and set(held) == {"fault"}, f"the trip is latched: {collections.Counter(held)}"
    after = [rpdo(d) for t, d in std(rows, RPDO1) if t >= t_trip]
    assert after and all(v == 0 for _, v in after), f"a non-zero target after the trip: {after}"
    assert after[-1][0] == 0x0007, "and operation disabled (stop = disable_operation)"


def test_killing_the_controller_faults_the_drive_by_its_heartbeat_consumer():
    rows = frames("cia402-kill-ctrl.candump")
    last_ctrl = max(t for t, i, _, ext in rows if i in CONTROLLER_IDS and not ext)
    last_hb = max(t for t, _ in std(rows, MASTER_HEARTBEAT))
    emcys = [(t, emcy_code(d)) for t, d in std(rows, EMCY) if t > last_ctrl]
    assert emcys, "no EMCY after the controller died"
    t_emcy, code = emcys[0]
    assert code == 0x8130, f"EMCY 0x{code:04X}, not heartbeat (0x8130)"
    since_hb, since_frame = t_emcy - last_hb, t_emcy - last_ctrl
    print(f"EMCY 0x8130 {since_hb * 1e3:.0f} ms after the controller's last heartbeat, {since_frame * 1e3:.0f} ms after its last frame")
    out("cia402-kill-ctrl.delay", written=True).write_text(f"{since_hb:.4f} {since_frame:.4f}\n")
    # the consumer counts from the last heartbeat and is polled once a period
    bound = DRIVE_CONSUMER_S + KILL_PERIOD + STALL_ALLOWANCE
    assert DRIVE_CONSUMER_S - 0.02 <= since_hb <= bound, since_hb
    assert since_frame <= bound, since_frame
    # then pre-operational (0x1029:01 = 0): the heartbeat says so and the TPDOs stop
    before = [d for t, d in std(rows, HEARTBEAT) if last_ctrl - 0.5 < t < t_emcy]
    later = [d for t, d in std(rows, HEARTBEAT) if t > t_emcy]
    assert before and all(d == bytes([OPERATIONAL]) for d in before), before
    assert len(later) >= 3 and all(d == bytes([PRE_OPERATIONAL]) for d in later), later
    assert not [t for t, _ in std(rows, TPDO1) if t > t_emcy + KILL_PERIOD], "TPDOs after the drop to pre-operational"


# ---------------------------------------------------------------------------------------------
# peer-master: python canopen's BaseNode402 as master of the emulator's drive


def test_python_master_takes_the_emulated_drive_to_operation_enabled():
    assert rc("peer-master.rc") == "0", text("peer-master.txt")[-3000:]
    assert rc("peer-master-plant.rc") == "0", text("peer-master-plant.txt")[-3000:]
    r = result("peer-master.json")
    assert r["errors"] == [], r["errors"]
    assert r["device_type"] & 0xFFFF == 0x0192 and r["supported_modes"] & 0x0004, r
    assert r["device_name"] == "ehps emulated CiA 402 drive" and r["product_code"] == 0x45485053
    # the EDS defaults, as the drive reports them after reset communication
    assert r["defaults"] == {"1017": 0, "1016_01": 0, "6007": 1}, r["defaults"]
    assert r["written"] == {"1017": 200, "1016_01": (MASTER << 16) | 1500, "6007": 1}, r["written"]
    # canopen's PdoMap.save() remap, read back by setup_402_state_machine()
    assert r["pdo_read_back"] == {
        "tpdo1": {"cob_id": TPDO1, "trans_type": 1, "enabled": True, "map": [[0x6041, 0, 16], [0x606C, 0, 32]]},
        "rpdo1": {"cob_id": RPDO1, "trans_type": 255, "enabled": True, "map": [[0x6040, 0, 16], [0x60FF, 0, 32]]},
    }
    assert r["mode_display"] == 3
    assert r["state_before"] == "SWITCH ON DISABLED" and r["state_enabled"] == "OPERATION ENABLED"
    assert r["state_after_targets"] == "OPERATION ENABLED"


def test_python_master_targets_come_back_as_velocity_actual():
    r = result("peer-master.json")
    by_target = {x["target"]: x for x in r["targets"]}
    assert sorted(by_target) == [0, 4775, 40000]
    # 50 rad/s = 4775 × 0.1 rpm: followed exactly, target reached (statusword bit 10)
    # 40000 = 419 rad/s: the pump's limit of 100π rad/s = 30000, target not reached
    for target, expected, reached in [(4775, 4775, True), (40000, 30000, False), (0, 0, True)]:
        x = by_target[target]
        assert x["first_at"] is not None and [v for _, v in x["last"]] == [expected] * 5, x
        assert all((sw & 0x6F == 0x27) and bool(sw & 0x0400) == reached for sw, _ in x["last"]), x


def test_python_master_capture_shows_reset_boot_up_pdos_and_the_cylinder_moving(db):
    rows = frames("peer-master.candump")
    nmt = [d for _, d in std(rows, NMT)]
    assert nmt == [b"\x82\x04", b"\x01\x04"], [d.hex() for d in nmt]
    t_reset = next(t for t, d in std(rows, NMT) if d == b"\x82\x04")
    boots = [t for t, d in std(rows, HEARTBEAT) if d == b"\x00"]
    assert boots[0] < t_reset, "the drive booted by itself before the python master was up"
    assert any(t_reset < t < t_reset + 0.5 for t in boots), "and again after the reset communication"
    requests, responses = std(rows, SDO_RX), std(rows, SDO_TX)
    assert len(requests) == len(responses) >= 30, (len(requests), len(responses))
    assert not [a.hex() for _, a in responses if a[0] == 0x80], "no SDO abort"
    rpdos = [(t, rpdo(d)) for t, d in std(rows, RPDO1)]
    cws = [cw for _, (cw, _) in rpdos]
    assert cws[:3] == [0x0006, 0x0007, 0x000F], [hex(c) for c in cws]
    t_fwd = next(t for t, (cw, v) in rpdos if (cw, v) == (0x000F, 4775))
    t_max = next(t for t, (cw, v) in rpdos if (cw, v) == (0x000F, 40000))
    t_zero = next(t for t, (cw, v) in rpdos if (cw, v) == (0x000F, 0) and t > t_max)
    tpdos = [(t, tpdo(d)) for t, d in std(rows, TPDO1)]
    # the RPDO applies at once (type 255) and the pump follows: the next SYNC's TPDO carries it
    for t_sent, t_next, expected in [(t_fwd, t_max, 4775), (t_max, t_zero, 30000), (t_zero, math.inf, 0)]:
        seen = [t for t, (_, v) in tpdos if t_sent < t < t_next and v == expected]
        assert seen, f"no velocity actual {expected} after the RPDO at {t_sent}"
        assert seen[0] - t_sent <= KILL_PERIOD + STALL_ALLOWANCE, (expected, seen[0] - t_sent)
    # the emulator's native Sensors (one per SYNC): the cylinder extends while the pump turns
    sensors = [(t, db.decode_message(SENSORS, d)["Position"]) for t, d in std(rows, SENSORS)]
    x0 = [x for t, x in sensors if t <= t_fwd][-1]
    x1 = sensors[-1][1]
    assert x1 - x0 >= 0.010, f"{x0:.4f} m -> {x1:.4f} m"
    # SYNC from the python thread, DLC 0, at 20 Hz
    syncs = [t for t, d in std(rows, SYNC)]
    assert all(d == b"" for _, d in std(rows, SYNC)) and len(syncs) >= 40
    assert abs(statistics.median(b - a for a, b in zip(syncs, syncs[1:])) - KILL_PERIOD) < 0.005


def test_python_master_heartbeat_loss_faults_the_drive_per_its_0x1016_and_0x6007():
    r = result("peer-master.json")
    rows = frames("peer-master.candump")
    hb = [t for t, _ in std(rows, MASTER_HEARTBEAT)]
    assert len(hb) >= 3, "the python master's heartbeat"
    emcys = [(t, emcy_code(d)) for t, d in std(rows, EMCY)]
    assert [c for _, c in emcys] == [0x8130], [hex(c) for _, c in emcys]
    since = emcys[0][0] - hb[-1]
    print(f"EMCY 0x8130 {since * 1e3:.0f} ms after the python master's last heartbeat (consumer 1500 ms)")
    out("peer-master.delay", written=True).write_text(f"{since:.4f}\n")
    assert 1.5 - 0.02 <= since <= 1.5 + KILL_PERIOD + STALL_ALLOWANCE, since
    # 0x6007 = 1: fault, 0x603F the heartbeat's code; 0x1029:01 = 0: pre-operational
    assert r["statusword_after_loss"] & 0x4F == 0x08, hex(r["statusword_after_loss"])
    assert r["error_code_after_loss"] == 0x8130 and r["drive_nmt_after_loss"] == PRE_OPERATIONAL, r
    assert [e["code"] for e in r["emcy"]] == [0x8130]
    drive_hb = [(t, d) for t, d in std(rows, HEARTBEAT) if d != b"\x00"]
    assert drive_hb and all(d == bytes([PRE_OPERATIONAL]) for t, d in drive_hb if t > emcys[0][0])
    gaps = [b[0] - a[0] for a, b in zip(drive_hb, drive_hb[1:])]
    assert abs(statistics.median(gaps) - 0.2) < 0.02, "0x1017 = 200 ms, as the python master wrote it"


# ---------------------------------------------------------------------------------------------
# peer-drive: a python canopen LocalNode as the controller's drive

def expected_startup_writes():
    """The SDO writes of the controller's start-up, from config/drive-cia402.toml (every key at
    its default) under tests/vm/frames.py's vm-drive.toml, laid out here from CiA 301/402: the
    heartbeats, 0x6007, the ramps, 0x605A, the extra `sdo` list, the remaps in CANopenNode's order
    (PDO invalid, count 0, entries, count, transmission type, valid), the mode, target 0."""
    cfg = tomllib.loads((ROOT / "config" / "drive-cia402.toml").read_text())
    cfg.update(tomllib.loads(text("vm-drive.toml")))
    assert (cfg["node_id"], cfg["master_node_id"]) == (NODE, MASTER), cfg
    mode = {"profile_velocity": 3, "cyclic_sync_velocity": 9}[cfg["mode"]]
    lost = {"none": 0, "fault": 1, "disable_voltage": 2, "quick_stop": 3}[cfg["on_connection_lost"]]
    ms = lambda s: round(s * 1000)  # noqa: E731
    writes = [
        (0x1017, 0, ms(cfg["heartbeat_producer_s"])),
        (0x1016, 1, (MASTER << 16) | ms(cfg["heartbeat_timeout_s"])),
        (0x6007, 0, lost),
        (0x6083, 0, cfg["acceleration"]),
        (0x6084, 0, cfg["deceleration"]),
        (0x605A, 0, cfg["quick_stop_option"]),
    ]
    writes += [(x["index"], x["sub"], x["value"]) for x in cfg["sdo"]]
    # CiA 301: a synchronous RPDO (type 1) for cyclic synchronous velocity, an event one (255)
    # for profile velocity; the TPDO after every SYNC
    for comm, mapping, cob, entries, tt, rtr in [
        (0x1400 + cfg["rpdo"] - 1, 0x1600 + cfg["rpdo"] - 1, 0x100 * cfg["rpdo"] + 0x100 + NODE, [0x60400010, 0x60FF0020],
         1 if mode == 9 else 255, 0),
        (0x1800 + cfg["tpdo"] - 1, 0x1A00 + cfg["tpdo"] - 1, 0x100 * cfg["tpdo"] + 0x80 + NODE, [0x60410010, 0x606C0020], 1,
         0x40000000),
    ]:
        writes += [(comm, 1, 0x80000000 | rtr | cob), (mapping, 0, 0)]
        writes += [(mapping, k, e) for k, e in enumerate(entries, 1)]
        writes += [(mapping, 0, len(entries)), (comm, 2, tt), (comm, 1, rtr | cob)]
    return writes + [(0x6060, 0, mode), (0x60FF, 0, 0)]


def syncs_while_enabled(rows, enabled_times):
    """SYNC frames from the first RPDO with the enable controlword to the last: the loop's periods."""
    if not enabled_times:
        return 0
    return sum(1 for t, _ in std(rows, SYNC) if enabled_times[0] <= t <= enabled_times[-1])


def stop_tail(rpdos):
    """The RPDOs from the last one with the enable controlword: the run's stop."""
    last_enable = max(k for k, (cw, _) in enumerate(rpdos) if cw == 0x000F)
    return rpdos[last_enable:]


def test_controller_starts_up_against_the_python_drive():
    ctrl = text("peer-drive-ctrl.txt")
    assert rc("peer-drive-ctrl.rc") == "0", ctrl[-3000:]
    assert rc("peer-drive.rc") == "0", text("peer-drive.txt")[-3000:]
    assert "state disabled -> running" in ctrl, ctrl[-3000:]
    # 3 s of control time at 20 Hz: a step for each SYNC while the loop ran (a VM stall swallows
    # SYNC ticks and steps alike: 60 and 60 in a run on 2026-12-21), and at least half of the 60.
    # The bound was 55: stalls of 0.25 s in all would have failed it.
    rows = frames("peer-drive.candump")
    syncs = syncs_while_enabled(rows, [t for t, d in std(rows, RPDO1) if rpdo(d)[0] == 0x000F])
    steps = log_value(ctrl, "steps")
    assert steps >= max(30, syncs - 2) and log_value(ctrl, "trips") == 0, (steps, syncs, ctrl[-1500:])
    r = result("peer-drive.json")
    assert r["errors"] == [] and r["sdo_aborts"] == [], (r["errors"], r["sdo_aborts"])
    writes = [(w["index"], w["sub"], w["value"]) for w in r["sdo_writes"]]
    assert writes == expected_startup_writes(), [f"0x{i:04X}:{s:02X}=0x{v:X}" for i, s, v in writes]
    assert [n["command"] for n in r["nmt"]] == [0x82, 0x01, 0x02], r["nmt"]
    walk = [(s["from"], s["to"]) for s in r["states"]]
    assert walk == [
        ("SWITCH ON DISABLED", "READY TO SWITCH ON"),
        ("READY TO SWITCH ON", "SWITCHED ON"),
        ("SWITCHED ON", "OPERATION ENABLED"),
        ("OPERATION ENABLED", "SWITCHED ON"),  # the end of the run: disable operation
    ], walk
    assert all(c["via"] == "rpdo" for c in r["controlwords"]), "controlwords by RPDO, not SDO"
    final = r["final"]
    assert final["nmt"] == 0x04 and final["mode_display"] == 3, final
    assert final["rpdo"] == {hex(RPDO1): [1, 255, [[0x6040, 0, 16], [0x60FF, 0, 32]]]}, final
    assert final["tpdo"] == {"1": [TPDO1, 1, [[0x6041, 0, 16], [0x606C, 0, 32]]]}, final


def test_python_drive_capture_shows_the_controller_commanding_it():
    rows = frames("peer-drive.candump")
    nmt = std(rows, NMT)
    assert [d for _, d in nmt] == [b"\x82\x04", b"\x01\x04", b"\x02\x04"], [d.hex() for _, d in nmt]
    t_start, t_stop = nmt[1][0], nmt[2][0]
    rpdos = [(t, rpdo(d)) for t, d in std(rows, RPDO1)]
    enabled = [(t, v) for t, (cw, v) in rpdos if cw == 0x000F]
    # one before each SYNC while the loop ran (63 against 60 SYNCs in a run on 2026-12-21; 55 was
    # the bound, which VM stalls of 0.4 s in all would have failed)
    syncs = syncs_while_enabled(rows, [t for t, _ in enabled])
    assert len(enabled) >= max(30, syncs - 2) and any(v != 0 for _, v in enabled), ("controlword 0x000F with the loop's targets", len(enabled), syncs)
    # the controller's own speed limit (100π rad/s = 30000 × 0.1 rpm) holds on the bus too
    assert all(abs(v) <= 30000 for _, v in enabled)
    # the end of the run: target 0, then disable operation (until the statusword confirms, when
    # the stop is staged), then NMT stop
    tail = stop_tail([x for _, x in rpdos])
    assert tail[0] == (0x000F, 0) and len(tail) >= 2 and set(tail[1:]) == {(0x0007, 0)}, tail
    assert rpdos[-1][0] < t_stop
    # the LocalNode's glue: a TPDO after each SYNC in operational, with the statusword it answered
    syncs = [t for t, _ in std(rows, SYNC) if t_start < t < t_stop]
    tps = [t for t, _ in std(rows, TPDO1)]
    per = collections.Counter(bisect.bisect_left(tps, b) - bisect.bisect_left(tps, a) for a, b in zip(syncs, syncs[1:]))
    assert per[1] >= 0.9 * (len(syncs) - 1), dict(per)
    states = [tpdo(d)[0] & 0x6F for _, d in std(rows, TPDO1)]
    assert 0x27 in states, [hex(s) for s in states]
    # its heartbeat, per the 0x1017 the controller wrote, operational while running
    hb = [(t, d) for t, d in std(rows, HEARTBEAT) if t_start < t < t_stop]
    assert len(hb) >= 10 and all(d == bytes([OPERATIONAL]) for t, d in hb if t > t_start + HEARTBEAT_S), hb
    gaps = [b[0] - a[0] for a, b in zip(hb, hb[1:])]
    # (a thread of a Python 40x slower than the host's, in a VM that stalls: the controller's
    # consumer allows 1 s, and trips=0 above says it never ran out)
    assert abs(statistics.median(gaps) - HEARTBEAT_S) < 0.02 and max(gaps) < 0.5, gaps
    # and the native Sensors frame on each SYNC, which the controller took (bad_crc=0, steps above)
    assert len(std(rows, SENSORS)) >= len(std(rows, SYNC)) - 2
    ctrl = text("peer-drive-ctrl.txt")
    assert log_value(ctrl, "bad_crc") == 0 and log_value(ctrl, "wrong_sequence") == 0, ctrl[-1500:]
