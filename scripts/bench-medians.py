"""Prints the median of every criterion benchmark under target/criterion (ns, with the unit scaled)."""
import json
import pathlib
import sys

root = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "target/criterion")
for est in sorted(root.glob("**/new/estimates.json")):
    bench = est.parent.parent.relative_to(root)
    median_ns = json.loads(est.read_text())["median"]["point_estimate"]
    for unit, scale in (("s", 1e9), ("ms", 1e6), ("µs", 1e3), ("ns", 1.0)):
        if median_ns >= scale:
            print(f"{str(bench):40s} median {median_ns / scale:8.3f} {unit}")
            break
