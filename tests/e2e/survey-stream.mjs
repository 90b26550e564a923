// The raw stream of a calibrated rod standing on survey points (the survey
// tests' fake rod): each sensor's reference-frame field with the calibration
// report's correction undone, so the page's corrected samples must give the
// field back. And what the survey tests set up alike: the served site, a
// scratch folder, the calibration report, the simulated building's field.

import assert from 'node:assert/strict';
import fs from 'node:fs';
import path from 'node:path';
import { serveDist } from './harness.mjs';
import { run, scratch } from './scenario.mjs';

/**
 * The survey tests' `before`: the built site served, a scratch folder, and
 * in it `cal.csv` (`rodcal simulate --seed 3`), whose calibration report
 * (`rodcal solve --json`) is `reportText`. `surveyTeardown` undoes it.
 */
export async function surveySetup() {
  const server = await serveDist();
  const dir = scratch();
  const cal = path.join(dir, 'cal.csv');
  fs.writeFileSync(cal, run(['simulate', '--seed', '3']));
  const reportText = run(['solve', cal, '--json']).toString('utf8');
  return { server, dir, reportText };
}

/** The survey tests' `after`: the server closed, the scratch folder removed (either may be missing when the setup failed). */
export function surveyTeardown({ server, dir }) {
  server?.close();
  if (dir) fs.rmSync(dir, { recursive: true, force: true });
}

/** The rows of `rodcal simulate building`'s CSV text: { x, y, z, b: [bx, by, bz] } each, in its order. */
export function buildingRows(text) {
  const csv = text.trim().split('\n');
  assert.equal(csv[0], 't_s,x_m,y_m,z_m,bx,by,bz');
  return csv.slice(1).map((l) => {
    const v = l.split(',').map(Number);
    return { x: v[1], y: v[2], z: v[3], b: [v[4], v[5], v[6]] };
  });
}

/** `rodcal simulate building --noise 0 ARGS` (the true field), as rows of {@link buildingRows}. */
export function simulateBuilding(args) {
  return buildingRows(run(['simulate', 'building', '--noise', '0', ...args]).toString('utf8'));
}

const mul = (A, v) => A.map((r) => r[0] * v[0] + r[1] * v[1] + r[2] * v[2]);
const T = (A) => [0, 1, 2].map((i) => [0, 1, 2].map((j) => A[j][i]));
function inv(A) {
  const [[a, b, c], [d, e, f], [g, h, i]] = A;
  const det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g);
  return [
    [(e * i - f * h) / det, (c * h - b * i) / det, (b * f - c * e) / det],
    [(f * g - d * i) / det, (a * i - c * g) / det, (c * d - a * f) / det],
    [(d * h - e * g) / det, (b * g - a * h) / det, (a * e - b * d) / det],
  ];
}
const add = (a, b) => a.map((x, k) => x + b[k]);

/**
 * The raw rod stream (protocol v1 long form, 50 cycles a second) of a rod
 * standing upright (reference frame = world frame) for 2.2 s on each grid
 * point and carried for 0.6 s between them: each sensor's raw vectors are its
 * reference-frame vectors with the report's correction undone.
 */
export function rodStream(report, points, seed = 12345) {
  const sensors = [];
  for (const i of report.intrinsic) {
    if (!i.magnetometer) continue;
    const R = i.sensor === report.reference ? [[1, 0, 0], [0, 1, 0], [0, 0, 1]] : report.sensors.find((s) => s.sensor === i.sensor)?.rotation?.matrix;
    if (!R) continue;
    const m = i.magnetometer;
    const A = m.alignment?.applied ? m.alignment.matrix : [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
    const acc = i.accelerometer ?? { bias: [0, 0, 0], scale: [[1, 0, 0], [0, 1, 0], [0, 0, 1]] };
    sensors.push({
      k: i.sensor,
      mag: (b) => add(m.offset, mul(inv(m.soft_iron), mul(T(A), mul(T(R), b)))),
      acc: (a) => add(acc.bias, mul(inv(acc.scale), mul(T(R), a))),
    });
  }
  const noise = (s) => {
    seed = (seed * 1103515245 + 12345) % 2147483648;
    return s * (seed / 2147483648 - 0.5) * 2;
  };
  const lines = ['t_ms,sensor,ax,ay,az,gx,gy,gz,mx,my,mz'];
  let t = 0;
  const f = (v) => v.map((x) => x.toFixed(4)).join(',');
  const cycle = (pos, moving) => {
    for (const s of sensors) {
      const p = pos[s.k];
      const a = moving ? [1.5 * Math.sin(t / 50), 1.2 * Math.cos(t / 70), 9.80665] : [noise(0.01), noise(0.01), 9.80665 + noise(0.01)];
      const g = moving ? [40, -30, 20] : [noise(0.05), noise(0.05), noise(0.05)];
      const b = p.b.map((x) => x + noise(0.02));
      lines.push(`${t},${s.k},${f(s.acc(a))},${f(g)},${f(s.mag(b))}`);
    }
    t += 20;
  };
  for (let i = 0; i < points.length; i++) {
    for (let c = 0; c < 30; c++) cycle(points[i], true);
    for (let c = 0; c < 110; c++) cycle(points[i], false);
  }
  return lines.join('\n') + '\n';
}

/**
 * A survey of `n` − 1 grid points of a 99 × 49 m building (every metre,
 * 5000 points, `rodcal simulate building` seed 5, noise-free), as the page
 * saves one, with `reportText` as its calibration; and the last point's
 * six sensors ({ b } each), for the rod to record through the port.
 * `simulate(args)`: runs `rodcal simulate building ARGS` and returns its CSV text.
 */
export function largeSurvey(reportText, simulate, n = 5000) {
  const field = buildingRows(simulate(['--seed', '5', '--width', '99', '--depth', '49', '--spacing', '1', '--noise', '0']));
  const byPoint = [];
  for (let i = 0; i < field.length && byPoint.length < n; i += 6) byPoint.push(field.slice(i, i + 6));
  const points = byPoint.slice(0, n - 1).map((p, i) => ({ i, x: p[0].x, y: p[0].y, t_ms: i * 2800, fields: p.map((s) => s.b) }));
  const state = { calibration: { text: reportText, source: 'report.json' }, points, skipped: [], area: { width: 99, depth: 49, spacing: 1, corner: 'sw' }, heights: '0.2,0.5,0.8,1.1,1.4,1.7' };
  const stream = rodStream(JSON.parse(reportText), [byPoint[n - 1]]).replace(/^(\d+),/gm, (_, ms) => `${Number(ms) + n * 2800},`);
  return { state, stream, points: n };
}

/** Puts a saved survey `state` into the page's store (IndexedDB "rodcal", store "kv", key "survey"), as the page saves one. */
export function saveSurvey(page, state) {
  return page.evaluate(
    (state) =>
      new Promise((resolve, reject) => {
        const req = indexedDB.open('rodcal', 1);
        req.onerror = () => reject(req.error);
        req.onsuccess = () => {
          const tx = req.result.transaction('kv', 'readwrite');
          tx.objectStore('kv').put(state, 'survey');
          tx.oncomplete = () => resolve();
          tx.onerror = () => reject(tx.error);
        };
      }),
    state,
  );
}
