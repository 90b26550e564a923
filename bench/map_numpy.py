"""The NumPy reference of the field map for `make bench` (bench/README.md).

The same model as src/map/ (curl-free reduced-rank GP, Solin et al. 2018;
Solin & Särkkä 2020), the same product-structure accumulation (a table of
cosine sums for Φ'Φ, tables of sine/cosine sums for Φ'y, in blocks of samples
as matrix products) and LAPACK's Cholesky (scipy.linalg.cholesky, potrf), on
one thread, with the same basis, domain, subsample and hyperparameter start
as `bench_map fit` printed. Hyperparameters by scipy's Nelder-Mead.

    python bench/map_numpy.py WORK FIT.json   -> one JSON object on stdout
"""

import json
import sys
import time

import numpy as np
import scipy.linalg as sla
from scipy.optimize import minimize

BLOCK = 2048


def harmonics(theta, n):
    """cos(jθ), sin(jθ) for j = 0..n-1, shape (len(theta), n)."""
    j = np.arange(n)
    a = theta[:, None] * j[None, :]
    return np.cos(a), np.sin(a)


def accumulate(x, y, dom, idx):
    """Φ'Φ (M × M), Φ'y (M), y'y for the vector model on basis `idx`."""
    c, L = np.array(dom["center_m"]), np.array(dom["half_extent_m"])
    J = idx.max(axis=0)
    P = 2 * J + 1
    Jp = J + 1
    T = np.zeros((P[0], P[1], P[2]))
    G = np.zeros((3, 2, Jp[0], Jp[1], Jp[2]))
    for s in range(0, len(x), BLOCK):
        xb, yb = x[s:s + BLOCK], y[s:s + BLOCK]
        th = np.pi / 2 * (xb - c + L) / L
        cs = [harmonics(th[:, d], P[d]) for d in range(3)]
        co = [cs[d][0] for d in range(3)]
        si = [cs[d][1][:, :Jp[d]] for d in range(3)]
        cj = [co[d][:, :Jp[d]] for d in range(3)]
        c23 = (co[1][:, :, None] * co[2][:, None, :]).reshape(len(xb), -1)
        T += (co[0].T @ c23).reshape(P[0], P[1], P[2])
        pats = [(cj[0], si[1], si[2]), (si[0], cj[1], si[2]), (si[0], si[1], cj[2])]
        for comp, (u, v, w) in enumerate(pats):
            vw = (v[:, :, None] * w[:, None, :]).reshape(len(xb), -1)
            left = np.concatenate([u * yb[:, comp:comp + 1], u], axis=1)
            G[comp] += (left.T @ vw).reshape(2, Jp[0], Jp[1], Jp[2])
    m = len(idx)
    norm = 1.0 / np.sqrt(np.prod(L))
    om = np.pi / 2 * idx / L
    # Φ'Φ from the table: eight signed lookups per pair.
    dif = np.abs(idx[:, None, :] - idx[None, :, :])
    sm = idx[:, None, :] + idx[None, :, :]
    t8 = {}
    for bits in range(8):
        pick = [sm[:, :, d] if bits >> d & 1 else dif[:, :, d] for d in range(3)]
        t8[bits] = T[pick[0], pick[1], pick[2]]

    def signed(cos_axes):
        acc = np.zeros((m, m))
        for bits in range(8):
            neg = bin(bits & ~cos_axes & 7).count("1") % 2 == 1
            acc += -t8[bits] if neg else t8[bits]
        return acc

    gram = norm**2 / 8 * sum(om[:, None, d] * om[None, :, d] * signed(1 << d) for d in range(3))
    ata = np.zeros((m + 3, m + 3))
    ata[:m, :m] = gram
    aty = np.zeros(m + 3)
    for comp in range(3):
        f = -norm * om[:, comp]
        gy = G[comp, 0][idx[:, 0], idx[:, 1], idx[:, 2]]
        g1 = G[comp, 1][idx[:, 0], idx[:, 1], idx[:, 2]]
        aty[:m] += f * gy
        ata[:m, m + comp] = ata[m + comp, :m] = f * g1
        ata[m + comp, m + comp] = len(x)
        aty[m + comp] = y[:, comp].sum()
    return ata, aty, float((y * y).sum()), 3 * len(x)


def prior_sd(idx, dom, h, lin=100.0):
    L = np.array(dom["half_extent_m"])
    lam = ((np.pi / 2 * idx / L) ** 2).sum(axis=1)
    mag, l = h
    s2 = (mag * l) ** 2
    sd = np.sqrt(s2 * (2 * np.pi * l * l) ** 1.5 * np.exp(-0.5 * lam * l * l))
    return np.concatenate([sd, [lin] * 3])


def solve(ne, idx, dom, mag, l, noise):
    ata, aty, yty, n = ne
    sd = prior_sd(idx, dom, (mag, l))
    z = sd[:, None] * ata * sd[None, :]
    z[np.diag_indices_from(z)] += noise * noise
    L = sla.cholesky(z, lower=True, check_finite=False)
    b = aty * sd
    v = sla.solve_triangular(L, b, lower=True, check_finite=False)
    alpha = sla.solve_triangular(L.T, v, lower=False, check_finite=False)
    big = len(sd)
    ll = -0.5 * ((n - big) * np.log(noise * noise) + 2 * np.log(np.diag(L)).sum() + max(yty - v @ v, 0) / noise**2 + n * np.log(2 * np.pi))
    return alpha * sd, ll


def main(work, fit_json):
    fit = json.load(open(fit_json))
    n = fit["n"]
    raw = np.fromfile(f"{work}/map_{n}.f64", dtype="<f8").reshape(-1, 6)
    x, y = raw[:, :3], raw[:, 3:]
    idx = np.array(fit["indices"])
    sidx = np.array(fit["search_indices"])
    dom = fit["domain"]
    h = fit["hyper"]
    # Fixed hyperparameters: one pass, one factorisation.
    t = time.perf_counter()
    ne = accumulate(x, y, dom, idx)
    w, _ = solve(ne, idx, dom, h["magnitude_ut"], h["length_scale_m"], h["noise_ut"])
    fixed = time.perf_counter() - t
    # Full: the search on the same even subsample and basis, then the fixed fit.
    t = time.perf_counter()
    step = -(-len(x) // fit["subsample"]) if len(x) > fit["subsample"] else 1
    sub_ne = accumulate(x[::step], y[::step], dom, sidx)
    L = np.array(dom["half_extent_m"])
    l_min = 3.0 / np.sqrt(((np.pi / 2 * sidx / L) ** 2).sum(axis=1).max())
    sd0 = np.sqrt(np.mean(np.var(y[::step], axis=0)))
    x0 = np.log([sd0, max(L.max() / 4, 1.5 * l_min), max(0.1 * sd0, 0.01)])
    evals = [0]

    def obj(p):
        evals[0] += 1
        mag, l, noise = np.exp(p)
        if l < l_min:
            return 1e3 * (np.log(l_min) - p[1]) - solve(sub_ne, sidx, dom, mag, l_min, noise)[1]
        return -solve(sub_ne, sidx, dom, mag, l, noise)[1]

    res = minimize(obj, x0, method="Nelder-Mead", options={"maxfev": 120, "xatol": 2e-3, "fatol": 1e-2, "initial_simplex": np.array([x0, x0 + [0.5, 0, 0], x0 + [0, 0.5, 0], x0 + [0, 0, 0.5]])})
    mag, l, noise = np.exp(res.x)
    ne = accumulate(x, y, dom, idx)
    w2, _ = solve(ne, idx, dom, mag, max(l, l_min), noise)
    full = time.perf_counter() - t
    print(json.dumps({"n": n, "basis": len(idx), "fixed_s": fixed, "full_s": full, "evaluations": evals[0],
                      "hyper": {"magnitude_ut": mag, "length_scale_m": max(l, l_min), "noise_ut": noise},
                      "weights_rms": float(np.sqrt(np.mean(w * w)))}))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
