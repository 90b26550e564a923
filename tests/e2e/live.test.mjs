// The live view while the rod streams: it keeps up with the stream, and a
// hidden page reads and calibrates but draws nothing until it is shown again.
// (How much the page costs is measured in `make bench`, "page cost", not here.)
import assert from 'node:assert/strict';
import { after, before, test } from 'node:test';
import { assertNoErrors, openPage, serveDist } from './harness.mjs';

let server;
before(async () => {
  server = await serveDist();
});
after(() => server?.close());

/**
 * Before the page's scripts: document.visibilityState made switchable (headless
 * Chromium keeps every page visible), and counters of what the page draws:
 * animation-frame callbacks, canvas redraws (each starts with clearRect) and
 * DOM changes (a MutationObserver).
 */
const PROBE = `(() => {
  let hidden = false;
  Object.defineProperty(document, 'visibilityState', { get: () => (hidden ? 'hidden' : 'visible'), configurable: true });
  Object.defineProperty(document, 'hidden', { get: () => hidden, configurable: true });
  const drawn = (window.__drawn = { frames: 0, paints: 0, mutations: 0, targets: [] });
  window.__setHidden = (h) => { hidden = h; document.dispatchEvent(new Event('visibilitychange')); };
  const raf = window.requestAnimationFrame.bind(window);
  window.requestAnimationFrame = (cb) => raf((t) => { drawn.frames++; cb(t); });
  const clear = CanvasRenderingContext2D.prototype.clearRect;
  CanvasRenderingContext2D.prototype.clearRect = function (...a) { drawn.paints++; return clear.apply(this, a); };
  window.__watchDom = () => {
    const o = new MutationObserver((records) => {
      for (const r of records) {
        drawn.mutations++;
        const n = r.target.nodeType === 1 ? r.target : r.target.parentElement;
        if (drawn.targets.length < 10) drawn.targets.push(n?.id || n?.className || n?.tagName || '?');
      }
    });
    o.observe(document.documentElement, { subtree: true, childList: true, characterData: true, attributes: true });
    return o;
  };
})();`;

/** Connects the page to the fake port and makes a simulated rod's stream (window.__stream, its rate in window.__rate B/s). */
async function connectWithStream(page, poses) {
  await page.goto(server.url);
  await page.locator('html[data-ready="1"]').waitFor({ state: 'attached', timeout: 20_000 });
  await page.getByRole('button', { name: 'Connect', exact: true }).click();
  await page.waitForFunction(() => window.__fakeSerial.isOpen && window.__fakeSerial.readerLocked, null, { timeout: 10_000 });
  await page.evaluate(async (poses) => {
    const m = await import('/pkg/rodcal.js');
    await m.default();
    const sim = new m.Simulator({ seed: 8, poses });
    const ms = sim.durationMs();
    const parts = [];
    while (!sim.done()) parts.push(sim.next(10_000));
    sim.free();
    const all = new Uint8Array(parts.reduce((n, p) => n + p.length, 0));
    let o = 0;
    for (const p of parts) {
      all.set(p, o);
      o += p.length;
    }
    window.__stream = all;
    window.__rate = all.length / (ms / 1000);
  }, poses);
}

/** In the page: pushes the stream from byte `from` at `speed` times the rod's rate for `seconds`, 10 ms at a time; resolves to the next offset. */
function clocked(page, { from, speed, seconds, sample = false }) {
  return page.evaluate(
    async ({ from, speed, seconds, sample }) => {
      const all = window.__stream;
      const rate = window.__rate * speed;
      const counter = document.querySelector('[data-testid="bytes"]');
      const t0 = performance.now();
      const pushed = [];
      const lags = [];
      let off = from;
      for (;;) {
        const t = performance.now() - t0;
        if (t > seconds * 1000 || off >= all.length) break;
        const due = Math.min(all.length, from + Math.floor((rate * t) / 1000));
        if (due > off) {
          window.__fakeSerial.push(all.subarray(off, due));
          off = due;
        }
        if (sample) {
          pushed.push({ t, bytes: window.__fakeSerial.pushedBytes });
          // The live view's count against what the port had delivered one second ago.
          const shown = Number(counter.dataset.bytes ?? 0);
          const earlier = pushed.findLast((p) => p.t <= t - 1000);
          if (earlier) lags.push({ t: Math.round(t), shown, due: earlier.bytes });
        }
        await new Promise((r) => setTimeout(r, 10));
      }
      return { off, lags };
    },
    { from, speed, seconds, sample },
  );
}

test('the live view never trails the stream by more than a second', { timeout: 90_000 }, async (t) => {
  await openPage(t, 'live lag', async ({ page, errors }) => {
    await connectWithStream(page, 24);
    // At the rod's own rate, then at 20 times it.
    for (const speed of [1, 20]) {
      const from = await page.evaluate(() => window.__fakeSerial.pushedBytes);
      const { lags } = await clocked(page, { from, speed, seconds: 5, sample: true });
      assert.ok(lags.length > 100, `too few samples (${lags.length}) at ${speed}x`);
      const behind = lags.filter((l) => l.shown < l.due);
      assert.deepEqual(behind.slice(0, 5), [], `at ${speed}x the byte counter showed less than the port had delivered a second earlier (${behind.length} of ${lags.length} samples)`);
    }
    // The plot and the counters moved with the data.
    const shown = await page.evaluate(() => Number(document.querySelector('[data-testid="bytes"]').dataset.bytes));
    assert.ok(shown > 0);
    assertNoErrors(assert, errors);
  });
});

test('a hidden page keeps reading and calibrating but draws nothing; shown again, it draws the current state', { timeout: 90_000 }, async (t) => {
  await openPage(t, 'live hidden', async ({ context, page, errors }) => {
    await context.addInitScript({ content: PROBE });
    await connectWithStream(page, 8);
    let { off } = await clocked(page, { from: 0, speed: 20, seconds: 1 });
    const before = await page.evaluate(() => ({ poses: Number(document.querySelector('[data-testid="pose-count"]').textContent), drawn: { ...window.__drawn } }));
    assert.ok(before.drawn.paints > 0, 'the page draws while it is shown');

    await page.evaluate(() => {
      window.__setHidden(true);
      window.__observer = window.__watchDom();
      window.__hiddenAt = { ...window.__drawn };
    });
    // Hidden: the rest of the stream (several more poses) at 20x.
    ({ off } = await clocked(page, { from: off, speed: 20, seconds: 6 }));
    await page.waitForTimeout(500);
    const hidden = await page.evaluate(() => {
      window.__observer.disconnect();
      const d = window.__drawn;
      const a = window.__hiddenAt;
      return {
        frames: d.frames - a.frames,
        paints: d.paints - a.paints,
        mutations: d.mutations,
        targets: d.targets,
        queued: window.__fakeSerial.queued,
        pushed: window.__fakeSerial.pushedBytes,
        shown: Number(document.querySelector('[data-testid="bytes"]').dataset.bytes),
      };
    });
    assert.ok(hidden.pushed > off / 2, 'the port delivered while the page was hidden');
    assert.equal(hidden.queued, 0, 'the page read everything the port delivered while hidden');
    assert.equal(hidden.frames, 0, 'a hidden page asks for no animation frames');
    assert.equal(hidden.paints, 0, 'a hidden page redraws no canvas');
    assert.equal(hidden.mutations, 0, `a hidden page changes nothing in the DOM (changed: ${hidden.targets.join(', ')})`);
    assert.ok(hidden.shown < hidden.pushed, 'the numbers were not redrawn while hidden');

    // Shown again: the page draws what the engine has now, once.
    await page.evaluate(() => {
      window.__shownAt = { ...window.__drawn };
      window.__setHidden(false);
    });
    await page.waitForFunction(() => Number(document.querySelector('[data-testid="bytes"]').dataset.bytes) === window.__fakeSerial.pushedBytes, null, { timeout: 1000 });
    const back = await page.evaluate(() => ({
      paints: window.__drawn.paints - window.__shownAt.paints,
      poses: Number(document.querySelector('[data-testid="pose-count"]').textContent),
    }));
    assert.ok(back.paints > 0, 'the plot is redrawn on return');
    assert.ok(back.poses > before.poses, `the poses held while hidden were found (${before.poses} before, ${back.poses} after)`);
    await page.locator('[data-testid="pose-list"] > li').nth(back.poses - 1).waitFor({ timeout: 2000 });
    assertNoErrors(assert, errors);
  });
});

test('the plot follows the stream: each line ends at the newest sample on the right edge, and its paths do not pile up', { timeout: 90_000 }, async (t) => {
  await openPage(t, 'live plot', async ({ page, errors }) => {
    await connectWithStream(page, 24);
    // At 20x the rod's rate for 8 s: about 27 windows of the plot's 600 samples.
    await clocked(page, { from: 0, speed: 20, seconds: 8 });
    await page.waitForTimeout(400);
    const plot = await page.evaluate(() => {
      const svg = document.querySelector('svg.plot-lines');
      const box = svg.getBoundingClientRect();
      const lines = [...svg.querySelectorAll('g.line')].map((g) => {
        const paths = [...g.querySelectorAll('path')];
        // Every point of the line, in the plot's CSS pixels (the paths' own
        // units through their transform), in drawing order.
        const points = [];
        for (const p of paths) {
          const m = p.getScreenCTM();
          const d = p.getAttribute('d') ?? '';
          for (const [, x, y] of d.matchAll(/[ML]([-\d.e]+) ([-\d.e]+)/g)) {
            const q = new DOMPoint(Number(x), Number(y)).matrixTransform(m);
            points.push([q.x - box.left, q.y - box.top]);
          }
        }
        return { paths: paths.length, points };
      });
      return { w: box.width, h: box.height, lines };
    });
    assert.equal(plot.lines.length, 6);
    for (const [k, line] of plot.lines.entries()) {
      // The trace holds 600 samples; a path holds 48: a line is at most 14 paths long.
      assert.ok(line.paths > 0 && line.paths <= 14, `sensor ${k}: ${line.paths} paths`);
      const last = line.points.at(-1);
      // The newest sample sits on the plot area's right edge (8 px margin), the values inside its height.
      assert.ok(Math.abs(last[0] - (plot.w - 8)) < 1, `sensor ${k}: the line ends at x ${last[0].toFixed(2)} of ${plot.w}`);
      const visible = line.points.filter(([x]) => x >= 40 - 0.5);
      assert.ok(visible.length > 500, `sensor ${k}: ${visible.length} points in view`);
      for (const [x, y] of visible) assert.ok(y >= 8 - 0.5 && y <= plot.h - 18 + 0.5 && x <= plot.w - 8 + 0.5, `sensor ${k}: a point at ${x}, ${y} outside the plot area`);
      for (let i = 1; i < visible.length; i++) assert.ok(visible[i][0] >= visible[i - 1][0] - 1e-6, `sensor ${k}: the line goes back in time at point ${i}`);
    }
    assertNoErrors(assert, errors);
  });
});

test('while the rod streams, the live report waits for the results panel to come into view', { timeout: 90_000 }, async (t) => {
  await openPage(t, 'live report in view', async ({ page, errors }) => {
    await connectWithStream(page, 24);
    const results = page.locator('#results-body');
    // Poses arrive while the results panel is below the fold.
    await page.evaluate(() => window.scrollTo(0, 0));
    let { off } = await clocked(page, { from: 0, speed: 20, seconds: 4 });
    const poses = Number(await page.getByTestId('pose-count').textContent());
    assert.ok(poses >= 3, `${poses} poses`);
    assert.equal(await results.getAttribute('data-report'), null, 'no live report drawn out of view');
    // In view, the live report is drawn while the data still flow.
    await page.locator('#results').scrollIntoViewIfNeeded();
    const streaming = clocked(page, { from: off, speed: 20, seconds: 3 });
    await page.locator('#results-body[data-report="live"] [data-testid="result-sensor-1"]').waitFor({ timeout: 3000 });
    ({ off } = await streaming);
    assertNoErrors(assert, errors);
  });
});
