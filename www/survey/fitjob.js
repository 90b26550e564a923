// The survey's map fits and what is read from the fitted maps: the live
// map, refitted as points come in (the hyperparameters searched while points
// are few, then kept), with the heat map's grid and the vertical profile
// predicted from it; the exported map with `rodcal map fit`'s defaults
// (its document, its grid CSV); and Compare, the survey's samples against
// an earlier map (loading its document and the change detection are both
// long: a map of m = 1024 is millions of numbers, and each sample's
// standard deviation an O(m²) solve). The same code runs in the fit worker
// (fitworker.js) and, where no worker can be made, on the page's main thread
// (fitter.js). Plain data in and out, so every result can be posted between
// threads.
//
// May import: ./exports.js only (the wasm module comes in as an argument);
// no DOM.

import { packedSampleRows, gridCsv } from './exports.js';

/** Fewer samples than this (rows of 6 values): no map yet (3 points of 6 sensors). */
const MIN_SAMPLES = 6 * 3;
/** The live map's basis sizes: the fit and the hyperparameter search (the exported map uses the defaults). */
const LIVE_FIT = { kind: 'heading_free', basis: 256, search_basis: 128 };

export class FitJob {
  /** `rodcal`: the wasm module's exports (its FieldMap). */
  constructor(rodcal) {
    this.rodcal = rodcal;
    this.map = null;
    /** `{ n, h }`: the hyperparameters searched at `n` samples, kept until the samples double. */
    this.hyper = null;
    /** The earlier map of Compare (a heading-free FieldMap), or null. */
    this.earlier = null;
  }

  /**
   * The earlier map to compare with: `source` is its rodcal.map/1 text or a
   * File (a Blob) holding it, read here, so that the page's thread neither
   * reads nor parses it. Returns `{ name }`; throws on a document that is
   * damaged or not heading-free (the survey's samples are).
   */
  async loadEarlier(source) {
    const text = typeof source === 'string' ? source : await source.text();
    const m = this.rodcal.FieldMap.fromJson(text);
    if (m.summary().kind !== 'heading_free') {
      m.free();
      throw new Error('the earlier map is a vector map; this survey is heading-free, so only a heading-free map compares');
    }
    this.earlier?.free();
    this.earlier = m;
    return { loaded: true };
  }

  /**
   * The survey's samples (packPoints, sensors at `heights` m: the rows the
   * exported CSV holds) against the earlier map: FieldMap.compare's report
   * (verdict, regions, and `outliers`, `[x, y, |z|]` of each sample beyond
   * 3σ) with `compareMs`, the time it took; null without an earlier map or
   * without samples.
   */
  compare(packed, heights) {
    if (!this.earlier) return null;
    const rows = packedSampleRows(packed, heights);
    if (!rows.length) return null;
    const t0 = performance.now();
    const report = this.earlier.compare(rows);
    return { ...report, compareMs: performance.now() - t0 };
  }

  /** Forget the map and its hyperparameters (the survey was cleared). */
  reset() {
    this.map?.free();
    this.map = null;
    this.hyper = null;
  }

  /**
   * Refits the map to the points `packed` (packPoints) with the sensors at
   * `heights` (m): the samples the exported CSV holds (packedSampleRows),
   * and predicts its grid for `view`. Returns `{ fitted, fitMs, noise, grid }`
   * (`fitted` false below three points: no map), or `{ error }` with the
   * fit's message.
   */
  fit(packed, heights, view) {
    const rows = packedSampleRows(packed, heights);
    const n = rows.length / 6;
    if (n < MIN_SAMPLES) {
      this.map?.free();
      this.map = null;
      return { fitted: false };
    }
    const t0 = performance.now();
    let map;
    try {
      const search = !this.hyper || n > 2 * this.hyper.n;
      map = search ? this.rodcal.FieldMap.fit(rows, LIVE_FIT) : this.rodcal.FieldMap.fitFixed(rows, this.hyper.h, LIVE_FIT);
      if (search) this.hyper = { n, h: map.summary().models.map((m) => m.hyperparameters) };
    } catch (e) {
      return { error: e?.message ?? String(e) };
    }
    this.map?.free();
    this.map = map;
    const fitMs = performance.now() - t0;
    return { fitted: true, fitMs, noise: this.noise(), grid: this.grid(view), warnings: map.warnings() };
  }

  /**
   * The map `rodcal map fit --heading-free` makes of the same samples (its
   * default basis, hyperparameters searched), as the exports need it;
   * `inputs`: the samples' file names, for the document's provenance.
   */
  #fitFull(packed, heights, inputs) {
    return this.rodcal.FieldMap.fit(packedSampleRows(packed, heights), { kind: 'heading_free', inputs });
  }

  /** That map's rodcal.map/1 text. */
  document(packed, heights, inputs) {
    const m = this.#fitFull(packed, heights, inputs);
    try {
      return m.documentJson();
    } finally {
      m.free();
    }
  }

  /** That map's grid of predictions at height `z` (m), as `rodcal map grid` writes it (exports.js). */
  gridCsv(packed, heights, inputs, z) {
    const m = this.#fitFull(packed, heights, inputs);
    try {
      return gridCsv(m, z);
    } finally {
      m.free();
    }
  }

  /** Each quantity's prior magnitude, µT: the scale of the heat map's fading. */
  noise() {
    return this.hyper?.h.map((h) => h.magnitude_ut) ?? [1, 1, 1];
  }

  /**
   * Predictions over `view.area` ({width, depth}, m) at height `view.z` (m),
   * on 64 steps along the longer side: `mean` rows of 3 (µT), and the full
   * predictions (rows of 8, sd at 4..6) on a grid `cs` = 4 times coarser,
   * `cx` wide, for the fading. Null without a map.
   */
  grid(view) {
    if (!this.map || !view) return null;
    const { width, depth } = view.area;
    const z = view.z;
    const step = Math.max(width, depth) / 64 || 0.1;
    const nx = Math.floor(width / step) + 1;
    const ny = Math.floor(depth / step) + 1;
    const pts = new Float64Array(nx * ny * 3);
    for (let j = 0; j < ny; j++) for (let i = 0; i < nx; i++) pts.set([i * step, j * step, z], (j * nx + i) * 3);
    const mean = this.map.predictMean(pts);
    const cs = 4;
    const cx = Math.ceil(nx / cs);
    const cy = Math.ceil(ny / cs);
    const cp = new Float64Array(cx * cy * 3);
    for (let j = 0; j < cy; j++) for (let i = 0; i < cx; i++) cp.set([Math.min(i * cs, nx - 1) * step, Math.min(j * cs, ny - 1) * step, z], (j * cx + i) * 3);
    const full = this.map.predict(cp);
    return { nx, ny, step, z, mean, full, cs, cx };
  }

  /** Predictions (rows of 8) at `at` ([x, y], m) at each of `heights` (m); null without a map. */
  profile(at, heights) {
    if (!this.map) return null;
    return this.map.predict(new Float64Array(heights.flatMap((h) => [at[0], at[1], h])));
  }
}

/** The standard deviation of quantity `q` at grid cell (i, j) of a `FitJob.grid()` result, µT. */
export function gridSd(grid, i, j, q) {
  return grid.full[(Math.floor(j / grid.cs) * grid.cx + Math.floor(i / grid.cs)) * 8 + 4 + q];
}

/** One request (fitter.js's and the worker's messages) on a FitJob: its result, or a promise of it. */
export function runJob(job, m) {
  if (m.type === 'fit') return job.fit(m.packed, m.heights, m.view);
  if (m.type === 'grid') return job.grid(m.view);
  if (m.type === 'profile') return job.profile(m.at, m.heights);
  if (m.type === 'reset') return job.reset();
  if (m.type === 'document') return job.document(m.packed, m.heights, m.inputs);
  if (m.type === 'gridCsv') return job.gridCsv(m.packed, m.heights, m.inputs, m.z);
  if (m.type === 'earlier') return job.loadEarlier(m.source);
  if (m.type === 'compare') return job.compare(m.packed, m.heights);
  throw new Error(`unknown fit request ${m.type}`);
}
