// The live plot: field magnitude of each sensor over the last seconds, from
// engine.trace() ({t_ms: Float64Array, field_ut: [Float64Array x 6]}).

import { Surface, cssVars } from './canvas.js';

const COLOURS = ['s0', 's1', 's2', 's3', 's4', 's5', 'grid', 'axis', 'muted'];
const SVG = 'http://www.w3.org/2000/svg';
const MARGIN = { left: 40, right: 8, top: 8, bottom: 18 };

/**
 * Samples in one path of a line: each line is a run of paths, and only its
 * newest path changes while the rod streams (the older ones keep their
 * geometry; a path's whole point list is parsed, laid out and painted again
 * whenever it changes).
 */
const CHUNK = 48;
/**
 * The paths' x is time since `base` in ms; past this the lines are rebuilt on
 * a new base (SVG geometry is single precision: 1e6 ms keeps a tenth of a ms).
 */
const REBASE_MS = 1e6;

/**
 * The grid and its labels are drawn on the canvas, only when the scale
 * changes; the six lines are SVG paths over it. A redraw of a whole canvas
 * costs the page a commit of its pixels (about 8 ms for this one in software
 * compositing, bench "page cost"). The paths hold the samples in data units
 * (ms since a base, µT) and one transform maps them to the canvas's pixels, so
 * a frame moves the lines by changing that transform and appends the new
 * samples to the newest path of each line (vector-effect: non-scaling-stroke
 * keeps the stroke's width in pixels): it no longer rebuilds 6 x 600 points
 * (bench "page cost": the rebuild was half of the frame's script).
 */
export class LivePlot {
  constructor(canvas) {
    this.trace = null;
    this.scaleKey = null;
    this.surface = new Surface(canvas, (ctx, w, h) => this.#drawGrid(ctx, w, h));
    this.svg = document.createElementNS(SVG, 'svg');
    this.svg.setAttribute('class', 'plot-lines');
    this.svg.setAttribute('aria-hidden', 'true');
    // The plot area clips the samples of a path that went out of the window on the left.
    this.area = document.createElementNS(SVG, 'svg');
    this.group = document.createElementNS(SVG, 'g');
    this.area.appendChild(this.group);
    // One group per sensor, in order: sensor 5's line lies over sensor 0's, as it always did.
    this.sensorGroups = [];
    for (let k = 0; k < 6; k++) {
      const g = document.createElementNS(SVG, 'g');
      g.setAttribute('class', `line s${k}`);
      this.group.appendChild(g);
      this.sensorGroups.push(g);
    }
    this.svg.appendChild(this.area);
    this.attrs = new Map();
    /**
     * Per sensor: {paths, pen, point}; paths oldest first, each {path, d, n,
     * last} (n samples, `last` the newest one's time, ms).
     */
    this.lines = [];
    this.base = null;
    /** Time of the newest sample drawn, ms (the trace's clock). */
    this.lastT = -Infinity;
    canvas.after(this.svg);
  }

  /** `now`: draw at once (the caller is in an animation frame), else at the next frame. */
  update(trace, now = false) {
    this.trace = trace;
    const size = this.surface.size;
    if (!size) {
      this.surface.request();
      return;
    }
    const scale = this.#scale(size.w, size.h);
    const key = scale ? `${scale.lo},${scale.hi},${scale.step},${(scale.span / 1000).toFixed(1)},${size.w},${size.h}` : `none,${size.w},${size.h}`;
    if (key !== this.scaleKey) {
      this.scaleKey = key;
      if (now) this.surface.paintNow();
      else this.surface.request();
    }
    this.#lines(scale);
  }

  /** The value range over every sensor, padded, on round numbers; null when there is nothing to draw. */
  #scale(w, h) {
    const t = this.trace?.t_ms;
    const series = this.trace?.field_ut ?? [];
    const n = t ? t.length : 0;
    let lo = Infinity;
    let hi = -Infinity;
    for (const s of series) {
      const m = Math.min(n, s?.length ?? 0);
      for (let i = 0; i < m; i++) {
        const v = s[i];
        if (Number.isFinite(v)) {
          if (v < lo) lo = v;
          if (v > hi) hi = v;
        }
      }
    }
    if (!(hi >= lo) || n < 2) return null;
    if (hi - lo < 2) {
      const mid = (hi + lo) / 2;
      lo = mid - 1;
      hi = mid + 1;
    }
    const step = niceStep((hi - lo) / 4);
    lo = Math.floor(lo / step) * step;
    hi = Math.ceil(hi / step) * step;
    const t0 = t[0];
    const span = Math.max(t[n - 1] - t0, 1);
    const pw = w - MARGIN.left - MARGIN.right;
    const ph = h - MARGIN.top - MARGIN.bottom;
    return {
      lo,
      hi,
      step,
      span,
      t0,
      pw,
      ph,
      w,
      h,
      x: (ti) => MARGIN.left + ((ti - t0) / span) * pw,
      y: (v) => MARGIN.top + (1 - (v - lo) / (hi - lo)) * ph,
    };
  }

  #drawGrid(ctx, w, h) {
    const c = cssVars(this.surface.canvas, COLOURS);
    ctx.font = '11px ui-monospace, SFMono-Regular, Menlo, Consolas, monospace';
    const sc = this.#scale(w, h);
    // A resize comes here first: the lines follow the new size.
    this.#lines(sc);
    if (!sc) {
      ctx.fillStyle = c.muted;
      ctx.textAlign = 'center';
      ctx.textBaseline = 'middle';
      ctx.fillText('no data yet', w / 2, h / 2);
      return;
    }
    const { lo, hi, step, span, y } = sc;
    const { left, right } = MARGIN;
    ctx.lineWidth = 1;
    ctx.strokeStyle = c.grid;
    ctx.fillStyle = c.muted;
    ctx.textAlign = 'right';
    ctx.textBaseline = 'middle';
    ctx.beginPath();
    for (let v = lo; v <= hi + step / 2; v += step) {
      const yy = Math.round(y(v)) + 0.5;
      ctx.moveTo(left, yy);
      ctx.lineTo(w - right, yy);
      ctx.fillText(trimNumber(v, step), left - 5, yy);
    }
    ctx.stroke();
    ctx.textAlign = 'left';
    ctx.textBaseline = 'alphabetic';
    ctx.fillText(`last ${(span / 1000).toFixed(1)} s`, left, h - 4);
    ctx.textAlign = 'right';
    ctx.fillText('µT', w - right, h - 4);
  }

  /** Sets an attribute only when it changes (setting it, even to the value it has, is a DOM change). */
  #set(node, name, value) {
    let m = this.attrs.get(node);
    if (!m) this.attrs.set(node, (m = {}));
    if (m[name] === value) return;
    m[name] = value;
    node.setAttribute(name, value);
  }

  /**
   * The lines: the samples newer than the last drawn appended, the paths
   * that left the window removed, and the transform from data units to the
   * canvas's CSS pixels. Gaps (NaN) break a line.
   */
  #lines(sc) {
    const t = this.trace?.t_ms;
    const series = this.trace?.field_ut ?? [];
    const n = t ? t.length : 0;
    if (!sc || n === 0) {
      this.#clear();
      return;
    }
    // The first sample of the trace is new (a new session, a long pause, the
    // page shown again): the window has nothing in common with what is drawn.
    const tLast = t[n - 1];
    if (this.base === null || t[0] > this.lastT || tLast < this.lastT || tLast - this.base > REBASE_MS) {
      this.#clear();
      this.base = t[0];
    }
    let from = n;
    while (from > 0 && t[from - 1] > this.lastT) from--;
    if (from < n) {
      const base = this.base;
      for (let k = 0; k < series.length; k++) {
        const s = series[k];
        if (!s || !this.sensorGroups[k]) continue;
        this.#append((this.lines[k] ??= { paths: [], pen: false, point: '' }), k, t, s, from, Math.min(n, s.length), base);
      }
      this.lastT = tLast;
    }
    // Paths whose newest sample is older than the window's first.
    for (const line of this.lines) {
      const paths = line?.paths;
      while (paths && paths.length > 1 && paths[0].last < sc.t0) paths.shift().path.remove();
    }
    // x_px = left + (t - t0) pw / span, y_px = top + (hi - v) ph / (hi - lo),
    // relative to the plot area's corner (left - 1, 0).
    const kx = sc.pw / sc.span;
    const ky = sc.ph / (sc.hi - sc.lo);
    const ex = 1 + (this.base - sc.t0) * kx;
    const ey = MARGIN.top + sc.hi * ky;
    this.#set(this.svg, 'viewBox', `0 0 ${sc.w} ${sc.h}`);
    this.#set(this.area, 'x', String(MARGIN.left - 1));
    this.#set(this.area, 'width', String(Math.max(0, sc.w - MARGIN.left + 1)));
    this.#set(this.area, 'height', String(sc.h));
    this.#set(this.group, 'transform', `matrix(${kx} 0 0 ${-ky} ${ex} ${ey})`);
  }

  /**
   * Samples from..to of sensor k onto its newest path, a new path every
   * CHUNK samples. `line`: {paths, pen, point}: the pen is down when the
   * newest sample drawn was a number, `point` is that sample ("x y").
   */
  #append(line, k, t, s, from, to, base) {
    let open = line.paths[line.paths.length - 1];
    let d = '';
    const flush = () => {
      if (!d) return;
      open.d += d;
      open.path.setAttribute('d', open.d);
      d = '';
    };
    for (let i = from; i < to; i++) {
      if (!open || open.n >= CHUNK) {
        flush();
        const path = document.createElementNS(SVG, 'path');
        this.sensorGroups[k].appendChild(path);
        // A new path starts where the last one ended, so the line goes on.
        open = { path, d: line.pen ? `M${line.point}` : '', n: 0, last: -Infinity };
        line.paths.push(open);
      }
      open.n++;
      open.last = t[i];
      const v = s[i];
      if (!Number.isFinite(v)) {
        line.pen = false;
        continue;
      }
      const point = `${Math.round((t[i] - base) * 10) / 10} ${Math.round(v * 1000) / 1000}`;
      d += (line.pen ? 'L' : 'M') + point;
      line.pen = true;
      line.point = point;
    }
    flush();
  }

  #clear() {
    for (const line of this.lines) for (const p of line?.paths ?? []) p.path.remove();
    this.lines = [];
    this.base = null;
    this.lastT = -Infinity;
  }
}

function niceStep(raw) {
  const p = 10 ** Math.floor(Math.log10(raw));
  const f = raw / p;
  return (f <= 1 ? 1 : f <= 2 ? 2 : f <= 5 ? 5 : 10) * p;
}

function trimNumber(v, step) {
  const digits = step >= 1 ? 0 : Math.min(3, Math.ceil(-Math.log10(step)));
  return v.toFixed(digits);
}
