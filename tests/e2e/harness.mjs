// The harness of the page tests (node --test tests/e2e/): a static server for
// dist/ on a free loopback port, a fresh headless Chromium per test (its own
// temporary profile), the fake Web Serial installed as an init script, every
// console error and request recorded, and a screenshot of each test in
// test-results/.
//
//   import { serveDist, openPage, DIST } from './harness.mjs';
//   const server = await serveDist();            // once per file; server.url, server.close()
//   await openPage(t, 'name', async ({ page, errors, requests }) => { ... });

import { spawn } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

export const ROOT = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..', '..');
export const DIST = path.join(ROOT, 'dist');
export const RESULTS = path.join(ROOT, 'test-results');
export const FAKE_SERIAL = path.join(ROOT, 'tests', 'e2e', 'fake-serial.js');
export const CHROMIUM = process.env.CHROMIUM || '/usr/bin/chromium';

/** The flags of shared/TOOLCHAIN.md (root, no GPU, no phoning home), and no QUIC. */
export const CHROMIUM_ARGS = [
  '--headless=new',
  '--no-sandbox',
  '--disable-gpu',
  '--disable-dev-shm-usage',
  '--disable-background-networking',
  '--disable-component-update',
  '--disable-sync',
  '--no-first-run',
  '--disable-quic',
];

/**
 * A headless Chromium for the benchmarks (playwright-core's `launch`): the
 * page tests' browser and flags, `extraArgs` after them.
 */
export function launchChromium(extraArgs = []) {
  return chromium.launch({ executablePath: CHROMIUM, headless: true, args: [...CHROMIUM_ARGS, ...extraArgs] });
}

/** The crate version from Cargo.toml (the workspace's, which the core and the wasm crate share), which the page must show. */
export function crateVersion() {
  const toml = fs.readFileSync(path.join(ROOT, 'Cargo.toml'), 'utf8');
  const pkg = toml.split(/^\[/m).find((s) => s.startsWith('workspace.package]')) ?? '';
  const m = pkg.match(/^version\s*=\s*"([^"]+)"/m);
  if (!m) throw new Error('Cargo.toml: no [workspace.package] version');
  return m[1];
}

/**
 * Starts scripts/serve.mjs on dist/ at a free port of 127.0.0.1 (PORT=0) and
 * resolves once it prints its URL. `close()` stops it.
 */
export async function serveDist(dir = DIST) {
  if (!fs.existsSync(path.join(dir, 'index.html'))) throw new Error(`${dir}/index.html is missing: run \`make dist\` first`);
  const child = spawn(process.execPath, [path.join(ROOT, 'scripts', 'serve.mjs'), dir], {
    env: { ...process.env, PORT: '0', HOST: '127.0.0.1' },
    stdio: ['ignore', 'pipe', 'pipe'],
  });
  let output = '';
  const url = await new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`serve.mjs printed no URL within 10 s:\n${output}`)), 10_000);
    const onData = (chunk) => {
      output += chunk;
      const m = output.match(/http:\/\/localhost:(\d+)\//);
      if (m) {
        clearTimeout(timer);
        // 127.0.0.1 rather than localhost: the server listens on IPv4 only.
        resolve(`http://127.0.0.1:${m[1]}/`);
      }
    };
    child.stdout.on('data', onData);
    child.stderr.on('data', onData);
    child.on('exit', (code) => {
      clearTimeout(timer);
      reject(new Error(`serve.mjs exited with ${code}:\n${output}`));
    });
  });
  return {
    url,
    close: () =>
      new Promise((resolve) => {
        if (child.exitCode !== null) return resolve();
        child.once('exit', () => resolve());
        child.kill('SIGTERM');
      }),
  };
}

/** A file name for a test's screenshot: letters, digits and dashes. */
const slug = (name) => name.toLowerCase().replace(/[^a-z0-9]+/g, '-').replace(/^-|-$/g, '');

/**
 * Runs `body` with a fresh browser: a persistent context on a new temporary
 * profile (so no test sees another's storage or service worker), the fake
 * serial port installed, and recorders for console errors, uncaught page
 * errors, failed requests and every request URL. A screenshot is written to
 * test-results/<name>.png when the body ends, passed or failed.
 *
 * body receives { context, page, errors, warnings, requests, screenshot(label) }.
 */
export async function openPage(t, name, body, { fakeSerial = true, viewport = { width: 1280, height: 900 } } = {}) {
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), 'rodcal-e2e-'));
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: CHROMIUM,
    headless: true,
    args: CHROMIUM_ARGS,
    viewport,
  });
  const errors = [];
  const warnings = [];
  const requests = [];
  context.on('request', (request) => requests.push(request.url()));
  context.on('requestfailed', (request) => {
    // A download or a navigation the test itself aborts is not the page's fault.
    if (request.failure()?.errorText !== 'net::ERR_ABORTED') errors.push(`request failed: ${request.url()} ${request.failure()?.errorText}`);
  });
  context.on('weberror', (e) => errors.push(`uncaught: ${e.error().stack ?? e.error()}`));
  if (fakeSerial) await context.addInitScript({ path: FAKE_SERIAL });

  const watch = (page) => {
    page.on('console', (msg) => {
      const where = msg.location()?.url ? ` (${msg.location().url}:${msg.location().lineNumber})` : '';
      if (msg.type() === 'error') errors.push(`console.error: ${msg.text()}${where}`);
      else if (msg.type() === 'warning') warnings.push(`console.warn: ${msg.text()}${where}`);
    });
  };
  context.pages().forEach(watch);
  context.on('page', watch);
  const page = context.pages()[0] ?? (await context.newPage());

  fs.mkdirSync(RESULTS, { recursive: true });
  const screenshot = (label = '') => page.screenshot({ path: path.join(RESULTS, `${slug(name)}${label ? `-${slug(label)}` : ''}.png`), fullPage: true });
  try {
    await body({ context, page, errors, warnings, requests, screenshot });
  } finally {
    await screenshot().catch((e) => t.diagnostic(`screenshot failed: ${e.message}`));
    if (warnings.length) t.diagnostic(`console warnings:\n${warnings.join('\n')}`);
    await context.close();
    fs.rmSync(profile, { recursive: true, force: true });
  }
}

/** Fails with every recorded error when there is any. */
export function assertNoErrors(assert, errors) {
  assert.deepEqual(errors, [], `the page reported errors:\n${errors.join('\n')}`);
}

/**
 * Waits until the locator's text (trimmed) equals `expected` (a string) or
 * matches it (a RegExp), and fails naming what it showed instead.
 */
export async function waitForText(locator, expected, { timeout = 15_000 } = {}) {
  const matches = (text) => (expected instanceof RegExp ? expected.test(text) : text === expected);
  const deadline = Date.now() + timeout;
  let text = null;
  for (;;) {
    text = (await locator.first().textContent({ timeout: Math.max(1, deadline - Date.now()) }).catch(() => null))?.trim() ?? null;
    if (text !== null && matches(text)) return text;
    if (Date.now() > deadline) throw new Error(`${locator} shows ${JSON.stringify(text)}, expected ${expected}`);
    await new Promise((resolve) => setTimeout(resolve, 100));
  }
}
