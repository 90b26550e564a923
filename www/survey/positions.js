// Where the rod was: the grid's rod positions in serpentine order, and the
// points of a walked line or a positions file, made from the kept corrected
// cycles by spreading positions over them by time. Pure functions of their
// arguments (no DOM, no engine).
//
// May import: nothing.

/** A walked line or a positions file gives one point per this span of the rod's time, ms. */
export const BIN_MS = 100;
/** Values per corrected cycle in a SurveyStream.feed() row: t_ms, still, still_ms, then 6 sensors × 3 field components (µT, levelled). */
export const ROW = 21;

/** The grid's rod positions in serpentine order: rows along x from the origin corner. */
export function gridPositions({ width, depth, spacing, corner }) {
  const nx = Math.floor(width / spacing + 1e-9) + 1;
  const ny = Math.floor(depth / spacing + 1e-9) + 1;
  const out = [];
  for (let iy = 0; iy < ny; iy++) {
    for (let k = 0; k < nx; k++) {
      const ix = iy % 2 === 0 ? k : nx - 1 - k;
      let x = ix * spacing;
      let y = iy * spacing;
      if (corner.includes('e')) x = width - x;
      if (corner.includes('n')) y = depth - y;
      out.push([+x.toFixed(6), +y.toFixed(6)]);
    }
  }
  return out;
}

/** The six sensors' mean fields of `n` summed cycles (`sum`: 18 sums, µT); a sensor with no finite mean is null. */
export function meanFields(sum, n) {
  const fields = [];
  for (let k = 0; k < 6; k++) {
    const v = [0, 1, 2].map((j) => sum[3 * k + j] / n);
    fields.push(v.every(Number.isFinite) ? v : null);
  }
  return fields;
}

/**
 * Points along a path from the kept cycles (`kept`: Float64Array chunks of
 * ROW-value rows) between t0 and t1 (ms): one per BIN_MS, the mean of its
 * cycles' fields, at `where(t_ms)` → [x, y] in m (or null: no position then).
 */
export function pathPoints(kept, t0, t1, where) {
  const bins = new Map();
  for (const rows of kept) {
    for (let o = 0; o < rows.length; o += ROW) {
      const t = rows[o];
      if (!(t >= t0 && t <= t1)) continue;
      const k = Math.floor((t - t0) / BIN_MS);
      const b = bins.get(k) ?? { n: 0, t: 0, sum: new Float64Array(18) };
      b.n++;
      b.t += t;
      for (let j = 0; j < 18; j++) b.sum[j] += rows[o + 3 + j];
      bins.set(k, b);
    }
  }
  const out = [];
  for (const b of bins.values()) {
    const t = b.t / b.n;
    const xy = where(t);
    if (!xy) continue;
    out.push({ i: null, x: +xy[0].toFixed(4), y: +xy[1].toFixed(4), t_ms: +t.toFixed(3), fields: meanFields(b.sum, b.n) });
  }
  return out;
}

/** Points of a line walked at a steady pace from `a` to `b` ([x, y], m) between the marks t0 and t1 (ms). */
export function linePoints(kept, t0, t1, a, b) {
  if (!(t1 > t0)) throw new Error('the end mark must come after the start mark');
  return pathPoints(kept, t0, t1, (t) => {
    const f = (t - t0) / (t1 - t0);
    return [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])];
  });
}

/**
 * A positions file `t_ms,x_m,y_m[,heading_deg]` joined on the rod's time
 * stamps (linear between rows): `{ points, bad, heading }` (`bad`: rows
 * skipped; `heading`: the file has a heading column). Throws a readable
 * error when it has fewer than two usable rows or none overlaps the data.
 */
export function positionsFilePoints(kept, text) {
  const pos = [];
  let bad = 0;
  const lines = text.split(/\r?\n/).filter((l) => l.trim() && !l.startsWith('#'));
  // A header names the columns: t_ms,x_m,y_m[,heading_deg].
  if (lines.length && /^\s*t_ms\s*,/i.test(lines[0])) lines.shift();
  for (const line of lines) {
    const v = line.split(',').map(Number);
    if (v.length < 3 || !v.slice(0, 3).every(Number.isFinite)) bad++;
    else pos.push(v);
  }
  if (pos.length < 2) throw new Error(`the positions file has ${pos.length} usable row(s) (t_ms,x_m,y_m[,heading_deg]); two or more are needed`);
  pos.sort((p, q) => p[0] - q[0]);
  let k = 0;
  const points = pathPoints(kept, pos[0][0], pos.at(-1)[0], (t) => {
    while (k < pos.length - 2 && pos[k + 1][0] < t) k++;
    const [p, q] = [pos[k], pos[k + 1]];
    const f = q[0] > p[0] ? (t - p[0]) / (q[0] - p[0]) : 0;
    return [p[1] + f * (q[1] - p[1]), p[2] + f * (q[2] - p[2])];
  });
  if (!points.length) throw new Error("no corrected data falls within the positions file's times");
  return { points, bad, heading: pos.some((p) => p.length > 3) };
}

/** The arrow keys' moves on the plan (x right, y up), in grid spacings. */
const MOVES = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, 1], ArrowDown: [0, -1] };

/**
 * The plan's keyboard cursor after `key` ([x, y] m, within the area), or
 * undefined when `key` is not an arrow: the first press puts it at `start`,
 * each further one moves it one grid spacing.
 */
export function movedCursor(key, cursor, start, { width, depth, spacing }) {
  if (!(key in MOVES)) return undefined;
  const from = cursor ?? start;
  const [dx, dy] = cursor ? MOVES[key] : [0, 0];
  const clamp = (v, hi) => Math.min(hi, Math.max(0, +v.toFixed(3)));
  return [clamp(from[0] + dx * spacing, width), clamp(from[1] + dy * spacing, depth)];
}

/** The index of the plan position nearest `p` ([x, y] m), or -1 when none is within a third of `spacing`. */
export function nearestPosition(plan, p, spacing) {
  let best = -1;
  let bd = Infinity;
  plan.forEach(([x, y], i) => {
    const d = Math.hypot(x - p[0], y - p[1]);
    if (d < bd) [best, bd] = [i, d];
  });
  return bd > spacing / 3 ? -1 : best;
}
