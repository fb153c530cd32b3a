#!/bin/sh
# Sourced by the guest scripts: sets PLANT and CTRL to copies of the two binaries in the guest's
# own memory (TMPDIR, a RAM disk in the VM). Run from the 9p share, a process faults its code in
# over 9p the first time a path runs; a 40-50 MB binary under TCG then stalls for up to seconds in
# the middle of a scenario (a CiA 402 drive's heartbeat lost after 1 s, arming that took 14 s), and
# more so when the host is busy. One copy at the start costs a few seconds, once.
BIN=$(mktemp -d "${TMPDIR:-/tmp}/ehps-bin.XXXXXX")
trap 'rm -rf "$BIN"' EXIT
for b in plant-emulator controller; do
  cp "$REPO/target/release/$b" "$BIN/$b" || { echo "guest: cannot copy $b into $BIN" >&2; exit 1; }
done
PLANT=$BIN/plant-emulator
CTRL=$BIN/controller
echo "== binaries copied into $BIN ($(du -sm "$BIN" | cut -f1) MB)"
