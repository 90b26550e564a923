#!/usr/bin/env node
// Two builds of the wasm module side by side in one headless Chromium page:
// the calls the page makes per frame and per refresh, on one streamed rod
// (100 poses, seed 5), timed in alternation. On this shared 2-core machine
// the absolute time of a call follows the machine's pace (a factor of two
// between runs an hour apart); the ratio of two builds timed in the same
// minutes does not, so this is how a change to the module is shown faster.
//
//   node bench/ab-page.mjs OLD_PKG_DIR NEW_PKG_DIR
//
// Each directory holds a wasm-bindgen output (rodcal.js, rodcal_bg.wasm),
// e.g. a copy of www/pkg/ before a change, and www/pkg/ after it.

import fs from 'node:fs';
import path from 'node:path';
import { launchChromium } from '../tests/e2e/harness.mjs';

const [oldDir, newDir] = process.argv.slice(2).map((d) => d && path.resolve(d));
if (!oldDir || !newDir) {
  console.error('usage: node bench/ab-page.mjs OLD_PKG_DIR NEW_PKG_DIR');
  process.exit(2);
}
const dirs = { old: oldDir, new: newDir };
const browser = await launchChromium();
const context = await browser.newContext();
await context.route('http://ab.test/**', (route) => {
  const u = new URL(route.request().url());
  if (u.pathname === '/') return route.fulfill({ status: 200, contentType: 'text/html', body: '<!doctype html><title>rodcal A/B</title>' });
  const [, which, file] = u.pathname.split('/');
  if (!dirs[which] || !['rodcal.js', 'rodcal_bg.wasm'].includes(file)) return route.fulfill({ status: 404, body: '' });
  const body = fs.readFileSync(path.join(dirs[which], file));
  return route.fulfill({ status: 200, contentType: file.endsWith('.wasm') ? 'application/wasm' : 'text/javascript', body });
});
const page = await context.newPage();
await page.goto('http://ab.test/');
const rows = await page.evaluate(async () => {
  const engines = {};
  for (const which of ['old', 'new']) {
    const m = await import(`/${which}/rodcal.js`);
    await m.default({ module_or_path: `/${which}/rodcal_bg.wasm` });
    const sim = new m.Simulator({ seed: 5, poses: 100 });
    const e = new m.Engine();
    while (!sim.done()) e.feed(sim.next(10_000));
    e.finish();
    sim.free();
    engines[which] = e;
  }
  // Median over 9 samples of `reps` calls each.
  const per = (f, reps) => {
    const t = [];
    for (let s = 0; s < 9; s++) {
      const t0 = performance.now();
      for (let i = 0; i < reps; i++) f();
      t.push((performance.now() - t0) / reps);
    }
    return t.sort((a, b) => a - b)[4];
  };
  const calls = {
    'report(0)': [(e) => e.report(0), 20],
    'reportJson(0)': [(e) => e.reportJson(0), 10],
    'poses()': [(e) => e.poses(), 20],
    'coverage(0)': [(e) => e.coverage(0), 20],
    'live()': [(e) => e.live(), 500],
    'stats()': [(e) => e.stats(), 2000],
  };
  const out = [];
  for (const [name, [f, reps]] of Object.entries(calls)) {
    const t = { old: [], new: [] };
    // Six rounds, the two builds in turn.
    for (let round = 0; round < 6; round++) for (const which of round % 2 ? ['new', 'old'] : ['old', 'new']) t[which].push(per(() => f(engines[which]), reps));
    const med = (v) => [...v].sort((a, b) => a - b)[v.length >> 1];
    out.push({ call: name, old_ms: med(t.old), new_ms: med(t.new), ratio: med(t.new) / med(t.old) });
  }
  return out;
});
await browser.close();
for (const r of rows) console.log(`${r.call.padEnd(14)} old ${r.old_ms.toFixed(4)} ms  new ${r.new_ms.toFixed(4)} ms  new/old ${r.ratio.toFixed(2)}`);
