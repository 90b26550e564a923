// The survey's anomaly finder (www/survey/mapview.js), in Node: no page needed.
// An anomaly is a claim about the room: raised where a deviation stands out of
// the map's uncertainty, and nowhere else.
import assert from 'node:assert/strict';
import { test } from 'node:test';
import { findAnomalies, ANOMALY_SIGMAS } from '../../www/survey/mapview.js';

/** A grid of nx × ny cells, `step` m apart, of |B| = f(x, y) (µT), with posterior sd `sd` everywhere. */
function grid(nx, ny, step, f, sd) {
  const mean = new Float64Array(nx * ny * 3);
  for (let j = 0; j < ny; j++) for (let i = 0; i < nx; i++) mean[(j * nx + i) * 3] = f(i * step, j * step);
  return { nx, ny, step, mean, sd: () => sd };
}

test('a flat map has no anomaly, however many cells tie', () => {
  assert.deepEqual(findAnomalies(grid(40, 30, 0.25, () => 49.06, 0.4), 0), []);
  // Flat with a posterior sd of 0 (a map that knows the field exactly): still none.
  assert.deepEqual(findAnomalies(grid(40, 30, 0.25, () => 49.06, 0), 0), []);
});

test('a dipole-like bump is one anomaly, at the bump, with its deviation', () => {
  const bump = (x, y) => 49 - 8 * Math.exp(-((x - 2) ** 2 + (y - 1.5) ** 2) / 0.1);
  const a = findAnomalies(grid(41, 31, 0.1, bump, 0.4), 0);
  assert.equal(a.length, 1, JSON.stringify(a));
  assert.ok(Math.abs(a[0].x - 2) < 1e-9 && Math.abs(a[0].y - 1.5) < 1e-9, JSON.stringify(a[0]));
  assert.ok(Math.abs(a[0].d + 8) < 1e-6 && Math.abs(a[0].v - 41) < 1e-9, JSON.stringify(a[0]));
});

test('a bump within the map uncertainty is not called an anomaly', () => {
  const small = (x, y) => 49 + 1.0 * Math.exp(-((x - 2) ** 2 + (y - 1.5) ** 2) / 0.1);
  // 1 µT against 3 × 0.4 µT: not beyond the map's own uncertainty.
  assert.ok(1.0 < ANOMALY_SIGMAS * 0.4);
  assert.deepEqual(findAnomalies(grid(41, 31, 0.1, small, 0.4), 0), []);
  // The same bump mapped ten times surer is one.
  assert.equal(findAnomalies(grid(41, 31, 0.1, small, 0.04), 0).length, 1);
});

test('a plateau is one anomaly, not one a cell', () => {
  const mesa = (x, y) => (Math.abs(x - 2) <= 0.2 && Math.abs(y - 1.5) <= 0.2 ? 55 : 49);
  const a = findAnomalies(grid(41, 31, 0.1, mesa, 0.4), 0);
  assert.equal(a.length, 1, JSON.stringify(a));
  assert.ok(a[0].d > 5.9);
});

test('the five strongest, strongest first', () => {
  const many = (x, y) => 49 + [1, 2, 3, 4, 5, 6].reduce((s, k) => s + (k + 2) * Math.exp(-((x - k * 0.6) ** 2 + (y - 1) ** 2) / 0.02), 0);
  const a = findAnomalies(grid(41, 21, 0.1, many, 0.1), 0);
  assert.equal(a.length, 5);
  for (let k = 1; k < a.length; k++) assert.ok(Math.abs(a[k - 1].d) >= Math.abs(a[k].d));
  assert.ok(Math.abs(a[0].x - 3.6) < 1e-9, JSON.stringify(a[0]));
});
