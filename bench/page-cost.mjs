#!/usr/bin/env node
// The "page cost" section of `make bench` (issue 15): what the live page
// costs while the rod streams, measured as a user would run it: the built
// page (dist/) in headless Chromium, the fake Web Serial port of
// tests/e2e/fake-serial.js connected through the page's own Connect button,
// and a clock outside the page's main thread (a worker) handing the port the
// demo rod's bytes at the rod's real rate (1×) or faster.
//
//   node bench/page-cost.mjs OUT.json
//   PAGE_COST_WINDOW_S=10 node bench/page-cost.mjs OUT.json    (a shorter window, to try things)
//   PAGE_COST_ONLY=rod-1x,rod-20x,rod-1x-hidden,survey-1x,survey-refit-5000   some of the runs
//   PAGE_COST_TRACE=1     also a 5 s trace of the main thread, summed by event (where the time goes),
//                         and one of the stream's stop (the exact report drawn)
//   PAGE_COST_INIT='...'  a script run in the page before its own (experiments)
//   PAGE_COST_PROFILE=1   also a 5 s JavaScript profile (CDP Profiler), self time by function
//   PAGE_COST_SHOT=1      also a screenshot of the whole page after the window (page-LABEL.png, and the live panel or the survey view: live-LABEL.png)
//   PAGE_COST_DIST=DIR    another build of the site instead of dist/ (to compare two versions)
//
// For each run:
//   busy       the main thread's busy share of one core: the difference of
//              Chromium's Performance domain metric TaskDuration (seconds of
//              main-thread tasks) over the window, divided by the window's
//              length (the metric's own Timestamp); with its Script, Layout
//              and RecalcStyle parts and the layout / style counts a second
//   bytes      sent by the clock against read by the page (what left the
//              port's queue), and lost (what arrived while the port's buffer,
//              the bufferSize the page opened it with, was full: a real port
//              drops those too)
//   frames     animation-frame callbacks the page ran a second, canvas paints
//              (clearRect calls: every redraw of a canvas, the sphere or the
//              plot's grid, starts with one; the plot's lines are SVG and
//              show as DOM changes) and DOM mutations a second, inside the live panel
//              (#live) and outside it (a MutationObserver, on only for a
//              census of a few seconds after the window, so it does not
//              weigh on the busy share)
//   lag        how far the live view's byte counter trails what the page has
//              read, sampled once a second, in seconds of stream
//   report     the longest main-thread task (Long Tasks API) of the window,
//              and after the stream stops (when the exact report is drawn),
//              with the page's own performance.measure('rodcal-report')
//              entries: how long each report refresh took
// The survey run (needs the release CLI, target/release/rodcal, for its
// inputs) streams a calibrated rod standing on the points of a survey grid
// in the simulated building, at the rod's rate, into the Survey tab with the
// calibration loaded: points are recorded and the map refitted as it goes;
// its lag is not sampled (the byte counter is the Calibrate tab's).
// The hidden run streams at 1×, hides the page, counts what the page still
// does, and shows it again. Headless Chromium keeps every page visible (a
// second tab in front, a minimised window: still "visible"), so hiding is
// emulated the way the page sees it: document.visibilityState and
// document.hidden say "hidden" and a visibilitychange event fires. The
// browser then goes on offering animation frames, so any frame the page
// still asks for, any canvas paint and any DOM change is the page's own doing.

import { spawnSync } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { FAKE_SERIAL, launchChromium, serveDist } from '../tests/e2e/harness.mjs';
import { rodStream } from '../tests/e2e/survey-stream.mjs';
import { surveyRefit } from './survey-refit.mjs';

const ROOT = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..');
const OUT = path.resolve(process.argv[2] ?? path.join(ROOT, 'bench', 'work', 'page_cost.json'));
const WINDOW_S = Number(process.env.PAGE_COST_WINDOW_S || 30);
/** Streaming before the window opens: the page's start, the first poses. */
const WARM_S = 5;
/** The census of DOM mutations, after the window. */
const CENSUS_S = 5;
/** After the stream stops: the views catch up, the exact report is drawn. */
const SETTLE_S = 4;
/** The clock's tick: a real port hands the page what arrived every few ms. */
const TICK_MS = 10;
/** A tick that reaches the page this much later than sent found the main thread busy. */
const LATE_MS = 3 * TICK_MS;
const log = (...a) => console.error('bench/page-cost:', ...a);
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

/** The release CLI (scripts/bench.sh builds it): the survey run's calibration and building. */
const CLI = path.join(ROOT, 'target', 'release', 'rodcal');
/** The survey run's grid (m): 7 x 5 points, 2.8 s of stream each, longer than the run. */
const SURVEY_GRID = { width: 3, depth: 2, spacing: 0.5 };

function cli(args) {
  const r = spawnSync(CLI, args, { maxBuffer: 1 << 28 });
  if (r.status !== 0) throw new Error(`rodcal ${args.join(' ')}: ${r.stderr}`);
  return r.stdout.toString('utf8');
}

/**
 * The survey run's inputs, as the e2e survey test makes them
 * (tests/e2e/survey.test.mjs, tests/e2e/survey-stream.mjs): a calibration report (`rodcal simulate` and
 * `rodcal solve --json`), the true field of the simulated building on the
 * grid (`rodcal simulate building`), and the raw stream of that rod standing
 * upright on each grid point for 2.2 s and carried for 0.6 s between them,
 * each sensor's vectors with the report's correction undone (50 cycles a
 * second, protocol v1 long form). Null when the CLI is not built.
 */
function surveyInputs() {
  if (!fs.existsSync(CLI)) return null;
  const dir = fs.mkdtempSync(path.join(path.dirname(OUT), 'survey-'));
  try {
    const cal = path.join(dir, 'cal.csv');
    fs.writeFileSync(cal, cli(['simulate', '--seed', '3']));
    const reportText = cli(['solve', cal, '--json']);
    const report = JSON.parse(reportText);
    const rows = cli(['simulate', 'building', '--seed', '5', '--width', String(SURVEY_GRID.width), '--depth', String(SURVEY_GRID.depth), '--spacing', String(SURVEY_GRID.spacing), '--noise', '0'])
      .trim()
      .split('\n')
      .slice(1)
      .map((l) => l.split(',').map(Number));
    // Six rows a grid point (one per height, the page's default heights), in the grid's order.
    const points = [];
    for (let i = 0; i + 6 <= rows.length; i += 6) points.push(rows.slice(i, i + 6).map((v) => ({ b: [v[4], v[5], v[6]] })));
    // 140 cycles of 20 ms a point (survey-stream.mjs).
    return { reportText, points: points.length, text: rodStream(report, points), duration_ms: points.length * 140 * 20 };
  } finally {
    fs.rmSync(dir, { recursive: true, force: true });
  }
}

/** Counters the page itself cannot see: installed before the page's scripts. */
const PROBE = `(() => {
  const pc = (window.__pageCost = { raf: 0, paints: 0, longest_ms: 0, longtasks: [], mutations: { live: 0, other: 0 } });
  const raf = window.requestAnimationFrame.bind(window);
  window.requestAnimationFrame = (cb) => raf((t) => { pc.raf++; cb(t); });
  const clear = CanvasRenderingContext2D.prototype.clearRect;
  CanvasRenderingContext2D.prototype.clearRect = function (...a) { pc.paints++; return clear.apply(this, a); };
  try {
    new PerformanceObserver((list) => {
      for (const e of list.getEntries()) { pc.longtasks.push({ at_ms: e.startTime, ms: e.duration }); if (e.duration > pc.longest_ms) pc.longest_ms = e.duration; }
    }).observe({ type: 'longtask', buffered: true });
  } catch { /* no Long Tasks API */ }
  let hidden = false;
  Object.defineProperty(document, 'visibilityState', { get: () => (hidden ? 'hidden' : 'visible'), configurable: true });
  Object.defineProperty(document, 'hidden', { get: () => hidden, configurable: true });
  pc.hide = (h) => { hidden = h; document.dispatchEvent(new Event('visibilitychange')); };
  pc.census = (on) => {
    if (!on) { pc.observer?.disconnect(); pc.observer = null; return; }
    pc.mutations = { live: 0, other: 0, live_targets: {}, other_targets: {} };
    const name = (n) => {
      if (!n) return '?';
      if (n.id) return '#' + n.id;
      const t = n.dataset?.testid;
      if (t) return '[' + t.replace(/-\d+$/, '-k') + ']';
      const c = n.getAttribute('class');
      return n.tagName.toLowerCase() + (c ? '.' + c.split(' ')[0] : '');
    };
    pc.observer = new MutationObserver((records) => {
      for (const r of records) {
        const n = r.target.nodeType === 1 ? r.target : r.target.parentElement;
        const key = name(n) + (r.type === 'attributes' ? '@' + r.attributeName : r.type === 'childList' ? ' children' : ' text');
        const inLive = Boolean(n?.closest('#live'));
        pc.mutations[inLive ? 'live' : 'other']++;
        const to = pc.mutations[inLive ? 'live_targets' : 'other_targets'];
        to[key] = (to[key] ?? 0) + 1;
      }
    });
    pc.observer.observe(document.documentElement, { subtree: true, childList: true, characterData: true, attributes: true });
  };
})();`;

/** The clock, in a worker: bytes due at `rate` B/s, posted every TICK_MS. */
const CLOCK = `
let bytes = null, rate = 0, off = 0, start = 0, timer = 0;
const tick = () => {
  const due = Math.min(bytes.length, Math.floor((rate * (performance.now() - start)) / 1000));
  if (due > off) { const c = bytes.slice(off, due); off = due; postMessage({ c, at: performance.timeOrigin + performance.now() }, [c.buffer]); }
  if (off >= bytes.length) { postMessage('end'); return; }
  timer = setTimeout(tick, ${TICK_MS});
};
onmessage = (e) => {
  if (e.data === 'stop') { clearTimeout(timer); postMessage('stopped'); return; }
  ({ bytes, rate } = e.data); off = 0; start = performance.now(); tick();
};`;

/**
 * CPU seconds used so far by the main thread of each of the
 * browser's renderer processes (Linux /proc; {} elsewhere): a figure the
 * other jobs on the machine do not inflate, unlike the wall time of tasks.
 */
async function mainThreadCpu(browserCdp) {
  const out = {};
  let infos = [];
  try {
    infos = (await browserCdp.send('SystemInfo.getProcessInfo')).processInfo.filter((p) => p.type === 'renderer');
  } catch {
    return out;
  }
  const tck = 100; // USER_HZ: clock ticks a second in /proc/*/stat on Linux
  for (const { id } of infos) {
    try {
      // The main thread is the one whose id is the process's.
      const f = fs.readFileSync(`/proc/${id}/task/${id}/stat`, 'utf8').split(') ')[1].split(' ');
      out[id] = (Number(f[11]) + Number(f[12])) / tck; // utime + stime (fields 14 and 15)
    } catch {
      /* gone */
    }
  }
  return out;
}

/** The busiest renderer's main-thread CPU seconds between two readings: the page's. */
function cpuDelta(c0, c1) {
  let best = null;
  for (const [pid, t] of Object.entries(c1)) if (pid in c0 && (best === null || t - c0[pid] > best)) best = t - c0[pid];
  return best;
}

async function metrics(cdp) {
  const { metrics } = await cdp.send('Performance.getMetrics');
  return Object.fromEntries(metrics.map((m) => [m.name, m.value]));
}

function busy(m0, m1) {
  const dt = m1.Timestamp - m0.Timestamp;
  const d = (k) => (m1[k] ?? 0) - (m0[k] ?? 0);
  return {
    window_s: dt,
    busy_share: d('TaskDuration') / dt,
    script_share: d('ScriptDuration') / dt,
    layout_share: d('LayoutDuration') / dt,
    style_share: d('RecalcStyleDuration') / dt,
    layouts_per_s: d('LayoutCount') / dt,
    style_recalcs_per_s: d('RecalcStyleCount') / dt,
  };
}

/** What the page and the port have done so far (in the page). */
const snapshot = (page) =>
  page.evaluate(() => {
    const c = window.__clock;
    const pc = window.__pageCost;
    const f = window.__fakeSerial;
    const shown = Number(document.querySelector('[data-testid="bytes"]')?.dataset.bytes ?? 0);
    return {
      t_ms: performance.now(),
      sent: c.sent,
      lost: c.lost,
      read: f.pushedBytes - f.queued,
      shown,
      raf: pc.raf,
      paints: pc.paints,
      visibility: document.visibilityState,
    };
  });

/**
 * One run: a fresh page, connected to the fake port, fed by the clock at
 * `speed` times the rod's rate. `hidden`: hide the page for the window.
 */
async function run(browser, url, { speed, hidden = false, label, survey = null }) {
  const context = await browser.newContext({ bypassCSP: true, viewport: { width: 1280, height: 900 } });
  await context.addInitScript({ path: FAKE_SERIAL });
  await context.addInitScript({ content: PROBE });
  // PAGE_COST_INIT: a script run in the page before its own, for experiments.
  if (process.env.PAGE_COST_INIT) await context.addInitScript({ content: process.env.PAGE_COST_INIT });
  const page = await context.newPage();
  page.on('pageerror', (e) => log(`${label}: page error:`, String(e)));
  await page.goto(url);
  await page.locator('html[data-ready="1"]').waitFor({ state: 'attached', timeout: 30_000 });

  // The demo rod's stream, long enough for the whole run, made by a second
  // instance of the engine's module (its own wasm memory, freed after).
  const streamS = WARM_S + WINDOW_S + CENSUS_S + 5;
  const gen = await page.evaluate(
    async ({ speed, streamS, clock, LATE_MS, given }) => {
      let all;
      let durationMs;
      let poses = null;
      if (given) {
        // The survey's stream, made outside the page.
        all = new TextEncoder().encode(given.text);
        durationMs = given.duration_ms;
      } else {
        const m = await import('/pkg/rodcal.js');
        await m.default();
        const probe = new m.Simulator({ seed: 21, poses: 13 });
        const perPoseMs = probe.durationMs() / 13;
        probe.free();
        poses = Math.ceil((speed * streamS * 1000) / perPoseMs) + 2;
        const sim = new m.Simulator({ seed: 21, poses });
        durationMs = sim.durationMs();
        const parts = [];
        let total = 0;
        while (!sim.done()) {
          const p = sim.next(60_000);
          parts.push(p);
          total += p.byteLength;
        }
        sim.free();
        all = new Uint8Array(total);
        let o = 0;
        for (const p of parts) {
          all.set(p, o);
          o += p.byteLength;
        }
      }
      const total = all.length;
      const rodRate = total / (durationMs / 1000);
      const worker = new Worker(URL.createObjectURL(new Blob([clock], { type: 'text/javascript' })));
      const c = (window.__clock = { worker, sent: 0, lost: 0, pending: 0, ended: false, rate: rodRate * speed, bytes: all });
      worker.onmessage = (e) => {
        if (typeof e.data === 'string') {
          if (e.data === 'end') c.ended = true;
          return;
        }
        // The port's buffer (the bufferSize the page opened it with) holds
        // what the page has not read. A message that comes late was sent
        // while the main thread was busy, when the page could not read: the
        // bytes of a run of late messages pile up in the buffer, and what
        // does not fit is lost, as on a real port.
        const { c: bytes, at } = e.data;
        const f = window.__fakeSerial;
        const late = performance.timeOrigin + performance.now() - at > LATE_MS;
        if (!late) c.pending = 0;
        const room = Math.max(0, f.bufferSize - f.queued - c.pending);
        const n = Math.min(room, bytes.length);
        if (n > 0) f.push(n === bytes.length ? bytes : bytes.subarray(0, n));
        if (late) c.pending += n;
        c.sent += bytes.length;
        c.lost += bytes.length - n;
      };
      return { bytes: total, duration_ms: durationMs, poses, rod_bytes_per_s: rodRate };
    },
    { speed, streamS, clock: CLOCK, LATE_MS, given: survey ? { text: survey.text, duration_ms: survey.duration_ms } : null },
  );
  if (survey) {
    // The Survey tab with the calibration loaded and the grid set; the rod stands on its first point.
    await page.getByRole('tab', { name: 'Survey' }).click();
    await page.locator('#survey').waitFor({ state: 'visible' });
    await page.locator('#survey-load').setInputFiles({ name: 'report.json', mimeType: 'application/json', buffer: Buffer.from(survey.reportText) });
    await page.getByTestId('survey-cal').filter({ hasText: /^Calibration: / }).waitFor({ timeout: 10_000 });
    for (const [id, v] of [['#survey-width', SURVEY_GRID.width], ['#survey-depth', SURVEY_GRID.depth], ['#survey-spacing', SURVEY_GRID.spacing]]) {
      await page.locator(id).fill(String(v));
      await page.locator(id).dispatchEvent('change');
    }
  }

  await page.getByRole('button', { name: 'Connect', exact: true }).click();
  await page.waitForFunction(() => window.__fakeSerial.isOpen && window.__fakeSerial.readerLocked, null, { timeout: 10_000 });
  const cdp = await context.newCDPSession(page);
  await cdp.send('Performance.enable', { timeDomain: 'timeTicks' });
  await page.evaluate(() => {
    const c = window.__clock;
    c.worker.postMessage({ bytes: c.bytes, rate: c.rate }, [c.bytes.buffer]);
    c.bytes = null;
  });
  await sleep(WARM_S * 1000);

  if (hidden) {
    await page.evaluate(() => window.__pageCost.hide(true));
    await sleep(1000);
    await page.evaluate(() => window.__pageCost.census(true));
  }
  const browserCdp = await browser.newBrowserCDPSession();
  const c0 = await mainThreadCpu(browserCdp);
  const s0 = await snapshot(page);
  const m0 = await metrics(cdp);
  // Long tasks count from here (the page's start and the stream's making are before).
  await page.evaluate(() => {
    const pc = window.__pageCost;
    pc.longtasks = [];
    pc.longest_ms = 0;
  });
  let maxLag = 0;
  for (let i = 0; i < WINDOW_S; i++) {
    await sleep(1000);
    if (!hidden && !survey) {
      const s = await snapshot(page);
      maxLag = Math.max(maxLag, (s.read - s.shown) / (gen.rod_bytes_per_s * speed));
    }
  }
  const m1 = await metrics(cdp);
  const s1 = await snapshot(page);
  const c1 = await mainThreadCpu(browserCdp);
  if (process.env.PAGE_COST_TRACE === '1' && !hidden) await traceSummary(browser, page, label);
  if (process.env.PAGE_COST_PROFILE === '1' && !hidden) await profileSummary(cdp, label);
  if (process.env.PAGE_COST_SHOT === '1') {
    fs.mkdirSync(path.dirname(OUT), { recursive: true });
    await page.screenshot({ path: path.join(path.dirname(OUT), `page-${label.replace(/\W+/g, '-')}.png`), fullPage: true });
    await page.locator(survey ? '#survey' : '#live').screenshot({ path: path.join(path.dirname(OUT), `live-${label.replace(/\W+/g, '-')}.png`) });
  }
  const dt = (s1.t_ms - s0.t_ms) / 1000;
  const out = {
    label,
    speed,
    hidden,
    stream: gen,
    visibility: s1.visibility,
    ...busy(m0, m1),
    main_thread_cpu_share: cpuDelta(c0, c1) === null ? null : cpuDelta(c0, c1) / ((s1.t_ms - s0.t_ms) / 1000),
    sent_bytes: s1.sent - s0.sent,
    read_bytes: s1.read - s0.read,
    lost_bytes: s1.lost - s0.lost,
    read_share: (s1.read - s0.read) / Math.max(1, s1.sent - s0.sent),
    sent_bytes_per_s: (s1.sent - s0.sent) / dt,
    read_bytes_per_s: (s1.read - s0.read) / dt,
    frame_callbacks_per_s: (s1.raf - s0.raf) / dt,
    paints_per_s: (s1.paints - s0.paints) / dt,
    frame_callbacks: s1.raf - s0.raf,
    paints: s1.paints - s0.paints,
    max_lag_s: hidden || survey ? null : maxLag,
  };
  if (hidden) {
    const census = await page.evaluate(() => {
      const pc = window.__pageCost;
      pc.census(false);
      return pc.mutations;
    });
    out.mutations = { live: census.live, other: census.other };
    out.mutations_in_live = census.live_targets;
    out.mutations_outside_live = census.other_targets;
    // Shown again: the page draws the state it has now, once.
    await page.evaluate(() => window.__pageCost.hide(false));
    await sleep(1000);
    const s2 = await snapshot(page);
    out.after_return = {
      visibility: s2.visibility,
      paints: s2.paints - s1.paints,
      frame_callbacks: s2.raf - s1.raf,
      lag_s: (s2.read - s2.shown) / (gen.rod_bytes_per_s * speed),
    };
  } else {
    // The census of DOM mutations, inside and outside the live panel.
    await page.evaluate(() => window.__pageCost.census(true));
    await sleep(CENSUS_S * 1000);
    const census = await page.evaluate(() => {
      const pc = window.__pageCost;
      pc.census(false);
      return pc.mutations;
    });
    out.mutations_per_s = { live: census.live / CENSUS_S, other: census.other / CENSUS_S };
    out.mutations_in_live = census.live_targets;
    out.mutations_outside_live = census.other_targets;
    // The stream stops: the views catch up and the exact report is drawn.
    let stopAt = 0;
    const stop = async () => {
      stopAt = await page.evaluate(() => {
        window.__clock.worker.postMessage('stop');
        return performance.now();
      });
      await sleep(SETTLE_S * 1000);
    };
    // PAGE_COST_TRACE=1: the stop is traced too (the exact report's draw).
    if (process.env.PAGE_COST_TRACE === '1') await traceSummary(browser, page, `${label} stop`, stop);
    else await stop();
    const tail = await page.evaluate((stopAt) => {
      const pc = window.__pageCost;
      const reports = performance.getEntriesByName('rodcal-report').map((e) => e.duration);
      const after = pc.longtasks.filter((t) => t.at_ms >= stopAt).map((t) => t.ms);
      return {
        longest_task_ms: pc.longest_ms || null,
        longest_task_after_stop_ms: after.length ? Math.max(...after) : null,
        long_tasks: pc.longtasks.length,
        report_refreshes: reports.length,
        report_refresh_max_ms: reports.length ? Math.max(...reports) : null,
        report_refresh_median_ms: reports.length ? [...reports].sort((a, b) => a - b)[reports.length >> 1] : null,
        poses: Number(document.querySelector('[data-testid="pose-count"]')?.textContent ?? 0),
      };
    }, stopAt);
    Object.assign(out, tail);
    if (survey) {
      // What the survey view did: the points recorded, the map's last refit.
      const text = (id) => page.evaluate((id) => document.getElementById(id)?.textContent ?? '', id);
      out.survey = { grid_points: survey.points, recorded: await text('survey-count'), fit: await text('survey-fit') };
      out.survey.points_recorded = Number(/^(\d+) points? recorded/.exec(out.survey.recorded)?.[1] ?? 0);
      out.survey.fit_ms = Number(/\(([\d.]+) ms\b/.exec(out.survey.fit)?.[1] ?? NaN);
    }
  }
  await context.close();
  return out;
}

/**
 * PAGE_COST_TRACE=1: a 5 s trace of the renderer's main thread after the
 * window, summed by event name (inclusive times), printed: where the busy
 * share goes.
 */
async function traceSummary(browser, page, label, during = () => sleep(5000)) {
  await browser.startTracing(page, { categories: ['devtools.timeline', 'disabled-by-default-devtools.timeline', 'blink', 'cc', 'toplevel'] });
  await during();
  const raw = await browser.stopTracing();
  fs.mkdirSync(path.dirname(OUT), { recursive: true });
  fs.writeFileSync(path.join(path.dirname(OUT), `trace-${label.replace(/\W+/g, '-')}.json`), raw);
  const trace = JSON.parse(raw.toString('utf8'));
  const events = trace.traceEvents ?? trace;
  const main = new Set(events.filter((e) => e.ph === 'M' && e.name === 'thread_name' && e.args?.name === 'CrRendererMain').map((e) => `${e.pid}:${e.tid}`));
  const by = new Map();
  for (const e of events) {
    if (e.ph !== 'X' || !main.has(`${e.pid}:${e.tid}`)) continue;
    const o = by.get(e.name) ?? { ms: 0, n: 0 };
    o.ms += (e.dur ?? 0) / 1000;
    o.n++;
    by.set(e.name, o);
  }
  const top = [...by.entries()].sort((a, b) => b[1].ms - a[1].ms).slice(0, 25);
  log(`${label}: trace of 5 s, main thread, inclusive ms (count):\n` + top.map(([k, v]) => `  ${v.ms.toFixed(1).padStart(8)} ms ${String(v.n).padStart(6)}  ${k}`).join('\n'));
}

/**
 * PAGE_COST_PROFILE=1: a 5 s sample of the page's JavaScript (the CDP
 * Profiler) after the window, self time summed by function, printed: where
 * the script share goes.
 */
async function profileSummary(cdp, label) {
  await cdp.send('Profiler.enable');
  await cdp.send('Profiler.setSamplingInterval', { interval: 500 });
  await cdp.send('Profiler.start');
  await sleep(5000);
  const { profile } = await cdp.send('Profiler.stop');
  await cdp.send('Profiler.disable');
  fs.mkdirSync(path.dirname(OUT), { recursive: true });
  fs.writeFileSync(path.join(path.dirname(OUT), `profile-${label.replace(/\W+/g, '-')}.cpuprofile`), JSON.stringify(profile));
  const dt = new Map();
  for (let i = 0; i < profile.samples.length; i++) dt.set(profile.samples[i], (dt.get(profile.samples[i]) ?? 0) + (profile.timeDeltas[i] ?? 0));
  const by = new Map();
  for (const n of profile.nodes) {
    const f = n.callFrame;
    const key = `${f.functionName || '(anonymous)'} ${f.url ? f.url.split('/').pop() : ''}:${f.lineNumber + 1}:${f.columnNumber + 1}`;
    by.set(key, (by.get(key) ?? 0) + (dt.get(n.id) ?? 0) / 1000);
  }
  const top = [...by.entries()].filter(([k]) => !k.startsWith('(idle)')).sort((a, b) => b[1] - a[1]).slice(0, 25);
  log(`${label}: JavaScript profile of 5 s, self ms:\n` + top.map(([k, ms]) => `  ${ms.toFixed(1).padStart(8)} ms  ${k}`).join('\n'));
}

const fmtPct = (x) => `${(x * 100).toFixed(1)} %`;

// PAGE_COST_DIST=DIR: measure another build of the site (to compare two versions of the page).
const server = await serveDist(process.env.PAGE_COST_DIST ? path.resolve(process.env.PAGE_COST_DIST) : undefined);
const results = { chromium: null, window_s: WINDOW_S, loadavg_start: fs.readFileSync('/proc/loadavg', 'utf8').trim(), runs: [] };
let browser;
try {
  browser = await launchChromium();
  results.chromium = browser.version();
  const only = (process.env.PAGE_COST_ONLY ?? '').split(',').filter(Boolean);
  for (const r of [
    { label: 'rod 1x', speed: 1 },
    { label: 'rod 20x', speed: 20 },
    { label: 'rod 1x hidden', speed: 1, hidden: true },
    { label: 'survey 1x', speed: 1, survey: true },
  ]) {
    if (only.length && !only.includes(r.label.replace(/ /g, '-'))) continue;
    if (r.survey) {
      r.survey = surveyInputs();
      if (!r.survey) {
        log(`${r.label}: skipped: the release CLI (${path.relative(ROOT, CLI)}) makes its inputs; cargo build --release --bin rodcal`);
        continue;
      }
    }
    log(`${r.label}: streaming for ${WARM_S + WINDOW_S} s`);
    const o = await run(browser, server.url, r);
    results.runs.push(o);
    log(
      `${r.label}: main thread busy ${fmtPct(o.busy_share)}, CPU ${o.main_thread_cpu_share === null ? '?' : fmtPct(o.main_thread_cpu_share)} (script ${fmtPct(o.script_share)}, layout ${fmtPct(o.layout_share)}, style ${fmtPct(o.style_share)}); ` +
        `read ${(o.read_bytes_per_s / 1e3).toFixed(1)} of ${(o.sent_bytes_per_s / 1e3).toFixed(1)} kB/s (${fmtPct(o.read_share)}); ` +
        `${o.frame_callbacks_per_s.toFixed(1)} frame callbacks/s, ${o.paints_per_s.toFixed(1)} canvas paints/s` +
        (o.mutations_per_s ? `, DOM mutations/s ${o.mutations_per_s.live.toFixed(0)} live, ${o.mutations_per_s.other.toFixed(0)} elsewhere` : '') +
        (o.max_lag_s !== null ? `; lag ≤ ${o.max_lag_s.toFixed(2)} s` : '') +
        (o.longest_task_ms !== undefined ? `; longest task ${o.longest_task_ms?.toFixed(0) ?? '< 50'} ms, report refresh max ${o.report_refresh_max_ms?.toFixed(1) ?? '?'} ms` : '') +
        (o.survey ? `; survey: ${o.survey.points_recorded} of ${o.survey.grid_points} points recorded, last refit ${o.survey.fit_ms} ms` : '') +
        (o.after_return ? `; ${o.visibility}: ${o.frame_callbacks} frame callbacks, ${o.paints} paints, ${o.mutations.live + o.mutations.other} DOM mutations; back: ${o.after_return.paints} paints, lag ${o.after_return.lag_s.toFixed(2)} s` : ''),
    );
  }
  // The survey's refit (bench/survey-refit.mjs): the longest main-thread task while 5 000 points are refitted.
  if (!only.length || only.includes('survey-refit-5000')) {
    if (!fs.existsSync(CLI)) {
      log(`survey refit 5000: skipped: the release CLI (${path.relative(ROOT, CLI)}) makes its inputs; cargo build --release --bin rodcal`);
    } else {
      log('survey refit 5000: a saved survey of 4999 points, the 5000th from the port');
      const o = await surveyRefit(browser, server.url);
      results.runs.push(o);
      log(`survey refit 5000: the fit ${o.fit_ms} ms ${o.where}; ${o.long_tasks} main-thread tasks over 50 ms meanwhile, the longest ${o.longest_task_ms.toFixed(0)} ms`);
    }
  }
} finally {
  await browser?.close();
  await server.close();
}
results.loadavg_end = fs.readFileSync('/proc/loadavg', 'utf8').trim();
fs.mkdirSync(path.dirname(OUT), { recursive: true });
fs.writeFileSync(OUT, JSON.stringify(results, null, 2) + '\n');
log(`wrote ${path.relative(process.cwd(), OUT)} (load average ${results.loadavg_start} -> ${results.loadavg_end})`);
