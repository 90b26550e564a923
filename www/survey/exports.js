// What the survey writes: its samples as the CSV `rodcal map fit
// --heading-free` reads (and the rows of 6 the wasm FieldMap takes, read
// back from that same text, so the page fits exactly what it exports), and
// the grid of predictions `rodcal map grid` writes.
//
// May import: nothing (the FieldMap comes in as an argument); no DOM, so
// the fit worker imports it too.

/** Name of the exported samples, written into the map's provenance. */
export const SAMPLES_NAME = 'survey-samples.csv';
export const SAMPLES_HEADER = 't_s,x_m,y_m,z_m,b_total,b_vertical,b_horizontal';
/** Spacing of the exported grid of predictions, m. */
export const GRID_STEP = 0.1;

/** `[|B|, b_z, √(b_x² + b_y²)]` of a levelled field (z up), µT. */
export function headingFree(b) {
  const h = Math.hypot(b[0], b[1]);
  return [Math.hypot(h, b[2]), b[2], h];
}

/** Rust's `{:.5}`, as `rodcal simulate building` writes values. */
const f5 = (v) => v.toFixed(5);

/**
 * The survey samples as CSV: one row per point and sensor, in time order;
 * `points`: { x, y, t_ms, fields: [sensor][3] µT | null }; `heights`: each
 * sensor's height above the floor, m.
 */
export function samplesCsv(points, heights) {
  const lines = [SAMPLES_HEADER];
  for (const p of [...points].sort((a, b) => a.t_ms - b.t_ms)) {
    p.fields.forEach((f, k) => {
      if (!f || !Number.isFinite(heights[k])) return;
      const h = headingFree(f);
      lines.push(`${p.t_ms / 1000},${p.x},${p.y},${heights[k]},${f5(h[0])},${f5(h[1])},${f5(h[2])}`);
    });
  }
  return lines.join('\n') + '\n';
}

/**
 * Values per point in packPoints(): t_ms, x_m, y_m, the grid index (NaN: a
 * point of a line or a positions file), then 6 sensors × 3 field
 * components (µT, NaN: none).
 */
const PACKED = 22;
const FIELDS_AT = 4;

/**
 * The points (in time order unless `sort` is false) as one Float64Array
 * (PACKED values each): cheap to make, to post to the fit worker and to
 * save, where the samples' CSV text or the point objects of thousands of
 * points are not.
 */
export function packPoints(points, { sort = true } = {}) {
  const list = sort ? [...points].sort((a, b) => a.t_ms - b.t_ms) : points;
  const out = new Float64Array(list.length * PACKED).fill(NaN);
  list.forEach((p, i) => {
    const o = i * PACKED;
    out[o] = p.t_ms;
    out[o + 1] = p.x;
    out[o + 2] = p.y;
    if (Number.isFinite(p.i)) out[o + 3] = p.i;
    p.fields.forEach((f, k) => f && out.set(f, o + FIELDS_AT + 3 * k));
  });
  return out;
}

/** The point objects ({ i, x, y, t_ms, fields }) of packPoints(points). */
export function unpackPoints(packed) {
  const out = [];
  for (let o = 0; o < packed.length; o += PACKED) {
    const fields = [];
    for (let k = 0; k < 6; k++) {
      const f = [...packed.subarray(o + FIELDS_AT + 3 * k, o + FIELDS_AT + 3 + 3 * k)];
      fields.push(Number.isNaN(f[0]) ? null : f);
    }
    out.push({ i: Number.isNaN(packed[o + 3]) ? null : packed[o + 3], x: packed[o + 1], y: packed[o + 2], t_ms: packed[o], fields });
  }
  return out;
}

/**
 * The rows sampleRows(samplesCsv(points, heights)) gives, made from
 * packPoints(points) without the text: each value is the number the CSV
 * text reads back as (positions and heights print exactly; the field
 * values are rounded to 5 decimals as written).
 */
export function packedSampleRows(packed, heights) {
  const rows = [];
  for (let o = 0; o < packed.length; o += PACKED) {
    for (let k = 0; k < 6; k++) {
      const f = packed.subarray(o + FIELDS_AT + 3 * k, o + FIELDS_AT + 3 + 3 * k);
      if (Number.isNaN(f[0]) || !Number.isFinite(heights[k])) continue;
      const h = headingFree(f);
      rows.push(packed[o + 1], packed[o + 2], heights[k], +f5(h[0]), +f5(h[1]), +f5(h[2]));
    }
  }
  return new Float64Array(rows);
}

/** Rows of 6 (x, y, z m; |B|, vertical, horizontal µT) for FieldMap, read back from samplesCsv's text. */
export function sampleRows(csv) {
  const rows = [];
  for (const line of csv.split('\n').slice(1)) {
    if (!line) continue;
    const c = line.split(',').map(Number);
    rows.push(c[1], c[2], c[3], c[4], c[5], c[6]);
  }
  return new Float64Array(rows);
}

/**
 * The grid of predictions of `map` (a FieldMap) at height `z` (m),
 * GRID_STEP apart over the samples' floor area: what `rodcal map grid MAP
 * --step 0.1 --z Z` writes for the same map.
 */
export function gridCsv(map, z) {
  const pts = map.gridPoints(GRID_STEP, z);
  const p = map.predict(pts);
  const lines = ['x_m,y_m,z_m,b_total,b_vertical,b_horizontal,sd_total,sd_vertical,sd_horizontal'];
  for (let i = 0; i < pts.length / 3; i++) {
    const v = [0, 1, 2, 4, 5, 6].map((k) => p[i * 8 + k].toFixed(4));
    lines.push(`${pts[i * 3]},${pts[i * 3 + 1]},${pts[i * 3 + 2]},${v.join(',')}`);
  }
  return lines.join('\n') + '\n';
}
