// The rod over Web Serial: the page's real serial code on the fake port of
// fake-serial.js, with the bytes the test pushes.
import assert from 'node:assert/strict';
import path from 'node:path';
import { after, before, test } from 'node:test';
import { pathToFileURL } from 'node:url';
import { DIST, assertNoErrors, crateVersion, openPage, serveDist, waitForText } from './harness.mjs';

let server;
before(async () => {
  server = await serveDist();
});
after(() => server?.close());

/** Protocol lines `t_ms,sensor,ax,ay,az,gx,gy,gz,mx,my,mz` (docs/js-api.md): the rod lying still. */
const LINES = [
  '0,0,0.1,0.2,9.8,0,0,0,20,0,-44\n',
  '0,1,0.1,0.2,9.8,0,0,0,20.5,0.2,-43.8\n',
  '0,2,0.0,0.3,9.8,0,0,0,19.8,-0.1,-44.1\n',
];

/** Connect, stream LINES, check the counters, disconnect: the page at `url`. */
async function connectAndCount(t, name, url) {
  await openPage(t, name, async ({ page, errors }) => {
    await page.goto(url);
    await waitForText(page.getByTestId('version'), crateVersion());

    await page.locator('html[data-ready]').waitFor({ state: 'attached' });
    const connect = page.getByRole('button', { name: 'Connect', exact: true });
    if (await connect.isDisabled()) {
      const why = await page.locator('[data-testid=engine-missing], [data-testid=serial-unavailable], [data-testid=message]').allTextContents();
      assert.fail(`the Connect button is disabled; the page says: ${why.filter(Boolean).join(' / ') || 'nothing'}`);
    }
    await connect.click();
    await page.waitForFunction(() => window.__fakeSerial.isOpen && window.__fakeSerial.readerLocked, null, { timeout: 10_000 });
    const opened = await page.evaluate(() => ({ n: window.__fakeSerial.opened, baud: window.__fakeSerial.baudRate, buffer: window.__fakeSerial.bufferSize }));
    assert.equal(opened.n, 1);
    assert.equal(opened.baud, 115200, 'the port opens at the selected baud rate');
    assert.ok(opened.buffer > 255, `the port opens with a buffer larger than the 255-byte default (got ${opened.buffer})`);
    await waitForText(page.getByTestId('connection'), /connected/i);

    // The first line arrives in two pieces: lines are assembled across chunks.
    const [first, ...rest] = LINES;
    await page.evaluate((s) => window.__fakeSerial.push(s), first.slice(0, 9));
    await page.evaluate((s) => window.__fakeSerial.push(s), first.slice(9));
    await page.evaluate((s) => window.__fakeSerial.push(s), rest.join(''));
    const bytes = LINES.join('').length;
    await waitForText(page.getByTestId('lines'), String(LINES.length));
    await waitForText(page.getByTestId('bytes'), new RegExp(`^${bytes}\\s*B$`));
    await waitForText(page.getByTestId('rejected'), '0');
    // One sample each for sensors 0, 1, 2; nothing yet from 3, 4, 5.
    for (const k of [0, 1, 2]) await waitForText(page.getByTestId(`samples-${k}`), '1');
    for (const k of [3, 4, 5]) await waitForText(page.getByTestId(`samples-${k}`), '0');

    // A line that is not the protocol is counted as rejected, not fatal.
    await page.evaluate(() => window.__fakeSerial.push('hello from the bootloader\n'));
    await waitForText(page.getByTestId('rejected'), '1');
    await waitForText(page.getByTestId('lines'), String(LINES.length + 1));

    // Disconnect releases the reader before closing, as close() requires.
    await page.getByRole('button', { name: 'Disconnect', exact: true }).click();
    await page.waitForFunction(() => window.__fakeSerial.closed === 1 && !window.__fakeSerial.isOpen, null, { timeout: 10_000 });
    await waitForText(page.getByTestId('connection'), /disconnected|not connected|closed/i);
    assertNoErrors(assert, errors);
  });
}

test('dist/ over HTTP: connect the rod, stream a few lines, see them counted', { timeout: 60_000 }, (t) => connectAndCount(t, 'serial http', server.url));

// The single file bundles the same modules: its serial path must work as well.
test('dist/rodcal.html over file://: connect the rod, stream a few lines, see them counted', { timeout: 60_000 }, (t) =>
  connectAndCount(t, 'serial file', pathToFileURL(path.join(DIST, 'rodcal.html')).href),
);
