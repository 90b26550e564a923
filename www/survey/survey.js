// Survey mode: the calibrated rod walked over a grid, its corrected field
// mapped as it goes. The correction of every sample (intrinsics, alignment,
// rotation into the reference frame, levelling) is the wasm SurveyStream's,
// the map the wasm FieldMap's; this module moves bytes, keeps the points,
// wires the survey's controls and saves the survey with the page's session.
// Without a heading the map is heading-free: |B|, the vertical component
// and the horizontal magnitude.
//
// The other files of survey/: positions.js (the grid, a walked line, a
// positions file), exports.js (samples CSV, grid CSV), compare.js (against
// an earlier map), mapview.js (predictions, anomalies, profile), plan.js
// (the plan's canvas), saved.js (the survey kept in IndexedDB).
//
// May import: ../dom.js, ../frame.js and the files of survey/; nothing else
// of the page (the page hands in the wasm module, its store and the session's
// report).

import { $, el, setText, setHidden, download, fmt } from '../dom.js';
import { FrameScheduler } from '../frame.js';
import { drawPlan, drawProfile } from './plan.js';
import { gridPositions, meanFields, linePoints, positionsFilePoints, movedCursor, nearestPosition, ROW } from './positions.js';
import { SAMPLES_NAME, samplesCsv, packPoints } from './exports.js';
import { saveSurvey, loadSurvey } from './saved.js';
import { compareText } from './compare.js';
import { QUANTITIES, findAnomalies, anomalyRows, profileText } from './mapview.js';
import { Fitter, serial } from './fitter.js';
import { gridSd } from './fitjob.js';

/** A point is recorded once the rod has been still this long, ms. */
const HOLD_MS = 1500;
/** Warnings of a calibration that matter for a survey. */
const SURVEY_WARNINGS = ['field_inhomogeneous', 'sensor_moved'];
/** Corrected cycles kept for the line and the positions file (about 30 min at 100 Hz). */
const MAX_ROWS = 200_000;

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
    this.kept = []; // Float64Array chunks of rows of ROW values (SurveyStream.feed)
    this.rowCount = 0;
    this.line = null; // { t0 } once the start mark is set
    this.calibration = null; // { text, source, report }
    this.points = []; // { x, y, t_ms, fields: [sensor][3] | null }
    this.plan = [];
    this.next = 0;
    this.skipped = new Set();
    this.run = null; // sums of the current still run
    this.armed = true;
    this.fitter = new Fitter(rodcal);
    // One refit, comparison, profile prediction at a time; the latest state next.
    [this.refitter, this.comparer, this.profiler] = [serial(() => this.#refitNow()), serial(() => this.#compareNow()), serial(() => this.#profileNow())];
    this.fitted = null; // { points, fitMs, at: Date, noise } of the map now shown
    this.grid = null; // the map's predictions over the area (fitjob.js's grid())
    this.dirty = false;
    /** Called when the Calibrate tab is shown instead (the survey demo pauses). */
    this.onHide = null;
    /** The plan and the anomaly table show a state not drawn yet (points, plan, map). */
    this.planStale = true;
    this.frames = new FrameScheduler((now, { returned }) => this.#draw(returned));
    this.#bind();
    this.#layout();
    /** Settles once the saved survey (if any) is back on the page. */
    this.restored = this.#restore();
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

  /**
   * The survey demo's walk (a wasm SurveyDemo): the rod's own simulated
   * calibration (`reportText`) applied, the walk's grid and sensor heights
   * as the plan, no points yet; its bytes then come in through ingest().
   */
  startDemo(walk, reportText) {
    this.setCalibration(reportText, "the demo rod's own simulated calibration");
    const p = walk.plan();
    $('#survey-width').value = String(p.width_m);
    $('#survey-depth').value = String(p.depth_m);
    $('#survey-spacing').value = String(p.spacing_m);
    $('#survey-corner').value = 'sw';
    $('#survey-heights').value = p.heights_m.join(',');
    this.points = [];
    this.skipped.clear();
    this.kept = [];
    this.rowCount = 0;
    this.run = null;
    this.armed = true;
    this.fitter.reset();
    this.#layout();
    this.next = this.#nextIndex(0);
    this.#changed();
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
    const n = rows.length / ROW;
    // Every corrected cycle is kept (for the line and the positions file), up to MAX_ROWS.
    if (n && this.rowCount + n <= MAX_ROWS) {
      this.kept.push(rows);
      this.rowCount += n;
    }
    for (let i = 0; i < n; i++) {
      const o = i * ROW;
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
    this.still = n ? rows[(n - 1) * ROW + 1] === 1 : this.still;
    this.frames.request({ text: true });
  }

  #record(run) {
    const i = this.#nextIndex();
    if (i < 0) return;
    const fields = meanFields(run.sum, run.n);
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
    this.planStale = true;
    this.#save();
    this.#refitSoon();
    if (this.earlierName) this.compare();
    this.frames.request({ text: true });
  }

  #lastT() {
    const r = this.kept.at(-1);
    return r ? r[r.length - ROW] : null;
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
    const pts = linePoints(this.kept, t0, t, a, b);
    this.points.push(...pts);
    setText($('#survey-line-state'), `Line recorded: ${pts.length} points over ${fmt((t - t0) / 1000, 3)} s.`);
    this.#changed();
  }

  /** A positions file `t_ms,x_m,y_m[,heading_deg]`, joined on the rod's time stamps (linear between rows). */
  importPositions(text) {
    const { points: pts, bad, heading } = positionsFilePoints(this.kept, text);
    this.points.push(...pts);
    setText($('#survey-line-state'), `Positions file: ${pts.length} points${bad ? `, ${bad} bad rows skipped` : ''}${heading ? '; its heading column is not used: the map stays heading-free' : ''}.`);
    this.#changed();
  }

  // ------------------------------------------------------------ samples and map

  heights() {
    return $('#survey-heights').value.split(',').map(Number);
  }

  /** The survey samples as CSV, the format `rodcal map fit --heading-free` reads. */
  samplesCsv() {
    return samplesCsv(this.points, this.heights());
  }

  /** The map `rodcal map fit --heading-free` makes of the same samples (hyperparameters searched): its rodcal.map/1 text, fitted where the live map is (fitter.js). */
  mapDocument() {
    return this.fitter.document(packPoints(this.points), this.heights(), [SAMPLES_NAME]);
  }

  /**
   * An earlier map to compare this survey with: `source` a File holding its
   * rodcal.map/1 document (or the text), read and parsed where the fits run
   * (fitter.js), as the comparison is; `name` its name for the page.
   */
  async loadEarlier(source, name) {
    const out = $('#survey-compare');
    const before = out.textContent;
    const loading = this.fitter.loadEarlier(source);
    setText(out, `Reading the earlier map ${name} ${this.fitter.where}…`);
    try {
      await loading;
    } catch (e) {
      setText(out, before);
      throw e;
    }
    this.earlierName = name;
    this.changes = null;
    this.compare();
  }

  /**
   * Change detection against the earlier map (FieldMap.compare: standardised
   * residuals, the samples beyond 3σ, regions, verdict), run where the fits
   * run. One at a time: points that arrive meanwhile are in the next one.
   */
  compare() {
    if (this.earlierName) this.comparer();
  }

  #compareNow() {
    const out = $('#survey-compare');
    const name = this.earlierName;
    return this.fitter
      .compare(packPoints(this.points), this.heights())
      .then((r) => {
        if (!r) {
          this.changes = null;
          setText(out, `Earlier map ${name} loaded: record points to compare.`);
        } else {
          const { changes, text } = compareText(r, name, this.fitter.where);
          this.changes = changes;
          setText(out, text);
        }
        this.frames.request({ force: true });
      })
      .catch((e) => setText(out, `The comparison with ${name} failed: ${e?.message ?? e}`));
  }

  /**
   * The grid of predictions at the chosen height, GRID_STEP (exports.js) apart over the
   * samples' floor area: what `rodcal map grid MAP --step 0.1 --z Z` writes
   * for the exported map.
   */
  gridCsv() {
    return this.fitter.gridCsv(packPoints(this.points), this.heights(), [SAMPLES_NAME], Number($('#survey-height').value));
  }

  #refitSoon() {
    clearTimeout(this.refitTimer);
    this.refitTimer = setTimeout(() => this.refit(), 50);
  }

  /**
   * Refits the live map (fitjob.js: the hyperparameters are searched while
   * points are few, then kept), in the fit worker where there is one
   * (fitter.js). One fit at a time: points that arrive meanwhile are in the
   * next one.
   */
  refit() {
    this.refitter();
  }

  #refitNow() {
    const points = this.points.length;
    const fail = (e) => setText($('#survey-fit'), `The map could not be fitted: ${e}`);
    return this.fitter
      .fit(packPoints(this.points), this.heights(), this.#gridView())
      .then((r) => {
        if (r.error) return fail(r.error);
        this.fitted = r.fitted ? { points, fitMs: r.fitMs, at: new Date(), noise: r.noise } : null;
        // What the live map (fitjob.js's small basis) cannot tell from these points (rodcal map fit's warnings).
        $('#survey-fit-warnings').replaceChildren(...(r.fitted ? r.warnings : []).map((w) => el('li', {}, `The live map: ${w}.`)));
        this.#showGrid(r.fitted ? r.grid : null);
      })
      .catch((e) => fail(e?.message ?? e));
  }

  /** What the heat map covers: the plan's area at the chosen height (m). */
  #gridView() {
    return { area: { width: this.area.width, depth: this.area.depth }, z: Number($('#survey-height').value) };
  }

  /** A grid of predictions from the fitter, drawn. */
  #showGrid(grid) {
    if (grid) {
      grid.noise = this.fitted?.noise ?? [1, 1, 1];
      grid.sd = (i, j, q) => gridSd(grid, i, j, q);
    }
    this.grid = grid;
    this.frames.request({ force: true });
  }

  // ------------------------------------------------------------ page

  get active() {
    return !$('#survey').hidden;
  }

  /** Shows Survey mode (`on`) or the Calibrate tab instead. */
  show(on) {
    $('#tab-calibrate').setAttribute('aria-selected', String(!on));
    $('#tab-survey').setAttribute('aria-selected', String(on));
    setHidden($('#survey'), !on);
    setHidden($('main.layout'), on);
    if (on) this.frames.request({ force: true });
    else this.onHide?.();
  }

  #bind() {
    $('#tab-calibrate').addEventListener('click', () => this.show(false));
    $('#tab-survey').addEventListener('click', () => this.show(true));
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
      if (!this.fitted) return;
      this.fitter.grid(this.#gridView()).then((g) => this.#showGrid(g), (e) => setText($('#survey-error'), `Not used: ${e?.message ?? e}`));
    });
    $('#survey-skip').addEventListener('click', () => {
      if (this.next < 0) return;
      this.skipped.add(this.next);
      this.next = this.#nextIndex(this.next + 1);
      this.frames.request({ force: true });
    });
    $('#survey-export-map').addEventListener('click', () =>
      this.#try(async () => download('survey-map.json', await this.mapDocument(), 'application/json')),
    );
    const earlier = $('#survey-earlier');
    earlier.addEventListener('change', async () => {
      const f = earlier.files?.[0];
      earlier.value = '';
      if (f) this.#try(() => this.loadEarlier(f, f.name));
    });
    $('#survey-earlier-button').addEventListener('click', () => earlier.click());
    $('#survey-export-grid').addEventListener('click', () => this.#try(async () => download('survey-grid.csv', await this.gridCsv(), 'text/csv')));
    $('#survey-export-png').addEventListener('click', () => $('#survey-plan').toBlob((b) => b && download('survey-heatmap.png', b)));
    $('#survey-export-samples').addEventListener('click', () => download(SAMPLES_NAME, this.samplesCsv(), 'text/csv'));
    $('#survey-clear').addEventListener('click', () => {
      this.points = [];
      this.skipped.clear();
      this.next = 0;
      this.fitter.reset();
      this.#changed();
    });
    const canvas = $('#survey-plan');
    // A new size (a turned phone, a resized window): drawn again at that size.
    new ResizeObserver(() => this.active && this.frames.request({ force: true })).observe(canvas);
    canvas.addEventListener('click', (e) => this.#click(e));
    canvas.addEventListener('mousemove', (e) => {
      this.cursor = this.#toPlan(e);
      this.keyCursor = false;
      this.frames.request({ now: true });
    });
    canvas.addEventListener('keydown', (e) => this.#key(e));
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

  /**
   * The plan from the keyboard: the arrows move a cursor by one grid spacing
   * (from the next point, or the plan's centre), with the vertical profile
   * there; Enter or Space chooses it as a click would; Escape removes it.
   */
  #key(e) {
    const moved = movedCursor(e.key, this.cursor, this.plan[this.next] ?? [this.area.width / 2, this.area.depth / 2], this.area);
    if (moved) [this.cursor, this.keyCursor] = [moved, true];
    else if ((e.key === 'Enter' || e.key === ' ') && this.cursor) this.#choose(this.cursor);
    else if (e.key === 'Escape' && this.cursor) [this.cursor, this.keyCursor] = [null, false];
    else return;
    e.preventDefault();
    this.frames.request({ force: true });
  }

  /** A click on the plan: that grid point is the next one (redo when recorded); outside the grid, a new point. */
  #click(e) {
    const p = this.#toPlan(e);
    if (p) this.#choose(p);
  }

  /** The grid point nearest `p` ([x, y] m) is the next one; farther than a third of the spacing from any, a new point there. */
  #choose(p) {
    let best = nearestPosition(this.plan, p, this.area.spacing);
    if (best < 0) {
      this.plan.push([+p[0].toFixed(2), +p[1].toFixed(2)]);
      best = this.plan.length - 1;
    }
    this.skipped.delete(best);
    this.next = best;
    this.frames.request({ force: true });
  }

  /** `full`: everything (a forced frame); else the texts, and the plan when it is stale. */
  #draw(full = true) {
    const rec = this.points.length;
    setText($('#survey-status'), this.next >= 0 ? `Next point ${this.next + 1} of ${this.plan.length} at x ${this.plan[this.next][0]} m, y ${this.plan[this.next][1]} m: hold the rod still there for ${HOLD_MS / 1000} s.` : 'Every grid point is recorded or skipped.');
    setText($('#survey-count'), `${rec} point${rec === 1 ? '' : 's'} recorded${this.skipped.size ? `, ${this.skipped.size} skipped` : ''}; rod ${this.still ? 'still' : 'moving'}.`);
    setText(
      $('#survey-fit'),
      this.fitted
        ? `Map refitted ${this.fitted.at.toLocaleTimeString()} on ${this.fitted.points} points (${fmt(this.fitted.fitMs, 2)} ms ${this.fitter.where}); heading-free: |B|, vertical and horizontal only (no heading known).`
        : 'The map appears after 3 points.',
    );
    // The plan's canvas and the anomaly table only when what they show
    // changed: a forced frame (a refit, a click, the quantity, a resize) or
    // points recorded. The frames the stream asks for (the rod's still or
    // moving, with every chunk of bytes) leave them as they are.
    if (full || this.planStale) this.#drawPlan();
    this.#profile();
  }

  #drawPlan() {
    this.planStale = false;
    const qi = Number($('#survey-quantity').value);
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
      cursor: this.keyCursor ? this.cursor : null,
      maxHeight: Math.max(240, Math.min(560, Math.round(0.6 * globalThis.innerHeight))),
    });
  }

  /** Strongest anomalies: local extrema of the deviation from the map's median, listed as a table. */
  #anomalies(q) {
    const body = $('#survey-anomalies tbody');
    if (!this.grid) return body.replaceChildren();
    this.grid.anomalies = findAnomalies(this.grid, q);
    body.replaceChildren(...anomalyRows(this.grid.anomalies));
  }

  /** The six sensors' heights at the point under the cursor, from the model. */
  #profile() {
    const out = $('#survey-profile');
    if (!this.fitted || !this.cursor) {
      drawProfile($('#survey-profile-plot'), {});
      return setText(out, 'Point at the plan (or focus it and use the arrow keys) for the vertical profile.');
    }
    this.profiler();
  }

  #profileNow() {
    const [at, heights, q] = [this.cursor, this.heights(), Number($('#survey-quantity').value)];
    if (!at) return;
    return this.fitter.profile(at, heights).then((p) => {
      if (!p) return;
      setText($('#survey-profile'), profileText(p, at, heights, q));
      drawProfile($('#survey-profile-plot'), { heights, values: heights.map((_, k) => p[k * 8 + q]), sds: heights.map((_, k) => p[k * 8 + 4 + q]), label: QUANTITIES[q] });
    });
  }

  // ------------------------------------------------------------ persistence

  #save() {
    clearTimeout(this.saveTimer);
    this.saveTimer = setTimeout(() => saveSurvey(this.store, { calibration: this.calibration, points: this.points, skipped: this.skipped, area: this.area, heights: $('#survey-heights').value }), 200);
  }

  async #restore() {
    const s = await loadSurvey(this.store);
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
    [this.points, this.skipped] = [s.points, s.skipped];
    this.next = this.#nextIndex(0);
    this.#showCalibration();
    this.refit();
  }
}
