#!/bin/sh
# The CANopen scenarios on vcan0 (sourced by guest-tests.sh; alone, `EHPS_GUEST_SCRIPT=$PWD/tests/vm/guest-canopen.sh
# tests/vm/run` runs only these, with the same two arguments as guest-tests.sh):
# the controller as CiA 402 master of the emulated rig with the rig's DBC-mapped sensors, the
# processes killed under it, and independent python-canopen peers on either side (the emulator's
# drive under a python master, the controller over a python LocalNode drive). At 50 Hz (the
# loop) and 20 Hz (the kills, the peers): this VM stalls for tens of ms; vm-drive.toml and
# vm-sensor-map.toml (tests/vm/frames.py) give heartbeat and message timeouts that such stalls
# do not reach. tests/python/test_vcan_canopen.py checks the results.
if [ -z "${PLANT:-}" ]; then
  set -u
  REPO=$1
  OUT=$2
  export RUST_LOG=${RUST_LOG:-info}
  step() { echo "== $(date +%T.%N | cut -c1-12) $*"; }
  . "$REPO/tests/vm/guest-binaries.sh"
fi

step "CiA 402: the controller as master of the emulated drive, DBC-mapped sensors, the paper's scenario (real time, 50 Hz)"
candump -L -r 8388608 vcan0 > "$OUT/cia402.candump" &
DUMP=$!
sleep 0.3
"$PLANT" run --bus vcan0 --rate 50 --drive cia402 --drive-config "$OUT/vm-drive.toml" \
  --sensor-map "$OUT/vm-sensor-map.toml" > "$OUT/cia402-plant.txt" 2>&1 &
P=$!
timeout 120 "$CTRL" run --bus vcan0 --algorithm pid --rate 50 --duration 8 --arm --drive cia402 \
  --drive-config "$OUT/vm-drive.toml" --sensor-map "$OUT/vm-sensor-map.toml" \
  --node-config "$OUT/vm-ctrl-node.toml" > "$OUT/cia402-ctrl.txt" 2>&1
echo $? > "$OUT/cia402-ctrl.rc"
sleep 0.3
kill -TERM $P
wait $P
echo $? > "$OUT/cia402-plant.rc"
sleep 0.3
kill $DUMP

for VICTIM in rig ctrl; do
  step "CiA 402: the $VICTIM killed under the armed loop (real time, 20 Hz)"
  candump -L -r 8388608 vcan0 > "$OUT/cia402-kill-$VICTIM.candump" &
  DUMP=$!
  sleep 0.3
  "$PLANT" run --bus vcan0 --rate 20 --drive cia402 --drive-config "$OUT/vm-drive.toml" \
    --sensor-map "$OUT/vm-sensor-map.toml" > "$OUT/cia402-kill-$VICTIM-plant.txt" 2>&1 &
  P=$!
  "$CTRL" run --bus vcan0 --algorithm pid --rate 20 --arm --drive cia402 --drive-config "$OUT/vm-drive.toml" \
    --sensor-map "$OUT/vm-sensor-map.toml" --node-config "$OUT/vm-ctrl-node.toml" > "$OUT/cia402-kill-$VICTIM-ctrl.txt" 2>&1 &
  C=$!
  sleep 6
  if [ $VICTIM = rig ]; then kill -KILL $P; else kill -KILL $C; fi
  sleep 3
  kill -TERM $P $C 2> /dev/null
  wait $P $C 2> /dev/null
  sleep 0.3
  kill $DUMP
done

# Independent peers (tests/vm/canopen_peer.py): python `canopen` 2.4.1 with canopen/ehps-drive.eds
# on either side of the Rust code, at 20 Hz (Python runs about 40x slower in this VM). The
# guest's environment is empty: the venv of tests/run-all (with canopen, cantools, autosar-e2e),
# else python3; a peer that cannot import them says so in its peer-*.txt.
PY=$REPO/target/venv/bin/python
[ -x "$PY" ] || PY=python3

step "CiA 402 peer: python canopen's BaseNode402 as the master of the emulated drive (real time, 20 Hz)"
candump -L -r 8388608 vcan0 > "$OUT/peer-master.candump" &
DUMP=$!
sleep 0.3
"$PLANT" run --bus vcan0 --rate 20 --drive cia402 --drive-config "$OUT/vm-drive.toml" > "$OUT/peer-master-plant.txt" 2>&1 &
P=$!
timeout 180 "$PY" "$REPO/tests/vm/canopen_peer.py" master --channel vcan0 --out "$OUT/peer-master.json" > "$OUT/peer-master.txt" 2>&1
echo $? > "$OUT/peer-master.rc"
kill -TERM $P
wait $P
echo $? > "$OUT/peer-master-plant.rc"
sleep 0.3
kill $DUMP

step "CiA 402 peer: a python canopen LocalNode as the controller's drive (real time, 20 Hz)"
candump -L -r 8388608 vcan0 > "$OUT/peer-drive.candump" &
DUMP=$!
sleep 0.3
rm -f "$OUT/peer-drive.ready"
"$PY" "$REPO/tests/vm/canopen_peer.py" drive --channel vcan0 --out "$OUT/peer-drive.json" --ready "$OUT/peer-drive.ready" > "$OUT/peer-drive.txt" 2>&1 &
D=$!
i=0
while [ ! -f "$OUT/peer-drive.ready" ] && [ $i -lt 120 ] && kill -0 $D 2> /dev/null; do
  sleep 0.5
  i=$((i + 1))
done
timeout 120 "$CTRL" run --bus vcan0 --algorithm pid --rate 20 --arm --drive cia402 --drive-config "$OUT/vm-drive.toml" \
  --node-config "$OUT/vm-ctrl-node.toml" --duration 3 > "$OUT/peer-drive-ctrl.txt" 2>&1
echo $? > "$OUT/peer-drive-ctrl.rc"
sleep 0.5
kill -TERM $D
wait $D
echo $? > "$OUT/peer-drive.rc"
sleep 0.3
kill $DUMP
