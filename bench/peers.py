"""The peers of `make bench`: SciPy, NumPy and pandas on the same data as ours.

    python bench/peers.py accuracy WORKDIR ACC_JSON   Rotation.align_vectors on the Monte Carlo vectors
    python bench/peers.py solve WORKDIR SOLVE_JSON    align_vectors + NumPy eq. 7, all five sensors
    python bench/peers.py pandas-worker CSV           pandas.read_csv merely parsing a recording, once
                                                      per line read on stdin (bench/batch.py drives it)

Each prints one JSON object. The inputs are the raw little-endian f64 files
that examples/bench.rs wrote (see there for the layouts). Timings are medians
of repeated samples with time.perf_counter.
"""

import json
import os
import resource
import statistics
import sys
import time

import numpy as np


def versions():
    import scipy

    out = {"python": sys.version.split()[0], "numpy": np.__version__, "scipy": scipy.__version__}
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        out["numpy_blas"] = f'{blas.get("name")} {blas.get("version")}'
    except Exception:  # the layout of show_config differs between versions
        pass
    try:
        import threadpoolctl

        out["blas"] = [
            {k: i.get(k) for k in ("internal_api", "version", "architecture", "num_threads")}
            for i in threadpoolctl.threadpool_info()
        ]
    except ImportError:
        pass
    out["OPENBLAS_CORETYPE"] = os.environ.get("OPENBLAS_CORETYPE")
    return out


def angle(a, b):
    """Angle of a' b in radians, for stacks of 3x3 matrices."""
    m = np.einsum("...ji,...jk->...ik", a, b)
    vee = np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1) / 2
    c = (np.trace(m, axis1=-2, axis2=-1) - 1) / 2
    return np.arctan2(np.linalg.norm(vee, axis=-1), c)


def accuracy(work, acc_json):
    from scipy.spatial.transform import Rotation

    cases = json.load(open(acc_json))["cases"]
    out = []
    for c in cases:
        n, e, stem = c["n_poses"], c["estimates"], c["files"]
        pairs = np.fromfile(os.path.join(work, stem + "_pairs.f64")).reshape(e, 2 * n, 7)
        truth = np.fromfile(os.path.join(work, stem + "_truth.f64")).reshape(e, 3, 3)
        ours = np.fromfile(os.path.join(work, stem + "_ours.f64")).reshape(e, 3, 3)
        t0 = time.perf_counter()
        mats = np.empty((e, 3, 3))
        for i in range(e):
            p = pairs[i]
            rot, _ = Rotation.align_vectors(p[:, 0:3], p[:, 3:6], weights=p[:, 6])
            mats[i] = rot.as_matrix()
        dt = time.perf_counter() - t0
        err = angle(truth, mats)
        err_ours = angle(truth, ours)
        crb = np.radians(c["crb_rms_deg"])
        rms = float(np.sqrt(np.mean(err**2)))
        out.append(
            {
                "scenario": c["scenario"],
                "n_poses": n,
                "estimates": e,
                "scipy_rms_deg": float(np.degrees(rms)),
                "scipy_ratio": rms / crb,
                "ours_rms_deg_recomputed": float(np.degrees(np.sqrt(np.mean(err_ours**2)))),
                # Same vectors, same weights: the two solutions should agree to rounding.
                "max_angle_ours_vs_scipy_deg": float(np.degrees(angle(ours, mats).max())),
                "seconds": dt,
            }
        )
    return {"cases": out, "versions": versions()}


def median_time(f, sample_s, samples):
    reps = 1
    while True:
        t = time.perf_counter()
        for _ in range(reps):
            f()
        dt = time.perf_counter() - t
        if dt >= sample_s or reps > 1 << 20:
            break
        reps = max(reps * 2, int(reps * sample_s / max(dt, 1e-9) * 1.1))
    ts = []
    for _ in range(samples):
        t = time.perf_counter()
        for _ in range(reps):
            f()
        ts.append((time.perf_counter() - t) / reps)
    return statistics.median(ts), reps


def solve(work, solve_json):
    from scipy.spatial.transform import Rotation

    cases = json.load(open(solve_json))["cases"]
    out = []
    for c in cases:
        n = c["n_poses"]
        data = np.fromfile(os.path.join(work, f"solve_{n}.f64")).reshape(6, n, 6)
        mag = [np.ascontiguousarray(data[s, :, 0:3]) for s in range(6)]
        acc = [np.ascontiguousarray(data[s, :, 3:6]) for s in range(6)]
        w = np.concatenate([np.full(n, c["w_mag"]), np.full(n, c["w_acc"])])

        def eq7(xr, xk):
            # R = Xr Xk' (Xk Xk')^-1 with the vectors as rows.
            m = (xr.T @ xk) @ np.linalg.inv(xk.T @ xk)
            return np.linalg.det(m)

        def solve_all():
            s = 0.0
            mr, ar = mag[0], acc[0]
            for k in range(1, 6):
                s += eq7(mr, mag[k]) + eq7(ar, acc[k])
                rot, _ = Rotation.align_vectors(np.vstack([mr, ar]), np.vstack([mag[k], acc[k]]), weights=w)
                s += np.trace(rot.as_matrix())
            return s

        def align_only():
            mr, ar = mag[0], acc[0]
            for k in range(1, 6):
                Rotation.align_vectors(np.vstack([mr, ar]), np.vstack([mag[k], acc[k]]), weights=w)

        sample_s, samples = (0.05, 15) if n < 1000 else (0.2, 7)
        t, reps = median_time(solve_all, sample_s, samples)
        t_align, _ = median_time(align_only, sample_s, samples)
        out.append(
            {
                "n_poses": n,
                "seconds": t,
                "align_vectors_only_seconds": t_align,
                "reps_per_sample": reps,
                "samples": samples,
                "checksum": float(solve_all()),
            }
        )
    return {"cases": out, "versions": versions()}


def pandas_worker(csv):
    """One read_csv per command line on stdin ("read"), timed; "rss" ends."""
    import pandas as pd

    print(json.dumps({"ready": True, "pandas": pd.__version__}), flush=True)
    for line in sys.stdin:
        if line.strip() == "read":
            t = time.perf_counter()
            df = pd.read_csv(csv, comment="#")
            dt = time.perf_counter() - t
            rows = len(df)
            del df
            print(json.dumps({"seconds": dt, "rows": rows}), flush=True)
        else:
            print(json.dumps({"max_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}), flush=True)
            return None
    return None


if __name__ == "__main__":
    cmd = sys.argv[1] if len(sys.argv) > 1 else ""
    if cmd == "accuracy":
        res = accuracy(sys.argv[2], sys.argv[3])
    elif cmd == "solve":
        res = solve(sys.argv[2], sys.argv[3])
    elif cmd == "pandas-worker":
        res = pandas_worker(sys.argv[2])
    else:
        sys.exit(__doc__)
    if res is not None:
        print(json.dumps(res, indent=2))
