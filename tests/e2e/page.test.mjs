// The page from dist/, served over HTTP by scripts/serve.mjs.
import assert from 'node:assert/strict';
import fs from 'node:fs';
import path from 'node:path';
import { after, before, test } from 'node:test';
import { DIST, assertNoErrors, crateVersion, openPage, serveDist, waitForText } from './harness.mjs';

let server;
before(async () => {
  server = await serveDist();
});
after(() => server?.close());

test('dist/ over HTTP: the page starts with no console errors and shows the wasm version', { timeout: 60_000 }, async (t) => {
  await openPage(t, 'http start', async ({ page, errors }) => {
    const response = await page.goto(server.url);
    assert.equal(response.status(), 200);
    assert.match(response.headers()['content-security-policy'] ?? '', /script-src 'self' 'wasm-unsafe-eval'/);
    assert.doesNotMatch(response.headers()['content-security-policy'], /'unsafe-eval'|'unsafe-inline'/);
    // The version comes from the wasm module: it shows once the module is instantiated.
    await waitForText(page.getByTestId('version'), crateVersion());
    await page.waitForLoadState('networkidle');
    assertNoErrors(assert, errors);
  });
});

test('dist/ over HTTP: boot.js compiles the wasm and opens the store before the modules run; the wasm is fetched once', { timeout: 60_000 }, async (t) => {
  await openPage(t, 'http boot', async ({ page, errors }) => {
    await page.goto(server.url);
    await waitForText(page.getByTestId('version'), crateVersion());
    const r = await page.evaluate(async () => {
      const boot = globalThis.__rodcalBoot;
      const wasm = await boot.wasm;
      const { db } = await boot.db;
      return {
        isModule: wasm instanceof WebAssembly.Module,
        exports: wasm ? WebAssembly.Module.exports(wasm).length : 0,
        db: db.name,
        stores: [...db.objectStoreNames].sort(),
        // The page's own fetches (the service worker's precache is not among them).
        wasmFetches: performance.getEntriesByType('resource').filter((e) => e.name.endsWith('/rodcal_bg.wasm')).length,
      };
    });
    assert.equal(r.isModule, true, 'boot.js did not compile the wasm');
    assert.ok(r.exports > 10, `the compiled module exports ${r.exports} names`);
    assert.deepEqual([r.db, r.stores], ['rodcal', ['blocks', 'kv']]);
    // The preload link and boot.js's fetch are one request (same URL and credentials mode).
    assert.equal(r.wasmFetches, 1, 'the wasm was fetched more than once');
    assertNoErrors(assert, errors);
  });
});

test('dist/ over HTTP: a server sending the wasm as application/octet-stream still gets a working page', { timeout: 60_000 }, async (t) => {
  await openPage(t, 'http wasm mime', async ({ context, page, errors }) => {
    // compileStreaming() refuses that type: boot.js gives up and init() loads the wasm itself.
    await context.route('**/rodcal_bg.wasm', async (route) => {
      const response = await route.fetch();
      await route.fulfill({ response, headers: { ...response.headers(), 'content-type': 'application/octet-stream' } });
    });
    await page.goto(server.url);
    await waitForText(page.getByTestId('version'), crateVersion());
    await page.waitForFunction(() => document.documentElement.dataset.ready === '1');
    assert.equal(await page.evaluate(async () => await globalThis.__rodcalBoot.wasm), null);
    assertNoErrors(assert, errors);
  });
});

test('dist/ over HTTP: Survey mode\'s code is fetched when its tab is first opened, not by a calibration\'s load', { timeout: 60_000 }, async (t) => {
  await openPage(t, 'http lazy survey', async ({ page, errors }) => {
    await page.goto(server.url);
    await page.waitForFunction(() => document.documentElement.dataset.ready === '1');
    const surveyFetches = () => page.evaluate(() => performance.getEntriesByType('resource').filter((e) => /\/chunks\/survey-[^/]*\.js$/.test(e.name)).length);
    // The page's own fetches (the service worker's precache is not among them).
    assert.equal(await surveyFetches(), 0, 'the survey chunk was fetched before the Survey tab was opened');
    assert.equal(await page.locator('#survey').isHidden(), true);
    await page.locator('#tab-survey').click();
    await page.locator('#survey').waitFor({ state: 'visible' });
    assert.equal(await surveyFetches(), 1, 'opening the Survey tab did not fetch its chunk once');
    assert.equal(await page.locator('#tab-survey').getAttribute('aria-selected'), 'true');
    // Its own listeners now switch the tabs both ways.
    await page.locator('#tab-calibrate').click();
    await page.locator('main.layout').waitFor({ state: 'visible' });
    assert.equal(await page.locator('#survey').isHidden(), true);
    await page.locator('#tab-survey').click();
    await page.locator('#survey').waitFor({ state: 'visible' });
    assert.equal(await surveyFetches(), 1);
    assertNoErrors(assert, errors);
  });
});

test('dist/ over HTTP: the stylesheet and the brand mark are in the page, so the first layout has the styles; closed, the demo settings have no boxes', { timeout: 60_000 }, async (t) => {
  const html = fs.readFileSync(path.join(DIST, 'index.html'), 'utf8');
  assert.doesNotMatch(html, /<link[^>]*rel="stylesheet"/, 'dist/index.html links a stylesheet instead of holding it');
  assert.doesNotMatch(html, /<img\b/, 'dist/index.html has an <img> (an SVG image is a document of its own)');
  await openPage(t, 'http start inline', async ({ page, errors }) => {
    await page.goto(server.url);
    await page.waitForFunction(() => document.documentElement.dataset.ready === '1');
    const r = await page.evaluate(() => {
      const sheets = [...document.styleSheets];
      const mark = document.querySelector('.brand svg');
      const form = document.querySelector('#demo-form');
      return {
        sheets: sheets.map((s) => [s.ownerNode?.tagName, s.href, s.cssRules.length > 100]),
        // The styles apply: the top bar is a flex row, the brand mark 32 px square.
        topbar: getComputedStyle(document.querySelector('.brand')).display,
        mark: mark && [mark.getBoundingClientRect().width, mark.getBoundingClientRect().height, mark.getAttribute('aria-hidden')],
        closedDisplay: getComputedStyle(form).display,
        closedBoxes: form.getClientRects().length,
      };
    });
    assert.deepEqual(r.sheets, [['STYLE', null, true]], 'the page has one stylesheet, its own inline <style>');
    assert.equal(r.topbar, 'flex');
    assert.deepEqual(r.mark, [32, 32, 'true'], 'the brand mark: inline SVG, 32 px, hidden from assistive technology as alt="" hid it');
    assert.equal(r.closedDisplay, 'none');
    assert.equal(r.closedBoxes, 0);
    // The page's own fetches (not the service worker's precache; the
    // favicon and the manifest's icon are fetched as "other", long after).
    const fetched = await page.evaluate(() => performance.getEntriesByType('resource').map((e) => `${new URL(e.name).pathname} ${e.initiatorType}`));
    assert.ok(fetched.includes('/pkg/rodcal_bg.wasm link'), `the page's fetches: ${fetched.join(', ')}`);
    assert.ok(!fetched.some((u) => /\.css | img$/.test(u)), `the page fetched a stylesheet or an image: ${fetched.join(', ')}`);
    // Opened, the form is there with the engine's starting values.
    await page.locator('#demo-settings summary').click();
    await page.getByRole('spinbutton', { name: 'Poses', exact: true }).waitFor({ state: 'visible' });
    assert.match(await page.getByRole('spinbutton', { name: 'Poses', exact: true }).inputValue(), /^\d+$/);
    assert.equal(await page.evaluate(() => getComputedStyle(document.querySelector('#demo-form')).display), 'flex');
    await page.locator('#demo-settings summary').click();
    assert.equal(await page.evaluate(() => document.querySelector('#demo-form').getClientRects().length), 0);
    assertNoErrors(assert, errors);
  });
});

test('dist/ over HTTP: the first frames format the counters without toLocaleString (its first call sets up the locale, tens of ms)', { timeout: 60_000 }, async (t) => {
  await openPage(t, 'http no locale formatting', async ({ context, page, errors }) => {
    await context.addInitScript(() => {
      const own = Number.prototype.toLocaleString;
      globalThis.__toLocaleStringCalls = 0;
      Number.prototype.toLocaleString = function (...args) {
        globalThis.__toLocaleStringCalls++;
        return own.apply(this, args);
      };
    });
    await page.goto(server.url);
    await page.waitForFunction(() => document.documentElement.dataset.ready === '1');
    // The first frame has drawn the counters.
    await waitForText(page.getByTestId('bytes'), '0 B');
    await waitForText(page.getByTestId('samples-0'), '0');
    await page.evaluate(() => new Promise((resolve) => requestAnimationFrame(() => requestAnimationFrame(resolve))));
    assert.equal(await page.evaluate(() => globalThis.__toLocaleStringCalls), 0);
    assertNoErrors(assert, errors);
  });
});

test('dist/ over HTTP: on a phone (390 px) every sensor card holds its name and its status ("missing" before any data)', { timeout: 60_000 }, async (t) => {
  await openPage(
    t,
    'http phone cards',
    async ({ page, errors }) => {
      await page.goto(server.url);
      await page.waitForFunction(() => document.documentElement.dataset.ready === '1');
      const cards = await page.evaluate(() =>
        [...document.querySelectorAll('#sensor-grid .sensor-card')].map((card) => {
          const box = card.getBoundingClientRect();
          const parts = [...card.querySelectorAll('header > *')].map((e) => e.getBoundingClientRect());
          return { status: card.querySelector('.status')?.textContent, left: box.left, right: box.right, parts: parts.map((r) => [r.left, r.right]) };
        }),
      );
      assert.equal(cards.length, 6);
      for (const [i, c] of cards.entries()) {
        assert.match(c.status ?? '', /missing/i, `sensor ${i}'s status`);
        for (const [l, r] of c.parts) assert.ok(l >= c.left - 0.5 && r <= c.right + 0.5, `sensor ${i}: a header item spans ${l}..${r}, outside its card ${c.left}..${c.right}`);
      }
      assertNoErrors(assert, errors);
    },
    { viewport: { width: 390, height: 844 } },
  );
});

test('dist/ over HTTP: the service worker caches the site under its stamped version and serves it offline', { timeout: 60_000 }, async (t) => {
  const sw = fs.readFileSync(path.join(DIST, 'sw.js'), 'utf8');
  assert.ok(!sw.includes('__VERSION__'), 'dist/sw.js still has the __VERSION__ placeholder');
  await openPage(t, 'http offline', async ({ context, page, errors }) => {
    await page.goto(server.url);
    await waitForText(page.getByTestId('version'), crateVersion());
    const caches = await page.evaluate(async () => {
      await navigator.serviceWorker.ready;
      return window.caches.keys();
    });
    const stamp = caches.map((name) => name.match(/[0-9a-f]{16}/)?.[0]).find((hex) => hex && sw.includes(hex));
    assert.ok(stamp, `no cache is named after the version stamped into dist/sw.js (caches: ${caches.join(', ') || 'none'})`);

    // Once the worker controls the page, the page loads with the network gone.
    await page.reload();
    await page.waitForFunction(() => navigator.serviceWorker.controller !== null, null, { timeout: 10_000 });
    await context.setOffline(true);
    await page.reload();
    await waitForText(page.getByTestId('version'), crateVersion());
    // Survey mode's chunk, loaded on first use, comes from the precache too.
    await page.locator('#tab-survey').click();
    await page.locator('#survey').waitFor({ state: 'visible' });
    await context.setOffline(false);
    assertNoErrors(assert, errors);
  });
});
