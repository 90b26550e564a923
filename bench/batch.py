"""`rodcal solve` on a large recording against pandas.read_csv parsing it.

    python bench/batch.py RODCAL CSV PEERS_PYTHON

Ours: the whole pipeline (parse, pose detection, motion accumulation, solve,
report) as a user runs it, `rodcal solve CSV --json`, output discarded after
one checked run; max RSS and CPU time (user + system, both of its threads:
the reader parsing beside the engine) from the kernel's rusage of each
child (wait4).
The peer: `pandas.read_csv(CSV, comment="#")` in a worker process started
once (bench/peers.py pandas-worker, with PEERS_PYTHON, the venv's python), so
neither Python's start nor the import of pandas is counted against it.
The two alternate, 5 rounds after one warm-up each, so that a change in the
machine's load (other jobs share its 2 cores) hits both alike. Medians.
"""

import json
import os
import statistics
import subprocess
import sys
import time

ROUNDS = 5


def run(cmd):
    t = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    _, status, ru = os.wait4(p.pid, 0)
    dt = time.perf_counter() - t
    code = os.waitstatus_to_exitcode(status)
    if code != 0:
        sys.exit(f"batch: {' '.join(cmd)} exited with {code}")
    return dt, ru.ru_maxrss * 1024, ru.ru_utime + ru.ru_stime


def main(rodcal, csv, peers_python):
    size = os.path.getsize(csv)
    out = subprocess.run([rodcal, "solve", csv, "--json"], capture_output=True, check=True, text=True).stdout
    rep = json.loads(out)
    here = os.path.dirname(os.path.abspath(__file__))
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")}
    worker = subprocess.Popen(
        [peers_python, os.path.join(here, "peers.py"), "pandas-worker", csv],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )

    def ask(cmd):
        worker.stdin.write(cmd + "\n")
        worker.stdin.flush()
        return json.loads(worker.stdout.readline())

    hello = json.loads(worker.stdout.readline())
    ours_t, ours_rss, ours_cpu, theirs_t = [], [], [], []
    rows = None
    run([rodcal, "solve", csv, "--json"])  # warm-up: page cache
    ask("read")  # warm-up: pandas' first call
    for _ in range(ROUNDS):
        dt, r, cpu = run([rodcal, "solve", csv, "--json"])
        ours_t.append(dt)
        ours_rss.append(r)
        ours_cpu.append(cpu)
        a = ask("read")
        theirs_t.append(a["seconds"])
        rows = a["rows"]
    rss = ask("rss")["max_rss_bytes"]
    worker.wait()
    t, tp = statistics.median(ours_t), statistics.median(theirs_t)
    return {
        "bytes": size,
        "seconds": t,
        "runs": ours_t,
        "bytes_per_s": size / t,
        "max_rss_bytes": max(ours_rss),
        "cpu_seconds": statistics.median(ours_cpu),
        "poses": rep.get("poses"),
        "lines": rep.get("input", {}).get("lines"),
        "sensors_solved": sum(1 for s in rep.get("sensors", []) if s.get("rotation")),
        "pandas": {
            "version": hello.get("pandas"),
            "seconds": tp,
            "runs": theirs_t,
            "rows": rows,
            "bytes_per_s": size / tp,
            "max_rss_bytes": rss,
        },
    }


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    print(json.dumps(main(*sys.argv[1:]), indent=2))
