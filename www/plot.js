// The live plot: field magnitude of each sensor over the last seconds, from
// engine.trace() ({t_ms: Float64Array, field_ut: [Float64Array x 6]}).

import { Surface, cssVars } from './canvas.js';

const COLOURS = ['s0', 's1', 's2', 's3', 's4', 's5', 'grid', 'axis', 'muted'];
const SVG = 'http://www.w3.org/2000/svg';
const MARGIN = { left: 40, right: 8, top: 8, bottom: 18 };

/**
 * The grid and its labels are drawn on the canvas, only when the scale
 * changes; the six lines are SVG paths over it, updated on every frame. A
 * redraw of a whole canvas costs the page a commit of its pixels (about 8 ms
 * for this one in software compositing, bench "page cost"); a path's new
 * points cost a small paint.
 */
export class LivePlot {
  constructor(canvas) {
    this.trace = null;
    this.scaleKey = null;
    this.surface = new Surface(canvas, (ctx, w, h) => this.#drawGrid(ctx, w, h));
    this.svg = document.createElementNS(SVG, 'svg');
    this.svg.setAttribute('class', 'plot-lines');
    this.svg.setAttribute('aria-hidden', 'true');
    this.paths = [];
    for (let k = 0; k < 6; k++) {
      const path = document.createElementNS(SVG, 'path');
      path.setAttribute('class', `line s${k}`);
      this.svg.appendChild(path);
      this.paths.push(path);
    }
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

  /** One path per sensor, in the canvas's CSS pixels; gaps (NaN) break the line. */
  #lines(sc) {
    const t = this.trace?.t_ms;
    const series = this.trace?.field_ut ?? [];
    if (sc) this.svg.setAttribute('viewBox', `0 0 ${sc.w} ${sc.h}`);
    this.paths.forEach((path, k) => {
      const s = series[k];
      let d = '';
      if (sc && s && t) {
        const m = Math.min(t.length, s.length);
        let pen = false;
        for (let i = 0; i < m; i++) {
          const v = s[i];
          if (!Number.isFinite(v)) {
            pen = false;
            continue;
          }
          d += `${pen ? 'L' : 'M'}${sc.x(t[i]).toFixed(1)} ${sc.y(v).toFixed(1)}`;
          pen = true;
        }
      }
      if (path.getAttribute('d') !== d) path.setAttribute('d', d);
    });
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
