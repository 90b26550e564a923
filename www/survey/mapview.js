// What the page says of the map's predictions (made by fitjob.js): the
// strongest anomalies (local extrema of the deviation from the map's
// median), as a table, and the vertical profile under the cursor. The plan
// itself is drawn by plan.js.
//
// May import: ../dom.js only.

import { el, fmt } from '../dom.js';

/** Names of the heading-free quantities, in the map's order. */
export const QUANTITIES = ['|B|', 'vertical', 'horizontal'];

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

/** The vertical profile at `at` ([x, y], m) in words: quantity `q` of the predictions `p` (rows of 8) at each of `heights` (m). */
export function profileText(p, at, heights, q) {
  return `At x ${fmt(at[0], 2)} m, y ${fmt(at[1], 2)} m, ${QUANTITIES[q]}: ` + heights.map((h, k) => `${h} m ${fmt(p[k * 8 + q], 2)} ± ${fmt(p[k * 8 + 4 + q], 2)} µT`).join('; ');
}
