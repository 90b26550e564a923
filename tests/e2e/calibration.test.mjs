// Whole calibrations through the page (issue 4 and issue 7's one-IMU flow):
// a stream simulated by the rodcal CLI goes through the fake serial port in
// random-sized chunks at an accelerated real rate, with the faults of real
// life on the way, and ends in the page's downloads, which are checked
// against the simulator's truth and against `rodcal solve` on the recording
// the page saved.
import assert from 'node:assert/strict';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { after, before, test } from 'node:test';
import { pathToFileURL } from 'node:url';
import { DIST, assertNoErrors, openPage, serveDist, waitForText } from './harness.mjs';
import {
  VIEWPORTS,
  accessibleControls,
  assertSameReport,
  checkLayouts,
  count,
  download,
  drained,
  loadStream,
  pushStream,
  ready,
  rotationErrors,
  run,
  shot,
  simulate,
  tabThrough,
  waitForCount,
} from './scenario.mjs';

let server;
let rod; // the six-sensor stream, shared by the tests that calibrate the rod
const dirs = [];
before(async () => {
  server = await serveDist();
  // Sensor 3 turned 90° about the rod, 5 % gain errors, 15 µT hard iron: the
  // eq. 7 magnetometer matrices fail their checks, the calibrated rotation not.
  rod = simulate(['--seed', '3', '--poses', '13', '--turned', '3', '--set', 'misalignment_deg=8', '--set', 'gain_error=0.05', '--set', 'hard_iron_ut=15']);
  dirs.push(rod.dir);
});
after(async () => {
  await server?.close();
  for (const d of dirs) fs.rmSync(d, { recursive: true, force: true });
});

const connectButton = (page) => page.getByRole('button', { name: 'Connect', exact: true });

async function connect(page) {
  await connectButton(page).click();
  await waitForText(page.getByTestId('connection'), /^connected/);
}

/** The report's recommended rotations are within `tol` degrees of the truth. */
function assertMatchesTruth(report, truth, tol, what) {
  const errors = rotationErrors(report, truth);
  assert.equal(errors.length, 5, `${what}: rotations for sensors 1 to 5`);
  for (const { sensor, error_deg } of errors) assert.ok(error_deg < tol, `${what}: sensor ${sensor} is ${error_deg.toFixed(4)}° off the truth`);
  return errors;
}

/** Same rotations to 1e-9, the same warning codes, the same number of poses. */

test('the rod through the fake port: garbage, a stream error, unplug and reconnect; the report matches the truth and `rodcal solve` on the saved recording', { timeout: 120_000 }, async (t) => {
  await openPage(
    t,
    'calibration rod',
    async ({ page, errors, requests }) => {
      await ready(page, server.url);
      await loadStream(page, rod.bytes, rod.durationMs);
      await connect(page);
      assert.equal(await page.evaluate(() => window.__fakeSerial.baudRate), 115200);

      // A third of the stream, then a burst of line noise (wrong baud rate on a
      // loose connector) and a buffer overrun; reading goes on.
      await pushStream(page, { from: 0, to: 0.3, seed: 1 });
      await page.evaluate(() => window.__fakeSerial.push(new Uint8Array([0x00, 0xff, 0xfe, 0x41, 0x0a, 0x80, 0x81, 0x0a, 0x1b, 0x5b, 0x32, 0x4a, 0x0a])));
      await page.evaluate(() => window.__fakeSerial.push('12,7,1,2\nhello from the bootloader\n'));
      await drained(page);
      await waitForCount(page, 'rejected', (n) => n >= 5);
      const reasons = await page.getByTestId('rejected-reasons').textContent();
      assert.match(reasons, /not text/);
      await page.evaluate(() => window.__fakeSerial.streamError('BufferOverrunError'));
      await waitForText(page.getByTestId('message'), /Stream error on the port \(BufferOverrunError/);
      await pushStream(page, { from: 0.3, to: 0.55, seed: 2 });
      await waitForText(page.getByTestId('connection'), /^connected/);

      // Mid-calibration: the screenshot of the README (laptop size).
      await page.setViewportSize(VIEWPORTS.laptop);
      await page.waitForTimeout(400);
      await shot(page, 'calibration-rod-mid-laptop');

      // The cable comes out: poses kept, then Connect goes on with the same session.
      await waitForCount(page, 'pose-count', (n) => n >= 5);
      const poseIds = () => page.locator('#pose-list > li').evaluateAll((li) => li.map((n) => n.dataset.poseId));
      const mid = await poseIds();
      await page.evaluate(() => window.__fakeSerial.unplug());
      await waitForText(page.getByTestId('connection'), 'disconnected');
      await waitForText(page.getByTestId('message'), /unplugged.*press Connect/);
      await page.waitForTimeout(500);
      const kept = await poseIds();
      assert.deepEqual(kept.slice(0, mid.length), mid, 'poses kept after the unplug');
      await shot(page, 'calibration-rod-unplugged');
      await page.evaluate(() => window.__fakeSerial.plug());
      await connect(page);
      assert.equal(await page.evaluate(() => window.__fakeSerial.opened), 2);
      await pushStream(page, { from: 0.55, to: 1, seed: 3 });
      await page.getByRole('button', { name: 'Disconnect', exact: true }).click();
      await waitForText(page.getByTestId('connection'), 'not connected');
      assert.equal(await page.evaluate(() => window.__fakeSerial.isOpen), false, 'Disconnect released the port');
      await waitForCount(page, 'pose-count', (n) => n === 13);
      await page.locator('[data-testid="result-sensor-5"]').waitFor();
      await page.waitForTimeout(400);

      // The report the page exports matches the truth.
      const exported = await download(page, 'Export report');
      assert.equal(exported.name, 'rodcal-report.json');
      const report = JSON.parse(exported.utf8);
      assert.equal(report.schema, 'rodcal.report/1');
      assert.equal(report.poses, 13);
      const errs = assertMatchesTruth(report, rod.truth, 0.1, 'page');
      t.diagnostic(`rotation errors vs truth: ${errs.map((e) => `${e.sensor}: ${e.error_deg.toFixed(4)}°`).join(', ')}`);
      assert.ok(report.input.rejected_lines >= 5);
      assert.equal(report.homogeneity.verdict, 'sensor_error', 'the paper\u2019s det effect, explained');
      // The page shows what the report says.
      const expected = report.sensors.map((s) => [s.sensor, `${s.rotation.angle_deg.toFixed(3)}\u00b0`]);
      const shows = () => page.evaluate((ex) => ex.map(([k]) => document.querySelector(`[data-testid="angle-${k}"]`)?.textContent ?? null), expected);
      await page
        .waitForFunction((ex) => ex.every(([k, a]) => document.querySelector(`[data-testid="angle-${k}"]`)?.textContent.startsWith(a)), expected, { timeout: 30_000 })
        .catch(async () => assert.fail(`the page shows the angles ${JSON.stringify(await shows())}, the report ${JSON.stringify(expected)}`));
      assert.equal(await page.locator('[data-testid="result-sensor-1"] [data-quantity="magnetometer"] .mark.fail').count() > 0, true, 'eq. 7 magnetometer marked fail');
      assert.match(await page.locator('.homogeneity-table thead').textContent(), /inclination/);
      const inclination = await page.locator('.homogeneity-table tbody tr').first().locator('td').nth(2).textContent();
      assert.ok(Math.abs(parseFloat(inclination) - 66) < 2, `inclination shown as ${inclination}`);

      // The same results from the CLI on the recording the page saved.
      const saved = await download(page, 'Save recording');
      assert.match(saved.name, /^rodcal-recording-.*\.csv$/);
      const cli = JSON.parse(run(['solve', saved.file, '--json']).toString('utf8'));
      assertSameReport(report, cli);
      assert.equal(cli.input.rejected_lines, report.input.rejected_lines, 'rejected lines: page vs CLI');

      // CSV, C header, MotionCal text of the reference.
      const csv = await download(page, 'Export CSV');
      assert.match(csv.text, /^sensor,item,r00/);
      const header = await download(page, 'Export C header');
      assert.match(header.text, /rodcal_rotation\[RODCAL_SENSORS\]\[3\]\[3\]/);
      const mc = await download(page, 'Export MotionCal');
      assert.match(mc.text, /Magnetic offset/i);

      await checkLayouts(page, 'calibration-rod-results', { scrollTo: '[data-testid="result-sensor-1"]' });

      // Keyboard: every control has a name and is reached by Tab with a visible focus.
      const controls = await accessibleControls(page);
      for (const name of ['Connect', 'Disconnect', 'Demo rod', 'Capture pose', 'Export report', 'New session', 'Import recording', 'Export MotionCal', 'Save recording', 'Remove pose 1']) {
        assert.ok(controls.some((c) => c.endsWith(`: ${name}`)), `no control named ${name} in ${controls.join(', ')}`);
      }
      const order = await tabThrough(page);
      for (const name of ['Baud rate', 'Connect', 'Demo rod', 'Import recording', 'Save recording', 'Capture pose', 'New session', 'Export report', 'Export MotionCal', 'Remove pose 13', 'Reference sensor']) {
        assert.ok(order.some((n) => n.startsWith(name)), `Tab never reaches ${name}: ${order.join(' | ')}`);
      }
      // Remove a pose by keyboard: the results follow.
      await page.getByRole('button', { name: 'Remove pose 13', exact: true }).focus();
      await page.keyboard.press('Enter');
      await waitForCount(page, 'pose-count', (n) => n === 12);
      await waitForText(page.getByTestId('report-poses'), '12');

      // The saved recording, imported into a new session, gives the same report again.
      await page.getByRole('button', { name: 'New session', exact: true }).click();
      await page.getByRole('button', { name: 'Clear session', exact: true }).click();
      await waitForCount(page, 'pose-count', (n) => n === 0);
      await page.getByLabel('Import recording').setInputFiles(saved.file);
      await waitForText(page.getByTestId('message'), /^Imported .* lines \(\d+ rejected\), 13 poses\.$/, { timeout: 30_000 });
      await waitForCount(page, 'pose-count', (n) => n === 13);
      assert.equal(await count(page, 'rejected'), cli.input.rejected_lines);
      assertSameReport(JSON.parse((await download(page, 'Export report')).text), cli);

      const outside = requests.filter((u) => !u.startsWith(server.url) && !u.startsWith('data:') && !u.startsWith('blob:'));
      assert.deepEqual(outside, [], 'requests outside the origin');
      assertNoErrors(assert, errors);
    },
    { viewport: VIEWPORTS.laptop },
  );
});

test('reload in the middle keeps the poses; Connect goes on; offline reload works; no request leaves the origin', { timeout: 90_000 }, async (t) => {
  await openPage(
    t,
    'calibration reload',
    async ({ context, page, errors, requests }) => {
      await ready(page, server.url);
      await page.evaluate(() => navigator.serviceWorker.ready);
      await loadStream(page, rod.bytes, rod.durationMs);
      await connect(page);
      await pushStream(page, { from: 0, to: 0.5, seed: 4 });
      // Mid-calibration, a pose being held (the engine's pose_open): "holding…", and the
      // README's screenshot (docs/screenshot.png is a copy).
      const holding = await waitForText(page.getByTestId('pose-holding'), /^holding pose \d+\u2026$/);
      const before = Number(holding.match(/\d+/)[0]);
      await waitForCount(page, 'pose-count', (n) => n === before);
      await page.locator(`[data-testid="pose-${before}"][data-open="true"]`).waitFor();
      await shot(page, 'calibration-reload-mid-laptop');
      assert.ok(before >= 5);
      // The session is saved at most a second after a pose changes.
      await waitForText(page.getByTestId('storage-state'), /Session saved/, { timeout: 5000 });
      await page.waitForTimeout(1200);
      await page.reload();
      await page.locator('html[data-ready="1"]').waitFor({ state: 'attached' });
      const restored = await count(page, 'pose-count');
      assert.ok(restored >= before - 1 && restored <= before + 1, `${before} poses before the reload, ${restored} after`);
      await waitForText(page.getByTestId('message'), /^Session restored/);
      await shot(page, 'calibration-reload-restored');

      // The port was closed with the tab; Connect again continues the session (no "new session?" dialog).
      await loadStream(page, rod.bytes, rod.durationMs);
      await connect(page);
      assert.equal(await page.locator('dialog#confirm[open]').count(), 0);
      await pushStream(page, { from: 0.5, to: 1, seed: 5 });
      await page.getByRole('button', { name: 'Disconnect', exact: true }).click();
      await waitForCount(page, 'pose-count', (n) => n >= 13);
      await page.waitForTimeout(400);
      const report = JSON.parse((await download(page, 'Export report')).text);
      const errs = assertMatchesTruth(report, rod.truth, 0.1, 'after a reload');
      t.diagnostic(`after a reload: ${report.poses} poses; errors ${errs.map((e) => e.error_deg.toFixed(4)).join(', ')}`);

      // With the network gone, the page loads from its service worker and still has the session.
      await page.waitForTimeout(1200);
      await context.setOffline(true);
      await page.reload();
      await page.locator('html[data-ready="1"]').waitFor({ state: 'attached' });
      await waitForCount(page, 'pose-count', (n) => n === report.poses);
      await page.locator('[data-testid="result-sensor-1"]').waitFor();
      await shot(page, 'calibration-reload-offline');
      await context.setOffline(false);

      const outside = requests.filter((u) => !u.startsWith(server.url) && !u.startsWith('data:') && !u.startsWith('blob:'));
      assert.deepEqual(outside, [], 'requests outside the origin');
      assertNoErrors(assert, errors);
    },
    { viewport: VIEWPORTS.laptop },
  );
});

test('a port that fails to open, a cancelled chooser, then a port that works', { timeout: 60_000 }, async (t) => {
  await openPage(t, 'calibration port failures', async ({ page, errors }) => {
    await ready(page, server.url);
    await page.evaluate(() => window.__fakeSerial.failOpen());
    await connectButton(page).click();
    await waitForText(page.getByTestId('message'), /in use by another program/);
    assert.equal(await page.getByTestId('message').getAttribute('data-level'), 'error');
    assert.equal(await connectButton(page).isEnabled(), true, 'Connect can be tried again');
    await page.evaluate(() => window.__fakeSerial.cancelChooser());
    await connectButton(page).click();
    await waitForText(page.getByTestId('message'), 'No port chosen.');
    assert.equal(await page.getByTestId('message').getAttribute('data-level'), 'info', 'cancelling the chooser is not an error');
    // A wrong baud rate: most lines are not text, and the page says so prominently.
    await page.getByLabel('Baud rate').selectOption('921600');
    await connect(page);
    assert.equal(await page.evaluate(() => window.__fakeSerial.baudRate), 921600);
    const noise = new Uint8Array(6000).map((_, i) => ((i * 7919) % 251) | 0x80);
    for (let i = 0; i < noise.length; i += 60) noise[i] = 10;
    await page.evaluate((b) => window.__fakeSerial.push(new Uint8Array(b)), [...noise]);
    await waitForText(page.getByTestId('input-warning'), /baud rate/);
    assert.equal(await page.getByTestId('input-warning').isVisible(), true);
    await shot(page, 'calibration-port-failures-input-warning');
    await page.getByRole('button', { name: 'Disconnect', exact: true }).click();
    await waitForText(page.getByTestId('connection'), 'not connected');

    // The paper's published matrices through the same checks (for teaching).
    await page.getByRole('button', { name: 'Paper example', exact: true }).click();
    const paper = page.getByTestId('paper-example');
    await paper.waitFor();
    assert.match(await page.getByTestId('paper-angle').textContent(), /\d\u00b0$/);
    assert.ok((await paper.locator('.mark.fail').count()) >= 2, 'eq. 10 magnetometer det and R\u1d40R marked fail');
    await paper.scrollIntoViewIfNeeded();
    await shot(page, 'calibration-paper-example');
    await page.getByRole('button', { name: 'Back to session results' }).click();
    await paper.waitFor({ state: 'detached' });
    assertNoErrors(assert, errors);
  });
});

test('dist/rodcal.html from file:// does the same calibration', { timeout: 90_000 }, async (t) => {
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'rodcal-single-'));
  dirs.push(dir);
  const file = path.join(dir, 'rodcal.html');
  fs.copyFileSync(path.join(DIST, 'rodcal.html'), file);
  const url = pathToFileURL(file).href;
  await openPage(t, 'calibration single file', async ({ page, errors, requests }) => {
    await ready(page, url);
    await loadStream(page, rod.bytes, rod.durationMs);
    await connect(page);
    await pushStream(page, { from: 0, to: 1, seed: 6 });
    await page.getByRole('button', { name: 'Disconnect', exact: true }).click();
    await waitForCount(page, 'pose-count', (n) => n === 13);
    await page.waitForTimeout(400);
    const report = JSON.parse((await download(page, 'Export report')).text);
    assertMatchesTruth(report, rod.truth, 0.1, 'single file');
    const saved = await download(page, 'Save recording');
    assertSameReport(report, JSON.parse(run(['solve', saved.file, '--json']).toString('utf8')));
    const others = requests.filter((r) => r !== url && !r.startsWith('data:') && !r.startsWith('blob:'));
    assert.deepEqual(others, [], 'the single file made requests besides itself');
    assertNoErrors(assert, errors);
  });
});

test('one IMU printing MotionCal lines at 30 Hz: the page times them from the turns and finds every pose', { timeout: 120_000 }, async (t) => {
  // MotionCal lines carry no time. Read at the 100 Hz once assumed, each
  // 2-4 s hold of a 30 Hz sketch lasted under a second: no pose at all.
  const one = simulate(['--sensors', '1', '--format', 'motioncal_raw', '--set', 'rate_hz=30', '--seed', '4']);
  dirs.push(one.dir);
  await openPage(t, 'calibration motioncal 30 hz', async ({ page, errors }) => {
    await ready(page, server.url);
    await loadStream(page, one.bytes, one.durationMs);
    await connect(page);
    await pushStream(page, { from: 0, to: 0.02, speed: 10, seed: 3 });
    await waitForText(page.getByTestId('format'), /no times: turn the rod once to time its lines$/);
    await pushStream(page, { from: 0.02, to: 1, speed: 60, seed: 4 });
    await page.getByRole('button', { name: 'Disconnect', exact: true }).click();
    await waitForText(page.getByTestId('connection'), 'not connected');
    const report = JSON.parse((await download(page, 'Export report')).text);
    assert.equal(report.poses, one.truth.poses_held, 'every held pose');
    const rate = report.input.line_rate;
    assert.equal(rate.source, 'magnetometer');
    assert.ok(Math.abs(rate.hz - 30) <= 3 * rate.uncertainty_hz, `estimated ${rate.hz} ± ${rate.uncertainty_hz} Hz`);
    assert.doesNotMatch(await page.getByTestId('format').textContent(), /turn the rod/);
    await page.getByText('estimated from the gyroscope and magnetometer').waitFor();
    assertNoErrors(assert, errors);
  });
});

test('one IMU: MotionCal Raw lines through the fake port fill the sphere, MotionCal\u2019s four figures, Export MotionCal matches the truth', { timeout: 120_000 }, async (t) => {
  const one = simulate(['--sensors', '1', '--set', 'heights_m=[0.985]', '--motion', 'sweep', '--format', 'motioncal_raw', '--set', 'no_gyro=true']);
  dirs.push(one.dir);
  assert.match(one.bytes.subarray(0, 5).toString(), /^Raw:/);
  await openPage(
    t,
    'calibration one imu',
    async ({ page, errors }) => {
      await ready(page, server.url);
      await loadStream(page, one.bytes, one.durationMs);
      await connect(page);
      await pushStream(page, { from: 0, to: 0.35, speed: 60, seed: 8 });
      await page.locator('body[data-layout="single"]').waitFor({ state: 'attached' });
      await waitForText(page.getByTestId('format'), 'motion cal');
      assert.equal(await page.getByTestId('sensor-card-0').isVisible(), true);
      for (const k of [1, 2, 3, 4, 5]) assert.equal(await page.getByTestId(`sensor-card-${k}`).isVisible(), false, `sensor ${k}'s card hidden`);
      assert.equal(await page.getByTestId('motioncal').isVisible(), true);
      await page.getByTestId('mc-gaps').waitFor();
      await shot(page, 'calibration-one-imu-turning');
      const gapsEarly = parseFloat(await page.getByTestId('mc-gaps').locator('.mc-value').textContent());
      await pushStream(page, { from: 0.35, to: 1, speed: 60, seed: 9 });
      await page.getByRole('button', { name: 'Disconnect', exact: true }).click();
      await waitForText(page.getByTestId('connection'), 'not connected');
      await page.waitForTimeout(600);
      const gaps = parseFloat(await page.getByTestId('mc-gaps').locator('.mc-value').textContent());
      assert.ok(gaps < gapsEarly, `gaps fall as the sphere fills (${gapsEarly} → ${gaps})`);
      for (const id of ['gaps', 'variance', 'wobble', 'fit-error']) assert.equal(await page.getByTestId(`mc-${id}`).locator('.mark').count(), 1, `${id} has a pass mark`);
      assert.equal(await page.getByTestId('mc-variance').locator('.mark.pass').count(), 1, 'field spread passes');

      // Export MotionCal (from the keyboard): the offsets within 0.2 µT of the truth.
      const mc = await download(page, 'Export MotionCal', { keyboard: true });
      assert.equal(mc.name, 'rodcal-motioncal-sensor0.txt');
      const m = mc.text.match(/Magnetic offset \(uT\):\s+(\S+)\s+(\S+)\s+(\S+)/i);
      assert.ok(m, `no offsets in:\n${mc.text}`);
      const offset = m.slice(1, 4).map(Number);
      const truth = one.truth.mag_offset_ut[0];
      for (let i = 0; i < 3; i++) assert.ok(Math.abs(offset[i] - truth[i]) <= 0.2, `offset ${'xyz'[i]}: ${offset[i]} µT, truth ${truth[i].toFixed(3)} µT`);
      const report = JSON.parse((await download(page, 'Export report')).text);
      const fitted = report.intrinsic[0].magnetometer.offset;
      for (let i = 0; i < 3; i++) assert.ok(Math.abs(fitted[i] - truth[i]) <= 0.2);
      const header = await download(page, 'Export C header', { keyboard: true });
      assert.match(header.text, /rodcal_mag_offset/);
      assert.ok(header.text.includes(fitted[0].toFixed(6).slice(0, 6)), 'the header carries the fitted offset');
      await checkLayouts(page, 'calibration-one-imu', { scrollTo: '#motioncal' });

      // The demo rod's one-IMU mode shows the same layout without hardware.
      await page.locator('#demo-settings summary').click();
      await page.getByLabel('Simulated rod').selectOption('one');
      await page.getByRole('button', { name: 'Demo rod', exact: true }).click();
      await page.getByRole('button', { name: 'Clear session' }).click();
      await waitForText(page.getByTestId('connection'), 'demo rod running');
      await page.getByTestId('demo-speed').selectOption('10');
      await waitForCount(page, 'samples-0', (n) => n > 300);
      await page.locator('body[data-layout="single"]').waitFor({ state: 'attached' });
      await waitForText(page.getByTestId('format'), 'motion cal');
      await page.getByRole('button', { name: 'Demo rod', exact: true }).click();
      await waitForText(page.getByTestId('connection'), 'demo rod paused');
      assertNoErrors(assert, errors);
    },
    { viewport: VIEWPORTS.laptop },
  );
});
