// What the page says of the map's predictions (made by fitjob.js): the
// strongest anomalies (local extrema of the deviation from the map's
// median), as a table, and the vertical profile under the cursor. The plan
// itself is drawn by plan.js.
//
// May import: ../dom.js only.

import { el, fmt } from '../dom.js';

/** Names of the heading-free quantities, in the map's order. */
export const QUANTITIES = ['|B|', 'vertical', 'horizontal'];

/**
 * How far out of the map's own uncertainty a deviation must stand to be
 * called an anomaly: 3 posterior standard deviations of the map at that
 * place (a Gaussian deviation is beyond 3σ 0.3 % of the time).
 */
export const ANOMALY_SIGMAS = 3;

/**
 * The five strongest anomalies of quantity `q`: local extrema of its
 * deviation from the grid's median (the building's undisturbed field) that
 * stand out of the map's uncertainty there (`grid.sd`, by [`ANOMALY_SIGMAS`]).
 * A plateau is one extremum (its first cell in scan order), and a map that
 * is flat within its uncertainty has none. `{ x, y m, v µT, d µT }`.
 */
export function findAnomalies(grid, q) {
  const { nx, ny, step, mean } = grid;
  const v = (i, j) => mean[(j * nx + i) * 3 + q];
  const sd = (i, j) => (grid.sd ? grid.sd(i, j, q) : 0);
  const all = [];
  for (let j = 0; j < ny; j++) for (let i = 0; i < nx; i++) if (Number.isFinite(v(i, j))) all.push(v(i, j));
  all.sort((a, b) => a - b);
  const med = all[all.length >> 1];
  const ext = [];
  for (let j = 1; j < ny - 1; j++) {
    for (let i = 1; i < nx - 1; i++) {
      const d = v(i, j) - med;
      if (!Number.isFinite(d) || !(Math.abs(d) > ANOMALY_SIGMAS * (sd(i, j) || 0))) continue;
      let peak = true;
      for (let b = -1; b <= 1 && peak; b++) {
        for (let a = -1; a <= 1; a++) {
          if (!(a || b)) continue;
          const n = Math.abs(v(i + a, j + b) - med);
          // A neighbour before it in scan order wins a tie: one cell a plateau.
          if (n > Math.abs(d) || (n === Math.abs(d) && (b < 0 || (b === 0 && a < 0)))) peak = false;
        }
      }
      if (peak) ext.push({ x: i * step, y: j * step, d, v: v(i, j) });
    }
  }
  ext.sort((a, b) => Math.abs(b.d) - Math.abs(a.d));
  return ext.slice(0, 5);
}

/** The anomaly table's rows. */
export function anomalyRows(anomalies) {
  if (!anomalies.length) return [el('tr', {}, el('td', { colspan: '5' }, `None: no deviation stands out of the map's uncertainty by ${ANOMALY_SIGMAS}σ.`))];
  return anomalies.map((a, k) => el('tr', {}, el('td', {}, String(k + 1)), el('td', {}, fmt(a.x, 2)), el('td', {}, fmt(a.y, 2)), el('td', {}, fmt(a.v, 2)), el('td', {}, (a.d > 0 ? '+' : '') + fmt(a.d, 2))));
}

/** The vertical profile at `at` ([x, y], m) in words: quantity `q` of the predictions `p` (rows of 8) at each of `heights` (m). */
export function profileText(p, at, heights, q) {
  return `At x ${fmt(at[0], 2)} m, y ${fmt(at[1], 2)} m, ${QUANTITIES[q]}: ` + heights.map((h, k) => `${h} m ${fmt(p[k * 8 + q], 2)} ± ${fmt(p[k * 8 + 4 + q], 2)} µT`).join('; ');
}
