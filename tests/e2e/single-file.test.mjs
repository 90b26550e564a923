// dist/rodcal.html opened straight from disk: one file, no network, wasm inlined.
import assert from 'node:assert/strict';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { test } from 'node:test';
import { pathToFileURL } from 'node:url';
import { DIST, assertNoErrors, crateVersion, openPage, waitForText } from './harness.mjs';

test('dist/rodcal.html over file:// loads the wasm with no console errors and no request', { timeout: 60_000 }, async (t) => {
  // Alone in an empty folder, so a reference to any file beside it would fail.
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'rodcal-single-'));
  const file = path.join(dir, 'rodcal.html');
  fs.copyFileSync(path.join(DIST, 'rodcal.html'), file);
  const url = pathToFileURL(file).href;

  const html = fs.readFileSync(file, 'utf8');
  const csp = html.match(/http-equiv="Content-Security-Policy" content="([^"]*)"/)?.[1];
  assert.ok(csp, 'rodcal.html has no CSP meta tag');
  // Only the hashes of its inline scripts (the start script, the module).
  assert.match(csp, /script-src (?:'sha256-[A-Za-z0-9+/=]+' )+'wasm-unsafe-eval';/);
  assert.doesNotMatch(csp, /'unsafe-eval'|'unsafe-inline'|\*|https?:/);

  try {
    await openPage(t, 'file single file', async ({ page, errors, requests }) => {
      await page.goto(url);
      await waitForText(page.getByTestId('version'), crateVersion());
      await page.waitForLoadState('networkidle');
      assertNoErrors(assert, errors);
      const others = requests.filter((r) => r !== url && !r.startsWith('data:') && !r.startsWith('blob:'));
      assert.deepEqual(others, [], `the single file made requests besides itself:\n${others.join('\n')}`);
      // file:// is a secure context in Chromium, so Web Serial is there for the page.
      assert.equal(await page.evaluate(() => window.isSecureContext), true);
    });
  } finally {
    fs.rmSync(dir, { recursive: true, force: true });
  }
});
