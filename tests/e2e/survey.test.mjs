// Survey mode (issue 14): the calibrated rod stood on a grid in the simulated
// building of `rodcal simulate building`, through the fake serial port. The
// rod's raw stream is made from the building's true field by undoing the
// calibration report the page applies (intrinsics, alignment, rotation), so
// the page's corrected samples must give the true field back, and its
// exported map must be the document `rodcal map fit` writes for the exported
// samples.
import assert from 'node:assert/strict';
import { spawnSync } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import { after, before, test } from 'node:test';
import { assertNoErrors, openPage, waitForText } from './harness.mjs';
import { VIEWPORTS, cli, download, ready, shot } from './scenario.mjs';
import { rodStream, simulateBuilding, surveySetup, surveyTeardown } from './survey-stream.mjs';

let server;
let dir;
let reportText;
let building; // [{ x, y, z, b: [bx, by, bz] }], serpentine grid order
let moved; // the same building with its strongest floor dipole moved 1 m along x
const GRID = { width: 3, depth: 2, spacing: 0.5 };
const HEIGHTS = [0.2, 0.5, 0.8, 1.1, 1.4, 1.7];

before(async () => {
  ({ server, dir, reportText } = await surveySetup());
  const grid = ['--seed', '5', '--width', String(GRID.width), '--depth', String(GRID.depth), '--spacing', String(GRID.spacing)];
  building = simulateBuilding(grid);
  moved = simulateBuilding([...grid, '--move-dipole', '1,0']);
});
after(() => surveyTeardown({ server, dir }));

/** Where two JSON values differ (at most `max` paths), to say what a byte difference is. */
function docDiff(a, b, where = '', out = [], max = 8) {
  if (out.length >= max) return out;
  if (a && b && typeof a === 'object' && typeof b === 'object') {
    for (const k of new Set([...Object.keys(a), ...Object.keys(b)])) docDiff(a[k], b[k], `${where}/${k}`, out, max);
  } else if (!Object.is(a, b)) out.push(`${where}: ${JSON.stringify(a)} vs ${JSON.stringify(b)}`);
  return out;
}

/**
 * Pushes a stream (ASCII) through the fake port in chunks of 8000 bytes. It
 * is handed to the page in pieces of 64 kB: the whole stream of a survey
 * (megabytes) in one page.evaluate is one long task of the page's main
 * thread (the test's own message being read), which the long-task checks
 * would count against the page.
 */
async function pushAll(page, text) {
  for (let at = 0; at < text.length; at += 64_000) {
    await page.evaluate(async (text) => {
      const all = new TextEncoder().encode(text);
      for (let off = 0; off < all.length; off += 8000) {
        window.__fakeSerial.push(all.subarray(off, off + 8000));
        await new Promise((r) => setTimeout(r, 4));
      }
    }, text.slice(at, at + 64_000));
  }
}

const pointsOf = (b) => {
  const out = [];
  for (let i = 0; i < b.length; i += HEIGHTS.length) out.push(b.slice(i, i + HEIGHTS.length));
  return out;
};

async function showSurvey(page) {
  await page.getByRole('tab', { name: 'Survey' }).click();
  await page.locator('#survey').waitFor({ state: 'visible' });
}

test('Survey without a calibration says so and offers to load one', { timeout: 60_000 }, async (t) => {
  await openPage(t, 'survey no calibration', async ({ page, errors }) => {
    await ready(page, server.url);
    await showSurvey(page);
    await waitForText(page.getByTestId('survey-nocal'), /^No calibration: a survey needs the rod's calibration/);
    assert.equal(await page.getByTestId('survey-plan').isVisible(), false, 'no plan without a calibration');
    await page.getByRole('button', { name: "Use this session's calibration" }).click();
    await waitForText(page.getByTestId('survey-error'), /^Not used: /);
    await page.locator('#survey-load').setInputFiles({ name: 'bad.json', mimeType: 'application/json', buffer: Buffer.from('{"schema":"x"}') });
    await waitForText(page.getByTestId('survey-error'), /^Not used: not a rodcal.report\/1 document/);
    assertNoErrors(assert, errors);
  });
});

test('a grid survey of the simulated building through the fake port: the true field back, and the map `rodcal map fit` makes of the exported samples', { timeout: 300_000 }, async (t) => {
  const report = JSON.parse(reportText);
  const byPoint = [];
  for (let i = 0; i < building.length; i += HEIGHTS.length) byPoint.push(building.slice(i, i + HEIGHTS.length));
  const stream = rodStream(report, byPoint);
  await openPage(
    t,
    'survey grid',
    async ({ page, errors }) => {
      await ready(page, server.url);
      await showSurvey(page);
      await page.locator('#survey-load').setInputFiles({ name: 'report.json', mimeType: 'application/json', buffer: Buffer.from(reportText) });
      await waitForText(page.getByTestId('survey-cal'), /^Calibration: report.json, \d+ poses, sensors 0, 1, 2, 3, 4, 5 corrected/);
      for (const [id, v] of [['#survey-width', GRID.width], ['#survey-depth', GRID.depth], ['#survey-spacing', GRID.spacing]]) {
        await page.locator(id).fill(String(v));
        await page.locator(id).dispatchEvent('change');
      }
      await waitForText(page.getByTestId('survey-status'), `Next point 1 of ${byPoint.length} at x 0 m, y 0 m: hold the rod still there for 1.5 s.`);
      await page.getByRole('button', { name: 'Connect', exact: true }).click();
      await waitForText(page.getByTestId('connection'), /^connected/);
      await pushAll(page, stream);
      await waitForText(page.getByTestId('survey-count'), new RegExp(`^${byPoint.length} points recorded`), { timeout: 60_000 });
      await waitForText(page.getByTestId('survey-fit'), new RegExp(`^Map refitted .* on ${byPoint.length} points`), { timeout: 60_000 });
      // A grid over the room: the live map (a small basis) does not hold the
      // dipoles' detail, and where it says so the true value of the quantity
      // it names is off its median by over 1 µT (twenty times the sensors'
      // noise); no other warning.
      const of = { b_total: (b) => Math.hypot(...b), b_vertical: (b) => b[2], b_horizontal: (b) => Math.hypot(b[0], b[1]) };
      const low = building.filter((b) => b.z === HEIGHTS[0]);
      // One line for the places that fit far worse, each quantity's worst named.
      const warned = await page.locator('#survey-fit-warnings li').allTextContents();
      assert.ok(warned.length <= 1, `one line for the places that fit far worse: ${warned.join(' | ')}`);
      for (const w of warned) {
        assert.match(w, /^The live map: a few places fit far worse than the rest: b_\w+ worst at /);
        const places = [...w.matchAll(/(b_\w+) worst at \(([\d.]+), ([\d.]+), ([\d.]+)\) m/g)];
        assert.ok(places.length >= 1, w);
        for (const at of places) {
          const q = of[at[1]];
          const [x, y, z] = at.slice(2).map(Number);
          const truth = building.find((b) => Math.abs(b.x - x) < 1e-9 && Math.abs(b.y - y) < 1e-9 && Math.abs(b.z - z) < 1e-9);
          const median = low.map((b) => q(b.b)).sort((a, b) => a - b)[low.length >> 1];
          assert.ok(z === HEIGHTS[0] && truth && Math.abs(q(truth.b) - median) > 1, `${at[0]}: the true value there ${truth && q(truth.b)} µT, the median ${median} µT`);
        }
      }
      // The building's dipoles stand out of the map: the strongest is listed
      // first, several µT off the undisturbed field, where the true field is
      // off by as much.
      const strongest = (await page.locator('#survey-anomalies tbody tr').first().locator('td').allTextContents()).map(Number);
      assert.equal(strongest[0], 1, `the anomaly table lists the strongest anomalies: ${strongest}`);
      assert.ok(Math.abs(strongest[4]) > 3, `the strongest anomaly deviates by ${strongest[4]} µT`);
      const z0 = building.filter((b) => b.z === HEIGHTS[0]);
      const near = z0.filter((b) => Math.hypot(b.x - strongest[1], b.y - strongest[2]) <= GRID.spacing);
      const median = z0.map((b) => Math.hypot(...b.b)).sort((a, b) => a - b)[z0.length >> 1];
      assert.ok(near.some((b) => Math.abs(Math.hypot(...b.b) - median) > 0.5 * Math.abs(strongest[4])), `no true deviation near the anomaly at ${strongest[1]}, ${strongest[2]} m`);

      // The corrected samples are the building's true field, heading-free.
      const samples = await download(page, 'Export samples');
      assert.equal(samples.name, 'survey-samples.csv');
      const rows = samples.utf8.trim().split('\n');
      assert.equal(rows[0], 't_s,x_m,y_m,z_m,b_total,b_vertical,b_horizontal');
      assert.equal(rows.length - 1, building.length);
      let worst = 0;
      for (const r of rows.slice(1)) {
        const v = r.split(',').map(Number);
        const truth = building.find((b) => b.x === v[1] && b.y === v[2] && b.z === v[3]);
        assert.ok(truth, `no true field at ${r}`);
        const b = truth.b;
        const want = [Math.hypot(...b), b[2], Math.hypot(b[0], b[1])];
        worst = Math.max(worst, ...want.map((w, k) => Math.abs(w - v[4 + k])));
      }
      t.diagnostic(`largest error of a corrected sample against the true field: ${worst.toFixed(4)} µT`);
      assert.ok(worst < 0.05, `corrected samples off the true field by ${worst} µT`);

      // The exported map is the document `rodcal map fit --heading-free`
      // writes for the exported samples, byte for byte: the same arithmetic
      // natively and in wasm (docs/map.md, "One arithmetic"). `map fit` is
      // given the file by the name the page wrote it under, so that the
      // one field that names a file, provenance.inputs, is the same too: no
      // field is masked.
      const map = await download(page, 'Export map');
      assert.equal(map.name, 'survey-map.json');
      fs.writeFileSync(path.join(dir, samples.name), samples.text, 'latin1');
      const r = spawnSync(cli(), ['map', 'fit', samples.name, '--heading-free', '--out', 'cli-map.json'], { cwd: dir, encoding: 'utf8' });
      assert.equal(r.status, 0, r.stderr);
      const cliText = fs.readFileSync(path.join(dir, 'cli-map.json'), 'utf8');
      const pageDoc = JSON.parse(map.utf8);
      assert.equal(pageDoc.schema, 'rodcal.map/1');
      assert.equal(pageDoc.kind, 'heading_free');
      assert.deepEqual(pageDoc.provenance.inputs, [samples.name]);
      assert.ok(map.utf8 === cliText, `the page's map is not the bytes rodcal map fit writes for the same samples (${map.utf8.length} vs ${cliText.length} bytes); first differences: ${docDiff(pageDoc, JSON.parse(cliText)).join('; ')}`);
      t.diagnostic(`page map vs rodcal map fit: byte for byte (${map.utf8.length} bytes)`);

      // The grid of predictions: what `rodcal map grid` writes for the same map.
      const grid = await download(page, 'Export grid CSV');
      const cliGrid = spawnSync(cli(), ['map', 'grid', 'cli-map.json', '--step', '0.1', '--z', '0.2'], { cwd: dir, encoding: 'utf8' });
      assert.equal(cliGrid.status, 0, cliGrid.stderr);
      const [gp, gc] = [grid.utf8, cliGrid.stdout].map((x) => x.trim().split('\n'));
      assert.equal(gp[0], gc[0]);
      assert.equal(gp.length, gc.length);
      assert.ok(gp.length > 500, `${gp.length} grid rows`);
      // The same map predicts the same values; JavaScript and Rust print
      // them in their own ways (5e-7 vs 0.0000005), so the numbers are compared.
      for (let i = 1; i < gp.length; i++) {
        const [a, b] = [gp[i], gc[i]].map((r) => r.split(',').map(Number));
        assert.ok(a.length === b.length && a.every((v, k) => v === b[k]), `grid row ${i}: ${gp[i]} vs ${gc[i]}`);
      }
      const png = await download(page, 'Export heat map');
      assert.equal(png.name, 'survey-heatmap.png');
      assert.equal(fs.readFileSync(png.file).subarray(1, 4).toString('latin1'), 'PNG');

      // The plan from the keyboard: focused, the first arrow puts a cursor
      // at the next point (none is left: the plan's centre, 1.5 m, 1 m),
      // each further one moves it a spacing, with the profile there; Enter
      // makes the grid point under it the next one; Escape removes it.
      await page.locator('#survey-plan').focus();
      await page.keyboard.press('ArrowRight');
      await waitForText(page.getByTestId('survey-profile'), /^At x 1\.50 m, y 1\.00 m, \|B\|: 0\.2 m .* µT$/);
      await page.keyboard.press('ArrowRight');
      await page.keyboard.press('ArrowUp');
      await waitForText(page.getByTestId('survey-profile'), /^At x 2\.00 m, y 1\.50 m, /);
      await page.keyboard.press('Enter');
      const redo = byPoint.findIndex((p) => p[0].x === 2 && p[0].y === 1.5);
      assert.ok(redo >= 0, 'the grid has a point at 2 m, 1.5 m');
      await waitForText(page.getByTestId('survey-status'), `Next point ${redo + 1} of ${byPoint.length} at x 2 m, y 1.5 m: hold the rod still there for 1.5 s.`);
      await page.keyboard.press('Escape');
      await waitForText(page.getByTestId('survey-profile'), /^Point at the plan/);

      await page.setViewportSize(VIEWPORTS.laptop);
      await page.locator('#survey-plan').hover({ position: { x: 200, y: 150 } });
      await waitForText(page.getByTestId('survey-profile'), /^At x .* 1.7 m .* µT$/);
      await page.evaluate(() => document.querySelector('#survey-h').scrollIntoView());
      await shot(page, 'survey-1400x900');
      await page.setViewportSize(VIEWPORTS.phone);
      await page.evaluate(() => document.querySelector('#survey-plan').scrollIntoView());
      await shot(page, 'survey-390x844');

      // Compare: the map just exported against a repeat survey of the same
      // building (other noise) and against one with a dipole moved. Reading
      // the earlier map (a 36 MB document) and comparing with it are long
      // (each sample's standard deviation is an O(m²) solve): both run in
      // the fit worker, and no task of the page's main thread is long
      // meanwhile (the Long Tasks API, as for the refit in survey-demo.test.mjs).
      await page.setViewportSize(VIEWPORTS.laptop);
      await page.evaluate(() => {
        window.__longTasks = [];
        new PerformanceObserver((list) => window.__longTasks.push(...list.getEntries().map((e) => e.duration))).observe({ type: 'longtask' });
      });
      const firstMap = path.join(dir, 'first-map.json');
      fs.writeFileSync(firstMap, map.utf8);
      await page.locator('#survey-earlier').setInputFiles(firstMap);
      const first = await waitForText(page.getByTestId('survey-compare'), /^Against first-map.json: no change; .* Compared in \d+ ms (in a worker|on the main thread)\.$/, { timeout: 60_000 });
      t.diagnostic(`the exported samples against their own map: ${first}`);
      await page.getByRole('button', { name: 'Clear points' }).click();
      await waitForText(page.getByTestId('survey-count'), /^0 points recorded/);
      await waitForText(page.getByTestId('survey-compare'), /^Earlier map first-map.json loaded: record points to compare\.$/);
      // The rod's clock goes on: the repeat's times follow the first survey's.
      const shift = (text, ms) => text.replace(/^(\d+),/gm, (_, t) => `${Number(t) + ms},`);
      const span = byPoint.length * 140 * 20;
      await pushAll(page, shift(rodStream(report, byPoint, 777), span).split('\n').slice(1).join('\n'));
      await waitForText(page.getByTestId('survey-count'), new RegExp(`^${byPoint.length} points recorded`), { timeout: 60_000 });
      const same = await waitForText(page.getByTestId('survey-compare'), new RegExp(`^Against first-map.json: no change; [\\d.]+ % of ${building.length} samples beyond 3σ`), { timeout: 60_000 });
      t.diagnostic(`repeat survey: ${same}`);
      await page.getByRole('button', { name: 'Clear points' }).click();
      await pushAll(page, shift(rodStream(report, pointsOf(moved), 778), 2 * span).split('\n').slice(1).join('\n'));
      await waitForText(page.getByTestId('survey-count'), new RegExp(`^${byPoint.length} points recorded`), { timeout: 60_000 });
      const changed = await waitForText(page.getByTestId('survey-compare'), new RegExp(`^Against first-map.json: the field has CHANGED; [\\d.]+ % of ${building.length} samples beyond 3σ`), { timeout: 60_000 });
      t.diagnostic(`moved dipole: ${changed}`);
      const long = await page.evaluate(() => window.__longTasks);
      const longest = Math.max(0, ...long);
      const compareMs = Math.max(...[first, same, changed].map((x) => Number(x.match(/Compared in (\d+) ms/)[1])));
      t.diagnostic(`Compare: the longest comparison ${compareMs} ms; main-thread tasks over 50 ms meanwhile: ${long.length}, the longest ${longest.toFixed(0)} ms`);
      // Generous (a busy test machine): reading the map or comparing on the
      // main thread is one task as long as the work itself.
      assert.ok(longest < 250, `a main-thread task of ${longest} ms while comparing (the longest comparison ${compareMs} ms)`);
      for (const x of [first, same, changed]) assert.match(x, /Compared in \d+ ms in a worker\.$/);

      await waitForText(page.getByTestId('survey-fit'), new RegExp(`^Map refitted .* on ${byPoint.length} points`), { timeout: 60_000 });
      await page.evaluate(() => document.querySelector('#survey-h').scrollIntoView());
      await shot(page, 'survey-compare-1400x900');

      // A reload loses no point, and the map is fitted again from them.
      await page.reload();
      await page.locator('html[data-ready="1"]').waitFor({ state: 'attached', timeout: 20_000 });
      await showSurvey(page);
      await waitForText(page.getByTestId('survey-count'), new RegExp(`^${byPoint.length} points recorded`));
      await waitForText(page.getByTestId('survey-fit'), new RegExp(`^Map refitted .* on ${byPoint.length} points`), { timeout: 60_000 });
      assertNoErrors(assert, errors);
    },
    { viewport: VIEWPORTS.laptop },
  );
});

test('a walked line and a positions file give points and a map', { timeout: 180_000 }, async (t) => {
  const report = JSON.parse(reportText);
  const byPoint = [];
  for (let i = 0; i < building.length; i += HEIGHTS.length) byPoint.push(building.slice(i, i + HEIGHTS.length));
  const first = rodStream(report, byPoint.slice(0, 4));
  await openPage(t, 'survey line and positions', async ({ page, errors }) => {
    await ready(page, server.url);
    await showSurvey(page);
    await page.locator('#survey-load').setInputFiles({ name: 'report.json', mimeType: 'application/json', buffer: Buffer.from(reportText) });
    await waitForText(page.getByTestId('survey-cal'), /^Calibration: report.json/);
    await page.getByRole('button', { name: 'Connect', exact: true }).click();
    await waitForText(page.getByTestId('connection'), /^connected/);
    const push = (text) =>
      page.evaluate(async (text) => {
        const all = new TextEncoder().encode(text);
        for (let off = 0; off < all.length; off += 8000) {
          window.__fakeSerial.push(all.subarray(off, off + 8000));
          await new Promise((r) => setTimeout(r, 4));
        }
        await new Promise((r) => setTimeout(r, 300));
      }, text);
    await push(first.split('\n').slice(0, 200).join('\n') + '\n');
    await page.getByText('A walked line, or a positions file').click();
    await page.getByRole('button', { name: 'Start mark' }).click();
    await waitForText(page.getByTestId('survey-line-state'), /^Walk the line at a steady pace; start marked at t /);
    await push(first.split('\n').slice(200).join('\n') + '\n');
    await page.getByRole('button', { name: 'End mark' }).click();
    const line = await waitForText(page.getByTestId('survey-line-state'), /^Line recorded: \d+ points over [\d.]+ s\.$/);
    const n = Number(line.match(/(\d+) points/)[1]);
    assert.ok(n >= 100 && n <= 113, `a line of about 11 s in bins of 0.1 s: ${n} points`);
    // A positions file over the same times (a tracker's export), with headings.
    const rows = ['t_ms,x_m,y_m,heading_deg', '0,0,1,0', '5000,1,1,10', '11200,2,1.5,20'];
    await page.locator('#survey-positions').setInputFiles({ name: 'pos.csv', mimeType: 'text/csv', buffer: Buffer.from(rows.join('\n') + '\n11300,nan,1\n') });
    const pos = await waitForText(page.getByTestId('survey-line-state'), /^Positions file: \d+ points, 1 bad rows skipped; its heading column is not used: the map stays heading-free\.$/);
    assert.ok(Number(pos.match(/(\d+) points/)[1]) >= 100);
    await waitForText(page.getByTestId('survey-fit'), /^Map refitted .* heading-free/, { timeout: 60_000 });
    // The points lie on one line: the map says it knows nothing across it
    // (rodcal map fit's warning, from the wasm FieldMap), and nothing else.
    const warned = await page.locator('#survey-fit-warnings li').allTextContents();
    assert.equal(warned.length, 1, JSON.stringify(warned));
    assert.match(warned[0], /^The live map: the samples span 0\.00 m in y .* across y the map has no data/);
    assertNoErrors(assert, errors);
  });
});
