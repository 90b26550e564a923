#!/usr/bin/env node
// The browser half of `make bench`: headless Chromium (playwright-core, the
// system /usr/bin/chromium) on dist/ served over loopback by scripts/serve.mjs.
//
//   node bench/browser.mjs WORKDIR OUT.json [SOLVE_JSON]
//
// Measures, each with the page's own timer (performance.now()):
//   load     10 cold loads of the site, each in a fresh browser context, to
//            document.documentElement.dataset.ready === "1" (the page's
//            performance.mark('rodcal-ready')); the gzip size of what it serves
//   solve    the solve kernel (bench/wasm-solve, the same Rust as the native
//            loop) on the vectors of examples/bench.rs, N = 13 and 100 000
//   engine   the shipped Engine (dist/pkg) on a pose table: feed + report
//   report   one full report() of 6 sensors and 100 poses (and reportJson)
//   stream   protocol bytes through Engine.feed in 4096-byte chunks, and a
//            plain JS parser (split + parseFloat) on the same chunks
//   soak     8 hours of simulated rod data, Simulator -> Engine.feed, with the
//            page's periodic reads; wasm memory and JS heap sampled
// The benchmark pages are blank pages at the served origin
// (/__bench/*, answered by Playwright's router from WORKDIR); they import the
// very dist/pkg/rodcal.js the page imports, so the page's timers, not the
// page's drawing, are measured. Progress goes to stderr, results to OUT.json.

import { spawn } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { launchChromium } from '../tests/e2e/harness.mjs';
import { siteSize } from '../scripts/site-size.mjs';

const ROOT = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..');
const DIST = path.join(ROOT, 'dist');
const WORK = path.resolve(process.argv[2] ?? path.join(ROOT, 'bench', 'work'));
const OUT = path.resolve(process.argv[3] ?? path.join(WORK, 'browser.json'));
const SOLVE_JSON = process.argv[4] ? path.resolve(process.argv[4]) : path.join(WORK, 'solve.json');
const ONLY = (process.env.BENCH_ONLY ?? '').split(',').filter(Boolean);
const want = (name) => ONLY.length === 0 || ONLY.includes(name);
const log = (...a) => console.error('bench/browser:', ...a);

function serve() {
  const child = spawn(process.execPath, [path.join(ROOT, 'scripts', 'serve.mjs'), DIST], {
    env: { ...process.env, PORT: '0', HOST: '127.0.0.1' },
    stdio: ['ignore', 'pipe', 'pipe'],
  });
  let output = '';
  return new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`serve.mjs printed no URL:\n${output}`)), 10_000);
    const onData = (d) => {
      output += d;
      const m = output.match(/http:\/\/localhost:(\d+)\//);
      if (m) {
        clearTimeout(timer);
        resolve({ url: `http://127.0.0.1:${m[1]}/`, close: () => child.kill('SIGTERM') });
      }
    };
    child.stdout.on('data', onData);
    child.stderr.on('data', onData);
    child.on('exit', (code) => reject(new Error(`serve.mjs exited with ${code}:\n${output}`)));
  });
}

const median = (xs) => {
  const s = [...xs].sort((a, b) => a - b);
  const n = s.length;
  return n % 2 ? s[(n - 1) / 2] : (s[n / 2 - 1] + s[n / 2]) / 2;
};

// ------------------------------------------------------------------ cold load

async function coldLoads(browser, url, n) {
  const loads = [];
  for (let i = 0; i < n; i++) {
    const context = await browser.newContext();
    const page = await context.newPage();
    const requests = [];
    page.on('requestfinished', (r) => requests.push(r.url()));
    const errors = [];
    page.on('pageerror', (e) => errors.push(String(e)));
    await page.goto(url, { waitUntil: 'commit' });
    // The page's own flag, awaited by a MutationObserver in the page:
    // Playwright's waitForFunction first injects its own script (about
    // 330 kB) into the page's main thread while the page is loading, and
    // polls it every frame, which made this row 50-90 ms slower (paired
    // cold loads of one dist/ timed both ways).
    await page.evaluate(
      () =>
        new Promise((resolve, reject) => {
          const done = () => ['1', 'error'].includes(document.documentElement?.dataset.ready);
          if (done()) return resolve();
          const watch = new MutationObserver(() => {
            if (done()) {
              watch.disconnect();
              resolve();
            }
          });
          watch.observe(document, { subtree: true, attributes: true, attributeFilter: ['data-ready'] });
          setTimeout(() => reject(new Error('the page was not ready within 30 s')), 30_000);
        }),
    );
    const t = await page.evaluate(() => {
      const nav = performance.getEntriesByType('navigation')[0];
      const mark = performance.getEntriesByName('rodcal-ready')[0];
      const wasm = performance.getEntriesByType('resource').find((r) => r.name.endsWith('.wasm'));
      // The page's own marks (www/app.js): its module runs, the wasm compiled
      // (boot.js's promise settled), instantiated, the saved session read.
      const at = (name) => performance.getEntriesByName(name)[0]?.startTime ?? null;
      return {
        ready: document.documentElement.dataset.ready,
        ready_ms: mark ? mark.startTime : null,
        response_end_ms: nav?.responseEnd ?? null,
        dom_content_loaded_ms: nav?.domContentLoadedEventEnd ?? null,
        wasm_response_end_ms: wasm?.responseEnd ?? null,
        module_ms: at('rodcal-module'),
        wasm_compiled_ms: at('rodcal-wasm-compiled'),
        wasm_ready_ms: at('rodcal-wasm'),
        restored_ms: at('rodcal-restored'),
      };
    });
    t.requests = requests.length;
    t.errors = errors;
    loads.push(t);
    await context.close();
  }
  const ok = loads.filter((l) => l.ready === '1' && l.ready_ms !== null);
  return { loads, ready_ms_median: ok.length === n ? median(ok.map((l) => l.ready_ms)) : null };
}

// ------------------------------------------------------------------ bench pages

async function benchPage(browser, url) {
  const context = await browser.newContext({ bypassCSP: true });
  await context.route('**/__bench/**', (route) => {
    const rel = decodeURIComponent(new URL(route.request().url()).pathname.replace(/^\/__bench\//, ''));
    if (rel === 'blank.html') return route.fulfill({ status: 200, contentType: 'text/html', body: '<!doctype html><meta charset="utf-8"><title>rodcal bench</title>' });
    const file = path.join(WORK, rel);
    if (!file.startsWith(WORK + path.sep) || !fs.existsSync(file)) return route.fulfill({ status: 404, body: 'not found' });
    const type = file.endsWith('.js') ? 'text/javascript' : file.endsWith('.wasm') ? 'application/wasm' : 'application/octet-stream';
    return route.fulfill({ status: 200, contentType: type, body: fs.readFileSync(file) });
  });
  const page = await context.newPage();
  page.on('pageerror', (e) => log('page error:', String(e)));
  page.on('console', (m) => {
    if (m.type() === 'error') log('console.error:', m.text());
  });
  await page.goto(new URL('__bench/blank.html', url).href);
  // Once per page: the shipped module, initialised; its exports (memory) kept.
  // BENCH_MODULE=/__bench/... swaps in another build of the same exports (for experiments).
  await page.evaluate(async (mod) => {
    const m = await import(mod);
    globalThis.__rodcal = m;
    globalThis.__wasm = await m.default();
  }, process.env.BENCH_MODULE || '/pkg/rodcal.js');
  return { context, page };
}

/** In the page: median ms per call of f(), each sample at least sampleMs. */
const TIMING_HELPERS = `
globalThis.__median = (xs) => { const s = [...xs].sort((a, b) => a - b); const n = s.length; return n % 2 ? s[(n - 1) / 2] : (s[n / 2 - 1] + s[n / 2]) / 2; };
// Warm-up: at least 3 calls and at least warmMs of them. V8 runs a wasm
// function in its baseline tier (Liftoff) until it has run enough to be
// compiled again by TurboFan on a background thread; on 2 busy cores the
// first hundred report() calls of a fresh page took 1.5 ms each against 0.7
// afterwards, and 3 calls of warm-up left half the samples in that stretch
// (min 1.1, median 2.0, max 4.8 ms in one run). The steady state is what a
// page that refreshes its report all session long runs; the first calls
// are timed on their own (reportTime's first_ms).
globalThis.__perCall = (f, sampleMs, samples, warmMs = 1000) => {
  let reps = 1, sink = 0;
  const tw = performance.now();
  for (let i = 0; i < 3 || performance.now() - tw < warmMs; i++) sink += f() || 0;
  for (;;) {
    const t = performance.now();
    for (let i = 0; i < reps; i++) sink += f() || 0;
    const dt = performance.now() - t;
    if (dt >= sampleMs || reps > 1e7) break;
    reps = Math.max(reps * 2, Math.ceil(reps * sampleMs / Math.max(dt, 0.05) * 1.1));
  }
  const ts = [];
  for (let s = 0; s < samples; s++) {
    const t = performance.now();
    for (let i = 0; i < reps; i++) sink += f() || 0;
    ts.push((performance.now() - t) / reps);
  }
  return { ms: __median(ts), reps, samples, min_ms: Math.min(...ts), max_ms: Math.max(...ts), sink };
};
`;

async function solveWasm(page) {
  const cases = JSON.parse(fs.readFileSync(SOLVE_JSON, 'utf8')).cases;
  return page.evaluate(
    async ({ cases, helpers }) => {
      (0, eval)(helpers);
      const m = await import('/__bench/wasm-solve/pkg/solve.js');
      await m.default({ module_or_path: '/__bench/wasm-solve/pkg/solve_bg.wasm' });
      const out = [];
      for (const c of cases) {
        const buf = await (await fetch(`/__bench/solve_${c.n_poses}.f64`)).arrayBuffer();
        const b = new m.SolveBench(new Float64Array(buf), c.n_poses, c.w_mag, c.w_acc);
        const big = c.n_poses > 1000;
        const r = __perCall(() => b.run(1), big ? 100 : 20, big ? 11 : 21);
        out.push({ n_poses: c.n_poses, seconds: r.ms / 1000, reps_per_sample: r.reps, samples: r.samples, checksum: b.run(1) });
        b.free();
      }
      return out;
    },
    { cases, helpers: TIMING_HELPERS },
  );
}

/** The shipped Engine on a pose table of the same vectors: new Engine, feed, finish, report. */
async function engineTable(page) {
  const cases = JSON.parse(fs.readFileSync(SOLVE_JSON, 'utf8')).cases.filter((c) => c.n_poses <= 1000);
  return page.evaluate(
    async ({ cases, helpers }) => {
      (0, eval)(helpers);
      const { Engine } = globalThis.__rodcal;
      const out = [];
      for (const c of cases) {
        const n = c.n_poses;
        const d = new Float64Array(await (await fetch(`/__bench/solve_${n}.f64`)).arrayBuffer());
        let text = 'pose,sensor,mx,my,mz,ax,ay,az\n';
        for (let i = 0; i < n; i++)
          for (let s = 0; s < 6; s++) {
            const o = (s * n + i) * 6;
            text += `${i},${s},${d[o]},${d[o + 1]},${d[o + 2]},${d[o + 3]},${d[o + 4]},${d[o + 5]}\n`;
          }
        const bytes = new TextEncoder().encode(text);
        let poses = 0;
        const r = __perCall(
          () => {
            const e = new Engine();
            e.feed(bytes);
            e.finish();
            const rep = e.report(0);
            poses = rep.poses;
            e.free();
            return rep.sensors.length;
          },
          50,
          15,
        );
        out.push({ n_poses: n, poses_in_report: poses, seconds: r.ms / 1000, reps_per_sample: r.reps, samples: r.samples });
      }
      return out;
    },
    { cases, helpers: TIMING_HELPERS },
  );
}

/** One full report() (all diagnostics) of 6 sensors and 100 poses. */
async function reportTime(page) {
  return page.evaluate(
    async ({ helpers }) => {
      (0, eval)(helpers);
      const { Engine, Simulator } = globalThis.__rodcal;
      const out = {};
      // As in the live page: a streamed rod (motion data, gyroscope, 100 auto poses).
      const sim = new Simulator({ seed: 5, poses: 100 });
      const e = new Engine();
      while (!sim.done()) e.feed(sim.next(10_000));
      e.finish();
      sim.free();
      out.stream_poses = e.stats().poses;
      // The first calls, before V8 has optimised the module's code: the
      // first report after the stream (its fits made), then the medians of
      // calls 2-11 and 2-101.
      const first = [];
      for (let i = 0; i < 101; i++) {
        const t = performance.now();
        e.report(0);
        first.push(performance.now() - t);
      }
      out.first_ms = first[0];
      out.first_10_median_ms = __median(first.slice(1, 11));
      out.first_100_median_ms = __median(first.slice(1));
      const rep = __perCall(() => e.report(0).sensors.length, 50, 21);
      const json = __perCall(() => e.reportJson(0).length, 50, 21);
      out.report_ms = rep.ms;
      out.report_reps = rep.reps;
      out.report_min_ms = rep.min_ms;
      out.report_max_ms = rep.max_ms;
      out.report_json_ms = json.ms;
      // Where the time goes: stats/live/trace/poses/coverage, what the page reads per frame.
      out.stats_ms = __perCall(() => (e.stats(), 1), 20, 11).ms;
      out.live_ms = __perCall(() => (e.live(), 1), 20, 11).ms;
      out.trace_ms = __perCall(() => (e.trace(), 1), 20, 11).ms;
      out.poses_ms = __perCall(() => e.poses().length, 20, 11).ms;
      out.coverage_ms = __perCall(() => (e.coverage(0), 1), 20, 11).ms;
      e.free();
      return out;
    },
    { helpers: TIMING_HELPERS },
  );
}

/** Protocol bytes/s through Engine.feed in 4096-byte chunks, and a plain JS parser. */
async function streamThroughput(page) {
  return page.evaluate(
    async ({ helpers }) => {
      (0, eval)(helpers);
      const { Engine, Simulator } = globalThis.__rodcal;
      // The same stream as the native measurement (examples/bench.rs stream).
      const sim = new Simulator({ seed: 3, poses: 40 });
      const parts = [];
      let total = 0;
      while (!sim.done()) {
        const p = sim.next(60_000);
        parts.push(p);
        total += p.byteLength;
      }
      sim.free();
      const all = new Uint8Array(total);
      let o = 0;
      for (const p of parts) {
        all.set(p, o);
        o += p.byteLength;
      }
      const CHUNK = 4096;
      const chunks = [];
      for (let i = 0; i < all.byteLength; i += CHUNK) chunks.push(all.subarray(i, Math.min(i + CHUNK, all.byteLength)));

      const runEngine = () => {
        const e = new Engine();
        for (const c of chunks) e.feed(c);
        e.finish();
        const s = e.stats();
        e.free();
        return s;
      };
      // A plain JS parser: decode, split lines, split fields, parseFloat each.
      const runJs = () => {
        const dec = new TextDecoder();
        let carry = '';
        let lines = 0;
        let values = 0;
        let sum = 0;
        const line = (l) => {
          lines++;
          if (l.length === 0 || l.charCodeAt(0) === 35 /* # */ || l.charCodeAt(0) === 116 /* t_ms header */) return;
          const f = l.split(',');
          for (let j = 0; j < f.length; j++) {
            const x = parseFloat(f[j]);
            if (x === x) {
              sum += x;
              values++;
            }
          }
        };
        for (const c of chunks) {
          const text = carry + dec.decode(c, { stream: true });
          const ls = text.split('\n');
          carry = ls.pop();
          for (let j = 0; j < ls.length; j++) line(ls[j]);
        }
        carry += dec.decode();
        if (carry.length) line(carry);
        return { lines, values, sum };
      };
      const te = [];
      const tj = [];
      let stats = null;
      let js = null;
      runEngine();
      runJs(); // warm up both
      for (let r = 0; r < 7; r++) {
        let t = performance.now();
        stats = runEngine();
        te.push(performance.now() - t);
        t = performance.now();
        js = runJs();
        tj.push(performance.now() - t);
      }
      return {
        bytes: total,
        chunk_bytes: CHUNK,
        engine_ms: __median(te),
        engine_runs_ms: te,
        engine_bytes_per_s: total / (__median(te) / 1000),
        engine_lines: stats.lines,
        engine_records: stats.records,
        engine_poses: stats.poses,
        js_ms: __median(tj),
        js_runs_ms: tj,
        js_bytes_per_s: total / (__median(tj) / 1000),
        js_lines: js.lines,
        js_values: js.values,
      };
    },
    { helpers: TIMING_HELPERS },
  );
}

/**
 * 8 hours of simulated rod data through Simulator.next -> Engine.feed, in
 * 1-second pieces (a demo frame at high speed), with what the page reads
 * while data flow: stats/live/trace every 10 s of stream time, a report
 * every 5 min. Memory is sampled every simulated minute after a forced GC.
 */
async function soak(page, options, label) {
  const t0 = Date.now();
  await page.evaluate((options) => {
    const { Engine, Simulator } = globalThis.__rodcal;
    globalThis.__soak = {
      sim: new Simulator(options),
      engine: new Engine(),
      t_s: 0,
      bytes: 0,
      lines: 0,
      samples: [],
      report_ms: [],
      feed_ms: 0,
      sim_ms: 0,
    };
    const s = globalThis.__soak;
    s.duration_s = s.sim.durationMs() / 1000;
  }, options);
  const duration = await page.evaluate(() => globalThis.__soak.duration_s);
  log(`soak ${label}: ${(duration / 3600).toFixed(2)} h of stream`);
  for (;;) {
    // One evaluate per simulated half hour, so progress can be shown.
    const r = await page.evaluate(() => {
      const s = globalThis.__soak;
      const mem = () => {
        if (typeof gc === 'function') gc();
        s.samples.push({ t_s: s.t_s, wasm_bytes: globalThis.__wasm.memory.buffer.byteLength, js_heap_bytes: performance.memory?.usedJSHeapSize ?? null });
      };
      if (s.t_s === 0) mem();
      const stop = s.t_s + 1800;
      while (!s.sim.done() && s.t_s < stop) {
        let t = performance.now();
        const bytes = s.sim.next(1000);
        s.sim_ms += performance.now() - t;
        s.t_s += 1;
        s.bytes += bytes.byteLength;
        for (let i = bytes.indexOf(10); i !== -1; i = bytes.indexOf(10, i + 1)) s.lines++;
        t = performance.now();
        s.engine.feed(bytes);
        s.feed_ms += performance.now() - t;
        if (s.t_s % 10 === 0) {
          s.engine.stats();
          s.engine.live();
          s.engine.trace();
        }
        if (s.t_s % 300 === 0) {
          t = performance.now();
          try {
            s.engine.report(0);
          } catch {
            /* too few poses yet */
          }
          s.report_ms.push(performance.now() - t);
        }
        if (s.t_s % 60 === 0) mem();
      }
      const done = s.sim.done();
      if (done) {
        s.engine.finish();
        mem();
        s.stats = s.engine.stats();
      }
      return { done, t_s: s.t_s };
    });
    log(`soak ${label}: ${(r.t_s / 3600).toFixed(1)} h done (${((Date.now() - t0) / 1000).toFixed(0)} s)`);
    if (r.done) break;
  }
  const res = await page.evaluate(() => {
    const s = globalThis.__soak;
    const out = {
      duration_s: s.duration_s,
      bytes_sent: s.bytes,
      lines_sent: s.lines,
      stats: s.stats,
      samples: s.samples,
      report_ms_median: s.report_ms.length ? [...s.report_ms].sort((a, b) => a - b)[s.report_ms.length >> 1] : null,
      report_ms_max: s.report_ms.length ? Math.max(...s.report_ms) : null,
      feed_ms: s.feed_ms,
      sim_ms: s.sim_ms,
    };
    s.sim.free();
    s.engine.free();
    globalThis.__soak = null;
    return out;
  });
  res.options = options;
  res.wall_s = (Date.now() - t0) / 1000;
  const after = res.samples.filter((x) => x.t_s >= 60);
  const base = after[0];
  res.wasm_growth_after_1min_bytes = Math.max(...after.map((x) => x.wasm_bytes)) - base.wasm_bytes;
  res.js_heap_growth_after_1min_bytes = base.js_heap_bytes === null ? null : Math.max(...after.map((x) => x.js_heap_bytes)) - base.js_heap_bytes;
  res.js_heap_end_minus_1min_bytes = base.js_heap_bytes === null ? null : after[after.length - 1].js_heap_bytes - base.js_heap_bytes;
  res.wasm_bytes_1min = base.wasm_bytes;
  res.wasm_bytes_end = after[after.length - 1].wasm_bytes;
  // Thin the samples kept in the JSON: one per 10 minutes.
  res.samples = res.samples.filter((x, i) => x.t_s % 600 === 0 || x.t_s === 60 || i === res.samples.length - 1);
  return res;
}

// ------------------------------------------------------------------ main

const server = await serve();
log(`serving dist/ at ${server.url}`);
const results = { chromium: null };
let browser;
try {
  // The same browser and flags as the page tests, and the memory and GC hooks the rows read.
  browser = await launchChromium(['--enable-precise-memory-info', '--js-flags=--expose-gc']);
  results.chromium = browser.version();
  if (want('load')) {
    results.site = siteSize(DIST);
    log(`site: ${results.site.gzip9} B gzip -9`);
    results.load = await coldLoads(browser, server.url, 10);
    log(`cold load: ready median ${results.load.ready_ms_median?.toFixed(1)} ms`);
  }
  // Each measurement in a page of its own, as the live page would run it:
  // the 100 000-pose solves leave a heap (and a grown wasm memory) behind
  // that made a report() timed after them in the same page 50-75 % slower.
  const inPage = async (f) => {
    const { context, page } = await benchPage(browser, server.url);
    try {
      return await f(page);
    } finally {
      await context.close();
    }
  };
  if (want('solve')) {
    results.solve = await inPage(solveWasm);
    log('solve (wasm):', results.solve.map((c) => `N=${c.n_poses} ${(c.seconds * 1e3).toFixed(3)} ms`).join(', '));
    results.engine_table = await inPage(engineTable);
    log('engine pose table (wasm):', results.engine_table.map((c) => `N=${c.n_poses} ${(c.seconds * 1e3).toFixed(3)} ms`).join(', '));
  }
  if (want('report')) {
    results.report = await inPage(reportTime);
    log(`report (wasm): ${results.report.report_ms.toFixed(3)} ms for ${results.report.stream_poses} poses`);
  }
  if (want('stream')) {
    results.stream = await inPage(streamThroughput);
    log(`stream (wasm): ${(results.stream.engine_bytes_per_s / 1e6).toFixed(1)} MB/s; plain JS ${(results.stream.js_bytes_per_s / 1e6).toFixed(1)} MB/s`);
  }
  if (want('soak')) {
    results.soak = [];
    // The rod in use all day: a new pose every 6 s (3 s hold, 3 s move), 8 h.
    // BENCH_SOAK_QUICK=1: a few minutes of stream instead, to try the code.
    const quick = process.env.BENCH_SOAK_QUICK === '1';
    for (const [label, options] of [
      ['moving', { seed: 11, poses: quick ? 40 : 4801 }],
      // The rod left connected and still: 12 long holds over 8 h.
      ['still', { seed: 12, poses: 12, hold_s: quick ? 20 : 2400, move_s: 3 }],
    ]) {
      const { context: c, page: p } = await benchPage(browser, server.url);
      const r = await soak(p, options, label);
      r.label = label;
      results.soak.push(r);
      log(`soak ${label}: wasm +${r.wasm_growth_after_1min_bytes} B, JS heap +${r.js_heap_growth_after_1min_bytes} B after the first minute; lines ${r.stats.lines}/${r.lines_sent}`);
      await c.close();
    }
  }
} finally {
  await browser?.close();
  server.close();
}
fs.writeFileSync(OUT, JSON.stringify(results, null, 2) + '\n');
log(`wrote ${path.relative(process.cwd(), OUT)}`);
