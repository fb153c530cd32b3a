#!/bin/sh
# The CANopen scenarios on vcan0 (sourced by guest-tests.sh, same $REPO, $OUT, $PLANT, $CTRL):
# the controller as CiA 402 master of the emulated rig with the rig's DBC-mapped sensors, and
# the processes killed under it. At 100 Hz (the loop) and 20 Hz (the kills): this VM stalls for
# tens of ms; vm-drive.toml and vm-sensor-map.toml (tests/vm/frames.py) give heartbeat and
# message timeouts that such stalls do not reach.

step "CiA 402: the controller as master of the emulated drive, DBC-mapped sensors, the paper's scenario (real time, 100 Hz)"
candump -L -r 8388608 vcan0 > "$OUT/cia402.candump" &
DUMP=$!
sleep 0.3
"$PLANT" run --bus vcan0 --rate 100 --drive cia402 --drive-config "$OUT/vm-drive.toml" \
  --sensor-map "$OUT/vm-sensor-map.toml" > "$OUT/cia402-plant.txt" 2>&1 &
P=$!
timeout 120 "$CTRL" run --bus vcan0 --algorithm proposed --rate 100 --duration 8 --arm --drive cia402 \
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
