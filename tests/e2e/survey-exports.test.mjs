// The survey's packed points (www/survey/exports.js, what the page saves and
// posts to its fit worker) stand for exactly the samples the page exports:
// the rows made from them are the rows read back from the samples' CSV.
// Plain modules, run in Node (no browser).
import assert from 'node:assert/strict';
import { test } from 'node:test';
import { packPoints, unpackPoints, packedSampleRows, samplesCsv, sampleRows } from '../../www/survey/exports.js';

/** A seeded generator (LCG), so the points are the same on every run. */
function lcg(seed) {
  return () => {
    seed = (seed * 1103515245 + 12345) % 2147483648;
    return seed / 2147483648;
  };
}

function points(n, rnd) {
  return Array.from({ length: n }, (_, k) => ({
    i: k % 7 === 3 ? null : k,
    x: +(rnd() * 20).toFixed(4),
    y: +(rnd() * 9).toFixed(4),
    t_ms: +(rnd() * 1e6).toFixed(3),
    // Levelled fields (µT), one sensor absent now and then.
    fields: Array.from({ length: 6 }, (_, s) => ((k + s) % 11 === 0 ? null : [30 * rnd() - 15, 30 * rnd() - 15, -45 + 10 * rnd()])),
  }));
}

test('packed points give the rows of the exported samples CSV, bit for bit, and unpack to the same points', () => {
  const rnd = lcg(42);
  const pts = points(500, rnd);
  for (const heights of [[0.2, 0.5, 0.8, 1.1, 1.4, 1.7], [0.05, 0.15, 0.3, 0.55, NaN, 1.9]]) {
    const want = sampleRows(samplesCsv(pts, heights));
    const got = packedSampleRows(packPoints(pts), heights);
    assert.equal(got.length, want.length);
    assert.ok(got.length > 6 * 500 * 3, `${got.length / 6} samples`);
    for (let k = 0; k < want.length; k++) assert.ok(Object.is(got[k], want[k]), `value ${k}: ${got[k]} vs ${want[k]}`);
  }
  assert.deepEqual(unpackPoints(packPoints(pts, { sort: false })), pts);
  assert.deepEqual(unpackPoints(packPoints([])), []);
});
