// Hostile files through "Import recording", and the page's security: the CSP
// on every served file and enforced, no request off the origin, and no text
// from a device or a file in an HTML sink (at run time and in the source).
import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import crypto from 'node:crypto';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { after, before, test } from 'node:test';
import { pathToFileURL } from 'node:url';
import { DIST, ROOT, assertNoErrors, openPage, serveDist, waitForText } from './harness.mjs';
import { CASES, assertRunners, connect, installRig, num, pushSimTo, pushText, ready, seededBytes, waitNum, waitPoses } from './faults-helpers.mjs';

let server;
let tmp;
before(async () => {
  server = await serveDist();
  tmp = fs.mkdtempSync(path.join(os.tmpdir(), 'rodcal-hostile-'));
});
after(async () => {
  await server?.close();
  if (tmp) fs.rmSync(tmp, { recursive: true, force: true });
});

// ------------------------------------------------------------- recorders

/**
 * An init script: every call of an HTML sink (innerHTML, outerHTML,
 * insertAdjacentHTML, document.write, createContextualFragment, DOMParser,
 * setHTMLUnsafe, srcdoc) goes to window.__sinks with its text; every element
 * added to the document, and every attribute set, to window.__added; CSP
 * violations to window.__csp; window.alert and friends to window.__dialogs.
 */
const RECORDER = () => {
  const sinks = [];
  const added = [];
  const csp = [];
  const dialogs = [];
  Object.assign(window, { __sinks: sinks, __added: added, __csp: csp, __dialogs: dialogs });
  const rec = (api, v) => sinks.push({ api, value: String(v).slice(0, 500) });
  const setter = (proto, prop) => {
    const d = proto && Object.getOwnPropertyDescriptor(proto, prop);
    if (!d?.set) return;
    Object.defineProperty(proto, prop, {
      ...d,
      set(v) {
        rec(prop, v);
        d.set.call(this, v);
      },
    });
  };
  const method = (owner, name, arg) => {
    const f = owner?.[name];
    if (typeof f !== 'function') return;
    owner[name] = function (...a) {
      rec(name, a[arg]);
      return f.apply(this, a);
    };
  };
  setter(Element.prototype, 'innerHTML');
  setter(Element.prototype, 'outerHTML');
  setter(ShadowRoot.prototype, 'innerHTML');
  setter(HTMLIFrameElement.prototype, 'srcdoc');
  method(Element.prototype, 'insertAdjacentHTML', 1);
  method(Element.prototype, 'setHTMLUnsafe', 0);
  method(ShadowRoot.prototype, 'setHTMLUnsafe', 0);
  method(Document.prototype, 'write', 0);
  method(Document.prototype, 'writeln', 0);
  method(Document, 'parseHTMLUnsafe', 0);
  method(Range.prototype, 'createContextualFragment', 0);
  method(DOMParser.prototype, 'parseFromString', 0);
  for (const name of ['alert', 'confirm', 'prompt']) {
    window[name] = (...a) => {
      dialogs.push([name, ...a].join(' '));
    };
  }
  const describe = (n) => ({ tag: n.tagName, attrs: [...n.attributes].map((a) => `${a.name}=${a.value}`) });
  // From the end of parsing on: what the parser builds is index.html itself.
  const observer = new MutationObserver((records) => {
    for (const r of records) {
      if (r.type === 'attributes') added.push({ tag: r.target.tagName, attrs: [`${r.attributeName}=${r.target.getAttribute(r.attributeName)}`] });
      for (const n of r.addedNodes) {
        if (n.nodeType !== 1) continue;
        added.push(describe(n));
        for (const d of n.querySelectorAll('*')) added.push(describe(d));
      }
    }
  });
  document.addEventListener('DOMContentLoaded', () => observer.observe(document, { childList: true, subtree: true, attributes: true }));
  document.addEventListener('securitypolicyviolation', (e) => csp.push(`${e.violatedDirective} ${e.blockedURI}`));
};

/** Hostile text carries this mark, so the checks can find it wherever it went. */
const MARK = 'PWN';
const HOSTILE = /PWN|<img|<script|onerror|javascript:/i;

/** What the recorders saw of hostile text: must all be empty. */
async function hostileTraces(page) {
  return page.evaluate(
    ({ source }) => {
      const re = new RegExp(source, 'i');
      return {
        sinks: window.__sinks.filter((c) => re.test(c.value)),
        // Elements that run or load something, handler attributes, and
        // hostile text in an attribute that is a URL or a style. (Hostile
        // text in a data-, aria- or title attribute is text, as in a node.)
        elements: window.__added.filter(
          (e) =>
            ['SCRIPT', 'IFRAME', 'FRAME', 'OBJECT', 'EMBED', 'BASE', 'META', 'LINK'].includes(e.tag) ||
            e.attrs.some((a) => {
              const [name, ...rest] = a.split('=');
              return /^on/i.test(name) || re.test(name) || (/^(src|srcset|href|xlink:href|srcdoc|style|action|formaction|poster|background)$/i.test(name) && re.test(rest.join('=')));
            }),
        ),
        dialogs: window.__dialogs,
        pwned: window.__pwned ?? null,
        csp: window.__csp,
      };
    },
    { source: HOSTILE.source },
  );
}

async function assertNoHostileTraces(assert_, page) {
  const traces = await hostileTraces(page);
  assert_.deepEqual(traces, { sinks: [], elements: [], dialogs: [], pwned: null, csp: [] }, 'device or file text reached the DOM as markup');
}

// ------------------------------------------------------------------ files

/** A recording that is good data wrapped in markup: comments, a bad header, the file name. */
function hostileRecording(simText) {
  return [
    `# <img src=x onerror="window.__pwned=1;alert(1)">${MARK}-comment`,
    `# <script>window.__pwned=2</script>${MARK}-comment-2`,
    `t_ms,<script>window.__pwned=3</script>${MARK},ax,ay,az`,
    `<b onmouseover="window.__pwned=4">${MARK}-line</b>,1,2,3`,
    simText,
  ].join('\n');
}

const HOSTILE_NAME = `<img src=x onerror="window.__pwned=5">${MARK}.csv`;

/** The simulated rod's first `ms` as text (the page's own Simulator). */
const simText = (page, ms) =>
  page.evaluate(async (t) => {
    const m = await import('./pkg/rodcal.js');
    const sim = new m.Simulator({ seed: 2 });
    const text = new TextDecoder().decode(sim.next(t));
    sim.free();
    return text;
  }, ms);

async function importBuffer(page, name, buffer, mimeType = 'text/csv') {
  await page.getByLabel('Import recording').setInputFiles({ name, mimeType, buffer });
}

/**
 * Waits for the end of an import (the message names the file) and for the
 * counters to show its lines; returns the message.
 */
async function imported(page, name) {
  await page.locator('#import-progress').waitFor({ state: 'hidden', timeout: 20_000 });
  const msg = await waitForText(page.getByTestId('message'), new RegExp(`Imported ${name.replace(/[.*+?^${}()|[\]\\]/g, '\\$&')}`));
  const lines = msg.match(/: ([\d\u2009 ]+) lines/)?.[1];
  assert.ok(lines, `the message gives no line count: ${msg}`);
  await waitNum(page, 'lines', Number(lines.replace(/\D/g, '')));
  return msg;
}

/** A sparse file of NUL bytes (truncate), in the test's temporary folder. */
function sparse(name, size) {
  const file = path.join(tmp, name);
  execFileSync('truncate', ['-s', size, file]);
  return file;
}

const FILES = {
  'html-in-recording': (t) =>
    openPage(t, 'file html in recording', async ({ context, page, errors }) => {
      await context.addInitScript(RECORDER);
      await ready(page, server.url);
      const text = hostileRecording(await simText(page, 40_000));
      await importBuffer(page, HOSTILE_NAME, Buffer.from(text));
      const msg = await imported(page, HOSTILE_NAME);
      // The good data in it is read: the markup lines are only rejected or skipped.
      assert.match(msg, /, 7 poses\./);
      await waitPoses(page, 7);
      await page.locator('[data-testid=results] table.matrix').first().waitFor();
      // The name is shown, as text: the message holds no element.
      assert.ok(msg.includes(HOSTILE_NAME), msg);
      assert.equal(await page.getByTestId('message').locator('*').count(), 0);
      assert.equal(await page.locator('img[src=x]').count(), 0);
      await assertNoHostileTraces(assert, page);
      assertNoErrors(assert, errors);
    }),

  'one-gigabyte': (t) =>
    openPage(t, 'file one gigabyte', async ({ page, errors }) => {
      await ready(page, server.url);
      const file = sparse('one-gigabyte.csv', '1G');
      await page.evaluate(() => {
        window.__frames = 0;
        const tick = () => {
          window.__frames++;
          requestAnimationFrame(tick);
        };
        requestAnimationFrame(tick);
      });
      await page.getByLabel('Import recording').setInputFiles(file);
      await page.locator('#import-progress').waitFor({ state: 'visible' });
      const bar = page.getByTestId('import-progress');
      const progress = () => bar.evaluate((b) => b.value);
      // The bar moves.
      const seen = [];
      for (let i = 0; i < 40 && seen.length < 3; i++) {
        const v = await bar.evaluate((b) => b.value);
        if (v > 0 && (seen.length === 0 || v > seen[seen.length - 1])) seen.push(v);
        await new Promise((r) => setTimeout(r, 100));
      }
      assert.ok(seen.length >= 3, `the progress bar advances (${seen.join(', ')})`);
      // The page answers clicks while it imports: Paper example draws its matrices.
      const frames = await page.evaluate(() => window.__frames);
      await page.getByRole('button', { name: 'Paper example' }).click();
      await page.getByTestId('paper-example').waitFor();
      assert.ok(await page.locator('#import-progress').isVisible(), 'the import was still going when the click was answered');
      assert.ok((await page.evaluate(() => window.__frames)) > frames, 'frames are drawn during the import');
      await page.getByRole('button', { name: 'Cancel import' }).click();
      await page.locator('#import-progress').waitFor({ state: 'hidden' });
      await waitForText(page.getByTestId('message'), /cancelled/i);
      const last = await progress();
      t.diagnostic(`1 GB import: progress ${seen.map((v) => v.toFixed(3)).join(' → ')}, cancelled at ${(last * 100).toFixed(1)} %`);
      assert.equal(await num(page, 'pose-count'), 0);
      assert.equal(await page.locator('[data-testid=results] table.matrix').count() > 0, true, 'the paper example is still shown');
      assertNoErrors(assert, errors);
    }),

  'over-limit': (t) =>
    openPage(t, 'file over limit', async ({ page, errors }) => {
      await ready(page, server.url);
      await page.getByLabel('Import recording').setInputFiles(sparse('three-gigabytes.csv', '3G'));
      // Refused before a byte is read, with what to do instead.
      await waitForText(page.getByTestId('message'), /three-gigabytes\.csv.*over 2 GB.*rodcal solve/);
      assert.equal(await page.getByTestId('message').getAttribute('data-level'), 'error');
      assert.equal(await page.locator('#import-progress').isVisible(), false);
      assert.equal(await num(page, 'bytes'), 0);
      assertNoErrors(assert, errors);
    }),

  'json-wrong-types': (t) =>
    openPage(t, 'file json wrong types', async ({ context, page, errors }) => {
      await context.addInitScript(RECORDER);
      await ready(page, server.url);
      const report = {
        schema: 'rodcal.report/1',
        generator: `<script>window.__pwned=1</script>${MARK}`,
        reference: 'zero',
        poses: '13',
        sensors: [
          { sensor: `<b>${MARK}</b>`, magnetometer: { matrix: [['1', '0', '0'], [null, {}, []], 'x'], det: 'one', pass: 'yes' } },
          'not a sensor',
          42,
        ],
        warnings: [{ code: `<img src=x onerror="window.__pwned=2">${MARK}`, message: { html: '<i>x</i>' } }],
        homogeneity: { verdict: ['homogeneous'], sensors: 'all' },
        intrinsic: { sensor: 1 },
      };
      const name = 'rodcal-report.json';
      await importBuffer(page, name, Buffer.from(JSON.stringify(report, null, 2)), 'application/json');
      const msg = await imported(page, name);
      // Refused as data: every line rejected, no pose, no result.
      const lines = await num(page, 'lines');
      assert.ok(lines >= 20, msg);
      assert.equal(await num(page, 'rejected'), lines, 'every line is rejected');
      assert.equal(await num(page, 'pose-count'), 0);
      assert.equal(await page.locator('[data-testid=results] table.matrix').count(), 0);
      await page.getByText(/most lines received were rejected/i).first().waitFor();
      await assertNoHostileTraces(assert, page);
      assertNoErrors(assert, errors);
    }),

  'binary-file': (t) =>
    openPage(t, 'file binary', async ({ page, errors }) => {
      await ready(page, server.url);
      await importBuffer(page, 'firmware.bin', Buffer.from(seededBytes(3, 256 * 1024)), 'application/octet-stream');
      await imported(page, 'firmware.bin');
      assert.equal(await num(page, 'pose-count'), 0);
      assert.ok((await num(page, 'rejected')) > 500);
      await page.getByText(/not text: check the baud rate/i).first().waitFor();
      assert.equal(await page.locator('[data-testid=results] table.matrix').count(), 0);
      assertNoErrors(assert, errors);
    }),

  'empty-file': (t) =>
    openPage(t, 'file empty', async ({ page, errors }) => {
      await ready(page, server.url);
      await importBuffer(page, 'empty.csv', Buffer.alloc(0));
      const msg = await imported(page, 'empty.csv');
      assert.match(msg, /0 lines.*0 poses/);
      assert.equal(await num(page, 'lines'), 0);
      assert.equal(await page.locator('[data-testid=results] table.matrix').count(), 0);
      assertNoErrors(assert, errors);
    }),
};

assertRunners('files', FILES);
for (const c of CASES.files) {
  test(`hostile file: ${c.title}`, { timeout: 60_000, todo: c.todo }, (t) => FILES[c.id](t));
}

// --------------------------------------------------------------- security

/** A policy as {directive: [sources]}. */
function parseCsp(text) {
  return Object.fromEntries(
    text
      .split(';')
      .map((d) => d.trim().split(/\s+/))
      .filter((d) => d[0])
      .map(([name, ...sources]) => [name.toLowerCase(), sources]),
  );
}

/** What every policy of the site must say. */
function checkPolicy(where, text) {
  const p = parseCsp(text);
  const all = Object.values(p).flat();
  assert.ok(!all.includes("'unsafe-eval'"), `${where}: 'unsafe-eval'`);
  assert.ok(!all.includes("'unsafe-inline'"), `${where}: 'unsafe-inline'`);
  assert.ok(!all.some((s) => s === '*' || /^(https?|wss?|ftp):/.test(s) || /^[a-z0-9.-]+\.[a-z]{2,}/i.test(s)), `${where}: a source outside the origin: ${text}`);
  assert.ok(p['default-src'], `${where}: no default-src`);
  assert.ok(p['script-src']?.includes("'wasm-unsafe-eval'"), `${where}: script-src lacks 'wasm-unsafe-eval'`);
  assert.deepEqual(p['object-src'], ["'none'"], `${where}: object-src`);
  assert.deepEqual(p['base-uri'], ["'none'"], `${where}: base-uri`);
  for (const d of ['connect-src', 'default-src']) assert.ok(p[d].every((s) => s === "'self'" || s === "'none'"), `${where}: ${d} ${p[d]}`);
  return p;
}

const listDist = (dir = DIST) =>
  fs.readdirSync(dir, { withFileTypes: true }).flatMap((e) => (e.isDirectory() ? listDist(path.join(dir, e.name)) : [path.join(dir, e.name)]));

const metaCspOf = (html) => html.match(/<meta\s+http-equiv="Content-Security-Policy"\s+content="([^"]*)"/i)?.[1] ?? null;

/** The <style> bodies of an HTML text. */
const inlineStyles = (html) => [...html.matchAll(/<style\b[^>]*>([\s\S]*?)<\/style\s*>/gi)].map((m) => m[1]);

/** The inline <script> bodies of an HTML text (a script with src= has none). */
const inlineScripts = (html) => [...html.matchAll(/<script\b([^>]*)>([\s\S]*?)<\/script\s*>/gi)].filter((m) => !/\bsrc\s*=/.test(m[1])).map((m) => m[2]);

/** The JS source as code: comment lines and trailing comments dropped. */
function codeOnly(src) {
  return src
    .replace(/\/\*[\s\S]*?\*\//g, (c) => c.replace(/[^\n]/g, ' '))
    .split('\n')
    .map((l) => (/^\s*\/\//.test(l) ? '' : l.replace(/\s\/\/\s.*$/, '')));
}

/** HTML sinks and string-to-code calls, as uses in code. */
const SINK_PATTERNS = [
  /\.\s*(innerHTML|outerHTML)\b/,
  /\[\s*['"`](innerHTML|outerHTML)['"`]\s*\]/,
  /\binsertAdjacentHTML\b/,
  /\bdocument\s*\.\s*(write|writeln)\b/,
  /\bcreateContextualFragment\b/,
  /\bDOMParser\b/,
  /\b(setHTMLUnsafe|parseHTMLUnsafe)\b/,
  /\.\s*srcdoc\b/,
  /(^|[^.\w])eval\s*\(/,
  /\bnew\s+Function\s*\(/,
  /\bset(Timeout|Interval)\s*\(\s*['"`]/,
];

/**
 * Uses of those that are there on purpose, each with why it is safe:
 * {file (relative to the repository), pattern source, why}. None today.
 */
const JUSTIFIED = [];

const SECURITY = {
  'csp-served': async () => {
    const files = listDist();
    assert.ok(files.length > 5);
    for (const file of files) {
      const rel = path.relative(DIST, file).split(path.sep).join('/');
      const res = await fetch(new URL(rel, server.url));
      assert.equal(res.status, 200, rel);
      const header = res.headers.get('content-security-policy');
      assert.ok(header, `${rel} is served with no CSP header`);
      checkPolicy(`${rel} (header)`, header);
      if (!rel.endsWith('.html')) continue;
      const html = await res.text();
      const meta = metaCspOf(html);
      assert.ok(meta, `${rel} has no CSP meta tag`);
      assert.equal(header, meta, `${rel}: the header and the meta tag differ`);
      checkPolicy(`${rel} (meta)`, meta);
      assert.doesNotMatch(html, /\son[a-z]+\s*=/i, `${rel}: an inline event handler attribute`);
      assert.doesNotMatch(html, /javascript:/i, `${rel}: a javascript: URL`);
      // The single file's scripts are all inline; the served page has one,
      // the start script (www/boot.js). Each is allowed by its hash only,
      // and the policy allows no other inline script.
      const inline = inlineScripts(html);
      const allowed = parseCsp(meta)['script-src'];
      assert.ok(inline.length > 0, `${rel}: no inline start script`);
      if (rel !== 'rodcal.html') assert.equal(inline.length, 1, `${rel}: inline scripts other than the start script`);
      const hashes = inline.map((body) => `'sha256-${crypto.createHash('sha256').update(body, 'utf8').digest('base64')}'`);
      for (const hash of hashes) assert.ok(allowed.includes(hash), `${rel}: an inline script not allowed by hash ${hash}`);
      assert.deepEqual(
        allowed.filter((v) => v.startsWith("'sha256-")).sort(),
        [...hashes].sort(),
        `${rel}: the policy allows a hash no script of the page has`,
      );
      // Its styles: the served page holds its stylesheet (www/style.css) in
      // one <style>, the single file too; each allowed by its hash only.
      const styles = inlineStyles(html);
      const styleAllowed = parseCsp(meta)['style-src'];
      if (rel !== 'rodcal.html') assert.equal(styles.length, 1, `${rel}: inline stylesheets other than the page's own`);
      const styleHashes = styles.map((body) => `'sha256-${crypto.createHash('sha256').update(body, 'utf8').digest('base64')}'`);
      for (const hash of styleHashes) assert.ok(styleAllowed.includes(hash), `${rel}: an inline stylesheet not allowed by hash ${hash}`);
      assert.deepEqual(styleAllowed.filter((v) => v.startsWith("'sha256-")).sort(), [...new Set(styleHashes)].sort(), `${rel}: the policy allows a style hash no stylesheet of the page has`);
      assert.doesNotMatch(html.replace(/<script\b[^>]*>[\s\S]*?<\/script\s*>/gi, ''), /\sstyle\s*=/i, `${rel}: a style="" attribute (the CSP blocks it)`);
    }
  },

  'csp-enforced': (t) =>
    openPage(t, 'security csp enforced', async ({ context, page, errors }) => {
      await context.addInitScript(RECORDER);
      // The probe runs in a timer task of the page: code run by DevTools
      // itself (page.evaluate) is allowed to compile strings whatever the CSP.
      const probe = () =>
        new Promise((resolve) => setTimeout(() => {
          const out = {};
          try {
            out.eval = String(eval('1 + 1'));
          } catch (e) {
            out.eval = e.name;
          }
          try {
            out.fn = String(new Function('return 2')());
          } catch (e) {
            out.fn = e.name;
          }
          const s = document.createElement('script');
          s.textContent = 'window.__pwned = "inline"';
          document.body.append(s);
          const img = document.createElement('img');
          img.setAttribute('onerror', 'window.__pwned = "handler"');
          img.src = 'data:,not-an-image';
          document.body.append(img);
          setTimeout(() => {
            out.pwned = window.__pwned ?? null;
            s.remove();
            img.remove();
            resolve(out);
          }, 300);
        }, 0));
      const urls = [server.url, pathToFileURL(path.join(DIST, 'rodcal.html')).href];
      for (const url of urls) {
        await ready(page, url);
        const out = await page.evaluate(probe);
        assert.deepEqual(out, { eval: 'EvalError', fn: 'EvalError', pwned: null }, `${url}: the CSP let code from a string run`);
        const violations = await page.evaluate(() => window.__csp);
        assert.ok(violations.some((v) => v.startsWith('script-src')), `${url}: the refusals are CSP violations (${violations.join('; ')})`);
      }
      // The refusals are logged by Chromium as console errors; nothing else is.
      const other = errors.filter((e) => !/Content Security Policy|unsafe-eval|unsafe-inline/i.test(e));
      assertNoErrors(assert, other);
    }),

  'no-request-leaves': (t) =>
    openPage(t, 'security no request leaves', async ({ context, page, errors, requests }) => {
      await context.addInitScript(RECORDER);
      await ready(page, server.url);
      // A whole demo calibration (6 poses, 33 s of rod at 10x), its exports,
      // the paper example and a reload.
      await page.locator('#demo-settings summary').click();
      await page.getByRole('spinbutton', { name: 'Poses', exact: true }).fill('6');
      await page.getByTestId('demo-speed').selectOption('10');
      await page.getByRole('button', { name: 'Demo rod' }).click();
      await page.locator('[data-testid=connection][data-state=demo-done]').waitFor({ state: 'attached', timeout: 30_000 });
      await page.locator('[data-testid=results] table.matrix').first().waitFor();
      const poses = await num(page, 'pose-count');
      assert.equal(poses, 6, 'the demo calibration found its poses');
      for (const [button, file] of [
        ['Export report', 'rodcal-report.json'],
        ['Export CSV', 'rodcal-report.csv'],
        ['Export C header', 'rodcal_calibration.h'],
        ['Save recording', /^rodcal-recording-.*\.csv$/],
      ]) {
        const download = page.waitForEvent('download');
        await page.getByRole('button', { name: button }).click();
        const name = (await download).suggestedFilename();
        if (file instanceof RegExp) assert.match(name, file);
        else assert.equal(name, file);
      }
      await page.getByRole('button', { name: 'Paper example' }).click();
      await page.getByTestId('paper-example').waitFor();
      const csp = await page.evaluate(() => window.__csp);
      await page.reload();
      await page.locator('html[data-ready="1"]').waitFor({ state: 'attached' });
      await waitPoses(page, poses);
      await page.waitForLoadState('networkidle');
      const origin = new URL(server.url).origin;
      const outside = requests.filter((u) => !u.startsWith(`${origin}/`) && !u.startsWith('blob:') && !u.startsWith('data:'));
      t.diagnostic(`${requests.length} requests, all to ${origin} (or blob:/data:)`);
      assert.deepEqual(outside, [], 'requests left the origin');
      assert.deepEqual([...csp, ...(await page.evaluate(() => window.__csp))], [], 'CSP violations during the session');
      assertNoErrors(assert, errors);
    }),

  'no-html-sink-runtime': (t) =>
    openPage(t, 'security no html sink', async ({ context, page, errors }) => {
      await context.addInitScript(RECORDER);
      await ready(page, server.url);
      await installRig(page);
      await connect(page);
      // The device: markup in comments, a header, fields and sensor numbers, then good data.
      const hostile = [
        `# <img src=x onerror="window.__pwned=1">${MARK}-device`,
        `t_ms,sensor,<script>window.__pwned=2</script>${MARK},ay,az`,
        `<b onmouseover="window.__pwned=3">${MARK}</b>,1,2`,
        `100,<img src=x onerror="window.__pwned=4">${MARK},0,0,9.8,0,0,0,20,0,-44`,
        '',
      ].join('\n');
      await pushText(page, hostile);
      await pushSimTo(page, 40_000);
      await pushText(page, hostile.split('\n').slice(2).join('\n'));
      await pushSimTo(page, 46_000);
      await waitPoses(page, 8);
      await page.locator('[data-testid=results] table.matrix').first().waitFor();
      await page.getByRole('button', { name: 'Disconnect', exact: true }).click();
      // Then a file with markup, which asks to clear the session first.
      await page.getByLabel('Import recording').setInputFiles({ name: HOSTILE_NAME, mimeType: 'text/csv', buffer: Buffer.from(hostileRecording(await simText(page, 20_000))) });
      await page.getByRole('button', { name: 'Clear session' }).click();
      await imported(page, HOSTILE_NAME);
      await waitPoses(page, 4);
      const traces = await hostileTraces(page);
      const total = await page.evaluate(() => window.__sinks.length);
      t.diagnostic(`HTML sink calls in the whole session: ${total}; with device or file text: ${traces.sinks.length}`);
      await assertNoHostileTraces(assert, page);
      assertNoErrors(assert, errors);
    }),

  'no-html-sink-static': () => {
    // Every script of www/ and dist/, their subfolders (survey/, chunks/, pkg/) included.
    const scripts = (d) =>
      fs.existsSync(d) ? fs.readdirSync(d, { withFileTypes: true }).flatMap((e) => (e.isDirectory() ? scripts(path.join(d, e.name)) : /\.m?js$/.test(e.name) ? [path.join(d, e.name)] : [])) : [];
    const sources = [...scripts(path.join(ROOT, 'www')), ...scripts(DIST)];
    const texts = sources.map((f) => [path.relative(ROOT, f), fs.readFileSync(f, 'utf8')]);
    // The pages' inline scripts (the start script; the single file's bundled modules): scan them too.
    for (const page of ['index.html', 'rodcal.html']) {
      const file = path.join(DIST, page);
      if (fs.existsSync(file)) inlineScripts(fs.readFileSync(file, 'utf8')).forEach((s, i) => texts.push([`dist/${page} <script> ${i + 1}`, s]));
    }
    for (const f of ['www/app.js', 'www/survey/survey.js', 'dist/index.html <script> 1']) assert.ok(texts.some(([g]) => g === f), `${f} was scanned`);
    const found = [];
    for (const [file, text] of texts) {
      codeOnly(text).forEach((line, i) => {
        for (const re of SINK_PATTERNS) {
          if (!re.test(line)) continue;
          if (JUSTIFIED.some((j) => j.file === file && j.pattern === re.source)) continue;
          found.push(`${file}:${i + 1}: ${line.trim().slice(0, 120)}`);
        }
      });
    }
    assert.deepEqual(found, [], 'HTML sinks or string-to-code calls with no justification in JUSTIFIED');
  },
};

assertRunners('security', SECURITY);
for (const c of CASES.security) {
  test(`security: ${c.title}`, { timeout: 60_000, todo: c.todo }, (t) => SECURITY[c.id](t));
}
