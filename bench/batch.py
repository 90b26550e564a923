"""`rodcal solve` on a large recording: wall time and max RSS, median of runs.

    python bench/batch.py RODCAL CSV

The whole pipeline (parse, pose detection, motion accumulation, solve,
report) as a user runs it: `rodcal solve CSV --json`, output discarded after
one checked run. Max RSS comes from the kernel's rusage of each child (wait4).
The first run only warms the page cache.
"""

import json
import os
import statistics
import subprocess
import sys
import time


def run(cmd, stdout=subprocess.DEVNULL):
    t = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=stdout)
    _, status, ru = os.wait4(p.pid, 0)
    dt = time.perf_counter() - t
    if os.waitstatus_to_exitcode(status) != 0:
        sys.exit(f"batch: {' '.join(cmd)} exited with {os.waitstatus_to_exitcode(status)}")
    return dt, ru.ru_maxrss * 1024


def main(rodcal, csv):
    size = os.path.getsize(csv)
    out = subprocess.run([rodcal, "solve", csv, "--json"], capture_output=True, check=True, text=True).stdout
    rep = json.loads(out)
    ts, rss = [], []
    for i in range(4):
        dt, r = run([rodcal, "solve", csv, "--json"])
        if i > 0:
            ts.append(dt)
            rss.append(r)
    t = statistics.median(ts)
    return {
        "bytes": size,
        "seconds": t,
        "runs": ts,
        "bytes_per_s": size / t,
        "max_rss_bytes": max(rss),
        "poses": rep.get("poses"),
        "lines": rep.get("input", {}).get("lines"),
        "sensors_solved": sum(1 for s in rep.get("sensors", []) if s.get("rotation")),
    }


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    print(json.dumps(main(sys.argv[1], sys.argv[2]), indent=2))
