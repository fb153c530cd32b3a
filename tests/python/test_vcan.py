"""Checks of the vcan0 scenarios (tests/vm/guest-tests.sh, run by tests/vm/run): the lock-step loop
tracks, the captures decode with protocol/ehps.dbc in cantools, injected frames are counted while
the loop keeps running, and the watchdogs act after three periods of silence (seen in the captures:
the controller's at three periods, the plant's, which checks once a period, at its fourth)."""
import collections
import itertools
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
# the VM stalls for tens of milliseconds at times, and now and then for more (a plant 170 ms late
# for its watchdog in 1 of 50 kill trials on 2026-12-20; 85 ms was the most seen before): a timeout
# that fires on time shows in the capture up to this much later. The exact three periods are
# unit-tested on a virtual clock (plant-emulator/model/src/node.rs, controller/algorithms/src/node.rs).
STALL_ALLOWANCE = 0.250


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(ROOT / "protocol" / "ehps.dbc"))


def out(name):
    return pathlib.Path(OUT) / name


def frames(name):
    """(t, id, data) of a candump -L log."""
    rows = []
    for line in out(name).read_text().splitlines():
        m = re.match(r"\((\d+\.\d+)\) \S+ ([0-9A-F]{3}|[0-9A-F]{8})#(R\d?|[0-9A-F]*)$", line.strip())
        assert m, f"{name}: not candump -L: {line!r}"
        if m.group(3).startswith("R"):
            continue  # a remote frame: foreign traffic, counted by the nodes, never ours
        rows.append((float(m.group(1)), int(m.group(2), 16), bytes.fromhex(m.group(3))))
    return rows


def counts(name):
    """Frame classes from a node's closing log line."""
    text = out(name).read_text()
    found = dict((k, int(v)) for k, v in re.findall(r"\b(ok|lost_frames|wrong_length|bad_crc|repeated_counter|wrong_sequence|out_of_range|unknown_id)=(\d+)", text))
    assert found, f"{name} has no closing counts:\n{text}"
    return found, text


def test_every_scenario_exited_cleanly():
    for rc in ["lockstep-ctrl.rc", "lockstep-plant.rc", "inject-ctrl.rc", "kill-plant-ctrl.rc", "kill-ctrl-plant.rc"]:
        assert out(rc).read_text().strip() == "0", rc


def test_lockstep_loop_tracks_within_the_offline_1khz_bounds(db):
    c, text = counts("lockstep-ctrl.txt")
    # the frames before arming (ten good ones from a running plant) are answered with zero
    # (a VM this slow takes a few hundred lock-step frames to see the plant's running status)
    assert "steps=6000" in text and 6000 < c["ok"] < 7000, text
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
    # the replayed frame's counter is far from the live one: a wrong sequence, or a repeat
    for kind in ["unknown_id", "wrong_length", "bad_crc"]:
        assert c[kind] >= 1, f"{kind}: {text}"
    assert c["wrong_sequence"] + c["repeated_counter"] >= 5, text
    # 4 s of measured control time at 100 Hz, to the end despite the injection: a step for each
    # period but those the stalled plant caught up (their frames lost) or skipped, which its log
    # counts (396 steps with 3 caught up and 1 skipped in a run on 2026-12-21), so a VM stall
    # costs the bound nothing; and 3 for the last step's rounding at the end of the 4 s. The
    # bound was 380: one stall of 0.2 s would have failed it.
    steps = int(re.search(r"steps=(\d+)", text).group(1))
    plant = out("inject-plant.txt").read_text()
    missed = sum(int(re.search(rf"\b{k}=(\d+)", plant).group(1)) for k in ["caught_up", "skipped"])
    assert 400 - missed - 3 <= steps <= 420 and "trips=0" in text, (missed, text)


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


def plant_periods(rows, after, until):
    """The plant's periods in (after, until]: its Sensors frames, one a period (a stalled plant
    catches up on late periods without their frames, or skips them, rather than sending them
    late, so a stall does not add to the count)."""
    return sum(1 for t, i, _ in rows if i == SENSORS and after < t <= until)


def commands_of(db, rows):
    """(t, Enable) of each PumpCommand in a capture."""
    return [(t, db.decode_message(COMMAND, d, decode_choices=False)["Enable"] == 1) for t, i, d in rows if i == COMMAND]


def stop_for_the_kill(db, rows, last_command):
    """A killed controller's capture: the plant's safe-stop statuses after the controller's last
    command (of any kind: the plant's watchdog counts every valid command) that came after its
    last `Running` status, and whether there was an earlier one.

    A stop before a `Running` status after the last command was not the kill's: the plant resumed
    from it on a command. That is the plant's verdict on a VM stall longer than its watchdog, the
    command read after it. CI's machine had one on 2026-12-21, 2.3 ms after the last command with
    none of the plant's periods between. A period sends its `Sensors` frame before the status of a
    new state, so that stop was decided before the command reached the plant; the capture was not
    kept. A stop that is never followed by `Running` is judged as the kill's."""
    state = lambda d: db.decode_message(STATUS_PLANT, d, decode_choices=False)["State"]  # noqa: E731
    statuses = [(t, state(d)) for t, i, d in rows if i == STATUS_PLANT and t > last_command]
    resumed = max((t for t, s in statuses if s == 1), default=last_command)
    stops = [t for t, s in statuses if s == 2]
    return [t for t in stops if t > resumed], any(t < resumed for t in stops)


def test_killing_the_controller_stops_the_pump_at_its_fourth_period(db):
    rows = frames("kill-ctrl.candump")
    commands = commands_of(db, rows)
    assert any(e for _, e in commands), "the controller never armed"
    last_command = max(t for t, _ in commands)
    stops, early = stop_for_the_kill(db, rows, last_command)
    if early:
        print("the plant stopped for a VM stall after the last command, before it had read it, and resumed")
    assert stops, "the plant reported no safe stop after the controller died"
    delay = stops[0] - last_command
    periods = plant_periods(rows, last_command, stops[0])
    print(f"plant safe stop {delay * 1e3:.1f} ms after the last command, at its period {periods} after it")
    (out("kill-ctrl.delay")).write_text(f"{delay:.4f}\n")
    # it checks the silence once a period, so it acts at its fourth period after the command. That
    # is judged in its own periods, as in the kill trials below, since a VM stall stretches the
    # wall time (a stalled plant catches up on periods without sending their frames, or skips
    # them: fewer then; a fifth for one that read the last
    # command late). No upper bound in wall time: the run is stopped 1 s after the kill, and the
    # plant's shutdown reports a safe stop too
    assert 2.5 * PERIOD <= delay, "waits three periods, not fewer"
    assert periods <= 5, f"acts at its fourth period (after a stall: earlier, or the fifth), not its {periods}th"
    # and it keeps measuring while the pump ramps down
    assert any(i == SENSORS and t > stops[0] for t, i, _ in rows)


def test_the_nodes_recover_when_the_interface_goes_down_and_up_again():
    assert out("bus-down-ctrl.rc").read_text().strip() == "0"
    assert out("bus-down-plant.rc").read_text().strip() == "0"
    c, text = counts("bus-down-ctrl.txt")
    # the outage trips the armed controller (sensors timeout, latched); reset and arm resume it,
    # and its 4 s of control time count from the second arming
    assert "trips=1" in text and "arms=2" in text, text
    steps = int(re.search(r"steps=(\d+)", text).group(1))
    assert steps >= 400, f"4 s at 100 Hz after the re-arming: {text}"
    errors = int(re.search(r"bus_errors=(\d+)", text).group(1))
    plant_text = out("bus-down-plant.txt").read_text()
    plant_errors = int(re.search(r"bus_errors=(\d+)", plant_text).group(1))
    assert errors + plant_errors > 0, "the outage was not noticed"


TRIP_CAUSES = ["over_pressure_p1", "out_of_stroke", "position_jump", "wrong_sequence", "plant_fault"]
STATUS_CONTROLLER, RIG_COMMAND = 0x702, 0x0F0


def status_timeline(db, name):
    """(t, state, trip cause) of every Status_Controller frame of a capture."""
    rows = []
    for t, i, d in frames(name):
        if i == STATUS_CONTROLLER:
            m = db.decode_message(i, d)
            rows.append((t, str(m["State"]), str(m["TripCause"])))
    return rows


@pytest.mark.parametrize("cause", TRIP_CAUSES)
def test_each_trip_cause_gives_its_code_stays_latched_and_clears_only_by_reset(db, cause):
    assert out(f"trip-{cause}-ctrl.rc").read_text().strip() == "0"
    rows = frames(f"trip-{cause}.candump")
    resets = [t for t, i, _ in rows if i == RIG_COMMAND]
    assert resets, "the reset was played"
    timeline = status_timeline(db, f"trip-{cause}.candump")
    armed = [t for t, state, _ in timeline if state == "running"]
    assert armed, f"never armed: {timeline}"
    tripped = [(t, c) for t, state, c in timeline if state == "fault"]
    assert tripped, f"no trip: {timeline}"
    assert {c for _, c in tripped} == {cause}, f"the cause reported: {tripped}"
    # latched: every status between the trip and the reset says so, while good frames flow
    between = [(state, c) for t, state, c in timeline if tripped[0][0] <= t < resets[0]]
    assert all(s == ("fault", cause) for s in between), between
    good_after = [t for t, i, _ in rows if i == SENSORS and tripped[0][0] < t < resets[0]]
    assert len(good_after) >= 10, "the cause was gone for a while before the reset"
    # until the played log ends (then the run is stopped, and its last status says safe_stop)
    last_played = max(t for t, i, _ in rows if i == SENSORS)
    after = [(state, c) for t, state, c in timeline if resets[0] + 0.01 < t <= last_played]
    assert after and all(s == ("disabled", "none") for s in after), f"reset clears, does not arm: {after}"
    enabled_after_trip = [
        t for t, i, d in rows
        if i == COMMAND and t > tripped[0][0] and db.decode_message(i, d, decode_choices=False)["Enable"] == 1
    ]
    assert not enabled_after_trip, "no enabled command once tripped"


def test_sync_frames_leave_the_watchdog_at_three_periods(db):
    rows = frames("sync-flood.candump")
    syncs = [t for t, i, _ in rows if i == 0x080]
    last_sensors = max(t for t, i, _ in rows if i == SENSORS)
    enabled = [(t, db.decode_message(i, d, decode_choices=False)["Enable"] == 1) for t, i, d in rows if i == COMMAND]
    armed_at = min((t for t, e in enabled if e), default=last_sensors)
    # while armed, and up to the kill (the last half second of it at least)
    assert sum(1 for t in syncs if armed_at <= t <= last_sensors) > 50, "Sync frames were on the bus while the loop ran armed"
    assert sum(1 for t in syncs if last_sensors - 0.5 <= t <= last_sensors) > 20, "Sync frames up to the kill"
    attempts = int(out("sync-flood.attempts").read_text())
    # armed when the plant died: else a stall had tripped it before, and the kill shows nothing
    # (the scenario runs up to three attempts for one that shows it)
    before = [e for t, e in enabled if t <= last_sensors]
    assert before and before[-1], f"the controller was not armed when the plant died, in any of {attempts} attempts"
    trip = [t for t, e in enabled if t > last_sensors and not e]
    assert trip, "no zero command after the plant died"
    delay = trip[0] - last_sensors
    # at 20 Hz three periods are 150 ms; had a Sync frame switched the watchdog to the lock-step
    # timeout (2 s in this run's node configuration), the first zero command would have been the
    # shutdown's, 1 s after the kill, when the run is stopped
    print(f"safe state {delay * 1e3:.0f} ms after the last Sensors frame (attempt {attempts})")
    assert 2.5 * PERIOD <= delay <= 3 * PERIOD + STALL_ALLOWANCE, f"{delay * 1e3:.0f} ms: not three periods"


def test_an_extended_id_and_remote_flood_is_counted_and_dropped_and_the_loop_runs_on(db):
    assert out("ext-flood-ctrl.rc").read_text().strip() == "0"
    c, text = counts("ext-flood-ctrl.txt")
    extended = int(re.search(r"extended_frames=(\d+)", text).group(1))
    remote = int(re.search(r"remote_frames=(\d+)", text).group(1))
    # what the controller counted against what was on the bus: every foreign frame between its
    # first and its last command at least, none it could not have seen (cangen's own pace in a
    # slow VM decides how much of the flood falls inside the run, so no fixed count)
    lines = out("ext-flood.candump").read_text().splitlines()
    at = lambda line: float(line[1 : line.index(")")])  # noqa: E731
    ext_t = [at(x) for x in lines if re.search(r" [0-9A-F]{8}#(?!R)", x)]
    rem_t = [at(x) for x in lines if "#R" in x]
    rows = frames("ext-flood.candump")
    cmd_t = [t for t, i, _ in rows if i == COMMAND]
    # Enable of each command, in order
    enabled = [db.decode_message(i, d, decode_choices=False)["Enable"] == 1 for t, i, d in rows if i == COMMAND]
    # (a few at the very end come while it winds down, after its counts are taken: 2 of 733 seen)
    inside = lambda ts: sum(1 for t in ts if cmd_t[0] <= t <= cmd_t[-1])  # noqa: E731
    slack = lambda n: 5 + n // 100  # noqa: E731
    n_ext, n_rem = inside(ext_t), inside(rem_t)
    assert n_ext >= 300 and n_ext - slack(n_ext) <= extended <= len(ext_t), (n_ext, extended, len(ext_t), text)
    assert n_rem >= 30 and n_rem - slack(n_rem) <= remote <= len(rem_t), (n_rem, remote, len(rem_t), text)
    assert "reopens=0" in text and "trips=0" in text, text
    # 3 s of measured control time at 100 Hz: about 300 steps (the VM's stalls stretch a few dt;
    # 253 seen with the host busy, 200 on 2026-12-21 with the host idle: the flood itself slows the
    # one-vCPU VM, so the lower bound only tells a loop that ran on from one the flood held). Control time restarts at each arming and `steps` counts them
    # all, so the bound is on the last arming's run of enabled commands: a VM stall that put the
    # plant in its safe stop holds the controller, which re-arms when the plant runs again (runs of
    # 87 and 271 steps, steps=358, in a run seen; 358 > 320 failed this check when it read `steps`)
    steps = int(re.search(r"steps=(\d+)", text).group(1))
    runs = [len(list(g)) for armed, g in itertools.groupby(enabled) if armed]
    arms = int(re.search(r"arms=(\d+)", text).group(1))
    assert runs and len(runs) == arms, (runs, text)
    assert 150 <= runs[-1] <= 320, (runs, steps, text)
    # every Sensors frame taken in and answered, counted rather than timed (the VM's stalls decide
    # when a command goes out, not whether). Timed per pair, a stall that hands the controller two
    # Sensors frames at once reads as one unanswered and one answered twice: 1 of 294 pairs here,
    # 22 of 286 on CI's machine, so the pairs are not judged in the VM.
    sensors = [t for t, i, _ in rows if i == SENSORS]
    taken = c.get("ok", 0) + c.get("lost_frames", 0)
    # none lost on the way in: every Sensors frame on the bus while the controller ran was accepted
    on_bus = sum(1 for t in sensors if cmd_t[0] <= t <= cmd_t[-1])
    assert on_bus - 2 <= taken <= len(sensors), (c, on_bus, len(sensors))
    # none lost on the way out: each armed step's command is on the bus (an implausible frame is
    # answered by the held command, also enabled), and every accepted frame was answered (the
    # disabled ones too, with Enable = 0; their count also holds the idle timer's zero commands
    # from before the first frame)
    implausible = int(re.search(r"implausible=(\d+)", text).group(1))
    assert steps <= sum(enabled) <= steps + implausible, (sum(enabled), steps, implausible)
    assert len(enabled) >= taken, (len(enabled), taken)


def kill_trials():
    n = int(out("kill-trials.txt").read_text())
    return [(k, "plant" if k % 2 == 0 else "ctrl") for k in range(n)]


def test_killing_either_process_gives_the_safe_state_in_every_trial(db):
    periods = {}
    already_safe = []
    # killed controllers whose plant stopped for a VM stall and resumed before its stop for the kill
    stopped_before = []
    # per trial: victim, delay, the last command's Enable and the gap before it (for a failure's message)
    seen = {}
    for k, victim in kill_trials():
        rows = frames(f"trial-{k}-{victim}.candump")
        commands = commands_of(db, rows)
        assert any(e for _, e in commands), f"trial {k}: the controller never armed"
        if victim == "plant":
            last = max(t for t, i, _ in rows if i == SENSORS)
            before = [e for t, e in commands if t <= last]
            plant = [db.decode_message(i, d, decode_choices=False)["State"] for t, i, d in rows if i == STATUS_PLANT and t <= last]
            if (before and not before[-1]) or (plant and plant[-1] != 1):
                # the controller was in its safe state before the kill (a VM stall longer than its
                # watchdog tripped it, latched), or the plant in its own safe stop (a stall longer
                # than the plant's command watchdog; the controller holds at its next frame, which
                # was the last: 0.5 ms after it in a run seen): nothing left to show
                already_safe.append(k)
                continue
            safe = [t for t, e in commands if t > last and not e]
        else:
            # the plant's watchdog counts valid commands, enabled or not
            last = max(t for t, _ in commands)
            safe, early = stop_for_the_kill(db, rows, last)
            if early:
                stopped_before.append(k)
        assert safe, f"trial {k} ({victim}): no safe state"
        if victim == "ctrl":
            # the safe stop by the fourth period after the last command (its status goes out
            # right after that period's Sensors frame)
            periods[k] = plant_periods(rows, last, safe[0])
        # the last command up to `last` (a killed plant's controller sends zero commands after it)
        upto = [(t, e) for t, e in commands if t <= last]
        gap = upto[-1][0] - upto[-2][0] if len(upto) > 1 else 0.0
        seen[k] = (victim, safe[0] - last, upto[-1][1] if upto else None, gap)
    # the delays, by victim
    delays = {v: [s[1] for s in seen.values() if s[0] == v] for v in ["plant", "ctrl"]}
    report = []
    for victim, d in delays.items():
        d = sorted(d)
        report.append(
            f"{victim} killed: {len(d)} trials, safe state after min {d[0] * 1e3:.0f} / median {d[len(d) // 2] * 1e3:.0f} / "
            f"max {d[-1] * 1e3:.0f} ms (three periods: {3 * PERIOD * 1e3:.0f} ms)"
        )
    report.append(f"controller tripped or plant in safe stop (a VM stall) before the kill: {len(already_safe)} trials {already_safe}")
    report.append(f"ctrl killed: the plant's periods (Sensors frames) until its safe stop: {dict(sorted(collections.Counter(periods.values()).items()))}")
    report.append(f"ctrl killed: the plant stopped for a VM stall and resumed, then stopped for the kill: {len(stopped_before)} trials {stopped_before}")
    out("kill-trials.report").write_text("\n".join(report) + "\n")
    print("\n".join(report))
    assert len(already_safe) + len(stopped_before) <= len(kill_trials()) // 10, (already_safe, stopped_before)
    # a killed plant: the controller's zero command at three periods, then the VM's stalls. A
    # killed controller: the plant notices at its next period after three (it checks the silence
    # once a period), so at its fourth. That is judged in the plant's periods, since a VM stall
    # delays it in wall time (309 and 339 ms seen against 4 periods + 100 ms, in 1 of 50 trials
    # each time) while the stalled plant catches up on periods without their frames (or skips
    # them) rather than sending them late. One period
    # more is allowed for a stall that makes the plant read the last command after its next period
    # had begun. In wall time only the lower bound is judged for it (the plant is stopped 0.6 s
    # after the kill, and its shutdown reports a safe stop too); the exact periods are unit-tested
    # on a virtual clock.
    bound = {"plant": 3 * PERIOD + STALL_ALLOWANCE, "ctrl": float("inf")}
    for victim, d in delays.items():
        off = {k: v for k, v in seen.items() if v[0] == victim and not 2.5 * PERIOD <= v[1] <= bound[victim]}
        assert not off, (victim, sorted(d), "trial: (victim, delay s, last command enabled, gap before it s)", off)
    # and at least one: the safe status goes out right after a period's Sensors frame, so a stop
    # with none between the last command and it would be a stop before the plant's watchdog ran
    assert all(1 <= n <= 5 for n in periods.values()), periods
