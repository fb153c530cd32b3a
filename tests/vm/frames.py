"""Writes the frames the vcan0 scenarios inject, into the results directory given as $1:

- valid-sensors.hex: one valid `Sensors` frame (candump hex), sent twice back to back to repeat a
  counter;
- trip-<cause>.log and trip-causes.txt: for each trip cause, a candump log that plays the plant at
  20 Hz: good frames (the controller arms after ten), the cause, good frames (the trip stays
  latched), a `RigCommand` reset (twice, consecutive counters, as `controller command` sends it),
  good frames (disabled, not armed);
- trip-node.toml, sync-node.toml, vm-ctrl-node.toml, vm-plant-node.toml: node settings for those
  runs;
- kill-trials.txt: how many kill trials to run ($EHPS_KILL_TRIALS, default 100);
- vm-drive.toml, vm-sensor-map.toml: the CiA 402 drive's settings and the rig's sensor map with
  timeouts this VM's stalls do not reach.

Every frame is laid out from protocol/ehps.dbc by cantools and protected by PyPI's autosar-e2e
(`e2e_p02_protect`), both independent of the Rust code under test."""
import os
import pathlib
import sys

import cantools
from e2e.p02 import e2e_p02_protect

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "python"))
from e2e_ids import data_id_list  # noqa: E402

DB = cantools.database.load_file(str(ROOT / "protocol" / "ehps.dbc"))
PERIOD = 0.050


class Sender:
    """Encodes messages with their E2E counters, as one node would."""

    def __init__(self):
        self.counters = {}

    def encode(self, name, counter=None, **signals):
        m = DB.get_message_by_name(name)
        protected = "CRC" in [s.name for s in m.signals]
        if protected:
            if counter is None:
                counter = self.counters.get(name, -1) + 1 & 0x0F
                self.counters[name] = counter
            signals = {"CRC": 0, "Counter": counter, **signals}
        data = bytearray(m.encode(signals, scaling=True, strict=True))
        if protected:
            e2e_p02_protect(data, data_id_list(name), length=len(data), increment_counter=False)
        return m.frame_id, bytes(data)

    def sensors(self, x_m=0.25, p1_bar=10.0, p2_bar=20.0, counter=None):
        return self.encode("Sensors", counter, Position=x_m, P1=p1_bar, P2=p2_bar)


def candump(frames, t0=0.0):
    return "".join(f"({t0 + k * PERIOD:.6f}) vcan0 {i:03X}#{d.hex().upper()}\n" for k, (i, d) in enumerate(frames))


def trip_sequence(cause):
    s = Sender()
    good = lambda n, x=0.25: [s.sensors(x) for _ in range(n)]  # noqa: E731
    frames = good(20)
    if cause == "over_pressure_p1":
        frames += [s.sensors(p1_bar=150.0)]
    elif cause == "out_of_stroke":
        # walked there at a plausible speed (20 mm a period at 20 Hz is 0.4 m/s)
        frames += [s.sensors(0.25 + 0.02 * k) for k in range(1, 13)] + [s.sensors(0.495)]
        frames += good(20, 0.495)
    elif cause == "position_jump":
        # 200 mm: the plausibility window grows with the time since the last used frame (0.5 m/s
        # times 50, 100, 150 ms at 20 Hz, plus canplayer's stalls), so the jump is far beyond it
        frames += [s.sensors(0.45) for _ in range(3)]
    elif cause == "wrong_sequence":
        last = s.counters["Sensors"]
        frames += [s.sensors(counter=(last + 8 + k) & 0x0F) for k in range(3)]
        # the stale frames did not advance the receiver: the next good one follows `last`
        s.counters["Sensors"] = last
    elif cause == "plant_fault":
        frames += [s.encode("Status_Plant", Node="plant", State="fault", TripCause="over_pressure_p1", FaultCode=0)]
    else:
        raise ValueError(cause)
    x = 0.495 if cause == "out_of_stroke" else 0.25
    frames += good(20, x)
    reset = Sender()
    frames += [reset.encode("RigCommand", Command="reset"), reset.encode("RigCommand", Command="reset")]
    frames += good(15, x)
    return frames


CAUSES = ["over_pressure_p1", "out_of_stroke", "position_jump", "wrong_sequence", "plant_fault"]

if __name__ == "__main__":
    out = pathlib.Path(sys.argv[1])
    i, d = Sender().sensors(counter=7)
    (out / "valid-sensors.hex").write_text(d.hex().upper() + "\n")
    for cause in CAUSES:
        (out / f"trip-{cause}.log").write_text(candump(trip_sequence(cause)))
    (out / "trip-causes.txt").write_text(" ".join(CAUSES) + "\n")
    # a watchdog of ten periods: this VM stalls for tens of ms, and canplayer with it
    (out / "trip-node.toml").write_text("watchdog_periods = 10\n")
    # the 100 Hz real-time scenarios: watchdogs of 20 periods (200 ms) on both sides, since this
    # VM stalls for tens of ms and a controller's trip latches (the watchdogs' three periods are
    # tested at 20 Hz, in the kill trials, and on a virtual clock)
    (out / "vm-ctrl-node.toml").write_text("watchdog_periods = 20\n")
    (out / "vm-plant-node.toml").write_text("watchdog_periods = 20\n")
    # a lock-step timeout far from three periods, so that a watchdog switched by Sync would show
    (out / "sync-node.toml").write_text("lockstep_timeout_s = 2.0\n")
    (out / "kill-trials.txt").write_text(os.environ.get("EHPS_KILL_TRIALS", "100") + "\n")
    # the CiA 402 scenarios: heartbeats and their timeouts, SDO and transition timeouts that the
    # VM's stalls of tens of ms do not reach (the defaults' 0.1/0.3 s are tested on a virtual
    # clock, tests/tests/canopen_rig.rs); the rig's sensor map with message timeouts of 0.5 s
    (out / "vm-drive.toml").write_text(
        "heartbeat_producer_s = 0.2\nheartbeat_timeout_s = 1.0\nmaster_heartbeat_s = 0.2\n"
        "drive_heartbeat_timeout_s = 1.0\nsdo_timeout_s = 2.0\nboot_timeout_s = 20.0\n"
        "transition_timeout_s = 2.0\n"
    )
    rig_map = (ROOT / "config" / "sensor-map-rig.toml").read_text()
    rig_map = rig_map.replace('dbc = "rig-sensors.dbc"', f'dbc = "{ROOT / "config" / "rig-sensors.dbc"}"')
    rig_map = rig_map.replace("timeout_s = 0.01", "timeout_s = 0.5")
    assert rig_map.count("timeout_s = 0.5") == 2, "config/sensor-map-rig.toml changed its timeouts"
    (out / "vm-sensor-map.toml").write_text(rig_map)
