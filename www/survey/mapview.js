// What the plan shows of the map: its predictions on a grid over the area
// (means for the colour, standard deviations on a coarser grid for the
// fading), the strongest anomalies (local extrema of the deviation from the
// map's median) and the vertical profile under the cursor. The plan itself
// is drawn by plan.js.
//
// May import: ../dom.js only (the FieldMap comes in as an argument).

import { el, fmt } from '../dom.js';

/** Names of the heading-free quantities, in the map's order. */
export const QUANTITIES = ['|B|', 'vertical', 'horizontal'];

/**
 * Predictions of `map` over `area` ({width, depth}, m) at height z (m), on
 * 64 steps along the longer side; sd on a grid 4 times coarser. `noise`:
 * each quantity's magnitude (µT), the fading's scale.
 */
export function predictGrid(map, area, z, noise) {
  const { width, depth } = area;
  const step = Math.max(width, depth) / 64 || 0.1;
  const nx = Math.floor(width / step) + 1;
  const ny = Math.floor(depth / step) + 1;
  const pts = new Float64Array(nx * ny * 3);
  for (let j = 0; j < ny; j++) for (let i = 0; i < nx; i++) pts.set([i * step, j * step, z], (j * nx + i) * 3);
  const mean = map.predictMean(pts);
  const cs = 4;
  const cx = Math.ceil(nx / cs);
  const cy = Math.ceil(ny / cs);
  const cp = new Float64Array(cx * cy * 3);
  for (let j = 0; j < cy; j++) for (let i = 0; i < cx; i++) cp.set([Math.min(i * cs, nx - 1) * step, Math.min(j * cs, ny - 1) * step, z], (j * cx + i) * 3);
  const full = map.predict(cp);
  const sd = (i, j, q) => full[((Math.floor(j / cs) * cx + Math.floor(i / cs)) * 8) + 4 + q];
  return { nx, ny, step, z, mean, sd, noise: noise ?? [1, 1, 1] };
}

/** The five strongest local extrema of quantity `q`'s deviation from the grid's median: { x, y m, v µT, d µT }. */
export function findAnomalies(grid, q) {
  const { nx, ny, step, mean } = grid;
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
  return ext.slice(0, 5);
}

/** The anomaly table's rows. */
export function anomalyRows(anomalies) {
  return anomalies.map((a, k) => el('tr', {}, el('td', {}, String(k + 1)), el('td', {}, fmt(a.x, 2)), el('td', {}, fmt(a.y, 2)), el('td', {}, fmt(a.v, 2)), el('td', {}, (a.d > 0 ? '+' : '') + fmt(a.d, 2))));
}

/** The vertical profile at `at` ([x, y], m): quantity `q` from `map` at each of `heights` (m), in words. */
export function profileText(map, at, heights, q) {
  const pts = new Float64Array(heights.flatMap((h) => [at[0], at[1], h]));
  const p = map.predict(pts);
  return `At x ${fmt(at[0], 2)} m, y ${fmt(at[1], 2)} m, ${QUANTITIES[q]}: ` + heights.map((h, k) => `${h} m ${fmt(p[k * 8 + q], 2)} ± ${fmt(p[k * 8 + 4 + q], 2)} µT`).join('; ');
}
