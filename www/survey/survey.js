// Survey mode: the calibrated rod walked over a grid, its corrected field
// mapped as it goes. The correction of every sample (intrinsics, alignment,
// rotation into the reference frame, levelling) is the wasm SurveyStream's,
// the map the wasm FieldMap's; this module moves bytes, keeps the points and
// draws. Without a heading the map is heading-free: |B|, the vertical
// component and the horizontal magnitude.

import { $, el, setText, setHidden, download, fmt } from '../dom.js';
import { FrameScheduler } from '../frame.js';
import { drawPlan } from './plan.js';

/** A point is recorded once the rod has been still this long, ms. */
const HOLD_MS = 1500;
/** Warnings of a calibration that matter for a survey. */
const SURVEY_WARNINGS = ['field_inhomogeneous', 'sensor_moved'];
/** Name of the exported samples, written into the map's provenance. */
export const SAMPLES_NAME = 'survey-samples.csv';
export const SAMPLES_HEADER = 't_s,x_m,y_m,z_m,b_total,b_vertical,b_horizontal';
const QUANTITIES = ['|B|', 'vertical', 'horizontal'];
/** Corrected cycles kept for the line and the positions file (about 30 min at 100 Hz). */
const MAX_ROWS = 200_000;
/** A walked line or a positions file gives one point per this span of the rod's time, ms. */
const BIN_MS = 100;
/** Spacing of the exported grid of predictions, m. */
const GRID_STEP = 0.1;

/** `[|B|, b_z, √(b_x² + b_y²)]` of a levelled field (z up), µT. */
function headingFree(b) {
  const h = Math.hypot(b[0], b[1]);
  return [Math.hypot(h, b[2]), b[2], h];
}

/** Rust's `{:.5}`, as `rodcal simulate building` writes values. */
const f5 = (v) => v.toFixed(5);

/** The grid's rod positions in serpentine order: rows along x from the origin corner. */
export function gridPositions({ width, depth, spacing, corner }) {
  const nx = Math.floor(width / spacing + 1e-9) + 1;
  const ny = Math.floor(depth / spacing + 1e-9) + 1;
  const out = [];
  for (let iy = 0; iy < ny; iy++) {
    for (let k = 0; k < nx; k++) {
      const ix = iy % 2 === 0 ? k : nx - 1 - k;
      let x = ix * spacing;
      let y = iy * spacing;
      if (corner.includes('e')) x = width - x;
      if (corner.includes('n')) y = depth - y;
      out.push([+x.toFixed(6), +y.toFixed(6)]);
    }
  }
  return out;
}

/** One request on the page's IndexedDB store "kv" (key "survey": the survey session). */
function kv(store, mode, fn) {
  if (!store?.db) return Promise.resolve(null);
  return new Promise((resolve, reject) => {
    const req = fn(store.db.transaction('kv', mode).objectStore('kv'));
    req.onsuccess = () => resolve(req.result);
    req.onerror = () => reject(req.error);
  });
}

export class Survey {
  /**
   * `rodcal`: the wasm module's exports; `store`: the page's Store (or
   * null); `sessionReport()`: the current session's report JSON text or null.
   */
  constructor(rodcal, { store, sessionReport }) {
    this.rodcal = rodcal;
    this.store = store;
    this.sessionReport = sessionReport;
    this.stream = null;
    this.kept = []; // Float64Array chunks of rows of 21 (SurveyStream.feed)
    this.rowCount = 0;
    this.line = null; // { t0 } once the start mark is set
    this.calibration = null; // { text, source, report }
    this.points = []; // { x, y, t_ms, fields: [sensor][3] | null }
    this.plan = [];
    this.next = 0;
    this.skipped = new Set();
    this.run = null; // sums of the current still run
    this.armed = true;
    this.map = null;
    this.hyper = null;
    this.fittedAt = null;
    this.dirty = false;
    this.frames = new FrameScheduler(() => this.#draw());
    this.#bind();
    this.#layout();
    this.#restore();
  }

  // ------------------------------------------------------------ calibration

  /** Applies a report's text; throws a readable error when it is not one. */
  setCalibration(text, source, { save = true } = {}) {
    const stream = new this.rodcal.SurveyStream(text);
    this.stream?.free();
    this.stream = stream;
    const report = JSON.parse(text);
    this.calibration = { text, source, report };
    if (save) this.#save();
    this.#showCalibration();
  }

  #showCalibration() {
    const c = this.calibration;
    setHidden($('#survey-nocal'), !!c);
    setHidden($('#survey-body'), !c);
    if (!c) return;
    const sensors = c.report.intrinsic.filter((i) => i.magnetometer).map((i) => i.sensor);
    setText($('#survey-cal'), `Calibration: ${c.source}, ${c.report.poses} poses, sensors ${sensors.join(', ')} corrected (reference ${c.report.reference}).`);
    const w = c.report.warnings.filter((x) => SURVEY_WARNINGS.includes(x.code));
    if (c.report.homogeneity?.verdict === 'field_inhomogeneous' && !w.some((x) => x.code === 'field_inhomogeneous')) {
      w.push({ code: 'field_inhomogeneous', message: c.report.homogeneity.message });
    }
    const box = $('#survey-cal-warnings');
    box.replaceChildren(...w.map((x) => el('li', {}, el('strong', {}, x.code.replace(/_/g, ' ')), ': ', x.message)));
    setHidden(box.parentElement, w.length === 0);
  }

  // ------------------------------------------------------------ bytes in

  /** The page's bytes (serial, demo, import): corrected in one call per chunk. */
  ingest(bytes) {
    if (!this.stream || !this.active) return;
    this.#rows(this.stream.feed(bytes));
  }

  #rows(rows) {
    const n = rows.length / 21;
    // Every corrected cycle is kept (for the line and the positions file), up to MAX_ROWS.
    if (n && this.rowCount + n <= MAX_ROWS) {
      this.kept.push(rows);
      this.rowCount += n;
    }
    for (let i = 0; i < n; i++) {
      const o = i * 21;
      if (rows[o + 1] !== 1) {
        this.run = null;
        this.armed = true;
        continue;
      }
      const r = (this.run ??= { n: 0, sum: new Float64Array(18), t: rows[o] });
      r.n++;
      for (let k = 0; k < 18; k++) r.sum[k] += rows[o + 3 + k];
      if (this.armed && rows[o + 2] >= HOLD_MS) {
        this.armed = false;
        this.#record(r);
      }
    }
    this.still = n ? rows[(n - 1) * 21 + 1] === 1 : this.still;
    this.frames.request({ text: true });
  }

  #record(run) {
    const i = this.#nextIndex();
    if (i < 0) return;
    const fields = [];
    for (let k = 0; k < 6; k++) {
      const v = [0, 1, 2].map((j) => run.sum[3 * k + j] / run.n);
      fields.push(v.every(Number.isFinite) ? v : null);
    }
    const [x, y] = this.plan[i];
    this.points = this.points.filter((p) => p.i !== i);
    this.points.push({ i, x, y, t_ms: run.t, fields });
    this.skipped.delete(i);
    this.next = this.#nextIndex(i + 1);
    this.#changed();
  }

  /** The first plan position from `from` on that is neither recorded nor skipped. */
  #nextIndex(from = this.next) {
    const done = new Set(this.points.map((p) => p.i));
    for (let k = 0; k < this.plan.length; k++) {
      const i = (from + k) % this.plan.length;
      if (!done.has(i) && !this.skipped.has(i)) return i;
    }
    return -1;
  }

  #changed() {
    this.dirty = true;
    this.#save();
    this.#refitSoon();
    if (this.earlier) this.#try(() => this.compare());
    this.frames.request({ text: true });
  }

  /**
   * Points along a path from the kept cycles between t0 and t1 (ms): one
   * per BIN_MS, the mean of its cycles' fields, at `where(t_ms)` → [x, y]
   * (or null: no position then).
   */
  #pathPoints(t0, t1, where) {
    const bins = new Map();
    for (const rows of this.kept) {
      for (let o = 0; o < rows.length; o += 21) {
        const t = rows[o];
        if (!(t >= t0 && t <= t1)) continue;
        const k = Math.floor((t - t0) / BIN_MS);
        const b = bins.get(k) ?? { n: 0, t: 0, sum: new Float64Array(18) };
        b.n++;
        b.t += t;
        for (let j = 0; j < 18; j++) b.sum[j] += rows[o + 3 + j];
        bins.set(k, b);
      }
    }
    const out = [];
    for (const b of bins.values()) {
      const t = b.t / b.n;
      const xy = where(t);
      if (!xy) continue;
      const fields = [];
      for (let k = 0; k < 6; k++) {
        const v = [0, 1, 2].map((j) => b.sum[3 * k + j] / b.n);
        fields.push(v.every(Number.isFinite) ? v : null);
      }
      out.push({ i: null, x: +xy[0].toFixed(4), y: +xy[1].toFixed(4), t_ms: +t.toFixed(3), fields });
    }
    return out;
  }

  #lastT() {
    const r = this.kept.at(-1);
    return r ? r[r.length - 21] : null;
  }

  /** The line's start or end mark: on the end, positions spread over the cycles between the marks by time. */
  #lineMark() {
    const t = this.#lastT();
    if (t === null) throw new Error('no corrected data yet: connect the rod (or start the demo) first');
    if (!this.line) {
      this.line = { t0: t };
      setText($('#survey-line-mark'), 'End mark');
      setText($('#survey-line-state'), `Walk the line at a steady pace; start marked at t ${fmt(t / 1000, 3)} s.`);
      return;
    }
    const { t0 } = this.line;
    this.line = null;
    setText($('#survey-line-mark'), 'Start mark');
    const num = (id) => Number($(id).value);
    const a = [num('#survey-line-x0'), num('#survey-line-y0')];
    const b = [num('#survey-line-x1'), num('#survey-line-y1')];
    if (!(t > t0)) throw new Error('the end mark must come after the start mark');
    const pts = this.#pathPoints(t0, t, (tt) => {
      const f = (tt - t0) / (t - t0);
      return [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])];
    });
    this.points.push(...pts);
    setText($('#survey-line-state'), `Line recorded: ${pts.length} points over ${fmt((t - t0) / 1000, 3)} s.`);
    this.#changed();
  }

  /** A positions file `t_ms,x_m,y_m[,heading_deg]`, joined on the rod's time stamps (linear between rows). */
  importPositions(text) {
    const pos = [];
    let bad = 0;
    const lines = text.split(/\r?\n/).filter((l) => l.trim() && !l.startsWith('#'));
    // A header names the columns: t_ms,x_m,y_m[,heading_deg].
    if (lines.length && /^\s*t_ms\s*,/i.test(lines[0])) lines.shift();
    for (const line of lines) {
      const v = line.split(',').map(Number);
      if (v.length < 3 || !v.slice(0, 3).every(Number.isFinite)) bad++;
      else pos.push(v);
    }
    if (pos.length < 2) throw new Error(`the positions file has ${pos.length} usable row(s) (t_ms,x_m,y_m[,heading_deg]); two or more are needed`);
    pos.sort((p, q) => p[0] - q[0]);
    let k = 0;
    const pts = this.#pathPoints(pos[0][0], pos.at(-1)[0], (t) => {
      while (k < pos.length - 2 && pos[k + 1][0] < t) k++;
      const [p, q] = [pos[k], pos[k + 1]];
      const f = q[0] > p[0] ? (t - p[0]) / (q[0] - p[0]) : 0;
      return [p[1] + f * (q[1] - p[1]), p[2] + f * (q[2] - p[2])];
    });
    if (!pts.length) throw new Error("no corrected data falls within the positions file's times");
    this.points.push(...pts);
    const heading = pos.some((p) => p.length > 3);
    setText($('#survey-line-state'), `Positions file: ${pts.length} points${bad ? `, ${bad} bad rows skipped` : ''}${heading ? '; its heading column is not used: the map stays heading-free' : ''}.`);
    this.#changed();
  }

  // ------------------------------------------------------------ samples and map

  heights() {
    return $('#survey-heights').value.split(',').map(Number);
  }

  /** The survey samples as CSV, the format `rodcal map fit --heading-free` reads. */
  samplesCsv() {
    const z = this.heights();
    const lines = [SAMPLES_HEADER];
    for (const p of [...this.points].sort((a, b) => a.t_ms - b.t_ms)) {
      p.fields.forEach((f, k) => {
        if (!f || !Number.isFinite(z[k])) return;
        const h = headingFree(f);
        lines.push(`${p.t_ms / 1000},${p.x},${p.y},${z[k]},${f5(h[0])},${f5(h[1])},${f5(h[2])}`);
      });
    }
    return lines.join('\n') + '\n';
  }

  /** Rows of 6 for FieldMap, read back from the CSV text (so the page fits what it exports). */
  sampleRows(csv = this.samplesCsv()) {
    const rows = [];
    for (const line of csv.split('\n').slice(1)) {
      if (!line) continue;
      const c = line.split(',').map(Number);
      rows.push(c[1], c[2], c[3], c[4], c[5], c[6]);
    }
    return new Float64Array(rows);
  }

  /** The map `rodcal map fit --heading-free` makes of the same samples (hyperparameters searched). */
  fitFull(csv = this.samplesCsv()) {
    return this.rodcal.FieldMap.fit(this.sampleRows(csv), { kind: 'heading_free', inputs: [SAMPLES_NAME] });
  }

  /** An earlier map to compare this survey with (its `rodcal.map/1` text). */
  loadEarlier(text, name) {
    const m = this.rodcal.FieldMap.fromJson(text);
    if (m.summary().kind !== 'heading_free') {
      m.free();
      throw new Error('the earlier map is a vector map; this survey is heading-free, so only a heading-free map compares');
    }
    this.earlier?.free();
    this.earlier = m;
    this.earlierName = name;
    this.compare();
  }

  /**
   * Change detection against the earlier map (FieldMap.compare: standardised
   * residuals, regions, verdict), and each sample's largest |z| for the plan:
   * z = (y − μ) / √(s² + σ_n²), as the map's change detection standardises.
   */
  compare() {
    if (!this.earlier) return;
    const rows = this.sampleRows();
    const out = $('#survey-compare');
    if (!rows.length) return setText(out, `Earlier map ${this.earlierName} loaded: record points to compare.`);
    const r = this.earlier.compare(rows);
    const noise = this.earlier.summary().models.map((m) => m.hyperparameters.noise_ut);
    const n = rows.length / 6;
    const pts = new Float64Array(n * 3);
    for (let i = 0; i < n; i++) pts.set(rows.subarray(i * 6, i * 6 + 3), i * 3);
    const p = this.earlier.predict(pts);
    const beyond = [];
    for (let i = 0; i < n; i++) {
      let zmax = 0;
      for (let q = 0; q < 3; q++) {
        const sn = noise[noise.length === 3 ? q : 0];
        const z = (rows[i * 6 + 3 + q] - p[i * 8 + q]) / Math.sqrt(p[i * 8 + 4 + q] ** 2 + sn ** 2);
        if (Math.abs(z) > zmax) zmax = Math.abs(z);
      }
      if (zmax > 3) beyond.push({ x: rows[i * 6], y: rows[i * 6 + 1], z: zmax });
    }
    this.changes = { beyond, regions: r.regions };
    setText(
      out,
      `Against ${this.earlierName}: ${r.changed ? 'the field has CHANGED' : 'no change'}; ${(100 * r.beyond_3sigma_fraction).toFixed(1)} % of ${r.samples} samples beyond 3σ (mean z² ${fmt(r.mean_z2, 3)})${r.outside_domain ? `, ${r.outside_domain} outside the earlier map` : ''}; ${r.regions.length} region${r.regions.length === 1 ? '' : 's'} of change${r.regions.length ? ': ' + r.regions.map((g) => `around x ${fmt(g.center_m[0], 2)} m, y ${fmt(g.center_m[1], 2)} m (${g.samples} samples, |z| up to ${fmt(g.max_abs_z, 2)}, ${fmt(g.mean_residual_ut, 2)} µT)`).join('; ') : ''}.`,
    );
    this.frames.request({ force: true });
  }

  /**
   * The grid of predictions at the chosen height, GRID_STEP apart over the
   * samples' floor area: what `rodcal map grid MAP --step 0.1 --z Z` writes
   * for the exported map.
   */
  gridCsv() {
    const m = this.fitFull();
    try {
      const pts = m.gridPoints(GRID_STEP, Number($('#survey-height').value));
      const p = m.predict(pts);
      const lines = ['x_m,y_m,z_m,b_total,b_vertical,b_horizontal,sd_total,sd_vertical,sd_horizontal'];
      for (let i = 0; i < pts.length / 3; i++) {
        const v = [0, 1, 2, 4, 5, 6].map((k) => p[i * 8 + k].toFixed(4));
        lines.push(`${pts[i * 3]},${pts[i * 3 + 1]},${pts[i * 3 + 2]},${v.join(',')}`);
      }
      return lines.join('\n') + '\n';
    } finally {
      m.free();
    }
  }

  #refitSoon() {
    clearTimeout(this.refitTimer);
    this.refitTimer = setTimeout(() => this.refit(), 50);
  }

  /** Refits the live map: the hyperparameters are searched while points are few, then kept. */
  refit() {
    const rows = this.sampleRows();
    if (rows.length < 6 * 6 * 3) {
      this.map?.free();
      this.map = null;
      this.frames.request({ force: true });
      return;
    }
    const t0 = performance.now();
    let map;
    try {
      const opt = { kind: 'heading_free', basis: 256, search_basis: 128 };
      const search = !this.hyper || rows.length / 6 > 2 * this.hyper.n;
      map = search ? this.rodcal.FieldMap.fit(rows, opt) : this.rodcal.FieldMap.fitFixed(rows, this.hyper.h, opt);
      if (search) this.hyper = { n: rows.length / 6, h: map.summary().models.map((m) => m.hyperparameters) };
    } catch (e) {
      setText($('#survey-fit'), `The map could not be fitted: ${e?.message ?? e}`);
      return;
    }
    this.map?.free();
    this.map = map;
    this.fitMs = performance.now() - t0;
    this.fittedAt = new Date();
    this.grid = null;
    this.frames.request({ force: true });
  }

  // ------------------------------------------------------------ page

  get active() {
    return !$('#survey').hidden;
  }

  #bind() {
    const tabs = [$('#tab-calibrate'), $('#tab-survey')];
    const show = (survey) => {
      tabs[0].setAttribute('aria-selected', String(!survey));
      tabs[1].setAttribute('aria-selected', String(survey));
      setHidden($('#survey'), !survey);
      setHidden($('main.layout'), survey);
      if (survey) this.frames.request({ force: true });
    };
    tabs[0].addEventListener('click', () => show(false));
    tabs[1].addEventListener('click', () => show(true));
    const load = $('#survey-load');
    load.addEventListener('change', async () => {
      const f = load.files?.[0];
      load.value = '';
      if (!f) return;
      this.#try(async () => this.setCalibration(await f.text(), f.name));
    });
    for (const b of document.querySelectorAll('[data-survey-load]')) b.addEventListener('click', () => load.click());
    $('#survey-use-session').addEventListener('click', () =>
      this.#try(() => {
        const text = this.sessionReport();
        if (!text) throw new Error('the current session has no report yet: calibrate first, or load a saved one');
        this.setCalibration(text, 'this session');
      }),
    );
    $('#survey-line-mark').addEventListener('click', () => this.#try(() => this.#lineMark()));
    const posFile = $('#survey-positions');
    posFile.addEventListener('change', async () => {
      const f = posFile.files?.[0];
      posFile.value = '';
      if (f) this.#try(async () => this.importPositions(await f.text()));
    });
    $('#survey-positions-button').addEventListener('click', () => posFile.click());
    $('#survey-plan-form').addEventListener('change', () => this.#layout());
    $('#survey-quantity').addEventListener('change', () => this.frames.request({ force: true }));
    $('#survey-height').addEventListener('change', () => {
      this.grid = null;
      this.frames.request({ force: true });
    });
    $('#survey-skip').addEventListener('click', () => {
      if (this.next < 0) return;
      this.skipped.add(this.next);
      this.next = this.#nextIndex(this.next + 1);
      this.frames.request({ force: true });
    });
    $('#survey-export-map').addEventListener('click', () =>
      this.#try(() => {
        const m = this.fitFull();
        download(`survey-map.json`, m.documentJson(), 'application/json');
        m.free();
      }),
    );
    const earlier = $('#survey-earlier');
    earlier.addEventListener('change', async () => {
      const f = earlier.files?.[0];
      earlier.value = '';
      if (f) this.#try(async () => this.loadEarlier(await f.text(), f.name));
    });
    $('#survey-earlier-button').addEventListener('click', () => earlier.click());
    $('#survey-export-grid').addEventListener('click', () => this.#try(() => download('survey-grid.csv', this.gridCsv(), 'text/csv')));
    $('#survey-export-png').addEventListener('click', () => $('#survey-plan').toBlob((b) => b && download('survey-heatmap.png', b)));
    $('#survey-export-samples').addEventListener('click', () => download(SAMPLES_NAME, this.samplesCsv(), 'text/csv'));
    $('#survey-clear').addEventListener('click', () => {
      this.points = [];
      this.skipped.clear();
      this.next = 0;
      this.hyper = null;
      this.#changed();
    });
    const canvas = $('#survey-plan');
    // A new size (a turned phone, a resized window): drawn again at that size.
    new ResizeObserver(() => this.active && this.frames.request({ force: true })).observe(canvas);
    canvas.addEventListener('click', (e) => this.#click(e));
    canvas.addEventListener('mousemove', (e) => {
      this.cursor = this.#toPlan(e);
      this.frames.request({ now: true });
    });
  }

  async #try(fn) {
    try {
      await fn();
      setText($('#survey-error'), '');
    } catch (e) {
      setText($('#survey-error'), `Not used: ${e?.message ?? e}`);
    }
  }

  /** The plan form: area, spacing, origin corner, heights. */
  #layout() {
    const num = (id) => Number($(id).value);
    this.area = { width: num('#survey-width'), depth: num('#survey-depth'), spacing: num('#survey-spacing'), corner: $('#survey-corner').value };
    if (!(this.area.width >= 0 && this.area.depth >= 0 && this.area.spacing > 0)) return;
    const plan = gridPositions(this.area);
    if (plan.length > 5000) return setText($('#survey-error'), 'That grid has more than 5000 points: a wider spacing, please.');
    this.plan = plan;
    this.points = this.points.filter((p) => p.i === null || p.i < plan.length);
    this.next = this.#nextIndex(0);
    const hs = $('#survey-height');
    const old = hs.value;
    hs.replaceChildren(...this.heights().map((z, k) => el('option', { value: String(z) }, `sensor ${k}: ${z} m`)));
    if ([...hs.options].some((o) => o.value === old)) hs.value = old;
    this.frames.request({ force: true });
  }

  #toPlan(e) {
    const c = e.currentTarget.getBoundingClientRect();
    return this.view?.toPlan(e.clientX - c.left, e.clientY - c.top) ?? null;
  }

  /** A click on the plan: that grid point is the next one (redo when recorded); outside the grid, a new point. */
  #click(e) {
    const p = this.#toPlan(e);
    if (!p) return;
    let best = -1;
    let bd = Infinity;
    this.plan.forEach(([x, y], i) => {
      const d = Math.hypot(x - p[0], y - p[1]);
      if (d < bd) [best, bd] = [i, d];
    });
    if (bd > this.area.spacing / 3) {
      this.plan.push([+p[0].toFixed(2), +p[1].toFixed(2)]);
      best = this.plan.length - 1;
    }
    this.skipped.delete(best);
    this.next = best;
    this.frames.request({ force: true });
  }

  #draw() {
    const rec = this.points.length;
    setText($('#survey-status'), this.next >= 0 ? `Next point ${this.next + 1} of ${this.plan.length} at x ${this.plan[this.next][0]} m, y ${this.plan[this.next][1]} m: hold the rod still there for ${HOLD_MS / 1000} s.` : 'Every grid point is recorded or skipped.');
    setText($('#survey-count'), `${rec} point${rec === 1 ? '' : 's'} recorded${this.skipped.size ? `, ${this.skipped.size} skipped` : ''}; rod ${this.still ? 'still' : 'moving'}.`);
    setText(
      $('#survey-fit'),
      this.map ? `Map refitted ${this.fittedAt.toLocaleTimeString()} on ${rec} points (${fmt(this.fitMs, 2)} ms); heading-free: |B|, vertical and horizontal only (no heading known).` : 'The map appears after 3 points.',
    );
    const qi = Number($('#survey-quantity').value);
    const z = Number($('#survey-height').value);
    if (this.map && !this.grid) this.grid = this.#predictGrid(z);
    this.#anomalies(qi);
    this.view = drawPlan($('#survey-plan'), {
      area: this.area,
      plan: this.plan,
      points: this.points,
      skipped: this.skipped,
      next: this.next,
      grid: this.grid,
      quantity: qi,
      label: QUANTITIES[qi],
      changes: this.changes,
    });
    this.#profile();
  }

  /** Predictions on a grid over the area at height z: means for colour, sd on a coarser grid for fading. */
  #predictGrid(z) {
    const { width, depth } = this.area;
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
    const sd = (i, j, q) => full[((Math.floor(j / cs) * cx + Math.floor(i / cs)) * 8) + 4 + q];
    return { nx, ny, step, z, mean, sd, noise: this.hyper?.h.map((h) => h.magnitude_ut) ?? [1, 1, 1] };
  }

  /** Strongest anomalies: local extrema of the deviation from the map's median, listed as a table. */
  #anomalies(q) {
    const body = $('#survey-anomalies tbody');
    if (!this.grid) return body.replaceChildren();
    const { nx, ny, step, mean } = this.grid;
    const v = (i, j) => mean[(j * nx + i) * 3 + q];
    const all = [];
    for (let j = 0; j < ny; j++) for (let i = 0; i < nx; i++) if (Number.isFinite(v(i, j))) all.push(v(i, j));
    all.sort((a, b) => a - b);
    const med = all[all.length >> 1];
    const ext = [];
    for (let j = 1; j < ny - 1; j++) {
      for (let i = 1; i < nx - 1; i++) {
        const d = v(i, j) - med;
        let peak = true;
        for (let b = -1; b <= 1 && peak; b++) for (let a = -1; a <= 1; a++) if ((a || b) && Math.abs(v(i + a, j + b) - med) > Math.abs(d)) peak = false;
        if (peak && Number.isFinite(d)) ext.push({ x: i * step, y: j * step, d, v: v(i, j) });
      }
    }
    ext.sort((a, b) => Math.abs(b.d) - Math.abs(a.d));
    this.grid.anomalies = ext.slice(0, 5);
    body.replaceChildren(...this.grid.anomalies.map((a, k) => el('tr', {}, el('td', {}, String(k + 1)), el('td', {}, fmt(a.x, 2)), el('td', {}, fmt(a.y, 2)), el('td', {}, fmt(a.v, 2)), el('td', {}, (a.d > 0 ? '+' : '') + fmt(a.d, 2)))));
  }

  /** The six sensors' heights at the point under the cursor, from the model. */
  #profile() {
    const out = $('#survey-profile');
    if (!this.map || !this.cursor) return setText(out, 'Point at the plan for the vertical profile.');
    const q = Number($('#survey-quantity').value);
    const z = this.heights();
    const pts = new Float64Array(z.flatMap((h) => [this.cursor[0], this.cursor[1], h]));
    const p = this.map.predict(pts);
    setText(out, `At x ${fmt(this.cursor[0], 2)} m, y ${fmt(this.cursor[1], 2)} m, ${QUANTITIES[q]}: ` + z.map((h, k) => `${h} m ${fmt(p[k * 8 + q], 2)} ± ${fmt(p[k * 8 + 4 + q], 2)} µT`).join('; '));
  }

  // ------------------------------------------------------------ persistence

  #save() {
    clearTimeout(this.saveTimer);
    this.saveTimer = setTimeout(() => {
      const state = { calibration: this.calibration && { text: this.calibration.text, source: this.calibration.source }, points: this.points, skipped: [...this.skipped], area: this.area, heights: $('#survey-heights').value };
      kv(this.store, 'readwrite', (o) => o.put(state, 'survey')).catch(() => {});
    }, 200);
  }

  async #restore() {
    const s = await kv(this.store, 'readonly', (o) => o.get('survey')).catch(() => null);
    if (!s) return this.#showCalibration();
    if (s.area) {
      $('#survey-width').value = s.area.width;
      $('#survey-depth').value = s.area.depth;
      $('#survey-spacing').value = s.area.spacing;
      $('#survey-corner').value = s.area.corner;
    }
    if (s.heights) $('#survey-heights').value = s.heights;
    this.#layout();
    if (s.calibration) this.#try(() => this.setCalibration(s.calibration.text, s.calibration.source, { save: false }));
    this.points = s.points ?? [];
    this.skipped = new Set(s.skipped ?? []);
    this.next = this.#nextIndex(0);
    this.#showCalibration();
    this.refit();
  }
}
