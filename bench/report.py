"""Collects the measurements of one `make bench` run into the table.

    python bench/report.py WORKDIR results.json RESULTS.md

Reads the JSON files that scripts/bench.sh wrote into WORKDIR and writes
bench/results.json (every number, with the raw inputs) and bench/RESULTS.md
(the table: what, ours, the reference, the ratio, the target, pass/fail, and
what the profiles say about the misses). Prints the table.
"""

import datetime
import json
import os
import platform
import re
import statistics
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from map_report import map_rows  # noqa: E402  (the field map's rows, issue 13)

LINE_RATE = 921_600 / 10  # 921 600 baud, 8N1: 10 bits a byte -> 92 160 B/s
KB = 1000
MB = 1000 * 1000


def load(work, name, required=True):
    p = os.path.join(work, name)
    if not os.path.exists(p):
        if required:
            sys.exit(f"report: {p} is missing (a measurement did not run)")
        return None
    with open(p) as f:
        return json.load(f)


def fmt_s(s):
    if s < 1e-3:
        return f"{s * 1e6:.1f} µs"
    if s < 1:
        return f"{s * 1e3:.2f} ms"
    return f"{s:.2f} s"


def fmt_b(b):
    return f"{b / KB:.1f} kB" if b < MB else f"{b / MB:.1f} MB"


def fmt_rate(r):
    return f"{r / MB:.1f} MB/s" if r >= MB else f"{r / KB:.1f} kB/s"


def page_cost_rows(pc, row):
    """7. The live page's cost while the rod streams (bench/page-cost.mjs, issue 15)."""
    runs = {r["label"]: r for r in pc["runs"]}
    pct = lambda x: f"{x * 100:.1f} %"
    for label, limit in (("rod 1x", 0.15), ("rod 20x", 0.50)):
        r = runs.get(label)
        if not r:
            continue
        row(
            "7",
            f"page cost, {label}: main thread busy (CDP TaskDuration over {r['window_s']:.0f} s; its CPU time "
            f"{pct(r['main_thread_cpu_share']) if r.get('main_thread_cpu_share') is not None else '?'}; script {pct(r['script_share'])}, "
            f"layout {pct(r['layout_share'])}, style {pct(r['style_share'])}; {r['paints_per_s']:.0f} canvas paints/s, "
            f"{r['mutations_per_s']['live']:.0f} DOM changes/s in the live panel, {r['mutations_per_s']['other']:.0f} elsewhere)",
            pct(r["busy_share"]),
            "one core",
            f"{r['busy_share']:.3f}",
            f"≤ {limit * 100:.0f} %",
            r["busy_share"] <= limit,
        )
        row(
            "7",
            f"page cost, {label}: bytes read / bytes the port sent ({r['lost_bytes']} B lost to a full port buffer); "
            f"the live view's largest lag {r['max_lag_s']:.2f} s",
            f"{r['read_bytes_per_s'] / KB:.1f} kB/s",
            f"{r['sent_bytes_per_s'] / KB:.1f} kB/s",
            f"{r['read_share']:.4f}",
            "≥ 0.95",
            r["read_share"] >= 0.95,
        )
        if r.get("longest_task_ms") is not None or r.get("report_refresh_max_ms") is not None:
            after = r.get("longest_task_after_stop_ms")
            row(
                "7",
                f"page cost, {label}: the longest main-thread task during a report refresh: after the stream stops, when the exact "
                f"report of {r['poses']} poses is drawn (Long Tasks API; over the window and after it {r['long_tasks']} tasks over 50 ms, "
                f"the longest {r['longest_task_ms'] or 0:.0f} ms); the refreshes' own script ({r['report_refreshes']}) median "
                f"{r['report_refresh_median_ms'] or 0:.1f} ms",
                f"{after:.0f} ms" if after is not None else "none over 50 ms",
                f"refresh max {r['report_refresh_max_ms'] or 0:.1f} ms",
                "—",
                "—",
                None,
            )
    sr = runs.get("survey refit 5000")
    if sr:
        row(
            "7",
            f"page cost, survey: the longest main-thread task (Long Tasks API; {sr['long_tasks']} over 50 ms) while a map of "
            f"{sr['points']} points ({sr['samples']} samples) is refitted, the fit itself {sr['fit_ms'] or 0:.0f} ms {sr['where']} (bench/survey-refit.mjs)",
            f"{sr['longest_task_ms']:.0f} ms" if sr["long_tasks"] else "none over 50 ms",
            "—",
            "—",
            "≤ 50 ms",
            sr["longest_task_ms"] <= 50,
        )
    h = runs.get("rod 1x hidden")
    if h:
        drawn = h["frame_callbacks"] + h["paints"] + h["mutations"]["live"] + h["mutations"]["other"]
        row(
            "7",
            f"page cost, hidden page at 1× for {h['window_s']:.0f} s: frame callbacks + canvas paints + DOM changes "
            f"(reading {pct(h['read_share'])} of the port; busy {pct(h['busy_share'])}; on return {h['after_return']['paints']} paints, "
            f"lag {h['after_return']['lag_s']:.2f} s)",
            f"{h['frame_callbacks']} + {h['paints']} + {h['mutations']['live'] + h['mutations']['other']}",
            "0",
            "—",
            "= 0",
            drawn == 0 and h["read_share"] >= 0.95 and h["after_return"]["paints"] > 0,
        )
    sv = runs.get("survey 1x")
    if sv:
        su = sv.get("survey", {})
        row(
            "7",
            f"page cost, survey view at 1x (Survey tab, calibration loaded, {su.get('points_recorded', 0)} of {su.get('grid_points', 0)} grid points "
            f"recorded by the window's end, the map refitted after each): main thread busy (CDP TaskDuration over {sv['window_s']:.0f} s; its CPU time "
            f"{pct(sv['main_thread_cpu_share']) if sv.get('main_thread_cpu_share') is not None else '?'}; script {pct(sv['script_share'])}, "
            f"layout {pct(sv['layout_share'])}; {sv['frame_callbacks_per_s']:.0f} frame callbacks/s, {sv['paints_per_s']:.0f} canvas paints/s)",
            pct(sv["busy_share"]),
            "one core",
            f"{sv['busy_share']:.3f}",
            "≤ 15 %",
            sv["busy_share"] <= 0.15,
        )
        row(
            "7",
            f"page cost, survey view at 1x: bytes read / bytes the port sent ({sv['lost_bytes']} B lost to a full port buffer); "
            f"the longest main-thread task {sv['longest_task_ms'] or 0:.0f} ms ({sv['long_tasks']} over 50 ms; the last refit took {su.get('fit_ms', float('nan')):.1f} ms)",
            f"{sv['read_bytes_per_s'] / KB:.1f} kB/s",
            f"{sv['sent_bytes_per_s'] / KB:.1f} kB/s",
            f"{sv['read_share']:.4f}",
            "≥ 0.95",
            sv["read_share"] >= 0.95,
        )
    return pc


def main(work, out_json, out_md):
    acc = load(work, "accuracy.json")
    acc_sp = load(work, "accuracy_scipy.json")
    # Each side from the quieter of two alternating rounds (scripts/bench.sh).
    def quieter(stem):
        rounds = [load(work, f"{stem}_r{i}.json") for i in (1, 2)]
        out = json.loads(json.dumps(rounds[0]))
        for i, c in enumerate(out["cases"]):
            c["rounds_seconds"] = [r["cases"][i]["seconds"] for r in rounds]
            c["seconds"] = min(c["rounds_seconds"])
        return out

    solve = quieter("solve")
    solve_sp = quieter("solve_scipy")
    stream = load(work, "stream.json")
    batch = load(work, "batch.json")
    pandas = batch["pandas"]
    mem = {w: load(work, f"memory_{w}.json", required=(w == "moving")) for w in ("moving", "still")}
    br = load(work, "browser.json")
    size = load(work, "size.json")
    br_o3 = load(work, "browser_o3.json", required=False)

    rows = []

    def row(id_, what, ours, ref, ratio, target, ok, **extra):
        rows.append(
            {"id": id_, "what": what, "ours": ours, "reference": ref, "ratio": ratio, "target": target, "pass": ok, **extra}
        )
        # A short name for the summary line: the part before the first colon, and the case.
        head = what.split(":")[0]
        rows[-1]["short"] = head if len(head) < 60 else head.split(" vs ")[0]

    # 1. Accuracy against the Cramér–Rao bound.
    sp_by = {(c["scenario"], c["n_poses"]): c for c in acc_sp["cases"]}
    beside = []
    for c in acc["cases"]:
        key = (c["scenario"], c["n_poses"])
        sp = sp_by[key]
        label = f"N = {c['n_poses']}, {'rod noise' if c['scenario'] == 'rod' else 'heavy noise'}"
        row(
            "1",
            f"accuracy, {label}: RMS angle error of the rotation (Wahba, weights 1/σ²) / Cramér–Rao bound ({c['estimates']} estimates)",
            f"{c['wahba_rms_deg']:.4g}°",
            f"CRB {c['crb_rms_deg']:.4g}°",
            f"{c['wahba_ratio']:.3f} ± {c['wahba_ratio_se']:.3f}",
            "≤ 1.1",
            c["wahba_ratio"] <= 1.1,
        )
        se = c["wahba_ratio_se"]
        same = abs(sp["scipy_ratio"] - c["wahba_ratio"]) <= 2 * se
        row(
            "1",
            f"accuracy, {label}: SciPy Rotation.align_vectors on the same vectors (largest angle between its and our rotation: {sp['max_angle_ours_vs_scipy_deg']:.1e}°)",
            f"{c['wahba_rms_deg']:.4g}°",
            f"SciPy {sp['scipy_rms_deg']:.4g}°",
            f"{sp['scipy_ratio'] / c['wahba_ratio']:.4f}",
            "= 1 within MC noise (±2 SE)",
            same,
        )
        beside.append((label, c, sp))

    # 2. Solve speed against SciPy.
    sp_by = {c["n_poses"]: c for c in solve_sp["cases"]}
    wasm_by = {c["n_poses"]: c for c in br["solve"]}
    for c in solve["cases"]:
        n = c["n_poses"]
        ref = sp_by[n]["seconds"]
        for where, t in (("native", c["seconds"]), ("wasm, Chromium", wasm_by[n]["seconds"])):
            row(
                "2",
                "solve all 5 sensors, N = " + f"{n:,}".replace(",", " ") + f" poses, ours {where} vs SciPy align_vectors + NumPy eq. 7",
                fmt_s(t),
                fmt_s(ref),
                f"{ref / t:.1f}×",
                "≥ 5× faster",
                ref / t >= 5,
            )
    for c in br["engine_table"]:
        n = c["n_poses"]
        ref = sp_by[n]["seconds"]
        row(
            "2",
            f"(beside) the whole shipped Engine on a pose table, N = {n}: new Engine + feed + finish + report(0), wasm",
            fmt_s(c["seconds"]),
            fmt_s(ref),
            f"{ref / c['seconds']:.2f}×",
            "—",
            None,
        )
    rep = br["report"]
    row(
        "2",
        f"one full report(0) with all diagnostics, 6 sensors, {rep['stream_poses']} poses of a streamed rod, wasm (median)",
        fmt_s(rep["report_ms"] / 1e3),
        "1 ms",
        f"{rep['report_ms']:.1f}× the budget",
        "< 1 ms",
        rep["report_ms"] < 1,
    )
    if "first_ms" in rep:
        row(
            "2",
            "(beside) the first reports of that page, before V8 has optimised the module: the first (its motion fits made), then the median of the next 10 and of the next 100",
            fmt_s(rep["first_ms"] / 1e3),
            f"{fmt_s(rep['first_10_median_ms'] / 1e3)}, {fmt_s(rep['first_100_median_ms'] / 1e3)}",
            "—",
            "—",
            None,
        )
    row(
        "2",
        f"(beside) the same report natively, and reportJson(0) in wasm",
        fmt_s(stream["report_seconds"]),
        f"reportJson {fmt_s(rep['report_json_ms'] / 1e3)}",
        "—",
        "—",
        None,
    )

    # 3. Stream throughput.
    st = br["stream"]
    row(
        "3",
        f"stream: protocol bytes through Engine.feed in {st['chunk_bytes']} B chunks, wasm, vs the 921 600 baud line rate",
        fmt_rate(st["engine_bytes_per_s"]),
        fmt_rate(LINE_RATE),
        f"{st['engine_bytes_per_s'] / LINE_RATE:.0f}×",
        "≥ 200×",
        st["engine_bytes_per_s"] / LINE_RATE >= 200,
    )
    row(
        "3",
        "stream: Engine.feed (parse + pose detection + accumulation) vs a plain JS parser (split + parseFloat), same chunks, same page",
        fmt_rate(st["engine_bytes_per_s"]),
        fmt_rate(st["js_bytes_per_s"]),
        f"{st['engine_bytes_per_s'] / st['js_bytes_per_s']:.2f}×",
        "> 1× (faster)",
        st["engine_bytes_per_s"] > st["js_bytes_per_s"],
    )
    row(
        "3",
        f"(beside) stream natively, Engine::feed in {stream['chunk_bytes']} B chunks",
        fmt_rate(stream["bytes_per_s"]),
        fmt_rate(LINE_RATE),
        f"{stream['bytes_per_s'] / LINE_RATE:.0f}×",
        "—",
        None,
    )

    # 4. The page.
    site = br["site"]
    # The budget comes with the measurement (scripts/site-size.mjs, SITE_BUDGET_GZIP9).
    budget = site["budget_gzip9"]
    row(
        "4",
        f"page: total transfer size of the served site, gzip -9 ({len(site['files'])} files of dist/: wasm, page and survey code)",
        fmt_b(site["gzip9"]),
        fmt_b(budget),
        f"{site['gzip9'] / budget:.2f}",
        f"≤ {fmt_b(budget)}",
        site["gzip9"] <= budget,
    )
    ld = br["load"]
    row(
        "4",
        "page: cold load to ready (rodcal-ready mark), fresh context, localhost, median of 10",
        f"{ld['ready_ms_median']:.0f} ms" if ld["ready_ms_median"] is not None else "not ready",
        "300 ms",
        f"{ld['ready_ms_median'] / 300:.2f}" if ld["ready_ms_median"] is not None else "—",
        "≤ 300 ms",
        ld["ready_ms_median"] is not None and ld["ready_ms_median"] <= 300,
    )

    # 5. Batch.
    row(
        "5",
        f"batch: rodcal solve --json on a {fmt_b(batch['bytes'])} recording (parse, poses, solve; the file read and parsed in a thread beside the engine's"
        + (f", CPU time of both {fmt_s(batch['cpu_seconds'])}" if "cpu_seconds" in batch else "")
        + ") vs pandas.read_csv merely parsing it (one thread)",
        f"{fmt_s(batch['seconds'])} ({fmt_rate(batch['bytes_per_s'])})",
        f"{fmt_s(pandas['seconds'])} ({fmt_rate(pandas['bytes_per_s'])})",
        f"{pandas['seconds'] / batch['seconds']:.2f}",
        "≥ 1 (as fast)",
        pandas["seconds"] / batch["seconds"] >= 1,
    )
    row(
        "5",
        "batch: max RSS of rodcal solve on that recording",
        fmt_b(batch["max_rss_bytes"]),
        f"64 MiB (pandas: {fmt_b(pandas['max_rss_bytes'])})",
        f"{batch['max_rss_bytes'] / (64 * 1024 * 1024):.2f}",
        "< 64 MiB",
        batch["max_rss_bytes"] < 64 * 1024 * 1024,
    )

    # 6. All day.
    for s in br["soak"]:
        label = "rod moved all day (a pose every 6 s)" if s["label"] == "moving" else "rod left still (12 long holds)"
        hours = s["duration_s"] / 3600
        row(
            "6",
            f"all day, {hours:.1f} h, {label}: wasm linear memory growth after the first minute",
            fmt_b(s["wasm_growth_after_1min_bytes"]),
            "1 MB",
            f"{s['wasm_growth_after_1min_bytes'] / MB:.2f}",
            "< 1 MB",
            s["wasm_growth_after_1min_bytes"] < MB,
        )
        row(
            "6",
            f"all day, {hours:.1f} h, {label}: JS heap growth after the first minute (after gc())",
            fmt_b(max(s["js_heap_growth_after_1min_bytes"], 0)),
            "1 MB",
            f"{s['js_heap_growth_after_1min_bytes'] / MB:.2f}",
            "< 1 MB",
            s["js_heap_growth_after_1min_bytes"] < MB,
        )
        row(
            "6",
            f"all day, {hours:.1f} h, {label}: lines received (stats().lines) = lines sent",
            f"{s['stats']['lines']:,}".replace(",", " "),
            f"{s['lines_sent']:,}".replace(",", " "),
            f"{s['stats']['lines'] / s['lines_sent']:.6f}",
            "= 1",
            s["stats"]["lines"] == s["lines_sent"] and s["stats"]["bytes"] == s["bytes_sent"],
        )

    page_cost = page_cost_rows(load(work, "page_cost.json"), row)
    field_map = map_rows(load(work, "map.json", required=False), row)

    targets = [r for r in rows if r["pass"] is not None]
    passed = sum(1 for r in targets if r["pass"])
    failed = [r for r in targets if not r["pass"]]

    meta = {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}",
        "chromium": br.get("chromium"),
        "python": acc_sp["versions"],
        "pandas": pandas.get("version"),
        "load_average_start": open(os.path.join(work, "loadavg_start.txt")).read().split()[:3] if os.path.exists(os.path.join(work, "loadavg_start.txt")) else None,
        "load_average_end": open("/proc/loadavg").read().split()[:3] if os.path.exists("/proc/loadavg") else None,
    }
    results = {
        "meta": meta,
        "summary": {"targets": len(targets), "passed": passed, "failed": len(failed)},
        "measurements": rows,
        "raw": {
            "accuracy": acc,
            "accuracy_scipy": acc_sp,
            "solve": solve,
            "solve_scipy": solve_sp,
            "stream_native": stream,
            "batch": batch,
            "memory_native": mem,
            "browser": br,
            "wasm_size": size,
            "browser_opt_level_3": br_o3,
            "page_cost": page_cost,
            "field_map": field_map,
        },
    }
    with open(out_json, "w") as f:
        json.dump(results, f, indent=2)
        f.write("\n")

    # ------------------------------------------------------------ RESULTS.md
    def res(r):
        return "—" if r["pass"] is None else ("**pass**" if r["pass"] else "**FAIL**")

    md = []
    md.append("# rodcal benchmarks (`make bench`)\n")
    md.append(
        f"Generated by `scripts/bench.sh` on {meta['date']} ({meta['machine']}; Chromium {meta['chromium']}; "
        f"NumPy {meta['python'].get('numpy')}, SciPy {meta['python'].get('scipy')}, pandas {meta['pandas']}). "
        "Every number below comes from that one run; timings are medians of repeated samples on this 2-core machine "
        f"(load average at the start {' '.join(meta['load_average_start'] or ['?'])}, at the end {' '.join(meta['load_average_end'] or ['?'])}, "
        "the bench's own processes included; ours and the peers ran in the same minutes, alternating where a peer is timed). "
        "What each measurement does: bench/README.md. Every number with its inputs: bench/results.json.\n"
    )
    md.append(f"**{passed} of {len(targets)} targets met.** Failed: " + ("none." if not failed else "; ".join(f"{r['short']} ({r['ours']} vs {r['reference']})" for r in failed) + ".") + "\n")
    md.append("| # | what | ours | reference | ratio | target | result |")
    md.append("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        md.append(f"| {r['id']} | {r['what']} | {r['ours']} | {r['reference']} | {r['ratio']} | {r['target']} | {res(r)} |")
    md.append("")

    md.append("## 1. Beside the recommended rotation\n")
    md.append(
        "Same simulated pose sets (the simulator's rod, intrinsic errors zero, isotropic noise on both sensors; "
        "magnetometer and accelerometer together, σ of a pose mean as given). The bound is "
        "`sqrt(trace F⁻¹)`, `F = Σ (|r|² I − r rᵀ)/(2σ²)` over both vector sets, RMS over the estimates. "
        "The whole engine gets the same vectors as a pose table and also fits every sensor's offsets and gains, "
        "so the bound for known intrinsics does not strictly apply to it.\n"
    )
    md.append("| case | σ mag, acc | CRB | ours (Wahba) | eq. 7 + polar | SciPy align_vectors | whole engine (pose table) |")
    md.append("| --- | --- | --- | --- | --- | --- | --- |")
    for label, c, sp in beside:
        md.append(
            f"| {label} | {c['sigma_mag_ut']:.3g} µT, {c['sigma_acc']:.3g} m/s² | {c['crb_rms_deg']:.4g}° | {c['wahba_ratio']:.3f} | "
            f"{c['eq7_polar_ratio']:.3f} | {sp['scipy_ratio']:.3f} | {c['engine_ratio']:.3f} |"
        )
    md.append("")

    md.append("## What the measurements and profiles show\n")
    findings = []
    # Size.
    groups = size["groups"][:8]
    shipped = size["shipped"]
    secs = {s["section"]: s for s in shipped["sections"]}
    code, data = secs.get("code"), secs.get("data")
    js_gz = site["gzip9"] - next((f["gzip9"] for f in site["files"] if f["file"].endswith(".wasm")), 0)
    findings.append(
        f"**Site size.** {fmt_b(site['gzip9'])} gzip in all: the wasm {fmt_b(shipped['gzip9'])} "
        f"(code section {fmt_b(code['gzip9']) if code else '?'} gzip, data section {fmt_b(data['gzip9']) if data else '?'} gzip: string literals, messages, tables), "
        f"everything else {fmt_b(js_gz)}. Brotli (quality 11) would make the whole site {fmt_b(site['brotli'])}, if the host serves it. "
        "Code by origin (named build of the same wasm, raw bytes): "
        + ", ".join(f"{g['group']} {g['bytes'] / 1024:.0f} KiB ({100 * g['share']:.0f} %)" for g in groups)
        + ". The export shims hold what each export inlines: the serde_json serialisation of the type it returns "
        "(report, stats, live, poses, coverage), the postcard encoding and decoding of the session (`session()`, "
        "`Engine.restore`), and, for `FieldMap.fromJson`, `new SurveyStream(report)`, `new Simulator(options)`, "
        "`new SurveyDemo(options)`, `demoConfig(form)` and the map's fit options, the serde-wasm-bindgen "
        "deserialisation of what they read. Largest functions: "
        + ", ".join(f"`{f['name']}` {f['bytes'] / 1024:.0f} KiB" for f in size["top_functions"][:5])
        + ". How the wasm came down from 210 kB gzip (each step measured with gzip -9 in its own build of the code "
        "then, not part of this run): the exports became a crate of their own (wasm/, rodcal-wasm) compiled at "
        "opt-level \"z\" while the core stays at 2, so the generic serde and wasm-bindgen code they instantiate is "
        "compiled for size (−21 kB, report() and the stream as fast); the pretty JSON of `reportJson` re-indents the "
        "compact text instead of being a second serialiser, and one serialisation helper in the export crate (−4 kB); "
        "the parser's rare slow path for numbers is a big-integer division instead of `str::parse` and its 11 KiB "
        "table (−13 kB); the SVD is the unordered one; and the session the page keeps is postcard bytes instead of "
        "JSON text read through serde-wasm-bindgen (−10.7 kB: that deserialiser weighed 20.6 kB, and serde_json's "
        "would weigh 26 kB more). A heapsort, a quickselect and a sorted vector that stood "
        "in for the standard sort, selection and `BTreeMap` to save bytes are gone (the project does not rewrite std "
        "to save bytes): the standard ones cost +17.5 kB, of which the voxels' stable sort and building two small "
        "maps by insert instead of `collect` (which sorts a copy) took back 6.6 kB."
    )
    # Load.
    loads = [l for l in ld["loads"] if l["ready_ms"] is not None]
    if loads:
        med = lambda k: statistics.median(l[k] for l in loads if l[k] is not None)
        mark_med = lambda k: f"{med(k):.0f} ms" if all(l.get(k) is not None for l in loads) else "?"
        each = ", ".join(f"{l['ready_ms']:.0f}" for l in loads)
        findings.append(
            f"**Cold load.** Median over the 10 loads: HTML response end {med('response_end_ms'):.0f} ms, "
            f"wasm response end {med('wasm_response_end_ms'):.0f} ms, DOMContentLoaded {med('dom_content_loaded_ms'):.0f} ms, "
            f"ready {med('ready_ms'):.0f} ms (each: {each} ms). "
            f"{loads[0]['requests']} requests per load. The page is one module (and a chunk it shares with Survey mode, "
            "whose own chunk is fetched when its tab is first opened) beside the wasm-bindgen glue; the HTML preloads "
            "them and the wasm, and a small script inline in the head (www/boot.js, allowed by its hash) starts the wasm "
            "compile and the IndexedDB open before the module runs (a fresh renderer spends the time in between on the "
            "first style and layout). The page's marks split the rest: the module runs at "
            + mark_med("module_ms")
            + ", the wasm compiled at "
            + mark_med("wasm_compiled_ms")
            + ", instantiated at "
            + (f"{med('wasm_ready_ms'):.0f} ms" if all(l.get('wasm_ready_ms') is not None for l in loads) else "?")
            + ", saved session read from IndexedDB at "
            + (f"{med('restored_ms'):.0f} ms" if all(l.get('restored_ms') is not None for l in loads) else "?")
            + ", then the first report and drawing."
        )
    # Report.
    findings.append(
        f"**report() in wasm.** {rep['report_ms']:.1f} ms in wasm, {stream['report_seconds'] * 1e3:.1f} ms natively for the same 100-pose session: "
        "the time is in the core, not in the conversion to JS. Native profile of report() (perf record, top symbols):"
    )
    for name in ("report", "batch"):
        p = os.path.join(work, f"profile-{name}.txt")
        if os.path.exists(p):
            lines = [l.strip() for l in open(p) if l.strip()]
            top = []
            for l in lines[:8]:
                m = re.match(r"^([\d.]+%)\s+\[.\]\s+(.*?)(\s+-\s+-)?\s*$", l)
                if m:
                    top.append(f"`{m.group(2)}` {m.group(1)}")
            if name == "report":
                findings[-1] += " " + ", ".join(top) + "."
            else:
                findings.append(
                    f"**Batch.** rodcal solve reads {fmt_rate(batch['bytes_per_s'])}, pandas.read_csv {fmt_rate(pandas['bytes_per_s'])} "
                    f"(pandas' RSS {fmt_b(pandas['max_rss_bytes'])}, ours {fmt_b(batch['max_rss_bytes'])}). Profile of rodcal solve (perf record, top symbols): "
                    + ", ".join(top)
                    + "."
                )
    # Memory, natively (counting allocator) and in the page.
    parts = []
    for s_ in br["soak"]:
        wasm = s_["samples"]
        last_growth = 0
        for a, b in zip(wasm, wasm[1:]):
            if b["wasm_bytes"] > a["wasm_bytes"]:
                last_growth = b["t_s"]
        text = (
            f"{s_['label']}: the wasm memory last grew at {last_growth / 3600:.1f} h "
            f"({fmt_b(s_['wasm_bytes_1min'])} at 1 min → {fmt_b(s_['wasm_bytes_end'])}; linear memory never shrinks, so it shows the allocator's high-water mark)"
        )
        if mem.get(s_["label"]):
            m = mem[s_["label"]]["samples"]
            live = [x["live_bytes"] for x in m]
            at1 = next(x for x in m if x["t_s"] == 60)
            plateau_from = next((x["t_s"] for x in m if x["live_bytes"] >= 0.97 * max(live)), 0)
            text += (
                f"; natively, what the engine holds (counting allocator) is {fmt_b(at1['live_bytes'])} after 1 min and {fmt_b(live[-1])} after 8 h "
                f"(peak {fmt_b(max(x['peak_bytes'] for x in m))}; within 3 % of its maximum from {plateau_from / 3600:.1f} h on, "
                f"{m[-1]['poses']} poses kept)"
            )
        parts.append(text)
    findings.append(
        "**All day.** " + "; ".join(parts) + ". The growth is bounded, not a leak: it is the pose list (capped at MAX_POSES) and the thinned "
        "motion voxels (capped at max_voxels per sensor and quantity) filling up, and each move between poses adds voxels. "
        f"Reports during the soak (every 5 min of stream): median {br['soak'][0]['report_ms_median']:.0f} ms, longest {br['soak'][0]['report_ms_max']:.0f} ms "
        f"with up to {br['soak'][0]['stats']['poses']} poses (moving rod)."
    )
    if br_o3:
        o3 = {c["n_poses"]: c for c in br_o3["solve"]}
        findings.append(
            "**opt-level 3 (BENCH_WASM_O3=1).** The same solve kernel at opt-level 3 + wasm-opt -Oz: "
            + ", ".join(f"N = {n}: {fmt_s(o3[n]['seconds'])} (shipped settings {fmt_s(wasm_by[n]['seconds'])})" for n in sorted(o3))
            + f"; report(0) {br_o3['report']['report_ms']:.1f} ms; Engine.feed {fmt_rate(br_o3['stream']['engine_bytes_per_s'])}."
        )
    for f in findings:
        md.append(f"- {f}")
    md.append("")

    # What would fix the misses: printed only for the targets this run missed.
    failed_ids = {(r["id"], r["what"].split(",")[0].split(":")[0]) for r in failed}
    fixes = []

    def missed(id_, prefix):
        return any(i == id_ and w.startswith(prefix) for i, w in failed_ids)

    if missed("2", "solve all 5 sensors"):
        fixes.append(
            "**Solve in wasm.** The kernel is the same Rust as natively, built as the page's wasm is (the core at "
            "opt-level 2, its dependencies at \"z\", LTO, wasm-opt -Oz), and runs several times slower than natively. "
            "The per-vector 3×3 outer products of `WahbaSums::add` and the eq. 7 sums dominate the kernel; natively "
            "LLVM vectorises them with SSE/AVX, while the shipped wasm has no SIMD (`simd128` is not enabled). This "
            "is the likely cause, not yet profiled in wasm. Candidates: enable `simd128` (Chromium has it) or "
            "accumulate the sums in plain scalar code. `BENCH_WASM_O3=1 make bench` adds the kernel at opt-level 3."
        )
    if missed("2", "one full report"):
        gap = rep["report_ms"] / (stream["report_seconds"] * 1e3)
        fixes.append(
            f"**report() under 1 ms.** Natively the same report takes {stream['report_seconds'] * 1e3:.2f} ms, in wasm "
            f"{rep['report_ms']:.2f} ms ({gap:.1f}× slower): the solve kernel shows the same gap (see above). The magnetometer fits are cached between reports "
            "(`Engine::mag_fit_cache`); the profile above shows what is left: the ellipsoid fits that are not cached "
            "(the accelerometers', on the pose vectors, refitted on every report: `ellipsoid::normal_equations`, "
            "`ellipsoid::fit`), the symmetric eigen-decompositions and `analysis::analyse` itself. Fixes: cache the "
            "accelerometer fits like the magnetometer ones (refit when the poses change), accumulate JᵀWJ "
            "(upper triangle) and the 3×3 sums in plain scalar code, "
            "or build the hot modules at opt-level 3."
        )
    if any(r["id"] == "3" and "plain JS" in r["what"] and not r["pass"] for r in rows):
        fixes.append(
            f"**Stream against plain JS.** Engine.feed does more than the JS parser (pose detection, voxels, health, "
            f"gyroscope sums) and still runs at {st['engine_bytes_per_s'] / st['js_bytes_per_s']:.2f}× its speed in this run; "
            f"natively the same feed runs {stream['bytes_per_s'] / st['engine_bytes_per_s']:.1f}× faster than in wasm. "
            "(`BENCH_WASM_O3=1` shows Engine.feed at opt-level 3); "
            "the native profile of the same path is the batch one above (the parser inlined into Engine::feed, then the "
            "pose cycle and the voxel thinning)."
        )
    if missed("4", "page") and site["gzip9"] > site["budget_gzip9"]:
        fixes.append(
            "**Site size.** The breakdown above names what is largest. Of what is left, the deserialisations of the "
            "JSON the page reads are the biggest single items: 30.3 kB of gzip together (measured in a build without them: the "
            "earlier map of Compare 8.5 kB, the demo rod's options and form 7.9 kB, the calibration report, the map's "
            "fit options and hyperparameters the rest); read through serde_json instead, directly or from a "
            "`serde_json::Value`, they weigh more (+11.6 kB through a Value). The whole core at opt-level \"z\" "
            "would save 18 kB more, at 2.6 times report()'s time. Both together would still leave the site over "
            "the budget (about 263 kB): the rest is the calibration and the map themselves. Brotli, where the host "
            "serves it, gives "
            f"{fmt_b(site['brotli'])}."
        )
    if any(r["id"] == "4" and "cold load" in r["what"] and not r["pass"] for r in rows):
        fixes.append(
            "**Cold load.** The modules are bundled, the wasm preloaded, and its compile and the IndexedDB open start "
            "from boot.js ahead of the first layout; what is left is the fresh renderer's main thread: the first style "
            "and layout of the page, then the module's own start (see the marks above). Candidates: a lighter first "
            "layout (fewer elements before the fold), a smaller wasm."
        )
    if missed("5", "batch"):
        fixes.append(
            "**Batch.** The profile above says where the time goes: the line parser (inlined into `Engine::feed`), "
            "the per-cycle bookkeeping (`Engine::on_cycle`: pose detection, health), then the voxel thinning of the "
            "motion sets (`Thinned::add`, `Cells::find`)."
        )
    if any(r["id"] == "6" and "wasm linear memory" in r["what"] and not r["pass"] for r in rows):
        fixes.append(
            "**All day.** The memory is bounded but fills up over the first hours. To make it flat after the first "
            "minute: reserve the pose list and the voxel maps at their caps when the engine is made "
            "(`Vec::with_capacity(MAX_POSES)`, `HashMap::with_capacity(max_voxels)`), which costs their few MB up front, "
            "or lower the caps."
        )
    if fixes:
        md.append("## What would fix the misses\n")
        for f in fixes:
            md.append(f"- {f}")
        md.append("")
    with open(out_md, "w") as f:
        f.write("\n".join(md))

    # The table on stdout.
    w = max(len(r["what"]) for r in rows)
    w = min(w, 90)
    print(f"{'#':<2} {'what':<{w}} {'ours':>18} {'reference':>22} {'ratio':>16} {'target':>12} result")
    for r in rows:
        what = r["what"] if len(r["what"]) <= w else r["what"][: w - 1] + "…"
        print(f"{r['id']:<2} {what:<{w}} {r['ours']:>18} {r['reference']:>22} {r['ratio']:>16} {r['target']:>12} {res(r).strip('*')}")
    print(f"{passed} of {len(targets)} targets met; results in {out_json} and {out_md}")


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    main(*sys.argv[1:])
