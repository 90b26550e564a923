// The session outlives the tab: the browser closed or killed in the middle of
// a session and opened again on the same profile finds its poses; storage
// refused or full is said on the page, and the page goes on in memory.
import assert from 'node:assert/strict';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { after, before, test } from 'node:test';
import { assertNoErrors, openPage, serveDist, waitForText } from './harness.mjs';
import { CASES, assertRunners, connect, installRig, launchProfile, pushSimTo, ready, screenshotPath, waitPoses } from './faults-helpers.mjs';

let server;
before(async () => {
  server = await serveDist();
});
after(() => server?.close());

const poseIds = (page) => page.$$eval('[data-testid=pose-list] > li', (lis) => lis.map((li) => li.dataset.poseId));

/** The poses of the session stored in IndexedDB, as the engine restores them (null: nothing stored). */
function storedPoses(page) {
  return page.evaluate(async () => {
    const db = await new Promise((resolve, reject) => {
      const r = indexedDB.open('rodcal');
      r.onsuccess = () => resolve(r.result);
      r.onerror = () => reject(r.error);
    });
    try {
      const state = await new Promise((resolve, reject) => {
        const r = db.transaction('kv').objectStore('kv').get('state');
        r.onsuccess = () => resolve(r.result);
        r.onerror = () => reject(r.error);
      });
      if (!state?.session) return null;
      const e = window.__rx.module.Engine.restore(state.session);
      const n = e.stats().poses;
      e.free();
      return n;
    } finally {
      db.close();
    }
  });
}

/** Waits until the stored session holds the poses the page shows. */
async function waitStored(page, n) {
  const deadline = Date.now() + 10_000;
  let stored = null;
  while ((stored = await storedPoses(page)) !== n) {
    if (Date.now() > deadline) throw new Error(`IndexedDB holds ${stored} poses, the page shows ${n}`);
    await new Promise((r) => setTimeout(r, 100));
  }
}

/**
 * In `page` of a fresh profile: a session through the fake port stopped in
 * the middle of pose 2 (held, open), once IndexedDB holds its poses. Their ids.
 */
async function sessionStored(page) {
  await ready(page, server.url);
  await installRig(page);
  await connect(page);
  await pushSimTo(page, 13_500);
  await waitPoses(page, 3);
  const ids = await poseIds(page);
  await waitStored(page, ids.length);
  return ids;
}

/**
 * A session as in sessionStored(), the browser ended by `end`, and the same
 * profile opened again.
 */
async function endAndReopen(t, name, end) {
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), 'rodcal-durable-'));
  try {
    let ids;
    const first = await launchProfile(profile);
    try {
      ids = await sessionStored(first.page);
      await first.page.screenshot({ path: screenshotPath(`${name}-before`), fullPage: true });
      assertNoErrors(assert, first.errors);
      // Still connected, data was flowing: the tab goes.
      await end(first);
    } finally {
      await first.close();
    }

    const second = await launchProfile(profile);
    try {
      await ready(second.page, server.url);
      await waitPoses(second.page, ids.length);
      assert.deepEqual(await poseIds(second.page), ids, 'the same poses come back');
      await waitForText(second.page.getByTestId('message'), new RegExp(`Session restored: ${ids.length} poses`));
      // The session goes on: Connect again, more poses join the restored ones.
      await installRig(second.page);
      await second.page.evaluate(() => {
        window.__rx.sim.next(15_000);
        window.__rx.simMs = 15_000;
      });
      await connect(second.page);
      assert.equal(await second.page.locator('#confirm[open]').count(), 0, 'reconnecting does not ask to clear the session');
      await pushSimTo(second.page, 28_000);
      await waitPoses(second.page, 5);
      assert.deepEqual((await poseIds(second.page)).slice(0, ids.length), ids);
      await second.page.screenshot({ path: screenshotPath(`${name}-after`), fullPage: true });
      assertNoErrors(assert, second.errors);
    } finally {
      await second.close();
    }
  } finally {
    fs.rmSync(profile, { recursive: true, force: true });
  }
}

/**
 * A session saved by a page from before the byte sessions: its engine is
 * JSON text, which this page does not read. The poses come back from the
 * recording the session kept.
 */
async function earlierVersion(t) {
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), 'rodcal-earlier-'));
  try {
    let ids;
    const first = await launchProfile(profile);
    try {
      ids = await sessionStored(first.page);
      assertNoErrors(assert, first.errors);
    } finally {
      await first.close();
    }

    const second = await launchProfile(profile);
    try {
      // On the page's origin but not the page (which would save again):
      // the stored engine becomes what an earlier version wrote.
      await second.page.goto(new URL('sw.js', server.url).href);
      await second.page.evaluate(async () => {
        const db = await new Promise((resolve, reject) => {
          const r = indexedDB.open('rodcal');
          r.onsuccess = () => resolve(r.result);
          r.onerror = () => reject(r.error);
        });
        const tx = db.transaction('kv', 'readwrite');
        const kv = tx.objectStore('kv');
        const state = await new Promise((resolve, reject) => {
          const r = kv.get('state');
          r.onsuccess = () => resolve(r.result);
          r.onerror = () => reject(r.error);
        });
        kv.put({ ...state, session: JSON.stringify({ schema: 'rodcal.session/1', poses: [] }) }, 'state');
        await new Promise((resolve, reject) => {
          tx.oncomplete = resolve;
          tx.onerror = () => reject(tx.error);
        });
        db.close();
      });
      // What that visit logged (the browser's own favicon request) is not the page's.
      second.errors.length = 0;
      await ready(second.page, server.url);
      await waitForText(second.page.getByTestId('message'), /written by an earlier version of the page; it was rebuilt from its recording .*: 3 poses/);
      await waitPoses(second.page, ids.length);
      assert.deepEqual(await poseIds(second.page), ids, 'the same poses come back, from the recording');
      await second.page.screenshot({ path: screenshotPath('durability earlier version'), fullPage: true });
      assertNoErrors(assert, second.errors);
    } finally {
      await second.close();
    }
  } finally {
    fs.rmSync(profile, { recursive: true, force: true });
  }
}

/** An init script: IndexedDB refuses every open, as with storage denied by a policy. */
const DENY = () => {
  IDBFactory.prototype.open = function open() {
    throw new DOMException('The user denied permission to access the database.', 'SecurityError');
  };
};

/**
 * An init script: once window.__storageFull is set, every write transaction
 * aborts with a QuotaExceededError, as Chromium does when the origin's quota
 * is used up.
 */
const QUOTA = () => {
  const transaction = IDBDatabase.prototype.transaction;
  IDBDatabase.prototype.transaction = function (...args) {
    const tx = transaction.apply(this, args);
    if (window.__storageFull && args[1] === 'readwrite') {
      const error = new DOMException('The quota has been exceeded.', 'QuotaExceededError');
      Object.defineProperty(tx, 'error', { get: () => error });
      setTimeout(() => {
        try {
          tx.abort();
        } catch {
          /* already finished */
        }
      }, 0);
    }
    return tx;
  };
};

/** The page works with no storage: poses, a manual capture, results and an export. */
async function worksInMemory(page) {
  await installRig(page);
  await connect(page);
  await pushSimTo(page, 40_000);
  await waitPoses(page, 7);
  await page.getByRole('button', { name: 'Capture pose' }).click();
  await waitForText(page.getByTestId('message'), 'Pose captured.');
  await waitPoses(page, 8);
  await page.locator('[data-testid=results] table.matrix').first().waitFor();
  const download = page.waitForEvent('download');
  await page.getByRole('button', { name: 'Export report' }).click();
  assert.equal((await download).suggestedFilename(), 'rodcal-report.json');
}

const RUNNERS = {
  'context-closed': (t) => endAndReopen(t, 'durability context closed', (b) => b.context.close()),

  'browser-killed': (t) =>
    endAndReopen(t, 'durability browser killed', async (b) => {
      assert.ok(b.pid, 'the browser process this test started was found');
      process.kill(b.pid, 'SIGKILL');
      await new Promise((resolve) => b.context.once('close', resolve));
    }),

  'earlier-version': (t) => earlierVersion(t),

  'storage-denied': (t) =>
    openPage(t, 'durability storage denied', async ({ context, page, errors }) => {
      await context.addInitScript(DENY);
      await ready(page, server.url);
      await waitForText(page.getByTestId('storage-unavailable'), /storage unavailable.*only in this tab/i);
      await worksInMemory(page);
      assertNoErrors(assert, errors);
    }),

  'storage-full': (t) =>
    openPage(t, 'durability storage full', async ({ context, page, errors }) => {
      await context.addInitScript(QUOTA);
      await ready(page, server.url);
      await installRig(page);
      await connect(page);
      await pushSimTo(page, 10_000);
      await waitPoses(page, 2);
      await waitForText(page.getByTestId('storage-state'), /saved/i);
      assert.equal(await page.getByTestId('storage-unavailable').isVisible(), false);
      // The quota runs out in the middle of the session.
      await page.evaluate(() => {
        window.__storageFull = true;
      });
      await pushSimTo(page, 16_000);
      await waitForText(page.getByTestId('storage-unavailable'), /storage full/i);
      await waitPoses(page, 3);
      await pushSimTo(page, 40_000);
      await waitPoses(page, 7);
      await page.locator('[data-testid=results] table.matrix').first().waitFor();
      assertNoErrors(assert, errors);
    }),
};

assertRunners('durability', RUNNERS);
for (const c of CASES.durability) {
  test(`durability: ${c.title}`, { timeout: 90_000, todo: c.todo }, (t) => RUNNERS[c.id](t));
}
