// The coverage sphere: directions of gravity and of the field in the reference
// sensor's frame (engine.coverage(reference)), as two orthographic discs,
// the front hemisphere (+z toward the viewer) and the back one (seen from -z).
// Gravity: filled dots; field: open diamonds (shape as well as colour); the
// field directions seen while turning: small squares (larger for one IMU,
// where they are the whole picture, as in MotionCal).

import { Surface, cssVars } from './canvas.js';

const COLOURS = ['gravity', 'field', 'motion', 'grid', 'axis', 'muted', 'surface'];

export class CoverageSphere {
  constructor(canvas) {
    this.coverage = null;
    this.single = false;
    this.surface = new Surface(canvas, (ctx, w, h) => this.#draw(ctx, w, h));
  }

  setSingle(single) {
    this.single = single;
    this.surface.request();
  }

  /** `now`: draw at once (the caller is in an animation frame), else at the next frame. */
  update(coverage, now = false) {
    this.coverage = coverage;
    if (now) this.surface.paintNow();
    else this.surface.request();
  }

  #draw(ctx, w, h) {
    const c = cssVars(this.surface.canvas, COLOURS);
    const labelH = 16;
    const gap = 16;
    const r = Math.max(10, Math.min((w - gap) / 4, (h - labelH) / 2) - 4);
    const cy = labelH + (h - labelH) / 2;
    const discs = [
      { cx: w / 2 - r - gap / 2, label: 'front (+z)', sign: 1 },
      { cx: w / 2 + r + gap / 2, label: 'back (\u2212z)', sign: -1 },
    ];
    ctx.font = '11px system-ui, -apple-system, "Segoe UI", Roboto, sans-serif';
    ctx.textAlign = 'center';
    ctx.textBaseline = 'alphabetic';
    const cov = this.coverage;

    for (const d of discs) {
      // Rim, polar-angle rings at 30° and 60°, and the axes.
      ctx.fillStyle = c.surface;
      ctx.beginPath();
      ctx.arc(d.cx, cy, r, 0, 2 * Math.PI);
      ctx.fill();
      ctx.strokeStyle = c.grid;
      ctx.lineWidth = 1;
      for (const a of [30, 60]) {
        ctx.beginPath();
        ctx.arc(d.cx, cy, r * Math.sin((a * Math.PI) / 180), 0, 2 * Math.PI);
        ctx.stroke();
      }
      ctx.beginPath();
      ctx.moveTo(d.cx - r, cy);
      ctx.lineTo(d.cx + r, cy);
      ctx.moveTo(d.cx, cy - r);
      ctx.lineTo(d.cx, cy + r);
      ctx.stroke();
      ctx.strokeStyle = c.axis;
      ctx.beginPath();
      ctx.arc(d.cx, cy, r, 0, 2 * Math.PI);
      ctx.stroke();
      ctx.fillStyle = c.muted;
      ctx.fillText(d.label, d.cx, 12);
      // Axis letters: x to the right on the front, to the left on the back.
      ctx.fillText('+x', d.cx + d.sign * (r - 10), cy - 4);
      ctx.fillText('+y', d.cx + 10, cy - r + 12);
    }

    if (!cov) return;
    const project = (v) => {
      if (!Array.isArray(v) || v.length < 3) return null;
      const [x, y, z] = v;
      if (![x, y, z].every(Number.isFinite)) return null;
      const n = Math.hypot(x, y, z) || 1;
      const d = z / n >= 0 ? discs[0] : discs[1];
      return [d.cx + d.sign * (x / n) * r, cy - (y / n) * r];
    };

    // Motion samples first (faint), then the poses on top.
    ctx.fillStyle = c.motion;
    const s = this.single ? 3 : 2;
    for (const v of cov.motion_field ?? []) {
      const p = project(v);
      if (p) ctx.fillRect(p[0] - s / 2, p[1] - s / 2, s, s);
    }
    ctx.fillStyle = c.gravity;
    for (const v of cov.gravity ?? []) {
      const p = project(v);
      if (!p) continue;
      ctx.beginPath();
      ctx.arc(p[0], p[1], 4, 0, 2 * Math.PI);
      ctx.fill();
    }
    ctx.strokeStyle = c.field;
    ctx.lineWidth = 2;
    for (const v of cov.field ?? []) {
      const p = project(v);
      if (!p) continue;
      ctx.beginPath();
      ctx.moveTo(p[0], p[1] - 5);
      ctx.lineTo(p[0] + 5, p[1]);
      ctx.lineTo(p[0], p[1] + 5);
      ctx.lineTo(p[0] - 5, p[1]);
      ctx.closePath();
      ctx.stroke();
    }
  }
}
