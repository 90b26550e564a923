// Shared by faults.test.mjs, durability.test.mjs and security.test.mjs: the
// list of cases each file runs (docs/reliability.md, "The page", states the
// same list and its counts, and a test keeps the two equal), a rig that puts
// the engine's own simulator behind the fake port of fake-serial.js, a
// launcher for a browser on a profile that outlives it (the harness deletes
// its profile), and small readers of the page's counters.
//
// The fake port is not changed here: the rig only calls window.__fakeSerial.

import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import { chromium } from 'playwright-core';
import { CHROMIUM, CHROMIUM_ARGS, FAKE_SERIAL, RESULTS, ROOT } from './harness.mjs';

export const RELIABILITY_DOC = path.join(ROOT, 'docs', 'reliability.md');

/**
 * Every case the page tests try, by group. Each test file builds its tests
 * from its group (one test per case, and a test fails if a case has no
 * runner), so this list is what runs; docs/reliability.md states it. A case
 * with `todo` is a known gap: it runs as a node:test todo.
 */
export const CASES = {
  faults: [
    { id: 'unplug-before-first-line', title: 'unplugged after a reconnect, before the first line arrives' },
    { id: 'unplug-mid-line', title: 'unplugged in the middle of a line' },
    { id: 'unplug-mid-pose', title: 'unplugged in the middle of a held pose, then reconnected' },
    { id: 'unplug-during-solve', title: 'unplugged while the page computes the results' },
    { id: 'garbage-burst', title: 'a burst of random bytes between good lines' },
    { id: 'stream-errors', title: 'a buffer overrun and a framing error on the stream' },
    { id: 'silent-device', title: 'a device that sends nothing' },
    { id: 'wrong-baud-rate', title: 'a wrong baud rate: bytes that decode to noise' },
    { id: 'wrong-baud-after-good-data', title: 'reconnected at a wrong baud rate after good data' },
    { id: 'ten-minute-flood', title: '10 minutes of rod data sent as fast as the page takes it' },
  ],
  durability: [
    { id: 'context-closed', title: 'the browser closed in the middle of a session, then reopened' },
    { id: 'browser-killed', title: 'the browser process killed (SIGKILL) in the middle of a session, then reopened' },
    { id: 'storage-denied', title: 'IndexedDB refused at open' },
    { id: 'storage-full', title: 'a quota error on write in the middle of a session' },
    { id: 'earlier-version', title: 'a session saved by an earlier version of the page (engine as JSON text)' },
  ],
  files: [
    { id: 'html-in-recording', title: 'a recording with HTML and script in its comments, header and file name' },
    { id: 'one-gigabyte', title: 'a 1 GB file of NUL bytes, cancelled during the import' },
    { id: 'over-limit', title: 'a 3 GB file, over the page\'s 2 GB limit' },
    { id: 'json-wrong-types', title: 'a JSON report from elsewhere with wrong types' },
    { id: 'binary-file', title: 'a binary file of random bytes' },
    { id: 'empty-file', title: 'an empty file' },
  ],
  security: [
    { id: 'csp-served', title: 'every served page and script carries the CSP, HTML in header and meta alike' },
    { id: 'csp-enforced', title: 'the CSP is enforced: eval and an injected inline script are refused' },
    { id: 'no-request-leaves', title: 'no request leaves the origin during a whole demo calibration' },
    { id: 'no-html-sink-runtime', title: 'no device or file text reaches an HTML sink at run time' },
    { id: 'no-html-sink-static', title: 'no HTML sink in the page\'s scripts (static scan)' },
  ],
};

/** The cases of a group that have no runner, or runners with no case: both must be empty. */
export function assertRunners(group, runners) {
  const ids = CASES[group].map((c) => c.id);
  assert.deepEqual(Object.keys(runners).sort(), [...ids].sort(), `tests of "${group}" and CASES.${group} differ`);
}

// ------------------------------------------------------------ page readers

/** The integer a counter shows ("12 345" with thin spaces, "—" for none). */
export async function num(page, testid) {
  const text = (await page.getByTestId(testid).first().textContent()) ?? '';
  const digits = text.replace(/[^0-9]/g, '');
  return digits === '' ? null : Number(digits);
}

/** Waits until a counter shows `n`. */
export async function waitNum(page, testid, n, timeout = 15_000) {
  const deadline = Date.now() + timeout;
  let last = null;
  for (;;) {
    last = await num(page, testid).catch(() => null);
    if (last === n) return;
    if (Date.now() > deadline) throw new Error(`[data-testid=${testid}] shows ${last}, expected ${n}`);
    await new Promise((r) => setTimeout(r, 50));
  }
}

/** {reason: count} from the rejected-by-reason list. */
export async function reasons(page) {
  return page.evaluate(() =>
    Object.fromEntries(
      [...document.querySelectorAll('[data-testid=rejected-reasons] li[data-reason]')].map((li) => [li.dataset.reason, Number(li.textContent.replace(/^\D*/, '').replace(/[^0-9]/g, ''))]),
    ),
  );
}

export async function ready(page, url) {
  await page.goto(url);
  await page.locator('html[data-ready="1"]').waitFor({ state: 'attached', timeout: 20_000 });
}

/** Presses Connect and waits until the page reads the fake port. */
export async function connect(page) {
  const opened = await page.evaluate(() => window.__fakeSerial.opened);
  await page.getByRole('button', { name: 'Connect', exact: true }).click();
  await page.waitForFunction((n) => window.__fakeSerial.opened === n + 1 && window.__fakeSerial.readerLocked, opened, { timeout: 10_000 });
  await page.locator('[data-testid=connection][data-state=connected]').waitFor({ state: 'attached', timeout: 10_000 });
}

/** The device goes away; waits until the page says so and has released the port. */
export async function unplug(page) {
  await page.evaluate(() => window.__fakeSerial.unplug());
  await page.locator('[data-testid=connection][data-state=disconnected]').waitFor({ state: 'attached', timeout: 10_000 });
  await page.waitForFunction(() => !window.__fakeSerial.isOpen, null, { timeout: 10_000 });
}

// -------------------------------------------------------------- the rig

/**
 * Installs window.__rx in the page: the engine's Simulator (the module the
 * page itself loaded, ./pkg/rodcal.js) feeding the fake port, with
 *   rx.pushSimTo(ms)   push the simulated stream up to simulated time ms, in seeded random chunks
 *   rx.push(data)      push text or bytes
 *   rx.newlines        line ends delivered to the page so far
 *   rx.simMs           simulated time pushed so far
 * The default simulated rod (docs/simulator.md): SIM_POSES = 12 poses held
 * 3 s, moved 3 s (pose i is held from 6i s to 6i + 3 s; 69 s in all), 100
 * cycles a second, six sensors.
 */
export const SIM_POSES = 12;

export async function installRig(page, options = { seed: 1 }) {
  await page.evaluate(async (opts) => {
    const m = await import('./pkg/rodcal.js');
    let seed = 0x9e3779b9;
    const rand = () => {
      seed = (Math.imul(seed, 1664525) + 1013904223) >>> 0;
      return seed / 2 ** 32;
    };
    const countNewlines = (bytes) => {
      let n = 0;
      for (let i = 0; i < bytes.length; i++) if (bytes[i] === 10) n++;
      return n;
    };
    const rx = {
      module: m,
      sim: new m.Simulator(opts),
      simMs: 0,
      newlines: 0,
      pushed: 0,
      push(data) {
        const bytes = typeof data === 'string' ? new TextEncoder().encode(data) : data;
        const n = window.__fakeSerial.push(bytes);
        if (n > 0) {
          rx.newlines += countNewlines(bytes);
          rx.pushed += n;
        }
        return n;
      },
      /** Push the simulated stream up to `ms`, in chunks of 1 to 4096 bytes (lines split anywhere). */
      pushSimTo(ms) {
        const bytes = rx.sim.next(Math.max(0, ms - rx.simMs));
        rx.simMs = Math.max(rx.simMs, ms);
        for (let off = 0; off < bytes.length; ) {
          const len = 1 + Math.floor(rand() * 4096);
          rx.push(bytes.subarray(off, off + len));
          off += len;
        }
        return bytes.length;
      },
    };
    window.__rx = rx;
  }, options);
}

/**
 * Pushes the simulated stream up to `ms` and waits until the page has counted
 * every line of it (the page's count goes up by the line ends pushed; call it
 * when the page has counted what came before).
 */
export async function pushSimTo(page, ms) {
  const before = await num(page, 'lines');
  const added = await page.evaluate((t) => {
    const n = window.__rx.newlines;
    window.__rx.pushSimTo(t);
    return window.__rx.newlines - n;
  }, ms);
  await waitNum(page, 'lines', before + added, 30_000);
  return before + added;
}

/** Pushes text or bytes (an array of numbers) and waits until the page has counted its lines. */
export async function pushText(page, data) {
  const before = await num(page, 'lines');
  const added = await page.evaluate((d) => {
    const n = window.__rx.newlines;
    window.__rx.push(typeof d === 'string' ? d : new Uint8Array(d));
    return window.__rx.newlines - n;
  }, data);
  await waitNum(page, 'lines', before + added);
  return before + added;
}

/** Waits until the pose counter is `n` and the list shows as many rows. */
export async function waitPoses(page, n, timeout = 15_000) {
  await waitNum(page, 'pose-count', n, timeout);
  await page.waitForFunction((k) => document.querySelectorAll('[data-testid=pose-list] > li').length === k, n, { timeout });
}

/** A seeded generator of bytes. */
export function seededBytes(seed, n, map = (x) => x) {
  const out = new Uint8Array(n);
  let x = seed >>> 0;
  for (let i = 0; i < n; i++) {
    x = (Math.imul(x, 1103515245) + 12345) >>> 0;
    out[i] = map(x >>> 16);
  }
  return out;
}

// ------------------------------------------------- a profile that outlives

/**
 * A persistent Chromium context on `profile` (created if missing, never
 * deleted here), with the fake port and recorders like the harness's
 * openPage. Returns {context, page, errors, requests, pid, close()}.
 * `pid` is the browser process this call started (for the SIGKILL test).
 */
export async function launchProfile(profile, { initScripts = [] } = {}) {
  fs.mkdirSync(profile, { recursive: true });
  const before = childPids();
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: CHROMIUM,
    headless: true,
    args: CHROMIUM_ARGS,
    viewport: { width: 1280, height: 900 },
  });
  const pid = childPids().find((p) => !before.includes(p) && cmdline(p).includes(profile)) ?? null;
  const errors = [];
  const requests = [];
  context.on('request', (r) => requests.push(r.url()));
  context.on('weberror', (e) => errors.push(`uncaught: ${e.error().stack ?? e.error()}`));
  context.on('requestfailed', (r) => {
    if (r.failure()?.errorText !== 'net::ERR_ABORTED') errors.push(`request failed: ${r.url()} ${r.failure()?.errorText}`);
  });
  await context.addInitScript({ path: FAKE_SERIAL });
  for (const s of initScripts) await context.addInitScript(s);
  const watch = (p) => p.on('console', (msg) => msg.type() === 'error' && errors.push(`console.error: ${msg.text()}`));
  context.pages().forEach(watch);
  context.on('page', watch);
  const page = context.pages()[0] ?? (await context.newPage());
  return { context, page, errors, requests, pid, close: () => context.close().catch(() => {}) };
}

function childPids() {
  try {
    return execFileSync('ps', ['-o', 'pid=', '--ppid', String(process.pid)], { encoding: 'utf8' })
      .split('\n')
      .map((s) => Number(s.trim()))
      .filter(Boolean);
  } catch {
    return [];
  }
}

function cmdline(pid) {
  try {
    return fs.readFileSync(`/proc/${pid}/cmdline`, 'utf8').replace(/\0/g, ' ');
  } catch {
    return '';
  }
}

export function screenshotPath(name) {
  fs.mkdirSync(RESULTS, { recursive: true });
  return path.join(RESULTS, `${name.toLowerCase().replace(/[^a-z0-9]+/g, '-').replace(/^-|-$/g, '')}.png`);
}

