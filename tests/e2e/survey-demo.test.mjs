// Survey mode without a rod (issue 14): the Demo rod button walks the
// simulated rod, calibrated with its own simulated calibration, over a grid
// through the simulated building of `rodcal simulate building`; and the map's
// refit runs off the page's main thread.
import assert from 'node:assert/strict';
import { spawnSync } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { after, before, test } from 'node:test';
import { pathToFileURL } from 'node:url';
import { DIST, assertNoErrors, openPage, waitForText } from './harness.mjs';
import { VIEWPORTS, cli, download, ready, run, shot } from './scenario.mjs';
import { largeSurvey, saveSurvey, simulateBuilding, surveySetup, surveyTeardown } from './survey-stream.mjs';

let server;
let dir;
let reportText;

before(async () => ({ server, dir, reportText } = await surveySetup()));
after(() => surveyTeardown({ server, dir }));

async function showSurvey(page) {
  await page.getByRole('tab', { name: 'Survey' }).click();
  await page.locator('#survey').waitFor({ state: 'visible' });
}

/** |B| of `map` (a rodcal.map/1 file) at the points of `truth` (`rodcal map predict`), against the true |B|: { rms, max, spread } in µT. */
function totalError(mapFile, truth, name) {
  const pts = path.join(dir, `${name}.csv`);
  fs.writeFileSync(pts, 'x_m,y_m,z_m\n' + truth.map((p) => `${p.x},${p.y},${p.z}`).join('\n') + '\n');
  const r = spawnSync(cli(), ['map', 'predict', mapFile, pts], { encoding: 'utf8' });
  assert.equal(r.status, 0, r.stderr);
  const rows = r.stdout.trim().split('\n');
  assert.equal(rows[0], 'x_m,y_m,z_m,b_total,b_vertical,b_horizontal,sd_total,sd_vertical,sd_horizontal');
  assert.equal(rows.length - 1, truth.length, `${name}: every point predicted`);
  let s2 = 0;
  let max = 0;
  const totals = truth.map((p) => Math.hypot(...p.b));
  rows.slice(1).forEach((row, i) => {
    const e = Number(row.split(',')[3]) - totals[i];
    s2 += e * e;
    max = Math.max(max, Math.abs(e));
  });
  const mean = totals.reduce((a, b) => a + b, 0) / totals.length;
  const spread = Math.sqrt(totals.reduce((a, b) => a + (b - mean) ** 2, 0) / totals.length);
  return { rms: Math.sqrt(s2 / truth.length), max, spread };
}

test("Survey mode's Demo rod walks the simulated building: the map's |B| is the simulator's true field", { timeout: 240_000 }, async (t) => {
  await openPage(
    t,
    'survey demo',
    async ({ page, errors }) => {
      await ready(page, server.url);
      await page.locator('#sim-speed').selectOption('10');
      await showSurvey(page);
      await page.getByRole('button', { name: 'Demo rod' }).click();
      await waitForText(page.getByTestId('survey-cal'), /^Calibration: the demo rod's own simulated calibration, \d+ poses, sensors 0, 1, 2, 3, 4, 5 corrected/);
      const first = await waitForText(page.getByTestId('survey-status'), /^Next point \d+ of \d+ at /);
      const n = Number(first.match(/ of (\d+) at/)[1]);
      const plan = await page.evaluate(() => ['#survey-width', '#survey-depth', '#survey-spacing', '#survey-heights'].map((id) => document.querySelector(id).value));
      t.diagnostic(`the demo's grid: ${plan[0]} × ${plan[1]} m every ${plan[2]} m, ${n} points, sensors at ${plan[3]} m`);
      await waitForText(page.getByTestId('survey-fit'), /^Map refitted .* on \d+ points/, { timeout: 60_000 });
      await page.evaluate(() => document.querySelector('#survey-h').scrollIntoView());
      await shot(page, 'survey-demo-growing-1400x900');
      await waitForText(page.getByTestId('message'), /^The demo rod has stood on every grid point/, { timeout: 120_000 });
      await waitForText(page.getByTestId('survey-count'), new RegExp(`^${n} points recorded`));
      await waitForText(page.getByTestId('survey-fit'), new RegExp(`^Map refitted .* on ${n} points`), { timeout: 60_000 });
      await shot(page, 'survey-demo-1400x900');

      // The exported map is fitted with \`rodcal map fit\`'s defaults (its hyperparameter search), in the worker.
      const t0 = Date.now();
      const map = await download(page, 'Export map', { timeout: 120_000 });
      t.diagnostic(`Export map: ${((Date.now() - t0) / 1000).toFixed(1)} s`);
      const mapFile = path.join(dir, 'demo-map.json');
      fs.writeFileSync(mapFile, map.text, 'latin1');
      // The true field of the same building (`rodcal simulate building`, seed
      // and floor of the demo's walk) at the rod's sensors on every grid point,
      // and half-way between the grid points (where the map interpolates).
      const args = ['--seed', '5', '--width', plan[0], '--depth', plan[1], '--spacing', plan[2], '--heights', plan[3]];
      const onGrid = simulateBuilding(args);
      assert.equal(onGrid.length, 6 * n);
      const between = simulateBuilding([...args, '--offset', String(plan[2] / 2) + ',' + String(plan[2] / 2)]).filter((p) => p.x < Number(plan[0]) && p.y < Number(plan[1]));
      // The corrected samples: the true field, but for the calibration's errors.
      const samples = await download(page, 'Export samples');
      const rows = samples.utf8.trim().split('\n').slice(1).map((r) => r.split(',').map(Number));
      assert.equal(rows.length, onGrid.length);
      let s2 = 0;
      let worst = 0;
      for (const v of rows) {
        const truth = onGrid.find((p) => p.x === v[1] && p.y === v[2] && p.z === v[3]);
        assert.ok(truth, `no true field at ${v}`);
        const e = v[4] - Math.hypot(...truth.b);
        s2 += e * e;
        worst = Math.max(worst, Math.abs(e));
      }
      const rms = Math.sqrt(s2 / rows.length);
      t.diagnostic(`corrected samples' |B| against the true field: RMS ${rms.toFixed(3)} µT, largest ${worst.toFixed(3)} µT`);
      // The rod's own calibration (hard iron up to 15 µT, gains to 5 %) leaves a few tenths of a µT.
      assert.ok(rms < 0.4 && worst < 1, `the demo's corrected samples are off the true |B| by ${rms} µT RMS, ${worst} µT at most`);
      // The best a map of this grid can do: \`rodcal map fit\` on the true samples.
      const perfect = path.join(dir, 'perfect.csv');
      fs.writeFileSync(perfect, run(['simulate', 'building', '--noise', '0', '--heading-free', ...args]));
      const fit = spawnSync(cli(), ['map', 'fit', perfect, '--heading-free', '--out', path.join(dir, 'perfect-map.json')], { encoding: 'utf8' });
      assert.equal(fit.status, 0, fit.stderr);
      const a = totalError(mapFile, onGrid, 'on-grid');
      const b = totalError(mapFile, between, 'between');
      const bestA = totalError(path.join(dir, 'perfect-map.json'), onGrid, 'on-grid-perfect');
      const bestB = totalError(path.join(dir, 'perfect-map.json'), between, 'between-perfect');
      t.diagnostic(
        `map |B| against the true field: at the samples RMS ${a.rms.toFixed(3)} µT, largest ${a.max.toFixed(3)} µT (a map of the true samples: RMS ${bestA.rms.toFixed(3)}, largest ${bestA.max.toFixed(3)}); ` +
          `half-way between the grid points RMS ${b.rms.toFixed(3)} µT, largest ${b.max.toFixed(3)} µT (a map of the true samples: RMS ${bestB.rms.toFixed(3)}, largest ${bestB.max.toFixed(3)}); true |B| varies by ${a.spread.toFixed(2)} µT RMS over the samples`,
      );
      // The tolerance: the demo's map is as good as the best map this grid
      // allows, with the calibration's error on top (added in quadrature), to
      // 10 %, at the samples and between them. (The largest errors are near the
      // floor, 0.05 m above dipoles 0.4–1 m under it, where a 0.5 m grid cannot
      // resolve the field, for the best map too.)
      for (const [got, best, where] of [[a, bestA, 'at the samples'], [b, bestB, 'between the grid points']]) {
        const limit = 1.1 * Math.hypot(best.rms, rms);
        assert.ok(got.rms <= limit, `the demo's map ${where}: RMS ${got.rms} µT, more than ${limit} µT (a map of the true samples: ${best.rms} µT; the calibration: ${rms} µT)`);
      }
      assertNoErrors(assert, errors);
    },
    { viewport: VIEWPORTS.laptop },
  );
});

test('a refit of 5 000 points runs off the main thread: no long task blocks the page while it runs', { timeout: 300_000 }, async (t) => {
  // A survey of 4 999 points of a 99 × 49 m building (every metre), saved as
  // the page saves one; the 5 000th comes from the rod through the fake port.
  const big = largeSurvey(reportText, (args) => run(['simulate', 'building', ...args]).toString('utf8'));
  await openPage(
    t,
    'survey refit off the main thread',
    async ({ page, errors }) => {
      await ready(page, server.url);
      await saveSurvey(page, big.state);
      await page.reload();
      await page.locator('html[data-ready="1"]').waitFor({ state: 'attached', timeout: 20_000 });
      await showSurvey(page);
      await waitForText(page.getByTestId('survey-count'), /^4999 points recorded/);
      await waitForText(page.getByTestId('survey-fit'), /^Map refitted .* on 4999 points/, { timeout: 180_000 });
      await page.getByRole('button', { name: 'Connect', exact: true }).click();
      await waitForText(page.getByTestId('connection'), /^connected/);
      // Every task of 50 ms or more on the page's main thread from here on.
      await page.evaluate(() => {
        window.__longTasks = [];
        new PerformanceObserver((list) => window.__longTasks.push(...list.getEntries().map((e) => e.duration))).observe({ type: 'longtask' });
      });
      await page.evaluate((text) => window.__fakeSerial.push(new TextEncoder().encode(text)), big.stream);
      await waitForText(page.getByTestId('survey-count'), /^5000 points recorded/, { timeout: 60_000 });
      const fit = await waitForText(page.getByTestId('survey-fit'), /^Map refitted .* on 5000 points/, { timeout: 180_000 });
      const fitMs = Number(fit.match(/\(([\d.]+) ms in a worker\)/)?.[1]);
      const long = await page.evaluate(() => window.__longTasks);
      const longest = Math.max(0, ...long);
      t.diagnostic(`refit of 5000 points (30 000 samples): ${fitMs} ms in the worker; main-thread tasks over 50 ms meanwhile: ${long.length}, the longest ${longest.toFixed(0)} ms`);
      // What this test holds is where the refit ran: in the worker (the page
      // says so). How long the main thread's tasks are is a speed target,
      // measured on a quiet machine by `make bench` (bench/survey-refit.mjs,
      // 50 ms); here only a bound no busy machine reaches without the fit on
      // the main thread.
      assert.ok(Number.isFinite(fitMs), `the refit ran in a worker: ${fit}`);
      assert.ok(longest < 250, `a main-thread task of ${longest} ms during the refit: ${fit}`);
      await page.evaluate(() => document.querySelector('#survey-h').scrollIntoView());
      await shot(page, 'survey-5000-points-1400x900');
      assertNoErrors(assert, errors);
    },
    { viewport: VIEWPORTS.laptop },
  );
});

test('dist/rodcal.html from file:// (no worker can start there): the survey demo maps on the main thread', { timeout: 120_000 }, async (t) => {
  const single = fs.mkdtempSync(path.join(os.tmpdir(), 'rodcal-single-'));
  const file = path.join(single, 'rodcal.html');
  fs.copyFileSync(path.join(DIST, 'rodcal.html'), file);
  const url = pathToFileURL(file).href;
  try {
    await openPage(t, 'survey demo from file', async ({ page, errors, requests }) => {
      await page.goto(url);
      await page.locator('html[data-ready="1"]').waitFor({ state: 'attached', timeout: 20_000 });
      await page.locator('#sim-speed').selectOption('10');
      await showSurvey(page);
      await page.getByRole('button', { name: 'Demo rod' }).click();
      const fit = await waitForText(page.getByTestId('survey-fit'), /^Map refitted .* on \d+ points \([\d.]+ ms on the main thread\)/, { timeout: 60_000 });
      t.diagnostic(fit);
      await page.getByRole('button', { name: 'Demo rod' }).click();
      await waitForText(page.getByTestId('message'), /^Survey demo paused/);
      const others = requests.filter((r) => r !== url && !r.startsWith('data:') && !r.startsWith('blob:'));
      assert.deepEqual(others, [], `the single file made requests besides itself:\n${others.join('\n')}`);
      assertNoErrors(assert, errors);
    });
  } finally {
    fs.rmSync(single, { recursive: true, force: true });
  }
});
