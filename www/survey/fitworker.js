// The survey's fit worker: a module worker that loads the page's wasm module
// and runs FitJob (fitjob.js) off the main thread, so a refit of thousands of
// points never blocks the page's input. Made by fitter.js; scripts/build.mjs
// bundles it into dist/survey/fitworker.js with the wasm-bindgen glue left
// external (dist/pkg/rodcal.js, as for the page).
//
// Messages in: {type: 'init', module} (the page's compiled WebAssembly.Module,
// or null: the worker fetches pkg/rodcal_bg.wasm itself), then the requests
// of fitjob.js's runJob ({type: 'fit' | 'grid' | 'profile' | 'reset' |
// 'document' | 'gridCsv' | 'earlier' | 'compare', id, ...}), one at a time
// in the order they came. Out: {id, result} for each, or {id, error}; {type: 'ready'} once
// the wasm is instantiated, {type: 'failed', error} if it cannot be.
//
// May import: ../pkg/rodcal.js and ./fitjob.js (with what it imports) only.

import init, * as rodcal from '../pkg/rodcal.js';
import { FitJob, runJob } from './fitjob.js';

let job = null;
let ready = null;

/** Typed arrays in a result, handed over instead of copied. */
function transfers(result) {
  const out = [];
  const walk = (v) => {
    if (ArrayBuffer.isView(v)) out.push(v.buffer);
    else if (v && typeof v === 'object') for (const x of Object.values(v)) walk(x);
  };
  walk(result);
  return out;
}

/** The requests, run one after another: an asynchronous one (reading a file) must not let the next overtake it. */
let queue = Promise.resolve();

self.onmessage = (e) => {
  const m = e.data;
  if (m.type === 'init') {
    ready = init(m.module ? { module_or_path: m.module } : undefined).then(() => {
      job = new FitJob(rodcal);
      self.postMessage({ type: 'ready' });
    });
    ready.catch((err) => self.postMessage({ type: 'failed', error: err?.message ?? String(err) }));
    return;
  }
  queue = queue.then(async () => {
    try {
      await ready;
      const result = (await runJob(job, m)) ?? null;
      self.postMessage({ id: m.id, result }, transfers(result));
    } catch (err) {
      self.postMessage({ id: m.id, error: err?.message ?? String(err) });
    }
  });
};
