// The frame loop and the report: what each frame reads from the engine and
// draws (the live plot, the sensor cards, the stillness badge, the pose list
// and count, the coverage sphere), and when the results are computed and
// redrawn (the live report while data flow, the exact one once they stop).
// When a frame runs is www/frame.js's business; what the views draw is
// theirs (live.js, plot.js, sphere.js, poses.js, render.js).
//
// May import: dom.js, frame.js, canvas.js, poses.js, render.js, engine.js,
// notice.js, state.js, session.js. The connection's silence check comes in
// through startLoop(), so this module does not import connection.js.

import { $, el, setText, setHidden, setData, fmt } from './dom.js';
import { FrameScheduler, TEXT_EVERY_MS, pageHidden } from './frame.js';
import { coloursChanged } from './canvas.js';
import { renderPoses } from './poses.js';
import { renderReport, renderPaper, renderMotionCal } from './render.js';
import { call, value, errorText, noteMissing, currentEngine } from './engine.js';
import { message, drawDeferred } from './notice.js';
import { settings, sourceActive } from './state.js';
import { breakStream, saveSoon, saveWhileFlowing } from './session.js';

/** Least time between two reports; longer when the report itself is slow (many poses). */
const REPORT_EVERY_MS = 250;
/**
 * Least time between two reports while a source streams: a pose held still
 * changes on every frame, and each report redraws the whole results panel
 * (a layout of most of the page).
 */
const REPORT_STREAMING_EVERY_MS = 1000;
/** Least time between two redraws of the pose list and the sphere. */
const POSES_EVERY_MS = 250;
const REPORT_WHILE_FLOWING_MS = 3000;
/** The sphere while the rod streams: each redraw of a canvas costs a commit (bench, "page cost"). */
const COVERAGE_WHILE_FLOWING_MS = 1000;
/** No bytes for this long: the stream has stopped (or paused), the views catch up. */
const STOPPED_MS = 300;
const POSE_HELP = 'Hold the rod still in a new direction for a few seconds: a pose is taken when it is still. Or press Capture pose.';

let liveView;
let plot;
let sphere;
let frames = null; // FrameScheduler: when frame() runs
let checkSilence = () => {};

let bytesSinceFrame = 0;
let lastDataAt = -Infinity;
let shownRevision = null; // stats().pose_revision when the pose list was last read
let viewsBehind = false; // bytes arrived since the views last caught up with the stream
let reportExact = false; // the next report is the exact one
let singleLayout = false;
let lastCoverageAt = 0;
let lastFlowReportAt = 0;
let reportTimer = 0;
let reportSkipped = false; // a report came due while the page was hidden: drawn on return
let lastReportAt = -Infinity;
let lastReportCost = 0;
let lastPosesAt = -Infinity;
let lastPosesCost = 0;
let resultsMode = 'report'; // or 'paper'
const openDetails = new Set();
let resultsInView = true; // the results panel is in (or near) the viewport
let resultsBehind = false; // a live report was skipped while the results were out of view

/**
 * Starts the loop with its views (LiveView, LivePlot, CoverageSphere).
 * `onFrameData(now, flowing, lastDataAt)`: called on every frame, with
 * whether bytes arrived since the last one (the connection's silence check).
 */
export function startLoop(views, { onFrameData } = {}) {
  ({ liveView, plot, sphere } = views);
  if (onFrameData) checkSilence = onFrameData;
  frames = new FrameScheduler(frame);
  // While the rod streams the live report is redrawn about once a second, a
  // rebuild of the whole results panel; out of view nobody reads it, so it
  // waits until the panel scrolls into view (the exact report, once the data
  // stop, is always drawn).
  if (typeof IntersectionObserver === 'function') {
    new IntersectionObserver(
      (entries) => {
        resultsInView = entries[entries.length - 1].isIntersecting;
        if (resultsInView && resultsBehind) {
          lastReportAt = -Infinity;
          scheduleReport();
        }
      },
    ).observe($('#results'));
  }
  $('#results-body').addEventListener('toggle', (e) => {
    const key = e.target?.dataset?.openKey;
    if (!key) return;
    if (e.target.open) openDetails.add(key);
    else openDetails.delete(key);
  }, true);
}

/** `n` bytes went to the engine: the views follow in a frame soon. */
export function noteBytes(n) {
  bytesSinceFrame += n;
  requestFrame({});
}

/** Bytes arrive (taken by another view, Survey mode): the stream is not silent. */
export function noteDataArrived() {
  lastDataAt = performance.now();
}

/** One IMU streams (sensor 0 only): the page shows that sensor alone. */
export function isSingleLayout() {
  return singleLayout;
}

/** The pose list is read again at the next frame, whatever its revision. */
export function forgetPoses() {
  shownRevision = null;
}

/** The restored state (or the page's first) is drawn once, in the next animation frame. */
export function drawAll() {
  bytesSinceFrame = 1;
  requestFrame({ now: true, force: true });
}

/** After newSession(): the views empty, then drawn from the fresh engine. */
export function resetViews() {
  liveView.reset();
  plot.update(null);
  shownRevision = null;
  resultsMode = 'report';
  refreshPoses();
  refreshCoverage();
  computeReport();
  frame(performance.now(), { returned: true });
}

/**
 * The stream stopped. When the user disconnected (`final`), the engine also
 * closes the cycle and still run in progress, so a pose held at the end
 * counts; after an unplug it does not, so a hold interrupted by a loose cable
 * continues as one pose on reconnect.
 */
export function endOfStream(final) {
  breakStream();
  if (final) call('finish');
  scheduleReport(true);
  requestFrame();
}

// ------------------------------------------------------------ frame loop

/**
 * A frame soon (www/frame.js decides when: at most 20 a second, none while
 * hidden). By default the numbers are redrawn in it: a change of state
 * (connected, an import done, a pose captured) shows everywhere at once.
 * New bytes ask with `{}`: the numbers follow at their own pace.
 */
export function requestFrame(options = { text: true }) {
  frames?.request(options);
}

/**
 * One frame: read the engine once, update the views. The plot follows new
 * bytes on every frame; the numbers and badges only when `text` is due (a
 * few times a second). `returned`: the page is shown again (or a redraw is
 * forced), everything is drawn once from the engine's state.
 */
export function frame(now, { text = true, returned = false } = {}) {
  if (!currentEngine()) return;
  const flowing = bytesSinceFrame > 0;
  bytesSinceFrame = 0;
  if (flowing) lastDataAt = now;
  checkSilence(now, flowing, lastDataAt);

  const stats = value('stats');
  const poses = stats?.poses ?? 0;
  const changed = poseRevision(stats) !== shownRevision;
  // New poses: the list, the sphere, the results and the stored session follow,
  // each at its own pace (a fast import finds hundreds of poses a second).
  // (Timed here, not from the frame's timestamp, which may lie well before
  // this callback when the tab is busy.) The numbers follow in the same frame.
  const t0 = performance.now();
  const posesDue = changed && t0 - lastPosesAt >= Math.max(POSES_EVERY_MS, 10 * lastPosesCost);
  if (posesDue) text = true;
  if (flowing || returned) {
    const trace = value('trace');
    if (trace) plot.update(trace, true);
  }
  if (returned) drawDeferred();
  if (text) {
    const live = value('live');
    updateLayout(stats);
    liveView.update(stats, live, now);
    updateStill(live);
    updateInputWarning(stats);
    if (stats) updatePoseCount(stats);
  }

  if (changed) {
    if (posesDue) {
      refreshPoses();
      refreshCoverage();
      lastPosesCost = performance.now() - t0;
    }
    scheduleReport();
    saveSoon();
  } else if (flowing) {
    if (now - lastCoverageAt > COVERAGE_WHILE_FLOWING_MS) refreshCoverage();
    // One IMU: MotionCal's figures (from the report) grow while it turns. The
    // rod's results change with its poses, and once the data stop.
    if (singleLayout && now - lastFlowReportAt > REPORT_WHILE_FLOWING_MS && poses > 0) {
      lastFlowReportAt = now;
      scheduleReport();
    }
    saveWhileFlowing(now);
  }
  if (returned) {
    refreshCoverage();
    if (reportSkipped) scheduleReport();
  }
  // The motion between poses changes the results too (intrinsic fits,
  // gyroscope pairs): once the data stop, the views catch up with the last bytes.
  if (flowing) viewsBehind = true;
  else if (viewsBehind && now - lastDataAt > STOPPED_MS) {
    viewsBehind = false;
    refreshCoverage();
    if (poses > 0) scheduleReport(true);
  }

  const active = sourceActive();
  if (text) setData($('#live'), 'stale', !active && (stats?.bytes ?? 0) > 0);
  // While nothing arrives the frames slow to the text's pace (the silence
  // check, the catch-up); new bytes ask for a frame at once (ingest()).
  if (active || now - lastDataAt < 1500 || changed) requestFrame({ after: flowing || changed ? 0 : TEXT_EVERY_MS });
  else liveView.idle();
}

/** What identifies the pose list's state: the engine's revision (its count if the engine has none). */
function poseRevision(stats) {
  return stats?.pose_revision ?? `n${stats?.poses ?? 0}`;
}

/**
 * One IMU (only sensor 0 sends: a single-sensor rod, or MotionCal lines): the
 * page shows that sensor alone, the field directions seen while turning and
 * MotionCal's quality figures.
 */
function updateLayout(stats) {
  const per = stats?.samples_per_sensor ?? [];
  const single = (per[0] ?? 0) > 0 && per.slice(1).every((n) => !n);
  if (single === singleLayout) return;
  singleLayout = single;
  document.body.dataset.layout = single ? 'single' : 'rod';
  coloursChanged();
  liveView.setSingle(single);
  sphere.setSingle(single);
  $('#motioncal').hidden = !single;
  $('#ref-select').hidden = single;
  setText($('#poses-h'), single ? 'Coverage and poses' : 'Poses');
  setText(
    $('#pose-help'),
    single
      ? 'Turn the sensor slowly through every direction: each field direction seen fills the sphere. Holding it still now and then adds poses for the accelerometer.'
      : POSE_HELP,
  );
  refreshPoses();
  if (single && settings.reference !== 0) {
    settings.reference = 0;
    $('#reference').value = '0';
    refreshCoverage();
    scheduleReport();
  }
}

/** Most lines rejected: say so where it cannot be missed (the engine writes the sentence). */
function updateInputWarning(stats) {
  const box = $('#input-warning');
  const text = stats?.input_warning ?? '';
  setText(box, text);
  setHidden(box, !text);
}

function updateStill(live) {
  const node = $('#rod-still');
  if (!live || live.t_ms === null || live.t_ms === undefined) {
    setText(node, 'no data');
    setData(node, 'still', '');
    return;
  }
  if (live.still) {
    setText(node, `rod still${live.still_for_ms > 0 ? ` for ${fmt(live.still_for_ms / 1000, 1)} s` : ''}`);
    setData(node, 'still', 'true');
  } else {
    setText(node, 'rod moving');
    setData(node, 'still', 'false');
  }
}

// ----------------------------------------------------------- poses, coverage

export function refreshPoses() {
  lastPosesAt = performance.now();
  const stats = value('stats');
  const poses = value('poses') ?? [];
  shownRevision = poseRevision(stats);
  // The pose of the still run in progress is the last one while the rod holds still.
  const open = stats?.pose_open === true;
  const list = $('#pose-list');
  const grew = poses.length > list.childElementCount;
  renderPoses(list, poses, removePose, { open });
  // The newest pose (the one being held) in view at the end of the list.
  if (grew) list.scrollTop = list.scrollHeight;
  setHidden($('#no-poses'), poses.length > 0);
  updatePoseCount(stats, poses.length);
}

/**
 * The count against the target and the pose being held: from stats(), on
 * every frame (cheap), while the list itself is redrawn at its own pace.
 */
function updatePoseCount(stats, n = stats?.poses ?? 0) {
  const open = stats?.pose_open === true;
  setText($('#pose-holding'), open ? `holding pose ${n}\u2026` : '');
  setHidden($('#pose-holding'), !open);
  setText($('#pose-count'), String(n));
  const target = stats?.pose_target;
  setText($('#pose-target'), Number.isFinite(target) ? String(target) : '\u2014');
  setHidden($('#pose-more'), singleLayout || !Number.isFinite(target) || n >= target * 2);
  const box = $('.pose-count');
  const enough = Number.isFinite(target) && n >= target ? 'true' : 'false';
  if (box.dataset.enough !== enough) box.dataset.enough = enough;
  if (box.dataset.open !== String(open)) box.dataset.open = String(open);
}

/** A pose was added or removed by hand: the list, the sphere, the results and the stored session follow. */
export function posesEdited() {
  refreshPoses();
  refreshCoverage();
  scheduleReport(!sourceActive());
  saveSoon();
}

/** The reference sensor changed: the sphere and the results follow at once. */
export function referenceChanged() {
  refreshCoverage();
  lastReportAt = -Infinity;
  scheduleReport(!sourceActive());
}

function removePose(id, index) {
  const r = call('removePose', id);
  if (!r.ok) {
    message(r.error ? `Could not remove the pose: ${errorText(r.error)}` : 'Removing poses needs the engine.', 'error');
    return;
  }
  message(`Pose ${index + 1} removed.`);
  posesEdited();
  // Keep the keyboard where it was: the next remove button, or the list's heading.
  const buttons = document.querySelectorAll('#pose-list button');
  (buttons[Math.min(index, buttons.length - 1)] ?? $('#poses-h')).focus?.();
}

export function refreshCoverage() {
  lastCoverageAt = performance.now();
  const r = call('coverage', settings.reference);
  if (!r.ok) {
    sphere.update(null);
    setText($('#coverage-hint'), '');
    return;
  }
  const cov = r.value;
  sphere.update(cov, frames?.inFrame === true);
  setText($('#coverage-hint'), cov?.hint ?? '');
  // Empty regions out of 100 equal-area ones, as MotionCal counts them.
  const parts = [];
  if (Number.isFinite(cov?.gaps)) parts.push(`${cov.gaps} / 100`);
  if (Number.isFinite(cov?.gravity_gaps)) parts.push(`gravity ${cov.gravity_gaps} / 100`);
  if (Number.isFinite(cov?.field_gaps)) parts.push(`field ${cov.field_gaps} / 100`);
  setHidden($('#gaps-box'), parts.length === 0);
  setText($('#coverage-gaps'), parts.join(', '));
}

// ----------------------------------------------------------------- results

/**
 * Compute and draw the results soon. `exact`: with every fit on all the data
 * (reportJson, the exported document), for when the stream has stopped; the
 * live report() reuses a magnetometer's motion fit until its data grew by 5 %.
 */
export function scheduleReport(exact = false) {
  if (exact) reportExact = true;
  if (reportTimer) return;
  const every = Math.max(REPORT_EVERY_MS, 10 * lastReportCost, sourceActive() && !exact ? REPORT_STREAMING_EVERY_MS : 0);
  const wait = Math.max(0, lastReportAt + every - performance.now());
  reportTimer = setTimeout(() => {
    reportTimer = 0;
    if (pageHidden()) {
      // Drawn once when the page is shown again (frame(), `returned`).
      reportSkipped = true;
      requestFrame();
      return;
    }
    reportSkipped = false;
    const t0 = performance.now();
    lastReportAt = t0;
    const exactNow = reportExact;
    reportExact = false;
    // (A live report left for later, out of view, costs nothing and is not measured.)
    if (computeReport(exactNow) === false) return;
    lastReportCost = performance.now() - t0;
    performance.measure?.('rodcal-report', { start: t0 });
  }, wait);
}

/** The report object: the live one, or the exact one (the exported document, parsed). */
function reportNow(exact) {
  if (!exact) return call('report', settings.reference);
  const r = call('reportJson', settings.reference);
  if (!r.ok) return r;
  try {
    return { ok: true, value: JSON.parse(r.value) };
  } catch (e) {
    return { ok: false, error: e };
  }
}

/** Computes the report and draws it; false when nothing was done (a live report out of view, waiting). */
export function computeReport(exact = false) {
  const poses = value('stats')?.poses ?? 0;
  // A live report while the source streams and the results are out of view:
  // drawn when they come into view (MotionCal's figures, beside the sphere, still follow).
  const unseen = !exact && !resultsInView && resultsMode === 'report' && sourceActive();
  if (unseen && !singleLayout) {
    resultsBehind = true;
    return false;
  }
  const r = poses === 0 ? null : reportNow(exact);
  renderMotionCal($('#motioncal-figures'), r?.ok ? r.value : null, 0);
  if (unseen) resultsBehind = true;
  if (resultsMode !== 'report' || unseen) return;
  resultsBehind = false;
  const body = $('#results-body');
  delete body.dataset.report;
  if (!r) {
    body.replaceChildren(el('p', { class: 'muted', text: 'Results appear here as poses arrive. Try the Demo rod, or Paper example for the published matrices.' }));
    return;
  }
  if (!r.ok) {
    body.replaceChildren(el('p', { class: 'muted', text: r.missing ? 'engine not available: Engine.report' : `No results yet: ${errorText(r.error)}` }));
    return;
  }
  const focusKey = document.activeElement?.closest?.('#results-body') ? document.activeElement.dataset.focusKey : null;
  renderReport(body, r.value, openDetails);
  // 'exact': every fit on all the data, as exported; 'live': the quick one
  // drawn while data flow (tests wait for 'exact' before reading the results).
  body.dataset.report = exact ? 'exact' : 'live';
  if (focusKey) body.querySelector(`[data-focus-key="${focusKey}"]`)?.focus();
}

/** The paper's published matrices (eq. 10) through the same checks, in the results panel; `rodcal`: the wasm module. */
export function showPaper(rodcal) {
  if (typeof rodcal.paperExample !== 'function') {
    noteMissing('paperExample');
    message('engine not available: paperExample', 'error');
    return;
  }
  let paper;
  try {
    paper = rodcal.paperExample();
  } catch (e) {
    message(`Paper example failed: ${errorText(e)}`, 'error');
    return;
  }
  resultsMode = 'paper';
  delete $('#results-body').dataset.report;
  renderPaper($('#results-body'), paper, () => {
    resultsMode = 'report';
    computeReport();
    $('#results').focus();
  });
  $('#results').scrollIntoView({ block: 'start' });
  $('#results').focus({ preventScroll: true });
  message('Paper example: the published matrices of eq. 10 through the same checks.');
}

