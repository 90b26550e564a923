// Helpers of the whole-journey page tests (calibration.test.mjs): simulated
// streams from the rodcal CLI, pacing them through the fake serial port at an
// accelerated real rate in random-sized chunks, downloads, rotation angles,
// layout and accessibility checks.
//
//   const { bytes, truth, durationMs } = simulate(['--turned', '3', ...]);
//   await loadStream(page, bytes, durationMs);        // once per page
//   await pushStream(page, { from: 0, to: 0.5 });   // 40× the real rate

import assert from 'node:assert/strict';
import { spawnSync } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { ROOT, RESULTS } from './harness.mjs';

export const CLI = path.join(ROOT, 'target', 'release', 'rodcal');

let built = false;
/**
 * target/release/rodcal, built (incrementally) on first use so it is the
 * binary of the same sources as dist/'s wasm.
 */
export function cli() {
  if (!built) {
    const r = spawnSync('cargo', ['build', '--release', '--quiet', '--bin', 'rodcal'], { cwd: ROOT, stdio: ['ignore', 'inherit', 'inherit'] });
    assert.equal(r.status, 0, 'cargo build --release failed');
    built = true;
  }
  return CLI;
}

/** Runs the CLI; returns stdout (a Buffer); fails with its stderr on a non-zero exit (unless allowed). */
export function run(args, { allow = [0] } = {}) {
  const r = spawnSync(cli(), args, { cwd: ROOT, maxBuffer: 1 << 30 });
  assert.ok(allow.includes(r.status), `rodcal ${args.join(' ')} exited ${r.status}:\n${r.stderr}`);
  return r.stdout;
}

/** A scratch folder for a test's files, removed by the caller's `after`. */
export function scratch() {
  return fs.mkdtempSync(path.join(os.tmpdir(), 'rodcal-scen-'));
}

/**
 * `rodcal simulate ARGS --truth FILE`: the stream's bytes, the truth, and the
 * stream's length in ms (from the simulator's `duration_s=` comment, else
 * 10 ms per line as MotionCal streams are timed).
 */
export function simulate(args, dir = scratch()) {
  const truthFile = path.join(dir, 'truth.json');
  const bytes = run(['simulate', ...args, '--truth', truthFile]);
  const truth = JSON.parse(fs.readFileSync(truthFile, 'utf8'));
  const head = bytes.subarray(0, 200).toString('latin1');
  const m = head.match(/duration_s=([\d.]+)/);
  const lines = bytes.reduce((n, b) => n + (b === 10), 0);
  const durationMs = m ? Number(m[1]) * 1000 : lines * 10;
  return { bytes, truth, durationMs, dir };
}

/** Waits for the page's start (the wasm instantiated, controls wired). */
export async function ready(page, url) {
  await page.goto(url);
  await page.locator('html[data-ready="1"]').waitFor({ state: 'attached', timeout: 20_000 });
}

/** Hands the stream to the page once (window.__stream), so pacing runs in the page. */
export async function loadStream(page, bytes, durationMs) {
  await page.evaluate(
    ({ text, durationMs }) => {
      window.__stream = new TextEncoder().encode(text);
      window.__streamMs = durationMs;
      // The page's byte counter minus the port's: what a restored session brought along.
      window.__byteBase = Number(document.querySelector('[data-testid="bytes"]').dataset.bytes ?? 0) - window.__fakeSerial.pushedBytes;
    },
    { text: bytes.toString('latin1'), durationMs },
  );
}

/**
 * Pushes the part [from, to) of the loaded stream (fractions of its length)
 * through the fake port in chunks of 1 to `maxChunk` bytes (seeded), at
 * `speed` times the stream's real rate (default 40), 20 ms at a time. Resolves to the
 * bytes the port delivered (0 for any chunk pushed while it was closed), after
 * the page has had time to read them.
 */
export async function pushStream(page, { from = 0, to = 1, speed = 40, seed = 7, maxChunk = 3000 } = {}) {
  return page.evaluate(
    async ({ from, to, speed, seed, maxChunk }) => {
      const all = window.__stream;
      let off = Math.floor(all.length * from);
      const end = Math.floor(all.length * to);
      const perTick = Math.ceil((all.length / window.__streamMs) * speed * 20);
      let x = (seed * 2654435761) >>> 0 || 1;
      const rand = () => {
        x ^= x << 13;
        x >>>= 0;
        x ^= x >>> 17;
        x ^= x << 5;
        x >>>= 0;
        return x / 4294967296;
      };
      let delivered = 0;
      const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
      while (off < end) {
        const t0 = performance.now();
        for (let sent = 0; sent < perTick && off < end; ) {
          const n = Math.min(end - off, 1 + Math.floor(rand() * maxChunk));
          delivered += window.__fakeSerial.push(all.subarray(off, off + n));
          off += n;
          sent += n;
        }
        await sleep(Math.max(0, 20 - (performance.now() - t0)));
      }
      // Until the page has read (and counted) every byte the port holds.
      const counter = document.querySelector('[data-testid="bytes"]');
      const read = () => Number(counter.dataset.bytes ?? -1) - (window.__byteBase ?? 0);
      for (const deadline = performance.now() + 20_000; read() < window.__fakeSerial.pushedBytes && performance.now() < deadline; ) await sleep(20);
      return delivered;
    },
    { from, to, speed, seed, maxChunk },
  );
}

/** Waits until the page has read every byte pushed into the port so far. */
export async function drained(page) {
  await page.waitForFunction(
    () => Number(document.querySelector('[data-testid="bytes"]').dataset.bytes ?? -1) - (window.__byteBase ?? 0) >= window.__fakeSerial.pushedBytes,
    null,
    { timeout: 20_000 },
  );
}

/** Clicks the button and returns the download: { name, file, text }; `timeout`: ms to wait for it. */
export async function download(page, buttonName, { keyboard = false, timeout = 15_000 } = {}) {
  const button = page.getByRole('button', { name: buttonName, exact: true });
  const waiting = page.waitForEvent('download', { timeout });
  if (keyboard) {
    await button.focus();
    await page.keyboard.press('Enter');
  } else await button.click();
  const dl = await waiting;
  const file = await dl.path();
  // `text` byte for byte (recordings), `utf8` decoded (reports: their messages carry µ, °, −).
  return { name: dl.suggestedFilename(), file, text: fs.readFileSync(file, 'latin1'), utf8: fs.readFileSync(file, 'utf8') };
}

/** The angle of the rotation A Bᵀ, degrees. */
export function angleBetween(A, B) {
  let tr = 0;
  for (let i = 0; i < 3; i++) for (let j = 0; j < 3; j++) tr += A[i][j] * B[i][j];
  return (Math.acos(Math.min(1, Math.max(-1, (tr - 1) / 2))) * 180) / Math.PI;
}

/** Each sensor's recommended rotation against the truth (reference 0): [{sensor, error_deg}]. */
export function rotationErrors(report, truth) {
  return report.sensors.map((s) => ({ sensor: s.sensor, error_deg: angleBetween(s.rotation.matrix, truth.rotations[s.sensor]) }));
}

/** The number a counter shows ("3 600", "12"): digits only. */
export async function count(page, testid) {
  const text = await page.getByTestId(testid).first().textContent();
  return Number(text.replace(/[^\d]/g, ''));
}

/** Waits until the counter's number satisfies `ok`. */
export async function waitForCount(page, testid, ok, { timeout = 20_000 } = {}) {
  const deadline = Date.now() + timeout;
  let n;
  for (;;) {
    n = await count(page, testid);
    if (ok(n)) return n;
    if (Date.now() > deadline) throw new Error(`${testid} shows ${n} after ${timeout} ms`);
    await page.waitForTimeout(100);
  }
}

/** The viewports the page must hold at: a laptop, a phone, and a laptop at 200 % zoom (half the CSS pixels). */
export const VIEWPORTS = {
  laptop: { width: 1400, height: 900 },
  phone: { width: 390, height: 844 },
  zoom200: { width: 700, height: 450 },
};

/** A screenshot of the viewport (not the whole page) into test-results/NAME.png. */
export async function shot(page, name, { fullPage = false } = {}) {
  fs.mkdirSync(RESULTS, { recursive: true });
  const file = path.join(RESULTS, `${name}.png`);
  await page.screenshot({ path: file, fullPage });
  return file;
}

/**
 * At each viewport: no horizontal scrolling of the page, and no control
 * cut off at the right edge; screenshots `${name}-${viewport}.png` (the
 * visible part) and, with `full`, the whole page. Returns to the laptop size.
 */
export async function checkLayouts(page, name, { full = false, scrollTo = null } = {}) {
  for (const [label, size] of Object.entries(VIEWPORTS)) {
    await page.setViewportSize(size);
    await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
    const overflow = await page.evaluate(() => {
      const width = document.documentElement.clientWidth;
      const wide = [...document.querySelectorAll('button, select, input:not(.visually-hidden), label.button, h2, .panel, table.matrix')]
        .filter((n) => n.offsetParent !== null && !n.closest('.table-scroll, [hidden], dialog:not([open])'))
        .filter((n) => n.getBoundingClientRect().right > width + 1)
        .map((n) => `${n.tagName.toLowerCase()}#${n.id || ''}.${n.className || ''} "${(n.textContent || '').trim().slice(0, 30)}" right=${Math.round(n.getBoundingClientRect().right)}`);
      // The innermost elements that stick out: what makes the page scroll.
      const out = [...document.body.querySelectorAll('*')].filter((n) => n.offsetParent !== null && n.getBoundingClientRect().right > width + 1 && !n.closest('.table-scroll'));
      const leaves = out
        .filter((n) => !out.some((m) => m !== n && n.contains(m)))
        .map((n) => `${n.tagName.toLowerCase()}.${n.className || ''} "${(n.textContent || '').trim().slice(0, 40)}" right=${Math.round(n.getBoundingClientRect().right)}`);
      return { scrollWidth: document.documentElement.scrollWidth, width, wide: wide.slice(0, 10), leaves: leaves.slice(0, 6) };
    });
    assert.ok(overflow.scrollWidth <= overflow.width + 1, `${label}: the page scrolls sideways (${overflow.scrollWidth} > ${overflow.width}): ${overflow.leaves.join('; ')}`);
    assert.deepEqual(overflow.wide, [], `${label}: elements stick out on the right`);
    await page.evaluate(() => window.scrollTo(0, 0));
    await shot(page, `${name}-${label}-top`);
    if (scrollTo) {
      await page.locator(scrollTo).first().evaluate((n) => n.scrollIntoView({ block: 'start' }));
      await shot(page, `${name}-${label}`);
    }
    if (full) await shot(page, `${name}-${label}-full`, { fullPage: true });
  }
  await page.setViewportSize(VIEWPORTS.laptop);
}

/**
 * Every focusable control in the accessibility tree (Chromium's own
 * computation, through CDP) has a name. Returns the controls by role.
 */
export async function accessibleControls(page) {
  const cdp = await page.context().newCDPSession(page);
  const { nodes } = await cdp.send('Accessibility.getFullAXTree');
  await cdp.detach();
  const roles = new Set(['button', 'checkbox', 'combobox', 'link', 'spinbutton', 'textbox', 'slider', 'radio', 'switch', 'tab', 'menuitem', 'DisclosureTriangle', 'listbox', 'searchbox']);
  const controls = nodes.filter((n) => !n.ignored && roles.has(n.role?.value));
  const unnamed = controls.filter((n) => !String(n.name?.value ?? '').trim());
  assert.deepEqual(
    unnamed.map((n) => `${n.role.value} (backend node ${n.backendDOMNodeId})`),
    [],
    'controls without an accessible name',
  );
  return controls.map((n) => `${n.role.value}: ${n.name.value}`);
}

/**
 * Tabs through the page from the top; returns the accessible names (or ids)
 * reached in order, once round. Fails if focus is ever invisible (no outline
 * and no box-shadow on the focused element or its visible stand-in).
 */
export async function tabThrough(page, max = 200) {
  // Start where a keyboard user starts: the first element in the tab order (the skip link).
  await page.evaluate(() => {
    window.scrollTo(0, 0);
    document.querySelector('a[href], button, input, select, summary, [tabindex="0"]')?.focus();
  });
  await page.keyboard.press('Tab');
  await page.keyboard.press('Shift+Tab');
  const seen = [];
  for (let i = 0; i < max; i++) {
    if (i > 0) await page.keyboard.press('Tab');
    const info = await page.evaluate(() => {
      const a = document.activeElement;
      if (!a || a === document.body) return null;
      // A visually hidden file input shows its focus on its label.
      const shown = a.classList.contains('visually-hidden') && a.id ? document.querySelector(`label[for="${a.id}"]`) : a;
      const cs = getComputedStyle(shown);
      const visible = (cs.outlineStyle !== 'none' && parseFloat(cs.outlineWidth) > 0) || cs.boxShadow !== 'none';
      const name = a.getAttribute('aria-label') || a.labels?.[0]?.textContent?.trim() || a.textContent.trim().slice(0, 40) || a.id;
      return { key: a.id || name, name, visible, tag: a.tagName.toLowerCase() };
    });
    if (!info) break;
    if (seen.length && info.key === seen[0].key) break;
    seen.push(info);
  }
  const hidden = seen.filter((s) => !s.visible).map((s) => `${s.tag} ${s.name}`);
  assert.deepEqual(hidden, [], 'focused without a visible focus indicator');
  return seen.map((s) => s.name);
}

const near = (a, b, tol, what) => assert.ok(Math.abs(a - b) <= tol, `${what}: page ${a}, CLI ${b}`);
const nearMatrix = (a, b, tol, what) => {
  for (let r = 0; r < 3; r++) for (let c = 0; c < 3; c++) near(a[r][c], b[r][c], tol, `${what}[${r}][${c}]`);
};

/**
 * The page's exported report and `rodcal solve`'s agree: the same poses and
 * warnings (codes, sensors, quantities and their `poses`/`factor`), the same
 * rotations to 1e-9, the same magnetometer alignments, moved sensors and
 * homogeneity verdict.
 */
export function assertSameReport(page, cli) {
  assert.equal(cli.schema, 'rodcal.report/1');
  assert.equal(page.poses, cli.poses, 'poses: page vs CLI');
  const key = (w) => `${w.code}/${w.sensor}/${w.quantity}/${JSON.stringify(w.poses ?? null)}/${w.factor ?? ''}`;
  assert.deepEqual(page.warnings.map(key), cli.warnings.map(key), 'warnings: page vs CLI');
  assert.deepEqual(page.sensors.map((s) => s.sensor), cli.sensors.map((s) => s.sensor));
  for (let i = 0; i < cli.sensors.length; i++) {
    const [a, b] = [page.sensors[i], cli.sensors[i]];
    nearMatrix(a.rotation.matrix, b.rotation.matrix, 1e-9, `sensor ${b.sensor} R`);
    assert.equal(Boolean(a.moved), Boolean(b.moved), `sensor ${b.sensor} moved: page vs CLI`);
    if (b.moved) {
      assert.deepEqual(a.moved.between_poses, b.moved.between_poses);
      near(a.moved.angle_deg, b.moved.angle_deg, 1e-9, `sensor ${b.sensor} moved angle`);
    }
  }
  assert.equal(page.homogeneity.verdict, cli.homogeneity.verdict, 'homogeneity: page vs CLI');
  assert.deepEqual(page.intrinsic.map((i) => i.sensor), cli.intrinsic.map((i) => i.sensor));
  for (let i = 0; i < cli.intrinsic.length; i++) {
    const [a, b] = [page.intrinsic[i].magnetometer?.alignment ?? null, cli.intrinsic[i].magnetometer?.alignment ?? null];
    assert.equal(Boolean(a), Boolean(b), `sensor ${cli.intrinsic[i].sensor} alignment: page vs CLI`);
    if (!b) continue;
    nearMatrix(a.matrix, b.matrix, 1e-9, `sensor ${cli.intrinsic[i].sensor} alignment`);
    assert.equal(a.proper, b.proper);
    assert.equal(a.applied, b.applied);
    assert.equal(a.convention, b.convention);
  }
}
