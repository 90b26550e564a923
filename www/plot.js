// The live plot: field magnitude of each sensor over the last seconds, from
// engine.trace() ({t_ms: Float64Array, field_ut: [Float64Array x 6]}).

import { Surface, cssVars } from './canvas.js';

const COLOURS = ['s0', 's1', 's2', 's3', 's4', 's5', 'grid', 'axis', 'muted'];

export class LivePlot {
  constructor(canvas) {
    this.trace = null;
    this.surface = new Surface(canvas, (ctx, w, h) => this.#draw(ctx, w, h));
  }

  /** `now`: draw at once (the caller is in an animation frame), else at the next frame. */
  update(trace, now = false) {
    this.trace = trace;
    if (now) this.surface.paintNow();
    else this.surface.request();
  }

  #draw(ctx, w, h) {
    const c = cssVars(this.surface.canvas, COLOURS);
    const font = '11px ui-monospace, SFMono-Regular, Menlo, Consolas, monospace';
    ctx.font = font;
    const t = this.trace?.t_ms;
    const series = this.trace?.field_ut ?? [];
    const n = t ? t.length : 0;

    // The value range over every sensor, padded, on round numbers.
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
    const left = 40;
    const right = 8;
    const top = 8;
    const bottom = 18;
    const pw = w - left - right;
    const ph = h - top - bottom;

    if (!(hi >= lo) || n < 2) {
      ctx.fillStyle = c.muted;
      ctx.textAlign = 'center';
      ctx.textBaseline = 'middle';
      ctx.fillText('no data yet', w / 2, h / 2);
      return;
    }
    if (hi - lo < 2) {
      const mid = (hi + lo) / 2;
      lo = mid - 1;
      hi = mid + 1;
    }
    const step = niceStep((hi - lo) / 4);
    lo = Math.floor(lo / step) * step;
    hi = Math.ceil(hi / step) * step;

    const t0 = t[0];
    const t1 = t[n - 1];
    const span = Math.max(t1 - t0, 1);
    const x = (ti) => left + ((ti - t0) / span) * pw;
    const y = (v) => top + (1 - (v - lo) / (hi - lo)) * ph;

    // Grid and labels.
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

    // One polyline per sensor; gaps (NaN) break the line.
    ctx.lineWidth = 1.5;
    ctx.lineJoin = 'round';
    series.forEach((s, k) => {
      if (!s) return;
      const m = Math.min(n, s.length);
      ctx.strokeStyle = c[`s${k}`] ?? c.axis;
      ctx.beginPath();
      let pen = false;
      for (let i = 0; i < m; i++) {
        const v = s[i];
        if (!Number.isFinite(v)) {
          pen = false;
          continue;
        }
        const xx = x(t[i]);
        const yy = y(v);
        if (pen) ctx.lineTo(xx, yy);
        else ctx.moveTo(xx, yy);
        pen = true;
      }
      ctx.stroke();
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
