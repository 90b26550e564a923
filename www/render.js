// The results: the rodcal.report/1 document and the paper example as DOM.
// Every field may be missing or null; what is there is shown, the rest is a
// dash. Pass/fail comes from the report's own flags (the engine decides).

import { el, fmt, fmtInt, fmtVec, humanize, isNum, DASH } from './dom.js';

const QUANTITY = {
  magnetometer: 'Magnetometer',
  accelerometer: 'Accelerometer',
  gyroscope: 'Gyroscope',
};

const VERDICT = {
  homogeneous: { text: 'Field homogeneous', cls: 'pass' },
  sensor_error: { text: 'Sensor errors, no field problem', cls: 'pass' },
  field_inhomogeneous: { text: 'Field not homogeneous', cls: 'fail' },
  undetermined: { text: 'Homogeneity undetermined', cls: 'neutral' },
};

// ---------------------------------------------------------------- pieces

/** A pass/fail mark: symbol, word and colour (never colour alone). */
export function mark(pass) {
  if (pass === true) return el('span', { class: 'mark pass', 'data-pass': 'true' }, el('span', { 'aria-hidden': 'true', text: '\u2713 ' }), 'pass');
  if (pass === false) return el('span', { class: 'mark fail', 'data-pass': 'false' }, el('span', { 'aria-hidden': 'true', text: '\u2717 ' }), 'fail');
  return null;
}

function isMatrix(m) {
  return Array.isArray(m) && m.length > 0 && m.every((r) => Array.isArray(r) && r.every((x) => typeof x === 'number' || x === null));
}

function isVector(v) {
  return Array.isArray(v) && v.length > 0 && v.length <= 4 && v.every((x) => typeof x === 'number' || x === null);
}

/** A matrix as a bracketed monospace table, decimals aligned. */
export function matrix(m, label, digits = 4) {
  if (!isMatrix(m)) return el('p', { class: 'muted', text: `${label}: not available` });
  return el(
    'table',
    { class: 'matrix', 'aria-label': label },
    el(
      'tbody',
      {},
      m.map((row) => el('tr', {}, row.map((x) => el('td', { text: fmt(x, digits) })))),
    ),
  );
}

function angle(x, digits = 2) {
  return isNum(x) ? `${fmt(x, digits)}\u00b0` : DASH;
}

function uncertainty(x) {
  if (!isNum(x)) return '';
  return ` \u00b1 ${fmt(x, x < 0.001 ? 4 : 3)}\u00b0`;
}

/** A definition list of [term, value-node-or-text, extra?] rows. */
function facts(rows, cls = 'facts') {
  return el(
    'dl',
    { class: cls },
    rows
      .filter((r) => r)
      .map(([term, value, extra]) => el('div', {}, el('dt', { text: term }), el('dd', {}, value ?? DASH, extra ? [' ', extra] : null))),
  );
}

/** Wide tables scroll sideways inside their card instead of widening the page. */
function scrollable(table) {
  return el('div', { class: 'table-scroll' }, table);
}

function num(x, digits, unit = '') {
  return el('span', { class: 'num', text: isNum(x) ? `${fmt(x, digits)}${unit}` : DASH });
}

function warningList(warnings, testid) {
  if (!warnings.length) return null;
  return el(
    'ul',
    { class: 'warnings', 'data-testid': testid },
    warnings.map((w) =>
      el(
        'li',
        { class: `warning warning-${w?.code ?? 'other'}`, 'data-code': w?.code ?? '' },
        el('span', { class: 'warning-code', text: humanize(w?.code ?? 'warning') }),
        w?.quantity ? el('span', { class: 'warning-quantity', text: ` (${w.quantity})` }) : null,
        el('span', { class: 'warning-text', text: ` ${w?.message ?? ''}` }),
      ),
    ),
  );
}

// ------------------------------------------------------------ eq. 7 block

/** One eq. 7 least-squares result (magnetometer or accelerometer). */
export function leastSquares(ls, title, tol, opts = {}) {
  const box = el('figure', { class: 'eq7', 'data-quantity': title.toLowerCase() }, el('figcaption', { text: title }));
  if (!ls) {
    box.append(el('p', { class: 'muted', text: 'not computed' }));
    return box;
  }
  if (ls.singular) {
    box.append(el('p', { class: 'singular' }, el('strong', { text: 'Singular: ' }), ls.message ?? 'the poses do not span three directions, so eq. 7 has no solution.'));
    return box;
  }
  box.append(matrix(ls.matrix, `${title}, eq. 7 matrix`));
  const raw = checks(ls);
  const cal = ls.calibrated ? checks(ls.calibrated) : null;
  box.append(
    facts([
      ['det R', num(ls.det, 4), mark(raw.det)],
      ['\u2016R\u1d40R \u2212 I\u2016', num(ls.orthogonality_error, 4), mark(raw.orth)],
      ls.polar ? ['polar rotation', num(ls.polar.angle_deg, 2, '\u00b0')] : null,
      ls.polar?.stretch ? ['stretch', stretchSummary(ls.polar.stretch)] : null,
    ]),
  );
  if (opts.polarMatrices && ls.polar) {
    box.append(
      el('p', { class: 'sub-label', text: 'polar decomposition: rotation \u00d7 stretch' }),
      el('div', { class: 'polar-pair' }, matrix(ls.polar.rotation, `${title}, rotation factor`), el('span', { class: 'times', 'aria-hidden': 'true', text: '\u00d7' }), matrix(ls.polar.stretch, `${title}, stretch factor`, 3)),
    );
  }
  if (cal) {
    box.append(
      el('p', { class: 'sub-label', text: 'after intrinsic calibration' }),
      facts([
        ['det R', num(ls.calibrated.det, 4), mark(cal.det)],
        ['\u2016R\u1d40R \u2212 I\u2016', num(ls.calibrated.orthogonality_error, 4), mark(cal.orth)],
      ]),
    );
  }
  if (ls.message) box.append(el('p', { class: 'note', text: ls.message }));
  return box;
}

/**
 * Pass marks for det (eq. 9) and for R'R - I (eq. 8): the report's own
 * det_pass / orthogonality_pass (the engine decides; a check it did not make
 * gets no mark).
 */
function checks(ls) {
  return { det: ls.det_pass, orth: ls.orthogonality_pass };
}

/** The symmetric stretch of the polar decomposition, as its diagonal. */
function stretchSummary(s) {
  if (!isMatrix(s)) return DASH;
  return el('span', { class: 'num', text: `diag ${fmtVec(s.map((r, i) => r[i]), 3)}` });
}

// ---------------------------------------------------------- intrinsic

export function intrinsic(entry) {
  if (!entry) return el('p', { class: 'muted', text: 'No intrinsic calibration.' });
  const parts = [];
  const m = entry.magnetometer;
  if (m) {
    const pass = m.pass ?? {};
    parts.push(
      el(
        'div',
        { class: 'intrinsic-block', 'data-quantity': 'magnetometer' },
        el('h5', { text: `Magnetometer${m.model ? ` (${humanize(m.model)})` : ''}` }),
        facts([
          ['hard-iron offset', el('span', { class: 'num', text: `${fmtVec(m.offset, 2)} µT` })],
          isNum(m.field_ut) ? ['field', num(m.field_ut, 2, ' µT')] : null,
          isNum(m.field_spread_pct) || isNum(m.raw_field_spread_pct)
            ? ['field spread', el('span', { class: 'num', text: `${fmt(m.raw_field_spread_pct, 1)} % raw \u2192 ${fmt(m.field_spread_pct, 2)} %` }), mark(pass.field_spread)]
            : null,
          isNum(m.gaps) ? ['gaps', el('span', { class: 'num', text: `${fmtInt(m.gaps)} / 100` }), mark(pass.gaps)] : null,
          isNum(m.wobble_pct) ? ['wobble', num(m.wobble_pct, 2, ' %'), mark(pass.wobble)] : null,
          isNum(m.fit_error_pct) ? ['fit error', num(m.fit_error_pct, 2, ' %'), mark(pass.fit_error)] : null,
          isNum(m.outliers) ? ['outliers rejected', num(m.outliers, 0)] : null,
        ]),
        el('p', { class: 'matrix-label', text: 'soft-iron matrix' }),
        matrix(m.soft_iron, 'Magnetometer soft-iron matrix'),
        alignment(m.alignment),
      ),
    );
  } else parts.push(notIdentified('Magnetometer'));
  const a = entry.accelerometer;
  if (a) {
    parts.push(
      el(
        'div',
        { class: 'intrinsic-block', 'data-quantity': 'accelerometer' },
        el('h5', { text: 'Accelerometer' }),
        facts([
          ['bias', el('span', { class: 'num', text: `${fmtVec(a.bias, 3)} m/s\u00b2` })],
          isNum(a.magnitude_spread_pct) || isNum(a.raw_magnitude_spread_pct)
            ? ['|g| spread', el('span', { class: 'num', text: `${fmt(a.raw_magnitude_spread_pct, 2)} % raw \u2192 ${fmt(a.magnitude_spread_pct, 2)} %` })]
            : null,
        ]),
        el('p', { class: 'matrix-label', text: 'scale matrix' }),
        matrix(a.scale, 'Accelerometer scale matrix'),
      ),
    );
  } else parts.push(notIdentified('Accelerometer'));
  const g = entry.gyroscope;
  parts.push(
    g
      ? el(
          'div',
          { class: 'intrinsic-block', 'data-quantity': 'gyroscope' },
          el('h5', { text: 'Gyroscope' }),
          facts([['bias', el('span', { class: 'num', text: `${fmtVec(g.bias, 3)} \u00b0/s` })]]),
        )
      : notIdentified('Gyroscope'),
  );
  return el('div', { class: 'intrinsic' }, parts);
}

/** The magnetometer's axes against its accelerometer's (`x_acc = A x_mag`). */
function alignment(al) {
  if (!al) return el('p', { class: 'muted small', 'data-testid': 'alignment-none', text: 'Alignment to the accelerometer: not determined (6 poses or more, or the rod turning, are needed).' });
  return el(
    'div',
    { class: 'alignment', 'data-testid': 'alignment', 'data-applied': String(Boolean(al.applied)), 'data-proper': String(Boolean(al.proper)) },
    el('p', { class: 'matrix-label', text: 'alignment: magnetometer axes → accelerometer axes (x_acc = A x_mag)' }),
    facts([
      ['turned', el('span', { class: 'num', 'data-testid': 'alignment-angle', text: `${angle(al.angle_deg, 3)}${uncertainty(al.uncertainty_deg)}` })],
      al.convention ? ['convention', el('span', { 'data-testid': 'alignment-convention', text: al.convention })] : null,
      ['handedness', al.proper ? 'proper (a rotation)' : 'a reflection (left-handed)'],
      ['dip residual', num(al.residual_deg, 3, '°')],
      ['from', `${al.poses} poses${al.gyro_windows > 0 ? ` and ${al.gyro_windows} turning windows of the gyroscope` : ''}`],
      ['used', al.applied ? 'yes: the field vectors are put into the accelerometer frame' : 'no: too uncertain to improve on the identity'],
    ]),
    matrix(al.matrix, 'Magnetometer-to-accelerometer alignment matrix'),
  );
}

function notIdentified(what) {
  return el('div', { class: 'intrinsic-block none' }, el('h5', { text: what }), el('p', { class: 'muted', text: 'not identified by these data (see the warnings)' }));
}

// ---------------------------------------------------------- sensor card

function sensorCard(s, report, intrinsicEntry, open) {
  const k = s?.sensor;
  const ref = report.reference;
  const tol = report.tolerance ?? {};
  const warnings = (report.warnings ?? []).filter((w) => w?.sensor === k);
  const rot = s?.rotation;
  const title = el('h3', { id: `result-h-${k}`, text: `Sensor ${k}` });
  const card = el(
    'article',
    { class: 'result-card', 'data-testid': `result-sensor-${k}`, 'aria-labelledby': `result-h-${k}` },
    el(
      'header',
      {},
      el('span', { class: `swatch swatch-${k}`, 'aria-hidden': 'true' }),
      title,
      el('span', { class: 'muted', text: `into sensor ${ref}'s frame${isNum(s?.poses_used) ? ` \u00b7 ${s.poses_used} poses` : ''}` }),
      warnings.length ? el('span', { class: 'count-badge', text: `${warnings.length} warning${warnings.length > 1 ? 's' : ''}` }) : null,
    ),
  );

  // Recommended rotation.
  const recommended = el('section', { class: 'recommended', 'aria-label': `Sensor ${k} recommended rotation` }, el('h4', { text: 'Recommended rotation' }));
  if (rot) {
    recommended.append(
      el(
        'div',
        { class: 'rot-row' },
        matrix(rot.matrix, `Sensor ${k} recommended rotation matrix`, 5),
        facts([
          ['angle', el('span', { class: 'num big', 'data-testid': `angle-${k}`, text: `${angle(rot.angle_deg, 3)}${uncertainty(rot.uncertainty_deg)}` })],
          ['det', num(rot.det, 6)],
          rot.axis ? ['axis', el('span', { class: 'num', text: fmtVec(rot.axis, 3) })] : null,
          ['from', Array.isArray(rot.quantities) && rot.quantities.length ? rot.quantities.join(' + ') : DASH],
        ]),
      ),
    );
  } else {
    recommended.append(el('p', { class: 'muted', text: 'No rotation yet: more poses needed (see the warnings).' }));
  }
  card.append(recommended);

  // A mount that moved during the session.
  const mv = s?.moved;
  if (mv) {
    card.append(
      el(
        'section',
        { class: 'moved', 'data-testid': `moved-${k}`, 'aria-label': `Sensor ${k} moved` },
        el('h4', { text: 'Mount moved' }),
        el('p', {
          text: `Moved by ${fmt(mv.angle_deg, 2)}° between poses ${mv.between_poses?.[0]} and ${mv.between_poses?.[1]}. The rotation above is the latest mounting’s, from its ${mv.poses_after} poses; the first mounting’s was:`,
        }),
        matrix(mv.rotation_before, `Sensor ${k} rotation before it moved`, 5),
      ),
    );
  }

  // The paper's eq. 7, both quantities side by side.
  const ls = s?.least_squares ?? {};
  card.append(
    el(
      'section',
      { class: 'eq7-section', 'aria-label': `Sensor ${k} eq. 7 least squares` },
      el('div', { class: 'h4-row' }, el('h4', { text: 'Paper\u2019s eq. 7 (least squares)' }), el('span', { class: 'muted small', text: tolText(tol) })),
      el('div', { class: 'pair' }, leastSquares(ls.magnetometer, 'Magnetometer', tol), leastSquares(ls.accelerometer, 'Accelerometer', tol)),
    ),
  );

  // Each quantity's own proper rotation and how far apart they are.
  const byq = s?.by_quantity;
  if (byq && Object.keys(byq).length) {
    const rows = Object.entries(byq).map(([q, r]) =>
      el(
        'tr',
        { class: r?.used === false ? 'unused' : '' },
        el('th', { scope: 'row', text: QUANTITY[q] ?? humanize(q) }),
        el('td', { class: 'num', text: r ? angle(r.angle_deg, 3) : DASH }),
        el('td', { class: 'num', text: r && isNum(r.uncertainty_deg) ? `\u00b1${fmt(r.uncertainty_deg, 3)}\u00b0` : DASH }),
        el('td', { class: 'num', text: r && isNum(r.residual_rms) ? fmt(r.residual_rms, 4) : DASH }),
        el('td', { text: !r ? 'not available' : r.used === false ? 'dropped' : 'used' }),
      ),
    );
    const dis = Object.entries(s?.disagreement_deg ?? {}).filter(([, v]) => isNum(v));
    card.append(
      el(
        'section',
        { class: 'by-quantity', 'aria-label': `Sensor ${k} rotation by quantity` },
        el('h4', { text: 'Rotation from each quantity' }),
        scrollable(el(
          'table',
          { class: 'data' },
          el('thead', {}, el('tr', {}, ['quantity', 'angle', 'uncertainty', 'residual rms', 'in result'].map((h) => el('th', { scope: 'col', text: h })))),
          el('tbody', {}, rows),
        )),
        dis.length
          ? el(
              'p',
              { class: 'disagreement' },
              'Angle between them: ',
              dis.map(([pair, v], i) => [i ? ', ' : '', `${pair.split('_').map((q) => QUANTITY[q]?.toLowerCase() ?? q).join(' \u2194 ')} `, el('span', { class: 'num', text: angle(v, 3) })]),
            )
          : null,
      ),
    );
  }

  // Intrinsic calibration of this sensor.
  card.append(
    el(
      'details',
      { class: 'intrinsic-section', 'data-open-key': `intrinsic-${k}`, open: open.has(`intrinsic-${k}`) },
      el('summary', { 'data-focus-key': `intrinsic-${k}` }, el('h4', { text: 'Intrinsic calibration' })),
      intrinsic(intrinsicEntry),
    ),
  );

  const wl = warningList(warnings, `warnings-${k}`);
  if (wl) card.append(el('section', { class: 'card-warnings', 'aria-label': `Sensor ${k} warnings` }, wl));
  return card;
}

function tolText(tol) {
  const parts = [];
  if (isNum(tol?.det)) parts.push(`pass: |det \u2212 1| \u2264 ${tol.det}`);
  if (isNum(tol?.orthogonality)) parts.push(`\u2016R\u1d40R \u2212 I\u2016 \u2264 ${tol.orthogonality}`);
  return parts.join(', ');
}

function referenceCard(report, entry) {
  const r = report.reference;
  const warnings = (report.warnings ?? []).filter((w) => w?.sensor === r);
  const wl = warningList(warnings, `warnings-${r}`);
  return el(
    'article',
    { class: 'result-card reference', 'data-testid': `result-sensor-${r}`, 'aria-labelledby': `result-h-${r}` },
    el('header', {}, el('span', { class: `swatch swatch-${r}`, 'aria-hidden': 'true' }), el('h3', { id: `result-h-${r}`, text: `Sensor ${r}` }), el('span', { class: 'muted', text: 'reference (identity rotation)' })),
    el('section', { class: 'intrinsic-section open' }, el('h4', { text: 'Intrinsic calibration' }), intrinsic(entry)),
    wl ? el('section', { class: 'card-warnings', 'aria-label': `Sensor ${r} warnings` }, wl) : null,
  );
}

// ------------------------------------------------------------- summary

/** How the lines of an input without times were stamped (report.input.line_rate). */
function lineRate(r) {
  if (!r) return 'none in the input; stamped once the rod has turned';
  if (r.source === 'magnetometer') return `none in the input; stamped at ${fmt(r.hz, 1)} ± ${fmt(r.uncertainty_hz, 1)} Hz, estimated from the gyroscope and magnetometer`;
  if (r.source === 'given') return `none in the input; stamped at ${fmt(r.hz, 1)} Hz as given`;
  return `none in the input; stamped at ${fmt(r.hz, 1)} Hz, assumed: the gyroscope did not tell the rate (no gyroscope, or too little turning)`;
}

function summary(report) {
  const inp = report.input ?? {};
  const h = report.homogeneity;
  const verdict = VERDICT[h?.verdict] ?? { text: h?.verdict ? humanize(h.verdict) : 'Homogeneity not checked', cls: 'neutral' };
  const globalWarnings = (report.warnings ?? []).filter((w) => w?.sensor === null || w?.sensor === undefined);
  const section = el(
    'section',
    { class: 'summary', 'aria-label': 'Summary' },
    el(
      'div',
      { class: 'summary-head' },
      el('p', { class: `verdict verdict-${verdict.cls}`, 'data-testid': 'homogeneity', 'data-verdict': h?.verdict ?? '' }, el('strong', { text: verdict.text })),
      facts(
        [
          ['poses', el('span', { class: 'num', 'data-testid': 'report-poses', text: fmtInt(report.poses) })],
          ['reference', `sensor ${report.reference}`],
          ['input', `${inp.format ? humanize(inp.format) : DASH}, ${fmtInt(inp.lines)} lines, ${fmtInt(inp.rejected_lines)} rejected`],
          inp.timestamps_synthesized ? ['timestamps', lineRate(inp.line_rate)] : null,
          ['warnings', fmtInt((report.warnings ?? []).length)],
        ],
        'facts inline',
      ),
    ),
    h?.message ? el('p', { class: 'verdict-message', text: h.message }) : null,
  );
  if (Array.isArray(h?.sensors) && h.sensors.length) {
    section.append(scrollable(
      el(
        'table',
        { class: 'data homogeneity-table', 'aria-label': 'Field homogeneity per sensor' },
        el('thead', {}, el('tr', {}, ['sensor', 'field', 'spread', 'inclination', 'inclination spread', 'homogeneous'].map((t) => el('th', { scope: 'col', text: t })))),
        el(
          'tbody',
          {},
          h.sensors.map((s) =>
            el(
              'tr',
              {},
              el('th', { scope: 'row', text: String(s?.sensor ?? DASH) }),
              el('td', { class: 'num', text: isNum(s?.field_ut) ? `${fmt(s.field_ut, 2)} µT` : DASH }),
              el('td', { class: 'num', text: isNum(s?.field_spread_pct) ? `${fmt(s.field_spread_pct, 2)} %` : DASH }),
              el('td', { class: 'num', text: angle(s?.dip_deg, 2) }),
              el('td', { class: 'num', text: angle(s?.dip_spread_deg, 3) }),
              el('td', {}, mark(s?.homogeneous) ?? DASH),
            ),
          ),
        ),
      ),
    ));
  }
  const wl = warningList(globalWarnings, 'warnings-global');
  if (wl) section.append(wl);
  return section;
}

// --------------------------------------------------------------- entry

/** Replace `root`'s content with the report. */
export function renderReport(root, report, open = new Set()) {
  if (!report || typeof report !== 'object') {
    root.replaceChildren(el('p', { class: 'muted', text: 'No results yet.' }));
    return;
  }
  const intrinsicBySensor = new Map((report.intrinsic ?? []).map((e) => [e?.sensor, e]));
  const cards = (report.sensors ?? []).map((s) => sensorCard(s, report, intrinsicBySensor.get(s?.sensor), open));
  const refEntry = intrinsicBySensor.get(report.reference);
  root.replaceChildren(
    summary(report),
    el(
      'div',
      { class: 'result-grid' },
      refEntry || (report.warnings ?? []).some((w) => w?.sensor === report.reference) ? referenceCard(report, refEntry) : null,
      cards,
    ),
  );
}

/**
 * The paper example (paperExample()): its eq. 10 matrices through the same
 * checks. Known parts are drawn like a report; anything else generically.
 */
export function renderPaper(root, paper, onBack) {
  const tol = paper?.tolerance ?? { det: 0.02, orthogonality: 0.02 };
  const known = new Set(['magnetometer', 'accelerometer', 'warnings', 'tolerance', 'title', 'source', 'description', 'angle_between_deg', 'paper_det']);
  const blocks = [];
  for (const q of ['magnetometer', 'accelerometer']) {
    if (paper?.[q]) blocks.push(leastSquares(paper[q], QUANTITY[q], tol, { polarMatrices: true }));
  }
  const printed = Array.isArray(paper?.paper_det) ? paper.paper_det : null;
  const keyFacts = facts([
    isNum(paper?.angle_between_deg) ? ['angle between the two rotations', el('span', { class: 'num big', 'data-testid': 'paper-angle', text: angle(paper.angle_between_deg, 2) })] : null,
    printed ? ['det printed in the paper', el('span', { class: 'num', text: printed.map((x) => (isNum(x) ? String(x) : DASH)).join(' and ') })] : null,
  ]);
  const rest = Object.entries(paper ?? {}).filter(([key]) => !known.has(key));
  root.replaceChildren(
    el(
      'section',
      { class: 'paper', 'data-testid': 'paper-example', 'aria-label': 'Paper example' },
      el(
        'div',
        { class: 'paper-head' },
        el(
          'div',
          {},
          el('h3', { text: paper?.title ?? 'The paper\u2019s published matrices (eq. 10)' }),
          paper?.source ? el('p', { class: 'muted', text: paper.source }) : null,
          el('p', { class: 'muted', text: 'The rotation matrices printed in the paper, put through the same checks as your own data: det (eq. 9), R\u1d40R \u2212 I (eq. 8), and the polar decomposition into a rotation times a symmetric stretch.' }),
        ),
        el('button', { type: 'button', class: 'secondary', text: 'Back to session results', on: { click: onBack } }),
      ),
      blocks.length ? el('div', { class: 'pair' }, blocks) : null,
      keyFacts.childElementCount ? keyFacts : null,
      rest.length ? generic(rest) : null,
      warningList(paper?.warnings ?? [], 'warnings-paper'),
    ),
  );
}

/** Key/value rendering for parts whose shape the page does not know. */
function generic(entries) {
  return el(
    'dl',
    { class: 'facts generic' },
    entries.map(([key, v]) => el('div', {}, el('dt', { text: humanize(key) }), el('dd', {}, value(v, key)))),
  );
}

function value(v, key) {
  if (v === null || v === undefined) return DASH;
  if (typeof v === 'number') return el('span', { class: 'num', text: fmt(v, /deg|angle/.test(key) ? 2 : 4) });
  if (typeof v === 'string' || typeof v === 'boolean') return String(v);
  if (isMatrix(v) && v.length > 1) return matrix(v, humanize(key));
  if (isVector(v)) return el('span', { class: 'num', text: fmtVec(v, 4) });
  if (Array.isArray(v)) return el('ul', { class: 'plain' }, v.map((x, i) => el('li', {}, value(x, `${key} ${i}`))));
  if (typeof v === 'object') {
    if (('det' in v || 'matrix' in v) && !('sensors' in v)) return leastSquares(v, humanize(key), undefined);
    return generic(Object.entries(v));
  }
  return String(v);
}

// ------------------------------------------------------------- MotionCal

/**
 * One sensor's magnetometer fit as MotionCal shows it: its four quality
 * figures (gaps, variance = spread of the calibrated field magnitude, wobble,
 * fit error), each with the engine's pass mark, and the offsets, field and
 * soft-iron matrix a firmware needs. `report` may be null (nothing yet).
 */
export function renderMotionCal(root, report, sensor = 0) {
  const entry = (report?.intrinsic ?? []).find((e) => e?.sensor === sensor);
  const m = entry?.magnetometer;
  if (!m) {
    root.replaceChildren(el('p', { class: 'muted', text: report ? 'Not enough directions yet for the magnetometer fit: keep turning.' : 'The figures appear with the first pose.' }));
    return;
  }
  const pass = m.pass ?? {};
  const figure = (id, label, value, ok) =>
    el(
      'div',
      { class: `mc-figure${ok === false ? ' fail' : ok === true ? ' pass' : ''}`, 'data-testid': `mc-${id}` },
      el('span', { class: 'mc-label', text: label }),
      el('span', { class: 'mc-value num', text: value }),
      mark(ok),
    );
  root.replaceChildren(
    el(
      'div',
      { class: 'mc-figures', role: 'group', 'aria-label': 'MotionCal quality figures' },
      figure('gaps', 'Gaps', isNum(m.gaps) ? `${fmtInt(m.gaps)} %` : DASH, pass.gaps),
      figure('variance', 'Variance', isNum(m.field_spread_pct) ? `${fmt(m.field_spread_pct, 2)} %` : DASH, pass.field_spread),
      figure('wobble', 'Wobble', isNum(m.wobble_pct) ? `${fmt(m.wobble_pct, 2)} %` : DASH, pass.wobble),
      figure('fit-error', 'Fit error', isNum(m.fit_error_pct) ? `${fmt(m.fit_error_pct, 2)} %` : DASH, pass.fit_error),
    ),
    el(
      'div',
      { class: 'mc-numbers' },
      facts([
        ['offset', el('span', { class: 'num', 'data-testid': 'mc-offset', text: `${fmtVec(m.offset, 2)} µT` })],
        isNum(m.field_ut) ? ['field', num(m.field_ut, 2, ' µT')] : null,
        isNum(m.raw_field_spread_pct) ? ['raw spread', num(m.raw_field_spread_pct, 1, ' %')] : null,
        isNum(m.points) ? ['points fitted', el('span', { class: 'num', text: `${fmtInt(m.points)}${isNum(m.outliers) && m.outliers > 0 ? ` (${fmtInt(m.outliers)} outliers left out)` : ''}` })] : null,
      ]),
      el('div', {}, el('p', { class: 'matrix-label', text: 'soft-iron matrix (mapping)' }), matrix(m.soft_iron, 'Soft-iron matrix')),
    ),
  );
}
