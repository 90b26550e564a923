// The survey's plan view: floor coordinates in metres (x right, y up), the
// heat map of one quantity faded where the map is uncertain, the grid, the
// recorded points, the next point, the strongest anomalies, axes, a scale
// bar, the x arrow and a colour scale in µT.
//
// May import: nothing (it draws what survey.js hands it).

const M = { l: 44, r: 80, t: 14, b: 34 };

/** A canvas of `w` × `h` pixels for an image drawn scaled onto the plan. */
function cellCanvas(w, h) {
  const c = document.createElement('canvas');
  c.width = w;
  c.height = h;
  return c;
}

/** A perceptually ordered ramp (dark blue → teal → yellow), t in 0..1. */
function ramp(t) {
  const stops = [
    [68, 1, 84],
    [59, 82, 139],
    [33, 145, 140],
    [94, 201, 98],
    [253, 231, 37],
  ];
  const x = Math.min(1, Math.max(0, t)) * (stops.length - 1);
  const i = Math.min(stops.length - 2, Math.floor(x));
  const f = x - i;
  return stops[i].map((c, k) => Math.round(c + f * (stops[i + 1][k] - c)));
}

/** A round step near `span / n` (1, 2 or 5 times a power of ten). */
function niceStep(span, n) {
  const raw = span / n;
  const p = 10 ** Math.floor(Math.log10(raw));
  return [1, 2, 5, 10].map((k) => k * p).find((s) => s >= raw) ?? raw;
}

/** The canvas at `W` × `H` CSS pixels (its backing store at the device's resolution), cleared; its 2D context. */
function sized(canvas, W, H) {
  const dpr = globalThis.devicePixelRatio || 1;
  if (canvas.width !== Math.round(W * dpr) || canvas.height !== Math.round(H * dpr)) {
    canvas.width = Math.round(W * dpr);
    canvas.height = Math.round(H * dpr);
  }
  const g = canvas.getContext('2d');
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, W, H);
  return g;
}

/**
 * The plan of `area` in `canvas`: the plan fills the canvas's width and the
 * canvas is as tall as the plan needs (at most `maxHeight` CSS pixels), so a
 * wide room leaves no empty band under it. The colour scale stands beside the
 * plan. `cursor` ([x, y] m): the place the vertical profile is of, marked.
 */
export function drawPlan(canvas, { area, plan, points, skipped, next, grid, quantity, label, changes, cursor, maxHeight = 560 }) {
  const W = canvas.clientWidth || 600;
  const w = Math.max(area.width, 0.1);
  const d = Math.max(area.depth, 0.1);
  const s = Math.max(1, Math.min((W - M.l - M.r) / w, (maxHeight - M.t - M.b) / d));
  const H = Math.ceil(d * s + M.t + M.b);
  if (Math.abs((canvas.clientHeight || 0) - H) >= 1) canvas.style.height = `${H}px`;
  const g = sized(canvas, W, H);
  const X = (x) => M.l + x * s;
  const Y = (y) => M.t + (d - y) * s;
  const view = { toPlan: (px, py) => [(px - M.l) / s, d - (py - M.t) / s].every((v, k) => v >= -0.5 && v <= [w, d][k] + 0.5) ? [(px - M.l) / s, d - (py - M.t) / s] : null };

  g.fillStyle = '#f4f4f4';
  g.fillRect(X(0), Y(d), w * s, d * s);
  let lo = 0;
  let hi = 1;
  if (grid) {
    const { nx, ny, step, mean, sd, noise } = grid;
    const vals = [];
    for (let k = 0; k < nx * ny; k++) if (Number.isFinite(mean[k * 3 + quantity])) vals.push(mean[k * 3 + quantity]);
    lo = Math.min(...vals);
    hi = Math.max(...vals);
    if (!(hi > lo)) hi = lo + 1;
    // One pixel a cell (row 0 at the top: the largest y), drawn scaled up
    // with no smoothing: one image instead of a fill a cell.
    const img = new ImageData(nx, ny);
    for (let j = 0; j < ny; j++) {
      for (let i = 0; i < nx; i++) {
        const v = mean[(j * nx + i) * 3 + quantity];
        if (!Number.isFinite(v)) continue;
        const [r, gg, b] = ramp((v - lo) / (hi - lo));
        // Fading: opaque where the posterior sd is small against the prior magnitude.
        const a = Math.max(0.08, 1 - sd(i, j, quantity) / (noise[quantity] || 1));
        img.data.set([r, gg, b, Math.round(a * 255)], ((ny - 1 - j) * nx + i) * 4);
      }
    }
    const cells = cellCanvas(nx, ny);
    cells.getContext('2d').putImageData(img, 0, 0);
    // The cells at the edges are centred on them: clipped to the plan.
    g.save();
    g.beginPath();
    g.rect(X(0), Y(d), w * s, d * s);
    g.clip();
    g.imageSmoothingEnabled = false;
    g.drawImage(cells, X(-step / 2), Y((ny - 1) * step + step / 2), nx * step * s, ny * step * s);
    g.restore();
  }
  // Axes with ticks, metres.
  g.strokeStyle = '#333';
  g.fillStyle = '#222';
  g.lineWidth = 1;
  g.font = '11px system-ui, sans-serif';
  g.strokeRect(X(0), Y(d), w * s, d * s);
  const tick = niceStep(Math.max(w, d), 6);
  g.textAlign = 'center';
  for (let x = 0; x <= w + 1e-9; x += tick) g.fillText(String(+x.toFixed(3)), X(x), Y(0) + 14);
  g.textAlign = 'right';
  for (let y = 0; y <= d + 1e-9; y += tick) g.fillText(String(+y.toFixed(3)), X(0) - 4, Y(y) + 4);
  g.textAlign = 'center';
  g.fillText('x (m)', X(w / 2), Y(0) + 28);
  g.save();
  g.translate(10, Y(d / 2));
  g.rotate(-Math.PI / 2);
  g.fillText('y (m)', 0, 0);
  g.restore();
  // Scale bar and the x arrow, bottom left of the plan.
  const bar = niceStep(w, 4);
  g.fillRect(X(0) + 8, Y(0) - 10, bar * s, 3);
  g.textAlign = 'left';
  g.fillText(`${bar} m`, X(0) + 12 + bar * s, Y(0) - 6);
  g.beginPath();
  g.moveTo(X(0) + 8, Y(0) - 22);
  g.lineTo(X(0) + 38, Y(0) - 22);
  g.lineTo(X(0) + 32, Y(0) - 26);
  g.moveTo(X(0) + 38, Y(0) - 22);
  g.lineTo(X(0) + 32, Y(0) - 18);
  g.stroke();
  g.fillText('x', X(0) + 42, Y(0) - 18);
  // The grid, recorded and skipped points, the next one: one path of each
  // kind (a grid of thousands of points is a few draws, not thousands).
  const done = new Set(points.map((p) => p.i));
  const [open, recorded, crossed] = [new Path2D(), new Path2D(), new Path2D()];
  for (const [i, [x, y]] of plan.entries()) {
    const [px, py] = [X(x), Y(y)];
    if (skipped.has(i)) {
      crossed.moveTo(px - 3, py - 3);
      crossed.lineTo(px + 3, py + 3);
      crossed.moveTo(px + 3, py - 3);
      crossed.lineTo(px - 3, py + 3);
    } else {
      const r = done.has(i) ? 3 : 1.5;
      const path = done.has(i) ? recorded : open;
      path.moveTo(px + r, py);
      path.arc(px, py, r, 0, 2 * Math.PI);
    }
  }
  g.fillStyle = '#888';
  g.fill(open);
  g.fillStyle = '#000';
  g.fill(recorded);
  g.strokeStyle = '#a00';
  g.stroke(crossed);
  if (next >= 0 && plan[next]) {
    const [x, y] = plan[next];
    g.strokeStyle = '#d40';
    g.lineWidth = 2;
    g.beginPath();
    g.arc(X(x), Y(y), 8, 0, 2 * Math.PI);
    g.stroke();
    g.lineWidth = 1;
  }
  if (cursor) {
    const [cx, cy] = [X(cursor[0]), Y(cursor[1])];
    for (const [c, k] of [['#fff', 3], ['#000', 1]]) {
      g.strokeStyle = c;
      g.lineWidth = k;
      g.beginPath();
      g.moveTo(cx - 9, cy);
      g.lineTo(cx + 9, cy);
      g.moveTo(cx, cy - 9);
      g.lineTo(cx, cy + 9);
      g.stroke();
    }
    g.lineWidth = 1;
  }
  // The strongest anomalies with their value.
  for (const [k, a] of (grid?.anomalies ?? []).entries()) {
    g.strokeStyle = '#fff';
    g.fillStyle = '#000';
    g.beginPath();
    g.moveTo(X(a.x), Y(a.y) - 7);
    g.lineTo(X(a.x) + 6, Y(a.y) + 5);
    g.lineTo(X(a.x) - 6, Y(a.y) + 5);
    g.closePath();
    g.fill();
    g.stroke();
    g.textAlign = 'left';
    g.fillText(`${k + 1}: ${a.d > 0 ? '+' : ''}${a.d.toFixed(1)} µT`, X(a.x) + 8, Y(a.y) + 4);
  }
  // Against an earlier map: the regions of change and the samples beyond 3σ.
  if (changes) {
    g.strokeStyle = '#c00';
    g.lineWidth = 2;
    for (const r of changes.regions) g.strokeRect(X(r.min_m[0]) - 6, Y(r.max_m[1]) - 6, (r.max_m[0] - r.min_m[0]) * s + 12, (r.max_m[1] - r.min_m[1]) * s + 12);
    g.lineWidth = 1;
    for (const b of changes.beyond) {
      g.beginPath();
      g.arc(X(b.x), Y(b.y), 5, 0, 2 * Math.PI);
      g.stroke();
    }
  }
  // The colour scale, µT, beside the plan, with round ticks.
  if (grid) {
    const x0 = X(w) + 14;
    const h = d * s;
    const rows = Math.max(1, Math.round(h));
    const scale = new ImageData(1, rows);
    for (let k = 0; k < rows; k++) scale.data.set([...ramp(1 - k / rows), 255], k * 4);
    const column = cellCanvas(1, rows);
    column.getContext('2d').putImageData(scale, 0, 0);
    g.drawImage(column, x0, M.t, 12, h);
    g.strokeStyle = '#222';
    g.fillStyle = '#222';
    g.textAlign = 'left';
    const step = niceStep(hi - lo, Math.max(2, Math.min(6, Math.floor(h / 40))));
    const digits = Math.max(0, -Math.floor(Math.log10(step)));
    g.beginPath();
    for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9 * step; v += step) {
      const y = M.t + h * (1 - (v - lo) / (hi - lo));
      g.moveTo(x0 + 12, y);
      g.lineTo(x0 + 16, y);
      g.fillText(v.toFixed(digits), x0 + 18, y + 4);
    }
    g.stroke();
    g.save();
    g.translate(x0 + 52, M.t + h / 2);
    g.rotate(-Math.PI / 2);
    g.textAlign = 'center';
    g.fillText(`${label} (µT)`, 0, 0);
    g.restore();
  }
  canvas.setAttribute('aria-label', grid ? `Plan view, ${label} at ${grid.z} m from ${lo.toFixed(1)} to ${hi.toFixed(1)} µT; ${points.length} points recorded; the anomalies are listed in the table below.` : `Plan view of the survey grid, ${area.width} by ${area.depth} m; ${points.length} points recorded.`);
  return view;
}

/**
 * The vertical profile at one place: `values` and their standard deviations
 * `sds` (µT) at each of `heights` (m), a dot a sensor with a ±1σ bar, height
 * up. Empty without values.
 */
export function drawProfile(canvas, { heights, values, sds, label }) {
  const W = canvas.clientWidth || 280;
  const H = canvas.clientHeight || 200;
  const g = sized(canvas, W, H);
  if (!values?.length) return;
  const m = { l: 40, r: 10, t: 10, b: 32 };
  const lo = Math.min(...values.map((v, k) => v - sds[k]));
  const hi = Math.max(...values.map((v, k) => v + sds[k]));
  const pad = Math.max((hi - lo) * 0.1, 0.5);
  const [vlo, vhi] = [lo - pad, hi + pad];
  const top = Math.max(...heights, 0.1) * 1.05;
  const X = (v) => m.l + ((v - vlo) / (vhi - vlo)) * (W - m.l - m.r);
  const Y = (z) => m.t + (1 - z / top) * (H - m.t - m.b);
  g.strokeStyle = '#333';
  g.fillStyle = '#222';
  g.font = '11px system-ui, sans-serif';
  g.strokeRect(m.l, m.t, W - m.l - m.r, H - m.t - m.b);
  g.textAlign = 'center';
  const vs = niceStep(vhi - vlo, 4);
  const digits = Math.max(0, -Math.floor(Math.log10(vs)));
  for (let v = Math.ceil(vlo / vs) * vs; v <= vhi; v += vs) g.fillText(v.toFixed(digits), X(v), H - m.b + 13);
  g.fillText(`${label} (µT)`, m.l + (W - m.l - m.r) / 2, H - 4);
  g.textAlign = 'right';
  const zs = niceStep(top, 4);
  for (let z = 0; z <= top; z += zs) g.fillText(String(+z.toFixed(3)), m.l - 4, Y(z) + 4);
  g.save();
  g.translate(10, m.t + (H - m.t - m.b) / 2);
  g.rotate(-Math.PI / 2);
  g.textAlign = 'center';
  g.fillText('height (m)', 0, 0);
  g.restore();
  g.strokeStyle = '#3b528b';
  g.beginPath();
  heights.forEach((z, k) => (k ? g.lineTo(X(values[k]), Y(z)) : g.moveTo(X(values[k]), Y(z))));
  g.stroke();
  g.beginPath();
  heights.forEach((z, k) => {
    g.moveTo(X(values[k] - sds[k]), Y(z));
    g.lineTo(X(values[k] + sds[k]), Y(z));
  });
  g.stroke();
  g.fillStyle = '#000';
  for (const [k, z] of heights.entries()) {
    g.beginPath();
    g.arc(X(values[k]), Y(z), 3, 0, 2 * Math.PI);
    g.fill();
  }
}
