// Faults of the rod and its cable, injected through the fake port of
// fake-serial.js into the page's real serial code: unplugs in every phase,
// garbage, stream errors, silence, a wrong baud rate and a ten-minute flood.
// In every case what was captured before the fault is still there after it.
//
// The bytes are the engine's own simulated rod (faults-helpers.mjs:
// 12 poses, pose i held from 6i s to 6i + 3 s), pushed in random-sized chunks.
import assert from 'node:assert/strict';
import fs from 'node:fs';
import { after, before, test } from 'node:test';
import { assertNoErrors, openPage, serveDist, waitForText } from './harness.mjs';
import { CASES, RELIABILITY_DOC, SIM_POSES, assertRunners, connect, installRig, num, pushSimTo, pushText, ready, reasons, seededBytes, unplug, waitNum, waitPoses } from './faults-helpers.mjs';

let server;
before(async () => {
  server = await serveDist();
});
after(() => server?.close());

const poseIds = (page) => page.$$eval('[data-testid=pose-list] > li', (lis) => lis.map((li) => li.dataset.poseId));

async function start(page) {
  await ready(page, server.url);
  await installRig(page);
  await connect(page);
}

/** The rest of the simulated stream after a reconnect, then Disconnect: all the poses, as with no fault. */
async function finishSession(page) {
  await page.evaluate(() => window.__fakeSerial.plug());
  await connect(page);
  await pushSimTo(page, 76_000);
  await page.getByRole('button', { name: 'Disconnect', exact: true }).click();
  await page.locator('[data-testid=connection][data-state=idle]').waitFor({ state: 'attached' });
  await waitPoses(page, SIM_POSES);
}

const RUNNERS = {
  'unplug-before-first-line': (t) =>
    openPage(t, 'fault unplug before first line', async ({ page, errors }) => {
      await start(page);
      await pushSimTo(page, 10_000);
      await waitPoses(page, 2);
      await page.getByRole('button', { name: 'Disconnect', exact: true }).click();
      await page.locator('[data-testid=connection][data-state=idle]').waitFor({ state: 'attached' });
      const ids = await poseIds(page);
      const lines = await num(page, 'lines');
      // Connect again (the same session) and lose the rod before it sends a byte.
      await connect(page);
      await unplug(page);
      assert.deepEqual(await poseIds(page), ids, 'the poses before the fault are all kept');
      assert.equal(await num(page, 'lines'), lines);
      assert.equal((await reasons(page)).cut_off, undefined, 'no line was cut: nothing had arrived');
      await waitForText(page.getByTestId('message'), /unplugged.*kept/i);
      assert.equal(await page.getByTestId('message').getAttribute('data-level'), 'warn');
      await finishSession(page);
      assertNoErrors(assert, errors);
    }),

  'unplug-mid-line': (t) =>
    openPage(t, 'fault unplug mid line', async ({ page, errors }) => {
      await start(page);
      await pushSimTo(page, 13_500);
      await waitPoses(page, 3);
      const ids = await poseIds(page);
      // The next cycle: its first line whole, the second cut before its last
      // character, so the piece would still parse as a sample with a wrong number.
      const cut = await page.evaluate(() => {
        const rx = window.__rx;
        const [first, second] = new TextDecoder().decode(rx.sim.next(10)).split('\n');
        rx.simMs += 10;
        rx.push(`${first}\n${second.slice(0, -1)}`);
        return { sensor: Number(second.split(',')[1]), newlines: rx.newlines };
      });
      await waitNum(page, 'lines', cut.newlines);
      const samples = await num(page, `samples-${cut.sensor}`);
      await unplug(page);
      // The cut line is counted, once, as cut_off.
      await waitNum(page, 'lines', cut.newlines + 1);
      assert.equal((await reasons(page)).cut_off, 1, 'the cut line is rejected as cut_off');
      assert.equal(await num(page, `samples-${cut.sensor}`), samples, 'the cut line gave no sample');
      assert.deepEqual(await poseIds(page), ids);
      await finishSession(page);
      assertNoErrors(assert, errors);
    }),

  'unplug-mid-pose': (t) =>
    openPage(t, 'fault unplug mid pose', async ({ page, errors }) => {
      await start(page);
      // 13.5 s: pose 2 has been held for 1.5 s, so it is open in the list.
      await pushSimTo(page, 13_500);
      await waitPoses(page, 3);
      const ids = await poseIds(page);
      await unplug(page);
      assert.deepEqual(await poseIds(page), ids, 'the open pose and the ones before it are kept');
      // Reconnected, the hold goes on as one pose: as many in all as without the fault.
      await finishSession(page);
      assertNoErrors(assert, errors);
    }),

  'unplug-during-solve': (t) =>
    openPage(t, 'fault unplug during solve', async ({ page, errors }) => {
      await start(page);
      await pushSimTo(page, 40_000);
      await waitPoses(page, 7);
      await page.locator('[data-testid=results] table.matrix').first().waitFor();
      // The next solve the page asks for (the live report(), or the exact
      // reportJson() it draws once data pause) unplugs the rod from inside it.
      await page.evaluate(() => {
        const proto = window.__rx.module.Engine.prototype;
        const original = { report: proto.report, reportJson: proto.reportJson };
        for (const name of ['report', 'reportJson']) {
          proto[name] = function (...args) {
            proto.report = original.report;
            proto.reportJson = original.reportJson;
            window.__rx.posesAtFault = this.poses().map((p) => String(p.id));
            window.__fakeSerial.unplug();
            return original[name].apply(this, args);
          };
        }
      });
      await page.evaluate(() => window.__rx.pushSimTo(46_000));
      await page.waitForFunction(() => window.__rx.posesAtFault !== undefined, null, { timeout: 15_000 });
      await page.locator('[data-testid=connection][data-state=disconnected]').waitFor({ state: 'attached' });
      const atFault = await page.evaluate(() => window.__rx.posesAtFault);
      await waitPoses(page, atFault.length);
      assert.deepEqual(await poseIds(page), atFault, 'the poses the engine held when the rod went away are all shown');
      // The solve that was running when the rod went away still gave results.
      await page.locator('[data-testid=results] table.matrix').first().waitFor();
      assert.ok((await page.locator('[data-testid=results] table.matrix').count()) > 0);
      await finishSession(page);
      assertNoErrors(assert, errors);
    }),

  'garbage-burst': (t) =>
    openPage(t, 'fault garbage burst', async ({ page, errors }) => {
      await start(page);
      await pushSimTo(page, 10_000);
      await waitPoses(page, 2);
      const ids = await poseIds(page);
      const samples = await num(page, 'samples-5');
      // 64 KiB of every byte value, newlines among them.
      const garbage = [...seededBytes(7, 65536)];
      const expected = await page.evaluate((g) => {
        window.__rx.push(new Uint8Array(g));
        return window.__rx.newlines;
      }, garbage);
      await waitNum(page, 'lines', expected);
      const r = await reasons(page);
      assert.ok(r.not_text > 100, `random bytes are rejected as not_text (reasons: ${JSON.stringify(r)})`);
      assert.equal(await page.getByTestId('connection').getAttribute('data-state'), 'connected', 'garbage does not end the connection');
      // Good lines after the burst are read as before.
      await pushSimTo(page, 20_000);
      assert.ok((await num(page, 'samples-5')) > samples + 500, 'samples go on after the garbage');
      assert.deepEqual((await poseIds(page)).slice(0, ids.length), ids, 'the poses before the burst are kept');
      await waitPoses(page, 4);
      assertNoErrors(assert, errors);
    }),

  'stream-errors': (t) =>
    openPage(t, 'fault stream errors', async ({ page, errors }) => {
      await start(page);
      await pushSimTo(page, 10_000);
      await waitPoses(page, 2);
      const ids = await poseIds(page);
      for (const [name, until] of [['BufferOverrunError', 16_000], ['FramingError', 22_000]]) {
        await page.evaluate((n) => window.__fakeSerial.streamError(n), name);
        await waitForText(page.getByTestId('message'), new RegExp(`Stream error.*${name}.*goes on`));
        // The page reads the replaced stream: the next bytes are counted.
        await page.waitForFunction(() => window.__fakeSerial.readerLocked, null, { timeout: 10_000 });
        assert.equal(await page.getByTestId('connection').getAttribute('data-state'), 'connected');
        await pushSimTo(page, until);
      }
      assert.equal(await page.evaluate(() => window.__fakeSerial.opened), 1, 'no reopen was needed');
      assert.deepEqual((await poseIds(page)).slice(0, ids.length), ids);
      await waitPoses(page, 4);
      assertNoErrors(assert, errors);
    }),

  'silent-device': (t) =>
    openPage(t, 'fault silent device', async ({ page, errors }) => {
      await start(page);
      // Nothing arrives: within a few seconds the page says so.
      await waitForText(page.getByTestId('message'), /no data/i, { timeout: 8_000 });
      assert.equal(await page.getByTestId('message').getAttribute('data-level'), 'warn');
      assert.equal(await page.getByTestId('connection').getAttribute('data-state'), 'connected', 'silence is not a disconnect');
      // Once bytes come, the notice goes.
      await pushSimTo(page, 2_000);
      await waitForText(page.getByTestId('message'), /arriving from the rod again/i);
      // Silent again, then disconnected: the notice is not repeated over what follows.
      await waitForText(page.getByTestId('message'), /no data/i, { timeout: 8_000 });
      await page.getByRole('button', { name: 'Disconnect', exact: true }).click();
      await page.getByLabel('Import recording').setInputFiles({ name: 'short.csv', mimeType: 'text/csv', buffer: Buffer.from('t_ms,sensor,ax,ay,az,gx,gy,gz,mx,my,mz\n0,0,0,0,9.8,0,0,0,20,0,-44\n') });
      await page.getByRole('button', { name: 'Clear session' }).click();
      await waitForText(page.getByTestId('message'), /^Imported short\.csv/);
      await page.waitForTimeout(300);
      await waitForText(page.getByTestId('message'), /^Imported short\.csv/, { timeout: 100 });
      assertNoErrors(assert, errors);
    }),

  'wrong-baud-rate': (t) =>
    openPage(t, 'fault wrong baud rate', async ({ page, errors }) => {
      await ready(page, server.url);
      await installRig(page);
      await page.getByTestId('baud').selectOption('9600');
      await connect(page);
      assert.equal(await page.evaluate(() => window.__fakeSerial.baudRate), 9600);
      // What a 115200 baud rod looks like read at 9600: bytes of any value.
      const noise = [...seededBytes(12345, 20_000)];
      const expected = await page.evaluate((b) => {
        window.__rx.push(new Uint8Array(b));
        return window.__rx.newlines;
      }, noise);
      await waitNum(page, 'lines', expected);
      await page.getByText(/check the baud rate/).first().waitFor({ timeout: 10_000 });
      assert.equal(await num(page, 'pose-count'), 0);
      assertNoErrors(assert, errors);
    }),

  'wrong-baud-after-good-data': (t) =>
    openPage(t, 'fault wrong baud after good data', async ({ page, errors }) => {
      await start(page);
      await pushSimTo(page, 10_000);
      await waitPoses(page, 2);
      const ids = await poseIds(page);
      await page.getByRole('button', { name: 'Disconnect', exact: true }).click();
      await page.locator('[data-testid=connection][data-state=idle]').waitFor({ state: 'attached' });
      await page.getByTestId('baud').selectOption('9600');
      await connect(page);
      // Noise from here on: the user should hear about the baud rate now.
      await pushText(page, [...seededBytes(100, 100_000)]);
      assert.deepEqual(await poseIds(page), ids);
      await page.getByText(/check the baud rate/).first().waitFor({ timeout: 2_000 });
      assertNoErrors(assert, errors);
    }),

  'ten-minute-flood': (t) =>
    openPage(t, 'fault ten minute flood', async ({ page, errors }) => {
      await start(page);
      // 607 s of the simulated rod (13 poses held 31 s), 26 MB, pushed in
      // chunks of up to 16 KiB, one per task, as fast as the page takes them.
      const flood = await page.evaluate(() => {
        const sim = new window.__rx.module.Simulator({ seed: 7, poses: 13, hold_s: 31, move_s: 17 });
        const parts = [];
        while (!sim.done()) parts.push(sim.next(60_000));
        const total = parts.reduce((n, p) => n + p.length, 0);
        const all = new Uint8Array(total);
        let at = 0;
        for (const p of parts) {
          all.set(p, at);
          at += p.length;
        }
        let newlines = 0;
        for (let i = 0; i < total; i++) if (all[i] === 10) newlines++;
        const f = { total, newlines, durationMs: sim.durationMs(), off: 0, active: true, raf: 0, clicks: [], counterUpdates: 0, t0: performance.now(), t1: 0 };
        window.__flood = f;
        let seed = 99;
        const ch = new MessageChannel();
        ch.port1.onmessage = () => {
          if (f.off >= total) {
            f.active = false;
            f.t1 = performance.now();
            return;
          }
          seed = (Math.imul(seed, 1664525) + 1013904223) >>> 0;
          const len = 1 + (seed % 16384);
          window.__fakeSerial.push(all.subarray(f.off, f.off + len));
          f.off += len;
          ch.port2.postMessage(0);
        };
        const tick = () => {
          if (!f.active) return;
          f.raf++;
          requestAnimationFrame(tick);
        };
        requestAnimationFrame(tick);
        document.addEventListener('click', () => f.clicks.push({ off: f.off, active: f.active }), true);
        new MutationObserver(() => f.active && f.counterUpdates++).observe(document.querySelector('[data-testid=lines]'), { childList: true, characterData: true, subtree: true });
        ch.port2.postMessage(0);
        return { total, newlines, durationMs: f.durationMs };
      });
      assert.ok(flood.durationMs >= 600_000, 'ten minutes of data');
      // During the flood: a click is answered by the page's handler.
      await page.getByRole('button', { name: 'Capture pose' }).click({ timeout: 20_000 });
      await waitForText(page.getByTestId('message'), /pose captured/i);
      await page.waitForFunction(() => !window.__flood.active, null, { timeout: 60_000 });
      const f = await page.evaluate(() => window.__flood);
      const floodMs = f.t1 - f.t0;
      t.diagnostic(`flood: ${f.total} bytes, ${f.newlines} lines in ${floodMs.toFixed(0)} ms; ${f.raf} frames and ${f.counterUpdates} counter updates during it; click at byte ${f.clicks[0]?.off}`);
      assert.ok(f.clicks.length >= 1 && f.clicks[0].active, `the click reached the page while the flood went on (at byte ${f.clicks[0]?.off} of ${f.total})`);
      assert.ok(f.raf >= 3, `animation frames ran during the flood (${f.raf})`);
      // The numbers follow every TEXT_EVERY_MS (250 ms) while frames run: a
      // flood of a second or more moves the counter more than once, a
      // shorter one (a fast machine takes the 26 MB in half a second) at least once.
      const wantUpdates = floodMs >= 1000 ? 2 : 1;
      assert.ok(f.counterUpdates >= wantUpdates, `the line counter moved during the flood (${f.counterUpdates} updates in ${floodMs.toFixed(0)} ms)`);
      // Every line sent is counted, none lost.
      await waitNum(page, 'lines', flood.newlines, 30_000);
      assert.equal(await num(page, 'rejected'), 0);
      assert.ok((await num(page, 'pose-count')) >= 13, 'the 13 held poses are found');
      assertNoErrors(assert, errors);
    }),
};

assertRunners('faults', RUNNERS);
for (const c of CASES.faults) {
  test(`fault: ${c.title}`, { timeout: 90_000, todo: c.todo }, (t) => RUNNERS[c.id](t));
}

// ---------------------------------------------------------------- the doc

/** The rows of the markdown tables in docs/reliability.md's "The page" section. */
function pageSection() {
  const text = fs.readFileSync(RELIABILITY_DOC, 'utf8');
  const m = text.match(/^## The page\s*$([\s\S]*?)(?=^## |(?![\s\S]))/m);
  assert.ok(m, 'docs/reliability.md has no "## The page" section');
  const rows = m[1]
    .split('\n')
    .filter((l) => /^\|/.test(l) && !/^\|\s*-/.test(l))
    .map((l) => l.replace(/^\||\|\s*$/g, '').split('|').map((c) => c.trim()));
  return { text: m[1], rows };
}

test('docs/reliability.md, "The page": its counts and cases are the ones these tests run', () => {
  const { rows } = pageSection();
  const GROUP = { faults: 'fake-port faults injected', files: 'hostile files imported', durability: 'session durability cases', security: 'security checks' };
  for (const [group, label] of Object.entries(GROUP)) {
    const row = rows.find((r) => r[0].toLowerCase() === label);
    assert.ok(row, `the counts table has no row "${label}"`);
    assert.equal(Number(row[1]), CASES[group].length, `the doc says ${row[1]} ${label}; the tests run ${CASES[group].length}`);
    const ids = rows.filter((r) => r[0] === group).map((r) => r[1].replace(/`/g, ''));
    assert.deepEqual(ids, CASES[group].map((c) => c.id), `the doc's ${group} cases differ from CASES.${group}`);
  }
  const total = rows.find((r) => r[0].toLowerCase() === 'total');
  assert.ok(total, 'the counts table has no "total" row');
  assert.equal(Number(total[1]), Object.values(CASES).reduce((n, l) => n + l.length, 0));
});
