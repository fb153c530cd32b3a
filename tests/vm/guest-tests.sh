#!/bin/sh
# The vcan0 scenarios. Runs inside the test VM (in a chroot of the host's /) or directly on a host
# whose kernel has vcan. $1: the repository (with target/release built), $2: a writable directory
# for the results, which tests/python/test_vcan.py checks afterwards.
set -u
REPO=$1
OUT=$2
export RUST_LOG=${RUST_LOG:-info}
step() { echo "== $(date +%T.%N | cut -c1-12) $*"; }
. "$REPO/tests/vm/guest-binaries.sh"

step "lock-step closed loop: the paper's scenario, 6 s of control time at 1 kHz"
candump -L -r 8388608 vcan0 > "$OUT/lockstep.candump" &
DUMP=$!
sleep 0.3
"$PLANT" run --bus vcan0 --lockstep --record "$OUT/lockstep-plant.log" > "$OUT/lockstep-plant.txt" 2>&1 &
P=$!
sleep 0.3
timeout 300 "$CTRL" run --bus vcan0 --algorithm proposed --duration 6 --lockstep --arm --record "$OUT/lockstep-ctrl.log" > "$OUT/lockstep-ctrl.txt" 2>&1
echo $? > "$OUT/lockstep-ctrl.rc"
kill -TERM $P
wait $P
echo $? > "$OUT/lockstep-plant.rc"
sleep 0.3
kill $DUMP

. "$REPO/tests/vm/guest-canopen.sh"

step "injected frames: unknown ID, wrong length, bad CRC, stale counter (real time, 100 Hz)"
VALID=$(cat "$OUT/valid-sensors.hex")
"$PLANT" run --bus vcan0 --rate 100 --node-config "$OUT/vm-plant-node.toml" > "$OUT/inject-plant.txt" 2>&1 &
P=$!
timeout 60 "$CTRL" run --bus vcan0 --algorithm pid --rate 100 --duration 4 --arm --node-config "$OUT/vm-ctrl-node.toml" > "$OUT/inject-ctrl.txt" 2>&1 &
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
"$CTRL" run --bus vcan0 --algorithm pid --rate 20 --arm > "$OUT/kill-plant-ctrl.txt" 2>&1 &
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
"$CTRL" run --bus vcan0 --algorithm pid --rate 20 --arm > "$OUT/kill-ctrl-ctrl.txt" 2>&1 &
C=$!
sleep 2
kill -KILL $C
sleep 1
kill -TERM $P
wait $P
echo $? > "$OUT/kill-ctrl-plant.rc"
sleep 0.3
kill $DUMP
step "the interface goes down and up again: the controller trips, latched; reset and arm resume (real time, 100 Hz)"
"$PLANT" run --bus vcan0 --rate 100 --node-config "$OUT/vm-plant-node.toml" > "$OUT/bus-down-plant.txt" 2>&1 &
P=$!
timeout 60 "$CTRL" run --bus vcan0 --algorithm pid --rate 100 --duration 4 --arm --node-config "$OUT/vm-ctrl-node.toml" > "$OUT/bus-down-ctrl.txt" 2>&1 &
C=$!
sleep 1.5
ip link set vcan0 down
sleep 0.5
ip link set vcan0 up
sleep 1
"$CTRL" command --bus vcan0 reset > "$OUT/bus-down-reset.txt" 2>&1
sleep 0.2
"$CTRL" command --bus vcan0 arm >> "$OUT/bus-down-reset.txt" 2>&1
wait $C
echo $? > "$OUT/bus-down-ctrl.rc"
kill -TERM $P
wait $P
echo $? > "$OUT/bus-down-plant.rc"

# Each trip cause by injected frames: a pre-generated candump log (tests/vm/frames.py, on the host)
# plays the plant at 20 Hz: good frames (the controller arms after ten), the cause, good frames
# again (the trip stays latched), a RigCommand reset, good frames (disabled, not armed).
for CAUSE in $(cat "$OUT/trip-causes.txt"); do
  step "trip cause $CAUSE by injected frames (real time, 20 Hz)"
  candump -L -r 8388608 vcan0 > "$OUT/trip-$CAUSE.candump" &
  DUMP=$!
  sleep 0.3
  "$CTRL" run --bus vcan0 --algorithm pid --rate 20 --arm --node-config "$OUT/trip-node.toml" > "$OUT/trip-$CAUSE-ctrl.txt" 2>&1 &
  C=$!
  sleep 0.5
  canplayer -I "$OUT/trip-$CAUSE.log"
  sleep 0.3
  kill -TERM $C
  wait $C
  echo $? > "$OUT/trip-$CAUSE-ctrl.rc"
  sleep 0.3
  kill $DUMP
done

step "foreign traffic: Sync frames beside a real-time run leave the watchdog at three periods (20 Hz)"
# The kill shows the watchdog only if the controller is still armed when the plant dies: a VM stall
# of three periods can trip it first, and then the capture shows nothing. At 50 Hz (60 ms) that was
# 2 of 5 attempts, each 10-20 ms after arming with frames waiting in the controller's socket (its
# reaction time reached 44-75 ms in every attempt); hence 20 Hz (150 ms), and an attempt in which
# the controller is not running (armed) just before the kill (tripped, or holding for a plant a
# stall put in its safe stop) runs again, up to three in all. The checks read the last attempt and
# report which. The Sync frames (every 5 ms for 3 s) cover the run up to the kill.
attempt=0
while [ $attempt -lt 3 ]; do
  attempt=$((attempt + 1))
  candump -L -r 8388608 vcan0 > "$OUT/sync-flood.candump" &
  DUMP=$!
  sleep 0.3
  "$CTRL" run --bus vcan0 --algorithm pid --rate 20 --arm --node-config "$OUT/sync-node.toml" > "$OUT/sync-flood-ctrl.txt" 2>&1 &
  C=$!
  "$PLANT" run --bus vcan0 --rate 20 > "$OUT/sync-flood-plant.txt" 2>&1 &
  P=$!
  cangen vcan0 -I 080 -L 4 -D i -g 5 -n 600 &
  G=$!
  # long enough to start and to arm (ten frames at 20 Hz; the kill trials armed 0.52-1.14 s
  # after the plant's first frame)
  sleep 2.5
  grep "state " "$OUT/sync-flood-ctrl.txt" | tail -n 1 | grep -q -- "-> running$" && armed=1 || armed=0
  kill -KILL $P
  sleep 1
  wait $G
  kill -TERM $C
  wait $C
  sleep 0.3
  kill $DUMP
  wait $DUMP 2> /dev/null
  [ $armed -eq 1 ] && break
done
echo $attempt > "$OUT/sync-flood.attempts"

step "foreign traffic: a flood of extended-ID and remote frames beside the loop (real time, 100 Hz)"
candump -L -r 8388608 vcan0 > "$OUT/ext-flood.candump" &
DUMP=$!
sleep 0.3
"$PLANT" run --bus vcan0 --rate 100 --node-config "$OUT/vm-plant-node.toml" > "$OUT/ext-flood-plant.txt" 2>&1 &
P=$!
timeout 60 "$CTRL" run --bus vcan0 --algorithm pid --rate 100 --duration 3 --arm --node-config "$OUT/vm-ctrl-node.toml" > "$OUT/ext-flood-ctrl.txt" 2>&1 &
C=$!
# the floods start once the controller is on the bus and armed (its start-up takes this VM up to
# a second: a fixed sleep let the first frames go by before its socket was open)
i=0
while [ $i -lt 100 ] && ! grep -q "state disabled -> running" "$OUT/ext-flood-ctrl.txt"; do sleep 0.05; i=$((i + 1)); done
cangen vcan0 -e -g 1 -n 2000 &
G=$!
cangen vcan0 -R -g 10 -n 150 &
R=$!
wait $C
echo $? > "$OUT/ext-flood-ctrl.rc"
wait $G $R
kill -TERM $P
wait $P
sleep 0.3
kill $DUMP

# The kill trials: $EHPS_KILL_TRIALS (default 100) times, alternately the plant emulator and the
# controller killed once the loop is armed, at 20 Hz; each trial's capture is checked by
# tests/python/test_vcan.py.
TRIALS=$(cat "$OUT/kill-trials.txt")
i=0
while [ $i -lt "$TRIALS" ]; do
  if [ $((i % 2)) -eq 0 ]; then VICTIM=plant; else VICTIM=ctrl; fi
  step "kill trial $i: $VICTIM"
  candump -L -r 8388608 vcan0 > "$OUT/trial-$i-$VICTIM.candump" &
  DUMP=$!
  sleep 0.2
  "$PLANT" run --bus vcan0 --rate 20 > /dev/null 2>&1 &
  P=$!
  "$CTRL" run --bus vcan0 --algorithm pid --rate 20 --arm > "$OUT/trial-$i-ctrl.txt" 2>&1 &
  C=$!
  # until the controller has armed (both start, then ten frames at 20 Hz: 0.52-1.14 s after the
  # plant's first frame in 200 trials), at most 5 s, then ten periods of the running loop (and
  # the poll's delay) before the kill: about 2 s a trial where a fixed wait took 2.5 s, and a
  # start slower than that is waited for instead of killed before it arms
  w=0
  while [ $w -lt 50 ] && ! grep -qs -- '-> running' "$OUT/trial-$i-ctrl.txt"; do
    sleep 0.1
    w=$((w + 1))
  done
  sleep 0.5
  if [ $VICTIM = plant ]; then kill -KILL $P; else kill -KILL $C; fi
  sleep 0.6
  kill -TERM $P $C 2> /dev/null
  wait $P $C 2> /dev/null
  sleep 0.2
  kill $DUMP
  wait $DUMP 2> /dev/null
  i=$((i + 1))
done
step done
