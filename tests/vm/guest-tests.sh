#!/bin/sh
# The vcan0 scenarios. Runs inside the test VM (in a chroot of the host's /) or directly on a host
# whose kernel has vcan. $1: the repository (with target/release built), $2: a writable directory
# for the results, which tests/python/test_vcan.py checks afterwards.
set -u
REPO=$1
OUT=$2
PLANT=$REPO/target/release/plant-emulator
CTRL=$REPO/target/release/controller
export RUST_LOG=${RUST_LOG:-info}
step() { echo "== $(date +%T.%N | cut -c1-12) $*"; }

step "lock-step closed loop: the paper's scenario, 6 s of control time at 1 kHz"
candump -L -r 8388608 vcan0 > "$OUT/lockstep.candump" &
DUMP=$!
sleep 0.3
"$PLANT" run --bus vcan0 --lockstep --record "$OUT/lockstep-plant.log" > "$OUT/lockstep-plant.txt" 2>&1 &
P=$!
sleep 0.3
timeout 300 "$CTRL" run --bus vcan0 --algorithm proposed --duration 6 --record "$OUT/lockstep-ctrl.log" > "$OUT/lockstep-ctrl.txt" 2>&1
echo $? > "$OUT/lockstep-ctrl.rc"
kill -TERM $P
wait $P
echo $? > "$OUT/lockstep-plant.rc"
sleep 0.3
kill $DUMP

step "injected frames: unknown ID, wrong length, bad CRC, stale counter (real time, 100 Hz)"
VALID=$(cat "$OUT/valid-sensors.hex")
"$PLANT" run --bus vcan0 --rate 100 > "$OUT/inject-plant.txt" 2>&1 &
P=$!
timeout 60 "$CTRL" run --bus vcan0 --algorithm pid --rate 100 --duration 4 > "$OUT/inject-ctrl.txt" 2>&1 &
C=$!
sleep 1.5
cansend vcan0 555#0011
cansend vcan0 101#01020304
cansend vcan0 101#FF00000000000000
# the same valid frame twice, back to back (one canplayer process, no pacing): the second
# repeats the first's counter
printf '(0.000000) vcan0 101#%s\n(0.000000) vcan0 101#%s\n' "$VALID" "$VALID" > "$OUT/stale.log"
for i in 1 2 3 4 5; do
  canplayer -t -I "$OUT/stale.log"
  sleep 0.1
done
wait $C
echo $? > "$OUT/inject-ctrl.rc"
kill -TERM $P
wait $P

# The kill scenarios run at 20 Hz: the VM stalls for tens of milliseconds now and then, which
# would swamp the three 10 ms periods of a 100 Hz run.
step "killing the plant emulator: the controller's safe state (real time, 20 Hz)"
candump -L -r 8388608 vcan0 > "$OUT/kill-plant.candump" &
DUMP=$!
sleep 0.3
"$CTRL" run --bus vcan0 --algorithm pid --rate 20 > "$OUT/kill-plant-ctrl.txt" 2>&1 &
C=$!
"$PLANT" run --bus vcan0 --rate 20 > "$OUT/kill-plant-plant.txt" 2>&1 &
P=$!
sleep 2
kill -KILL $P
sleep 1
kill -TERM $C
wait $C
echo $? > "$OUT/kill-plant-ctrl.rc"
sleep 0.3
kill $DUMP

step "killing the controller: the plant's safe stop (real time, 20 Hz)"
candump -L -r 8388608 vcan0 > "$OUT/kill-ctrl.candump" &
DUMP=$!
sleep 0.3
"$PLANT" run --bus vcan0 --rate 20 > "$OUT/kill-ctrl-plant.txt" 2>&1 &
P=$!
"$CTRL" run --bus vcan0 --algorithm pid --rate 20 > "$OUT/kill-ctrl-ctrl.txt" 2>&1 &
C=$!
sleep 2
kill -KILL $C
sleep 1
kill -TERM $P
wait $P
echo $? > "$OUT/kill-ctrl-plant.rc"
sleep 0.3
kill $DUMP
step "the interface goes down and up again: both nodes recover (real time, 100 Hz)"
"$PLANT" run --bus vcan0 --rate 100 > "$OUT/bus-down-plant.txt" 2>&1 &
P=$!
timeout 60 "$CTRL" run --bus vcan0 --algorithm pid --rate 100 --duration 4 > "$OUT/bus-down-ctrl.txt" 2>&1 &
C=$!
sleep 1.5
ip link set vcan0 down
sleep 0.5
ip link set vcan0 up
wait $C
echo $? > "$OUT/bus-down-ctrl.rc"
kill -TERM $P
wait $P
echo $? > "$OUT/bus-down-plant.rc"
step done
