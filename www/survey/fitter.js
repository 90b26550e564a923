// Where the survey's map is fitted: in a module worker (fitworker.js) when
// the page is served over http(s), so a refit of thousands of points never
// blocks the page; on the main thread otherwise. From file:// (the single
// file dist/rodcal.html) there is no worker: Chromium refuses to start a
// worker from a file: URL, and the single file has no script of its own to
// start one from, so there the fit runs on the main thread and a large
// survey's refit blocks the page while it runs (the page says so). A worker
// that fails to start also falls back to the main thread.
//
// Every request returns a promise of FitJob's plain result (fitjob.js);
// requests are answered in order.
//
// May import: ./fitjob.js only.

import { FitJob, runJob } from './fitjob.js';

export class Fitter {
  /** `rodcal`: the wasm module's exports, for the main-thread fallback. */
  constructor(rodcal) {
    this.rodcal = rodcal;
    this.local = null;
    this.worker = null;
    this.pending = new Map();
    this.nextId = 1;
    /** The main thread's requests, one after another (as the worker runs them). */
    this.queue = Promise.resolve();
  }

  /** The worker, made on the first request (a page that never surveys starts none), or the main-thread FitJob. */
  #start() {
    if (this.worker || this.local) return;
    if (/^https?:$/.test(location.protocol) && typeof Worker === 'function') {
      try {
        this.worker = new Worker(new URL('survey/fitworker.js', document.baseURI), { type: 'module' });
      } catch {
        this.worker = null;
      }
    }
    if (!this.worker) {
      this.local = new FitJob(this.rodcal);
      return;
    }
    this.worker.onmessage = (e) => this.#answer(e.data);
    this.worker.onerror = (e) => this.#fallBack(e.message || 'the fit worker did not start');
    // The module compiled by boot.js, so the worker need not compile it again.
    this.started = Promise.resolve(globalThis.__rodcalBoot?.wasm)
      .catch(() => null)
      .then((module) => this.worker?.postMessage({ type: 'init', module: module ?? null }));
  }

  /** Where the fits run, in words: 'in a worker' or 'on the main thread'. */
  get where() {
    return this.worker ? 'in a worker' : 'on the main thread';
  }

  /** Refit to `packed` (packPoints) with the sensors at `heights` (m); the grid for `view` ({area, z}). */
  fit(packed, heights, view) {
    return this.#ask({ type: 'fit', packed, heights, view });
  }

  /** The grid of the current map for `view`. */
  grid(view) {
    return this.#ask({ type: 'grid', view });
  }

  /** Predictions (rows of 8) at `at` ([x, y], m) for each of `heights` (m). */
  profile(at, heights) {
    return this.#ask({ type: 'profile', at, heights });
  }

  /** The rodcal.map/1 text `rodcal map fit --heading-free` writes for the same samples (`inputs`: their file names). */
  document(packed, heights, inputs) {
    return this.#ask({ type: 'document', packed, heights, inputs });
  }

  /** That map's grid of predictions at height `z` (m): the CSV `rodcal map grid` writes. */
  gridCsv(packed, heights, inputs, z) {
    return this.#ask({ type: 'gridCsv', packed, heights, inputs, z });
  }

  /** The earlier map of Compare: its rodcal.map/1 text, or the File holding it (read where the fits run). */
  loadEarlier(source) {
    return this.#ask({ type: 'earlier', source });
  }

  /** This survey's samples against the earlier map (FitJob.compare): the report, or null. */
  compare(packed, heights) {
    return this.#ask({ type: 'compare', packed, heights });
  }

  /** Forget the map and its hyperparameters (the earlier map stays). */
  reset() {
    return this.#ask({ type: 'reset' });
  }

  #ask(message) {
    this.#start();
    if (!this.worker) return this.#runHere(message);
    const id = this.nextId++;
    return new Promise((resolve, reject) => {
      this.pending.set(id, { resolve, reject, message });
      // Copied, not transferred: a worker that fails to start leaves the request to the fallback.
      this.started.then(() => this.worker?.postMessage({ ...message, id }));
    });
  }

  #answer(m) {
    if (m.type === 'ready') return;
    if (m.type === 'failed') return this.#fallBack(m.error);
    const p = this.pending.get(m.id);
    if (!p) return;
    this.pending.delete(m.id);
    if (m.error) p.reject(new Error(m.error));
    else p.resolve(m.result);
  }

  /** The worker could not start: the fits run here from now on, the waiting requests too. */
  #fallBack(reason) {
    console.warn(`rodcal: survey fits on the main thread (${reason})`);
    this.worker?.terminate();
    this.worker = null;
    this.local = new FitJob(this.rodcal);
    for (const [id, p] of this.pending) {
      this.pending.delete(id);
      this.#runHere(p.message).then(p.resolve, p.reject);
    }
  }

  /** A request on the main thread's FitJob, after the ones before it. */
  #runHere(message) {
    const run = this.queue.then(() => runJob(this.local, message));
    this.queue = run.catch(() => {});
    return run;
  }
}

/**
 * `task` (a function returning a promise) run one at a time: a call while
 * one runs asks for one more run after it (of the state then), not one per
 * call. Its rejections are the task's to handle.
 */
export function serial(task) {
  let [running, again] = [false, false];
  const run = () => {
    if (running) {
      again = true;
      return;
    }
    running = true;
    Promise.resolve()
      .then(task)
      .catch(() => {})
      .finally(() => {
        running = false;
        if (again) {
          again = false;
          run();
        }
      });
  };
  return run;
}
