// The diagnosis issue's faults through the page: one simulated stream of
// each new fault (an MPU-9250's magnetometer axes, milligauss, a mount that
// slips), pushed through the fake port; the page shows the warning, the
// alignment and the moved sensor, and its exported report agrees with
// `rodcal solve` on the recording it saved.
import assert from 'node:assert/strict';
import fs from 'node:fs';
import { after, before, test } from 'node:test';
import { assertNoErrors, openPage, serveDist, waitForText } from './harness.mjs';
import { assertSameReport, download, loadStream, pushStream, ready, rotationErrors, run, shot, simulate, waitForCount } from './scenario.mjs';

let server;
const dirs = [];
before(async () => {
  server = await serveDist();
});
after(async () => {
  await server?.close();
  for (const d of dirs) fs.rmSync(d, { recursive: true, force: true });
});

const FAULTS = [
  {
    name: 'mpu9250',
    set: ['mag_axes="mpu9250"', 'mag_alignment_deg=2'],
    code: 'axis_convention',
    async shows(page) {
      // The intrinsic calibration is a closed disclosure: open it as a user would.
      await page.locator('[data-testid="result-sensor-1"] .intrinsic-section > summary').click();
      const conv = page.locator('[data-testid="result-sensor-1"] [data-testid="alignment-convention"]');
      await conv.waitFor();
      await conv.scrollIntoViewIfNeeded();
      assert.match(await conv.textContent(), /x and y swapped, z reversed/);
    },
  },
  {
    name: 'milligauss',
    set: ['mag_units="mG"'],
    code: 'units_suspect',
    async shows(page) {
      assert.match(await page.locator('.warning', { hasText: /milligauss/ }).first().textContent(), /factor of 10/);
    },
  },
  {
    name: 'slipped-mount',
    set: ['slip={"sensor":3,"after_pose":6,"angle_deg":1.5}'],
    code: 'sensor_moved',
    sensor: 3,
    async shows(page) {
      const moved = page.getByTestId('moved-3');
      await moved.waitFor();
      assert.match(await moved.textContent(), /Moved by 1\.\d\d° between poses 6 and 7/);
      assert.equal(await page.locator('[data-testid^="moved-"]').count(), 1, 'only sensor 3 moved');
    },
  },
];

for (const f of FAULTS) {
  test(`fault ${f.name}: the page warns ${f.code}, shows it, and agrees with rodcal solve`, { timeout: 300_000 }, async (t) => {
    const rod = simulate(['--poses', '14', ...f.set.flatMap((s) => ['--set', s])]);
    dirs.push(rod.dir);
    await openPage(t, `diagnosis ${f.name}`, async ({ page, errors }) => {
      await ready(page, server.url);
      await loadStream(page, rod.bytes, rod.durationMs);
      await page.getByRole('button', { name: 'Connect', exact: true }).click();
      await waitForText(page.getByTestId('connection'), /^connected/);
      await pushStream(page, { from: 0, to: 1, seed: 5, speed: 60 });
      await page.getByRole('button', { name: 'Disconnect', exact: true }).click();
      await waitForCount(page, 'pose-count', (n) => n === 14);
      // The results are drawn again once the data stop, with every fit on all
      // the data: read them after that, not from the live draw before it.
      await page.locator('#results-body[data-report="exact"] [data-testid="result-sensor-5"]').waitFor();
      await page.locator(`.warning[data-code="${f.code}"]`).first().waitFor({ timeout: 30_000 });
      await f.shows(page);
      await shot(page, `diagnosis-${f.name}`);

      const report = JSON.parse((await download(page, 'Export report')).utf8);
      const codes = report.warnings.filter((w) => w.code === f.code);
      assert.ok(codes.length > 0, `${f.code} in the report`);
      if (f.sensor !== undefined) assert.deepEqual(codes.map((w) => w.sensor), [f.sensor]);
      for (const { sensor, error_deg } of rotationErrors(report, rod.truth)) assert.ok(error_deg < 0.15, `sensor ${sensor} is ${error_deg.toFixed(3)}° off`);
      const saved = await download(page, 'Save recording');
      const cli = JSON.parse(run(['solve', saved.file, '--json']).toString('utf8'));
      assertSameReport(report, cli);
      assertNoErrors(assert, errors);
    });
  });
}
