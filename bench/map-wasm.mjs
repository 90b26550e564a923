#!/usr/bin/env node
// The field map's fits in wasm for `make bench` (bench/README.md): the shipped
// module (dist/pkg) in Node's V8, the engine Chromium runs, on the samples
// `bench_map data` wrote, with the hyperparameters `bench_map fit` found.
//
//   node bench/map-wasm.mjs WORK PKG_DIR N  -> one JSON object on stdout

import fs from 'node:fs';
import path from 'node:path';
import { pathToFileURL } from 'node:url';

const [work, pkg, nArg] = process.argv.slice(2);
const n = Number(nArg);
const mod = await import(pathToFileURL(path.resolve(pkg, 'rodcal.js')).href);
await mod.default({ module_or_path: fs.readFileSync(path.resolve(pkg, 'rodcal_bg.wasm')) });
const buf = fs.readFileSync(path.join(work, `map_${n}.f64`));
const samples = new Float64Array(buf.buffer, buf.byteOffset, buf.byteLength / 8);
const fit = JSON.parse(fs.readFileSync(path.join(work, `map_fit_${n}.json`), 'utf8'));
const time = (f) => {
  const t = performance.now();
  const r = f();
  return [r, (performance.now() - t) / 1000];
};
const runs = n >= 100000 ? 2 : 3;
let full = Infinity;
let fixed = Infinity;
let hyper = null;
for (let k = 0; k < runs; k++) {
  const [m, t] = time(() => mod.FieldMap.fit(samples, { basis: fit.basis }));
  full = Math.min(full, t);
  hyper = m.summary().models[0].hyperparameters;
  m.free();
}
for (let k = 0; k < runs; k++) {
  const [m, t] = time(() => mod.FieldMap.fitFixed(samples, fit.hyper, { basis: fit.basis }));
  fixed = Math.min(fixed, t);
  m.free();
}
console.log(JSON.stringify({ n, basis: fit.basis, full_s: full, fixed_s: fixed, hyper }));
