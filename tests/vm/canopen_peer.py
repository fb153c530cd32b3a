"""Independent CANopen peers for the CiA 402 scenarios on vcan0 (tests/vm/guest-canopen.sh), built
on python `canopen` 2.4.1 and `canopen/ehps-drive.eds` alone, not on the Rust code under test.

- `master`: `canopen.BaseNode402` as the master of the plant emulator's drive: NMT reset
  communication and the boot-up, SDO reads and writes (heartbeats both ways, 0x6007, the mode),
  the PDO remap by `PdoMap.save()` (which writes it in CANopenNode's order), read back by
  `setup_402_state_machine()`, NMT start, the state machine walked by RPDO and judged by TPDO to
  operation enabled, target velocities by RPDO read back as velocity actual by TPDO (one inside
  the pump's speed limit, one beyond it), then the master's heartbeat stopped: the drive's
  consumer must answer with EMCY 0x8130, fault (0x6007 = 1) and pre-operational. SYNC and the
  master's heartbeat come from threads (the test VM has no CAN_BCM for python-can's
  `send_periodic`).
- `drive`: a `canopen.LocalNode` with the same EDS as the controller's counterpart, with the glue
  LocalNode lacks (upstream canopen #145, #328, #555, #558): NMT reset communication and reset
  node restore the defaults and send the boot-up; the PDO mapping the master writes is checked as
  CANopenNode checks it and applied when the PDO becomes valid; RPDOs are written into the
  object dictionary (synchronous ones at the next SYNC); controlwords are answered with the CiA
  402 statusword; 0x6061 follows 0x6060; the TPDOs go out on SYNC in operational; the heartbeat
  follows 0x1017 from a thread; the pump is ideal (0x606C = 0x60FF while operation is enabled).
  Each SYNC also gets the native `Sensors` frame (cantools + autosar-e2e, tests/vm/frames.py's
  `Sender`), a cylinder standing at 0.25 m.

Both write a JSON result (`--out`); times are `time.time()`, the clock candump stamps with.
Usage: canopen_peer.py master|drive --out RESULT.json [--channel vcan0] [--interface socketcan]
"""
import argparse
import json
import pathlib
import signal
import struct
import sys
import threading
import time
import traceback

T_START = time.time()
ROOT = pathlib.Path(__file__).resolve().parents[2]
EDS = str(ROOT / "canopen" / "ehps-drive.eds")
SYNC_ID = 0x080

import canopen  # noqa: E402  (about 8 s in the test VM: after T_START on purpose)

T_IMPORTED = time.time()


class Periodic(threading.Thread):
    """Calls `fn` every `period` s (drift-free; a late tick skips what it missed) until stopped."""

    def __init__(self, period, fn):
        super().__init__(daemon=True)
        self.period, self.fn = period, fn
        self.halt = threading.Event()
        self.errors = []

    def run(self):
        due = time.monotonic()
        while not self.halt.is_set():
            try:
                self.fn()
            except Exception as e:  # recorded, and the test fails on it
                self.errors.append(repr(e))
            due += self.period
            now = time.monotonic()
            while due <= now:
                due += self.period
            self.halt.wait(due - now)

    def stop(self):
        self.halt.set()
        self.join(2.0)


def write_json(path, result):
    pathlib.Path(path).write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")


# --------------------------------------------------------------------------------------------
# master: python canopen's BaseNode402 drives the plant emulator's drive


def run_master(args):
    r = {"role": "master", "t_start": T_START, "import_s": T_IMPORTED - T_START, "steps": [], "errors": []}

    def step(name, **kw):
        r["steps"].append({"t": time.time(), "name": name, **kw})
        print(f"{time.time() - T_START:8.3f} s  {name} {kw if kw else ''}", flush=True)

    network = canopen.Network()
    node = canopen.BaseNode402(args.node, EDS)
    # the VM runs Python about 40x slower than the host and stalls for tens of ms
    node.sdo.RESPONSE_TIMEOUT = 3.0
    node.TIMEOUT_SWITCH_STATE_FINAL = 20.0
    node.TIMEOUT_SWITCH_STATE_SINGLE = 5.0
    node.TIMEOUT_CHECK_TPDO = 3.0
    network.add_node(node)
    network.connect(interface=args.interface, channel=args.channel)

    heartbeats = []  # (t, state) of the drive's heartbeat and boot-up frames
    bootup = threading.Event()

    def on_heartbeat(state):
        heartbeats.append((time.time(), state))
        if state == 0:
            bootup.set()

    node.nmt.add_heartbeat_callback(on_heartbeat)
    tpdos = []  # (t, statusword, velocity actual)

    emcys = []
    node.emcy.add_callback(lambda e: emcys.append({"t": time.time(), "code": e.code, "register": e.register}))

    master_hb = {"sent": 0, "last": None}

    def send_master_heartbeat():
        network.send_message(0x700 + args.master_id, bytes([0x05]))
        master_hb["sent"] += 1
        master_hb["last"] = time.time()

    syncs = {"sent": 0}

    def send_sync():
        network.send_message(SYNC_ID, b"")
        syncs["sent"] += 1

    hb_thread = Periodic(args.master_heartbeat_s, send_master_heartbeat)
    sync_thread = Periodic(1.0 / args.sync_hz, send_sync)
    try:
        # the drive booted before this process was up: reset its communication, see the boot-up
        hb_thread.start()
        bootup.clear()
        node.nmt.state = "RESET COMMUNICATION"
        step("NMT reset communication sent")
        if not bootup.wait(20.0):
            raise RuntimeError("no boot-up within 20 s of NMT reset communication")
        step("boot-up received")
        r["device_type"] = node.sdo[0x1000].raw
        r["supported_modes"] = node.sdo[0x6502].raw
        r["product_code"] = node.sdo[0x1018][2].raw
        r["device_name"] = node.sdo[0x1008].raw
        step("identity read", device_type=hex(r["device_type"]), supported_modes=hex(r["supported_modes"]))
        # EDS defaults: no heartbeat (0x1017 = 0), no consumer (0x1016:01 = 0), 0x6007 = 1 (fault)
        r["defaults"] = {
            "1017": node.sdo[0x1017].raw,
            "1016_01": node.sdo[0x1016][1].raw,
            "6007": node.sdo[0x6007].raw,
        }
        node.sdo[0x1017].raw = int(args.drive_heartbeat_s * 1000)
        consumer = (args.master_id << 16) | int(args.consumer_s * 1000)
        node.sdo[0x1016][1].raw = consumer
        node.sdo[0x6007].raw = 1
        r["written"] = {"1017": node.sdo[0x1017].raw, "1016_01": node.sdo[0x1016][1].raw, "6007": node.sdo[0x6007].raw}
        step("heartbeats configured", **r["written"])
        # the PDOs, remapped by canopen's own save(): invalid, count 0, entries, count, type, valid
        node.tpdo.read()
        node.rpdo.read()
        tpdo, rpdo = node.tpdo[1], node.rpdo[1]
        tpdo.clear()
        tpdo.add_variable(0x6041)
        tpdo.add_variable(0x606C)
        tpdo.trans_type = 1
        tpdo.enabled = True
        tpdo.save()
        rpdo.clear()
        rpdo.add_variable(0x6040)
        rpdo.add_variable(0x60FF)
        rpdo.trans_type = 255
        rpdo.enabled = True
        rpdo.save()
        step("PDOs remapped")
        # read back from the drive (setup_402_state_machine needs 0x6041 in a TPDO)
        node.setup_402_state_machine(read_pdos=True)
        r["pdo_read_back"] = {
            "tpdo1": {"cob_id": node.tpdo[1].cob_id, "trans_type": node.tpdo[1].trans_type, "enabled": node.tpdo[1].enabled,
                      "map": [[v.index, v.subindex, v.length] for v in node.tpdo[1]]},
            "rpdo1": {"cob_id": node.rpdo[1].cob_id, "trans_type": node.rpdo[1].trans_type, "enabled": node.rpdo[1].enabled,
                      "map": [[v.index, v.subindex, v.length] for v in node.rpdo[1]]},
        }
        step("PDOs read back", **r["pdo_read_back"])
        node.tpdo[1].add_callback(lambda m: tpdos.append((time.time(), m[0x6041].raw, m[0x606C].raw)))
        node.sdo[0x6060].raw = 3  # profile velocity
        r["mode_display"] = node.sdo[0x6061].raw
        node.sdo[0x60FF].raw = 0
        node.rpdo_pointers[0x60FF].raw = 0
        step("profile velocity, target 0", mode_display=r["mode_display"])
        sync_thread.start()
        node.nmt.state = "OPERATIONAL"
        step("NMT start sent")
        if node.tpdo[1].wait_for_reception(10.0) is None:
            raise RuntimeError("no TPDO within 10 s of NMT start")
        r["state_before"] = node.state
        step("first TPDO", state=node.state, statusword=hex(node.statusword))
        node.state = "OPERATION ENABLED"
        r["state_enabled"] = node.state
        step("operation enabled", statusword=hex(node.statusword))

        def follow(units, hold=5, timeout=10.0):
            """Target `units` by RPDO, then TPDOs until `hold` in a row carry what the pump should
            turn at (the target within its speed limit) or `timeout` passes."""
            want = max(-args.limit_units, min(args.limit_units, units))
            sent = time.time()
            node.rpdo_pointers[0x60FF].raw = units
            node.rpdo[1].transmit()
            while time.time() < sent + timeout:
                after = [v for t, _, v in tpdos if t > sent]
                if len(after) >= hold and all(v == want for v in after[-hold:]):
                    break
                node.tpdo[1].wait_for_reception(1.0)
            after = [(t, sw, v) for t, sw, v in tpdos if t > sent]
            first = next((t for t, _, v in after if v == want), None)
            out = {"target": units, "expected": want, "sent": sent, "first_at": first,
                   "last": [[sw, v] for _, sw, v in after[-hold:]], "tpdos_after": len(after)}
            step(f"target {units}", expected=want, last=out["last"][-1:] if after else None,
                 delay=None if first is None else round(first - sent, 3))
            return out

        r["targets"] = [follow(u) for u in args.targets]
        r["state_after_targets"] = node.state
        # the drive's heartbeat consumer, as configured above: no master heartbeat
        hb_thread.stop()
        r["master_heartbeat_stopped"] = master_hb["last"]
        step("master heartbeat stopped", last=master_hb["last"])
        deadline = time.time() + args.consumer_s + 5.0
        while time.time() < deadline and not any(e["code"] == 0x8130 for e in emcys):
            time.sleep(0.05)
        # what the drive shows afterwards: its heartbeat's NMT state, then 0x6041/0x603F by SDO
        # (pre-operational sends no TPDO; SDO still works)
        time.sleep(2 * args.drive_heartbeat_s + 0.2)
        r["drive_nmt_after_loss"] = heartbeats[-1][1] if heartbeats else None
        r["statusword_after_loss"] = node.sdo[0x6041].raw
        r["error_code_after_loss"] = node.sdo[0x603F].raw
        step("after the heartbeat loss", nmt=r["drive_nmt_after_loss"], statusword=hex(r["statusword_after_loss"]),
             error_code=hex(r["error_code_after_loss"]))
    except Exception as e:
        r["errors"].append("".join(traceback.format_exception(e)))
        print(r["errors"][-1], file=sys.stderr, flush=True)
    finally:
        sync_thread.stop()
        hb_thread.stop()
        r["errors"] += sync_thread.errors + hb_thread.errors
        r["emcy"] = emcys
        r["heartbeats"] = heartbeats
        r["tpdos"] = tpdos
        r["syncs_sent"] = syncs["sent"]
        r["master_heartbeats_sent"] = master_hb["sent"]
        r["t_end"] = time.time()
        write_json(args.out, r)
        network.disconnect()
    return 0 if not r["errors"] else 1


# --------------------------------------------------------------------------------------------
# drive: a canopen.LocalNode as the controller's CiA 402 drive, with the glue it needs

# statusword values (CiA 402 table 30) with bit 9 (remote) set and bit 4 (voltage enabled) where
# the power stage is on: the master must mask them (0x4F/0x6F)
REMOTE, VOLTAGE = 0x0200, 0x0010
STATUSWORD = {
    "NOT READY TO SWITCH ON": 0x0000,
    "SWITCH ON DISABLED": 0x0040 | REMOTE,
    "READY TO SWITCH ON": 0x0021 | REMOTE,
    "SWITCHED ON": 0x0023 | VOLTAGE | REMOTE,
    "OPERATION ENABLED": 0x0027 | VOLTAGE | REMOTE,
    "QUICK STOP ACTIVE": 0x0007 | VOLTAGE | REMOTE,
    "FAULT": 0x0008 | REMOTE,
}
TARGET_REACHED = 0x0400
NMT_NAMES = {0x01: "start", 0x02: "stop", 0x80: "pre-operational", 0x81: "reset node", 0x82: "reset communication"}
PRE_OPERATIONAL, OPERATIONAL, STOPPED = 0x7F, 0x05, 0x04
PDO_INVALID = 0x8000_0000


def next_state(state, cw, last_cw):
    """CiA 402 figure 16 / table 34: the state a controlword leads to from `state`."""
    if state == "FAULT":
        return "SWITCH ON DISABLED" if cw & 0x80 and not last_cw & 0x80 else state
    if cw & 0x80:
        return state  # fault reset outside fault: nothing
    if cw & 0x02 == 0:  # disable voltage: 7, 9, 10, 12
        return "SWITCH ON DISABLED" if state in ("READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED", "QUICK STOP ACTIVE") else state
    if cw & 0x04 == 0:  # quick stop: 7, 10, 11
        if state in ("READY TO SWITCH ON", "SWITCHED ON"):
            return "SWITCH ON DISABLED"
        return "QUICK STOP ACTIVE" if state == "OPERATION ENABLED" else state
    if cw & 0x07 == 0x06:  # shutdown: 2, 6, 8
        return "READY TO SWITCH ON" if state in ("SWITCH ON DISABLED", "SWITCHED ON", "OPERATION ENABLED") else state
    if cw & 0x0F == 0x07:  # switch on: 3; disable operation: 5
        return "SWITCHED ON" if state in ("READY TO SWITCH ON", "OPERATION ENABLED") else state
    if cw & 0x0F == 0x0F:  # enable operation: 4, 16 (3 + 4 from ready to switch on)
        return "OPERATION ENABLED" if state in ("READY TO SWITCH ON", "SWITCHED ON", "QUICK STOP ACTIVE") else state
    return state


class FakeDrive:
    """A LocalNode and its glue. Callbacks run in canopen's notifier thread; the heartbeat in its own."""

    def __init__(self, args, network):
        sys.path.insert(0, str(ROOT / "tests" / "vm"))
        from frames import Sender  # cantools + autosar-e2e, as the injected frames

        self.args, self.network = args, network
        self.sender = Sender()
        self.node = canopen.LocalNode(args.node, EDS)
        self.id = args.node
        self.lock = threading.RLock()
        self.nmt = None  # powered off
        self.state = "NOT READY TO SWITCH ON"
        self.last_cw = 0
        self.rpdos = {}  # cob-id -> (pdo number, transmission type, [(index, sub, bits)])
        self.tpdos = {}  # pdo number -> (cob-id, transmission type, [(index, sub, bits)])
        self.pending = {}  # synchronous RPDO data, applied at the next SYNC
        self.sync_counts = {}
        self.r = {"role": "drive", "t_start": T_START, "import_s": T_IMPORTED - T_START, "errors": [], "sdo_writes": [],
                  "sdo_aborts": [], "nmt": [], "controlwords": [], "states": [], "rpdos": 0, "rpdo_targets": [],
                  "syncs": 0, "tpdos_sent": 0, "sensors_sent": 0, "heartbeats_sent": 0, "boot_ups": []}
        network.add_node(self.node)
        # LocalNode's NmtSlave starts its heartbeat on a 0x1017 write with send_periodic, which needs
        # CAN_BCM (not in the test VM's kernel): ours is a thread
        self.node._write_callbacks.remove(self.node.nmt.on_write)
        self.node.add_write_callback(self.on_write)
        network.subscribe(0x000, self.guard(self.on_nmt))
        network.subscribe(SYNC_ID, self.guard(self.on_sync))
        self.next_heartbeat = None
        self.wake, self.halt = threading.Event(), threading.Event()
        self.heartbeat = threading.Thread(target=self.heartbeat_loop, daemon=True)

    def guard(self, fn):
        def call(*a, **kw):
            try:
                with self.lock:
                    return fn(*a, **kw)
            except Exception:
                self.r["errors"].append(traceback.format_exc())
        return call

    # -- the object dictionary
    def get(self, index, sub=0):
        obj = self.node._find_object(index, sub)
        return obj.decode_raw(self.node.get_data(index, sub))

    def put(self, index, sub, value):
        obj = self.node._find_object(index, sub)
        self.node.data_store.setdefault(index, {})[sub] = obj.encode_raw(value)

    def reset_range(self, lo, hi):
        for index in [i for i in self.node.data_store if lo <= i <= hi]:
            del self.node.data_store[index]

    # -- NMT and boot-up
    def power_on(self):
        with self.lock:
            self.state = "SWITCH ON DISABLED"  # not ready to switch on, then transition 1 by itself
            self.boot("power on")
        self.heartbeat.start()

    def boot(self, why):
        for cob in list(self.rpdos):
            self.network.unsubscribe(cob, self.on_rpdo)
        self.rpdos, self.tpdos, self.pending, self.sync_counts = {}, {}, {}, {}
        self.network.send_message(0x700 + self.id, b"\x00")
        self.r["boot_ups"].append({"t": time.time(), "why": why})
        self.nmt = PRE_OPERATIONAL
        self.apply_pdo_comm()
        self.refresh_statusword()
        self.schedule_heartbeat()

    def on_nmt(self, can_id, data, timestamp):
        if len(data) != 2 or data[1] not in (0, self.id) or self.nmt is None:
            return
        cmd = data[0]
        self.r["nmt"].append({"t": time.time(), "command": cmd, "name": NMT_NAMES.get(cmd, "?")})
        if cmd == 0x01:
            self.nmt = OPERATIONAL
        elif cmd == 0x02:
            self.nmt = STOPPED
        elif cmd == 0x80:
            self.nmt = PRE_OPERATIONAL
        elif cmd == 0x82:  # the communication area back to its defaults
            self.reset_range(0x1000, 0x1FFF)
            self.boot("reset communication")
        elif cmd == 0x81:
            self.reset_range(0x0000, 0xFFFF)
            self.state, self.last_cw = "SWITCH ON DISABLED", 0
            self.boot("reset node")

    def schedule_heartbeat(self):
        period = self.get(0x1017) / 1000.0
        self.next_heartbeat = time.monotonic() + period if period > 0 else None
        self.wake.set()

    def heartbeat_loop(self):
        """The heartbeat producer, per 0x1017 (its own thread: LocalNode's needs CAN_BCM)."""
        while not self.halt.is_set():
            with self.lock:
                due = self.next_heartbeat
            if due is None or due > time.monotonic():
                if self.wake.wait(1.0 if due is None else due - time.monotonic()):
                    self.wake.clear()
                continue
            try:
                with self.lock:
                    if self.nmt is None or self.next_heartbeat is None:
                        continue
                    self.network.send_message(0x700 + self.id, bytes([self.nmt]))
                    self.r["heartbeats_sent"] += 1
                    period = self.get(0x1017) / 1000.0
                    self.next_heartbeat = max(self.next_heartbeat + period, time.monotonic())
            except Exception:
                self.r["errors"].append(traceback.format_exc())

    # -- SDO writes: checks and side effects (called before the value is stored)
    def on_write(self, index, subindex, od, data):
        try:
            with self.lock:
                value = od.decode_raw(data)
                self.r["sdo_writes"].append({"t": time.time(), "index": index, "sub": subindex, "value": value})
                self.check_pdo_write(index, subindex, value)
                if index == 0x1017:
                    self.node.data_store.setdefault(index, {})[subindex] = bytes(data)
                    self.schedule_heartbeat()
                elif index == 0x6060:
                    self.put(0x6061, 0, value)  # the mode is taken at once
                elif index == 0x6040:
                    self.controlword(value, "sdo")
                if index in (0x1400, 0x1401, 0x1800, 0x1801) and subindex in (1, 2):
                    self.node.data_store.setdefault(index, {})[subindex] = bytes(data)
                    self.apply_pdo_comm()
        except canopen.sdo.SdoAbortedError as e:
            self.r["sdo_aborts"].append({"t": time.time(), "index": index, "sub": subindex, "code": e.code})
            raise
        except Exception:
            self.r["errors"].append(traceback.format_exc())
            raise

    def check_pdo_write(self, index, sub, value):
        """CANopenNode's rules: a valid PDO's mapping is not changed (0x06010000); entries only
        while the count is 0; the count only over entries that exist and fit 64 bits (0x06040042)."""
        comm = {0x1600: 0x1400, 0x1601: 0x1401, 0x1A00: 0x1800, 0x1A01: 0x1801}.get(index)
        if comm is None:
            return
        if not self.get(comm, 1) & PDO_INVALID:
            raise canopen.sdo.SdoAbortedError(0x06010000)
        if sub == 0:
            entries = [self.get(index, s) for s in range(1, value + 1)]
            if any(e == 0 for e in entries) or sum(e & 0xFF for e in entries) > 64:
                raise canopen.sdo.SdoAbortedError(0x06040042)
        elif self.get(index, 0) != 0:
            raise canopen.sdo.SdoAbortedError(0x06010000)

    def mapping(self, map_index):
        entries = [self.get(map_index, s) for s in range(1, self.get(map_index, 0) + 1)]
        return [(e >> 16, (e >> 8) & 0xFF, e & 0xFF) for e in entries]

    def apply_pdo_comm(self):
        """The PDOs as their communication parameters (and mappings) say now."""
        for cob in list(self.rpdos):
            self.network.unsubscribe(cob, self.on_rpdo)
        self.rpdos, self.tpdos = {}, {}
        for n, (comm, mp) in enumerate([(0x1400, 0x1600), (0x1401, 0x1601)], 1):
            cob = self.get(comm, 1)
            if not cob & PDO_INVALID:
                self.rpdos[cob & 0x7FF] = (n, self.get(comm, 2), self.mapping(mp))
                self.network.subscribe(cob & 0x7FF, self.on_rpdo)
        for n, (comm, mp) in enumerate([(0x1800, 0x1A00), (0x1801, 0x1A01)], 1):
            cob = self.get(comm, 1)
            if not cob & PDO_INVALID:
                self.tpdos[n] = (cob & 0x7FF, self.get(comm, 2), self.mapping(mp))

    # -- PDOs
    def on_rpdo(self, can_id, data, timestamp):
        try:
            with self.lock:
                if self.nmt != OPERATIONAL or can_id not in self.rpdos:
                    return
                n, tt, entries = self.rpdos[can_id]
                if len(data) < sum(bits for _, _, bits in entries) // 8:
                    return  # shorter than its mapping: not processed (CiA 301 7.2.2.2)
                self.r["rpdos"] += 1
                if tt <= 240:
                    self.pending[can_id] = bytes(data)
                else:
                    self.apply_rpdo(entries, bytes(data))
        except Exception:
            self.r["errors"].append(traceback.format_exc())

    def apply_rpdo(self, entries, data):
        offset = 0
        for index, sub, bits in entries:
            chunk = data[offset:offset + bits // 8]
            offset += bits // 8
            self.node.data_store.setdefault(index, {})[sub] = chunk
            if index == 0x6040:
                self.controlword(struct.unpack("<H", chunk)[0], "rpdo")
            elif index == 0x60FF:
                self.r["rpdo_targets"].append(struct.unpack("<i", chunk)[0])

    def on_sync(self, can_id, data, timestamp):
        self.r["syncs"] += 1
        if self.nmt == OPERATIONAL:
            for cob, d in list(self.pending.items()):
                self.apply_rpdo(self.rpdos[cob][2], d)
            self.pending = {}
            # an ideal pump: it turns at the target while operation is enabled, halt clear
            running = self.state == "OPERATION ENABLED" and not self.get(0x6040) & 0x0100
            self.put(0x606C, 0, self.get(0x60FF) if running else 0)
            self.refresh_statusword()
            for n, (cob, tt, entries) in sorted(self.tpdos.items()):
                if not 1 <= tt <= 240:
                    continue
                self.sync_counts[n] = self.sync_counts.get(n, 0) + 1
                if self.sync_counts[n] < tt:
                    continue
                self.sync_counts[n] = 0
                payload = b"".join(self.node.get_data(i, s)[:bits // 8] for i, s, bits in entries)
                self.network.send_message(cob, payload)
                self.r["tpdos_sent"] += 1
        # the cylinder's sensors answer every SYNC, whatever the drive's NMT state
        frame_id, payload = self.sender.sensors(x_m=0.25, p1_bar=10.0, p2_bar=20.0)
        self.network.send_message(frame_id, payload)
        self.r["sensors_sent"] += 1

    # -- CiA 402
    def controlword(self, cw, via):
        before = self.state
        self.state = next_state(self.state, cw, self.last_cw)
        self.last_cw = cw
        if not self.r["controlwords"] or self.r["controlwords"][-1]["cw"] != cw:
            self.r["controlwords"].append({"t": time.time(), "cw": cw, "via": via})
        if self.state != before:
            self.r["states"].append({"t": time.time(), "from": before, "to": self.state, "cw": cw})
        self.refresh_statusword()

    def refresh_statusword(self):
        sw = STATUSWORD[self.state]
        if self.state == "OPERATION ENABLED" and abs(self.get(0x60FF) - self.get(0x606C)) <= 10:
            sw |= TARGET_REACHED
        self.put(0x6041, 0, sw)

    def finish(self):
        self.halt.set()
        self.wake.set()
        self.heartbeat.join(2.0)
        with self.lock:
            self.r["final"] = {"nmt": self.nmt, "state": self.state, "statusword": self.get(0x6041),
                               "rpdo": {hex(k): v for k, v in self.rpdos.items()},
                               "tpdo": {str(k): v for k, v in self.tpdos.items()}, "mode_display": self.get(0x6061)}
            self.r["t_end"] = time.time()
            return self.r


def run_drive(args, stop=None):
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        signal.signal(signal.SIGINT, lambda *_: stop.set())
    network = canopen.Network()
    network.connect(interface=args.interface, channel=args.channel)
    drive = FakeDrive(args, network)
    drive.power_on()
    if args.ready:
        pathlib.Path(args.ready).write_text(f"{time.time()}\n")
    print(f"{time.time() - T_START:8.3f} s  fake drive {args.node} up (import {T_IMPORTED - T_START:.1f} s)", flush=True)
    end = time.monotonic() + args.duration if args.duration else None
    while not stop.wait(0.5):
        if end is not None and time.monotonic() >= end:
            break
    r = drive.finish()
    network.disconnect()
    write_json(args.out, r)
    print(f"{time.time() - T_START:8.3f} s  fake drive stopped: {len(r['sdo_writes'])} SDO writes, {r['rpdos']} RPDOs, "
          f"{r['syncs']} SYNCs, {r['tpdos_sent']} TPDOs, state {r['final']['state']}, errors {len(r['errors'])}", flush=True)
    return 0 if not r["errors"] else 1


def parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("role", choices=["master", "drive"])
    p.add_argument("--out", required=True, help="the JSON result")
    p.add_argument("--interface", default="socketcan")
    p.add_argument("--channel", default="vcan0")
    p.add_argument("--node", type=int, default=4)
    p.add_argument("--master-id", type=int, default=100)
    # master
    p.add_argument("--sync-hz", type=float, default=20.0)
    p.add_argument("--master-heartbeat-s", type=float, default=0.2)
    p.add_argument("--drive-heartbeat-s", type=float, default=0.2, help="written to the drive's 0x1017")
    p.add_argument("--consumer-s", type=float, default=1.5, help="written to the drive's 0x1016:01")
    p.add_argument("--targets", type=lambda s: [int(x) for x in s.split(",")], default=[4775, 40000, 0],
                   help="target velocities, drive units (0.1 rpm)")
    p.add_argument("--limit-units", type=int, default=30000, help="the pump's speed limit, 100π rad/s in 0.1 rpm")
    # drive
    p.add_argument("--ready", help="a file written once the fake drive is on the bus")
    p.add_argument("--duration", type=float, help="run this long (default: until SIGTERM)")
    return p.parse_args(argv)


if __name__ == "__main__":
    a = parse()
    sys.exit(run_master(a) if a.role == "master" else run_drive(a))
