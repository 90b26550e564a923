"""The field map's rows of bench/RESULTS.md (issue 13), from WORK/map.json (bench/map.sh)."""


def map_rows(m, row):
    """8. Field map: fit times (native, wasm, NumPy), accuracy, memory, the 1 GiB pipe."""
    if m is None:
        return None
    s = lambda x: f"{x:.2f} s"
    for f in m["fits"]:
        n, nat, npy, wasm = f["n"], f["native"], f["numpy"], f["wasm"]
        big = n == 100000
        row("8", f"map fit, {n // 1000}k samples, m = {nat['basis']}, hyperparameters searched ({nat['evaluations']} evaluations on {nat['subsample']} samples, basis {nat['search_basis']}): native vs NumPy+LAPACK (1 thread)",
            s(nat["full_s"]), s(npy["full_s"]), f"{npy['full_s'] / nat['full_s']:.2f}x", "≤ 2 s, < NumPy" if big else "-",
            (nat["full_s"] <= 2.0 and nat["full_s"] < npy["full_s"]) if big else None)
        row("8", f"map fit, {n // 1000}k samples, fixed hyperparameters: native vs NumPy+LAPACK (1 thread)",
            s(nat["fixed_s"]), s(npy["fixed_s"]), f"{npy['fixed_s'] / nat['fixed_s']:.2f}x", "≤ 0.5 s" if big else "-",
            nat["fixed_s"] <= 0.5 if big else None)
        row("8", f"map fit, {n // 1000}k samples, wasm (the shipped module in Node's V8), hyperparameters searched",
            s(wasm["full_s"]), s(npy["full_s"]) + " (NumPy)", f"{npy['full_s'] / wasm['full_s']:.2f}x", "≤ 4 s" if big else "-",
            wasm["full_s"] <= 4.0 if big else None)
        row("8", f"map fit, {n // 1000}k samples, wasm, fixed hyperparameters",
            s(wasm["fixed_s"]), s(npy["fixed_s"]) + " (NumPy)", f"{npy['fixed_s'] / wasm['fixed_s']:.2f}x", "≤ 1 s" if big else "-",
            wasm["fixed_s"] <= 1.0 if big else None)
    a = m["accuracy"]
    row("8", f"map held-out |B| RMSE ({a['heldout']} points in {a['area']} of the simulated building; map and exact GP on the same even subsample of {a['subsample']} of the {a['samples_in_area']} samples there, the exact GP's O(n³) limit; the map on all of them: {a['rmse_map_all_ut']:.4f} µT; field spread {a['field_spread_ut']:.3f} µT)",
        f"{a['rmse_map_subsample_ut']:.4f} µT", f"{a['rmse_exact_ut']:.4f} µT (exact GP)", f"{a['rmse_map_subsample_ut'] / a['rmse_exact_ut']:.3f}", "≤ 1.10", a["rmse_map_subsample_ut"] <= 1.1 * a["rmse_exact_ut"])
    mem = m["memory"]
    mb = mem["peak_rss_kib"] * 1024 / 1e6
    samples_mb = mem["samples_bytes"] / 1e6
    row("8", f"map fit memory, 100k samples held in memory ({samples_mb:.1f} MB of them; the CLI streams its files instead): peak RSS of the process",
        f"{mb:.1f} MB", "-", "-", "< 64 MB", mb < 64)
    p = m["pipe_1gib"]
    row("8", "map compare: 1 GiB of rows through a pipe (tests/cli_map.rs, #[ignore]d in cargo test)", f"{p['seconds']} s", "-", "-", "passes", p["pass"])
    return m
