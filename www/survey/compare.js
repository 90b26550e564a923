// Compare: this survey's samples against an earlier map (rodcal.map/1). The
// verdict and the regions of change are the wasm FieldMap.compare's; this
// module adds each sample's largest standardised residual for the plan and
// writes the sentence the page shows.
//
// May import: ../dom.js (number formatting) only.

import { fmt } from '../dom.js';

/**
 * `earlier`: the earlier FieldMap (heading-free); `rows`: this survey's
 * samples as rows of 6 (sampleRows). Returns `{ changes, text }`:
 * `changes.beyond` the samples whose largest |z| exceeds 3, with
 * z = (y − μ) / √(s² + σ_n²) as the map's change detection standardises
 * (μ, s: the earlier map's prediction and its sd; σ_n: its noise, µT);
 * `changes.regions` FieldMap.compare's regions; `text` the verdict in words.
 */
export function compareWith(earlier, earlierName, rows) {
  const r = earlier.compare(rows);
  const noise = earlier.summary().models.map((m) => m.hyperparameters.noise_ut);
  const n = rows.length / 6;
  const pts = new Float64Array(n * 3);
  for (let i = 0; i < n; i++) pts.set(rows.subarray(i * 6, i * 6 + 3), i * 3);
  const p = earlier.predict(pts);
  const beyond = [];
  for (let i = 0; i < n; i++) {
    let zmax = 0;
    for (let q = 0; q < 3; q++) {
      const sn = noise[noise.length === 3 ? q : 0];
      const z = (rows[i * 6 + 3 + q] - p[i * 8 + q]) / Math.sqrt(p[i * 8 + 4 + q] ** 2 + sn ** 2);
      if (Math.abs(z) > zmax) zmax = Math.abs(z);
    }
    if (zmax > 3) beyond.push({ x: rows[i * 6], y: rows[i * 6 + 1], z: zmax });
  }
  const text = `Against ${earlierName}: ${r.changed ? 'the field has CHANGED' : 'no change'}; ${(100 * r.beyond_3sigma_fraction).toFixed(1)} % of ${r.samples} samples beyond 3σ (mean z² ${fmt(r.mean_z2, 3)})${r.outside_domain ? `, ${r.outside_domain} outside the earlier map` : ''}; ${r.regions.length} region${r.regions.length === 1 ? '' : 's'} of change${r.regions.length ? ': ' + r.regions.map((g) => `around x ${fmt(g.center_m[0], 2)} m, y ${fmt(g.center_m[1], 2)} m (${g.samples} samples, |z| up to ${fmt(g.max_abs_z, 2)}, ${fmt(g.mean_residual_ut, 2)} µT)`).join('; ') : ''}.`;
  return { changes: { beyond, regions: r.regions }, text };
}
