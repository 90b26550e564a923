// Compare: this survey's samples against an earlier map (rodcal.map/1). The
// change detection (standardised residuals, the samples beyond 3σ, the
// regions, the verdict) is the wasm FieldMap.compare's, run where the fits
// run (fitjob.js: in the fit worker, or on the main thread where no worker
// can start); this module turns its report into what the plan marks and the
// sentence the page shows.
//
// May import: ../dom.js (number formatting) only.

import { fmt } from '../dom.js';

/**
 * `report`: FieldMap.compare's `{samples, outside_domain, uncovered,
 * beyond_3sigma_fraction, mean_z2, changed, regions, outliers}` with
 * `compareMs` (fitjob.js), for the earlier map `earlierName`, compared
 * `where` ('in a worker' or 'on the main thread'). Returns `{ changes, text
 * }`: `changes.beyond` the samples whose largest |z| exceeds 3 (`{x, y, z}`,
 * m and |z|), `changes.regions` the report's regions; `text` the verdict in
 * words.
 */
export function compareText(report, earlierName, where) {
  const r = report;
  const beyond = (r.outliers ?? []).map(([x, y, z]) => ({ x, y, z }));
  const regions = r.regions.length
    ? ': ' + r.regions.map((g) => `around x ${fmt(g.center_m[0], 2)} m, y ${fmt(g.center_m[1], 2)} m (${g.samples} samples, |z| up to ${fmt(g.max_abs_z, 2)}, ${fmt(g.mean_residual_ut, 2)} µT)`).join('; ')
    : '';
  const text =
    `Against ${earlierName}: ${r.changed ? 'the field has CHANGED' : 'no change'}; ${(100 * r.beyond_3sigma_fraction).toFixed(1)} % of ${r.samples} samples beyond 3σ (mean z² ${fmt(r.mean_z2, 3)})` +
    `${r.outside_domain ? `, ${r.outside_domain} outside the earlier map` : ''}${r.uncovered ? `, ${r.uncovered} where the earlier map had no data near (not compared)` : ''}; ${r.regions.length} region${r.regions.length === 1 ? '' : 's'} of change${regions}. ` +
    `Compared in ${fmt(r.compareMs, 0)} ms ${where}.`;
  return { changes: { beyond, regions: r.regions }, text };
}
