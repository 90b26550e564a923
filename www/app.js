// rodcal page: wiring between the controls, the byte sources (serial port,
// demo rod, imported file) and the wasm engine. JS moves bytes and draws
// pixels; every number, threshold and decision comes from the engine.
//
// WASM INITIALISATION
//
//   import init, * as rodcal from './pkg/rodcal.js';
//   await init(wasmSource());
//
// Served (dist/ or www/): boot.js has begun compiling pkg/rodcal_bg.wasm
// while the page was still being laid out, and init() instantiates that
// module; if it could not (an old browser, a server sending the wasm with
// another MIME type), wasmSource() returns undefined and wasm-bindgen's
// init() fetches pkg/rodcal_bg.wasm next to pkg/rodcal.js itself. In the single file
// (dist/rodcal.html) the builder (scripts/build.mjs, its esbuild plugin) wraps
// ./pkg/rodcal.js: the default export it gives this module is an init() that
// instantiates the wasm bytes inlined in the bundle and ignores its argument,
// so wasmSource() still returns undefined there and this same call works from
// file:// with no request. (wasmSource() also takes a global __RODCAL_WASM__ —
// bytes, a WebAssembly.Module or base64 — set by a script that runs first, for
// other embedders; no build of ours sets it.) The page has no top-level await,
// so app.js bundles as ESM or IIFE alike. index.html loads it `async`: it
// may run before the body is parsed, so nothing touches the DOM before
// main() has awaited documentParsed(). The service worker is registered
// only over http(s).
//
// Accessible names and data-testids the end-to-end tests rely on are in
// index.html (static controls), live.js (sensor cards), poses.js (pose list)
// and render.js (results).

import init, * as rodcal from './pkg/rodcal.js';
import { $, el, setText, setHidden, setData, fmt, fmtBytes, fmtInt, download, stamp } from './dom.js';
import { FrameScheduler, TEXT_EVERY_MS, pageHidden } from './frame.js';
import { SerialLink, serialUnavailableReason } from './serial.js';
import { DemoRod } from './demo.js';
import { fillDemoForm, readDemoForm, demoPlan } from './demoform.js';
import { Recording, DEFAULT_CAP, BLOCK } from './recording.js';
import { importFile, MAX_IMPORT_BYTES } from './importer.js';
import { LiveView } from './live.js';
import { LivePlot } from './plot.js';
import { CoverageSphere } from './sphere.js';
import { coloursChanged } from './canvas.js';
import { renderPoses } from './poses.js';
import { renderReport, renderPaper, renderMotionCal } from './render.js';
import { openStore } from './store.js';
import { Survey } from './survey/survey.js';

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
/** Least time between two saves when poses arrive. */
const SAVE_EVERY_MS = 1000;
const REPORT_WHILE_FLOWING_MS = 3000;
/** The sphere while the rod streams: each redraw of a canvas costs a commit (bench, "page cost"). */
const COVERAGE_WHILE_FLOWING_MS = 1000;
const SAVE_WHILE_FLOWING_MS = 5000;
/** Connected and no byte for this long: the page says so (rod off, wrong port). */
const SILENT_MS = 3000;
/** No bytes for this long: the stream has stopped (or paused), the views catch up. */
const STOPPED_MS = 300;
/**
 * Written into the recording where the engine dropped a cut-off line
 * (breakLine()): CAN ("cancel") and a newline. The partial line then ends in
 * a byte that is not text, so `rodcal solve` on the saved recording rejects
 * it too (as not_text) instead of reading a cut number as a number, and the
 * next line starts clean: the CLI sees the same samples as the page.
 */
const BREAK_MARK = new Uint8Array([0x18, 0x0a]);
const BLOCK_LAST = BLOCK - 1;
const POSE_HELP = 'Hold the rod still in a new direction for a few seconds: a pose is taken when it is still. Or press Capture pose.';

// ------------------------------------------------------------------ state

const settings = {
  baud: 115200,
  reference: 0,
  source: null, // 'serial' | 'demo' | 'import' | null: where this session's bytes came from
  demo: null, // the demo form's values
};

let Engine = null;
let engine = null;
let link = null;
let demo = null;
let store = null;
let survey = null; // Survey mode (www/survey/): takes the bytes while its tab is shown
let storeQueue = Promise.resolve();
let storageFailed = false;
const recording = new Recording(DEFAULT_CAP);
let recordingCapNoted = false;
let importAbort = null;

let liveView;
let plot;
let sphere;
let frames = null; // FrameScheduler: when frame() runs

let bytesSinceFrame = 0;
let lastDataAt = -Infinity;
let shownRevision = null; // stats().pose_revision when the pose list was last read
let viewsBehind = false; // bytes arrived since the views last caught up with the stream
let reportExact = false; // the next report is the exact one
let singleLayout = false;
let lastCoverageAt = 0;
let lastFlowReportAt = 0;
let lastSaveAt = 0;
let reportTimer = 0;
let reportSkipped = false; // a report came due while the page was hidden: drawn on return
let lastReportAt = -Infinity;
let lastReportCost = 0;
let lastPosesAt = -Infinity;
let lastPosesCost = 0;
let resultsMode = 'report'; // or 'paper'
const openDetails = new Set();
const missing = new Set();
let streamErrors = 0;
let connectedAt = -Infinity;
let silenceNoted = false;

// ------------------------------------------------------------ small utils

function message(text, level = 'info') {
  whenShown('message', () => {
    const m = $('#message');
    m.dataset.level = level;
    setText(m, text);
  });
}

/**
 * While the page is hidden nothing is drawn: a change to the page waits for
 * the page's return (the latest one of each `key`); else it happens now.
 */
const deferred = new Map();
function whenShown(key, draw) {
  if (pageHidden()) deferred.set(key, draw);
  else {
    deferred.delete(key);
    draw();
  }
}

function noteMissing(name) {
  if (missing.has(name)) return;
  missing.add(name);
  const b = $('#engine-missing');
  b.hidden = false;
  setText(b, `engine not available: ${[...missing].join(', ')}. The page shows what it can.`);
}

/** Call an engine method; a missing export is reported once, errors are returned. */
function call(name, ...args) {
  if (!engine) return { ok: false, missing: true };
  if (typeof engine[name] !== 'function') {
    noteMissing(`Engine.${name}`);
    return { ok: false, missing: true };
  }
  try {
    return { ok: true, value: engine[name](...args) };
  } catch (e) {
    return { ok: false, error: e };
  }
}

function value(name, ...args) {
  const r = call(name, ...args);
  return r.ok ? r.value : null;
}

function errorText(e) {
  return e?.message ?? String(e);
}

function wasmSource() {
  let w = globalThis.__RODCAL_WASM__;
  if (!w) return undefined;
  if (typeof w === 'string') {
    const bin = atob(w);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    w = bytes;
  }
  return { module_or_path: w };
}

// ------------------------------------------------------------ bytes in

/** Every source's bytes come through here: serial, demo rod, imported file. */
function ingest(bytes) {
  if (survey?.active) {
    lastDataAt = performance.now(); // bytes do arrive: no "no data from the rod" warning
    return survey.ingest(bytes);
  }
  if (!engine) return;
  recording.append(bytes);
  if (recording.capped && !recordingCapNoted) {
    recordingCapNoted = true;
    message(`The recording kept in the page stops at ${fmtBytes(recording.cap)}; calibration goes on, but Save recording will hold only the first ${fmtBytes(recording.cap)}.`, 'warn');
  }
  const r = call('feed', bytes);
  if (!r.ok && r.error) message(`The engine refused the data: ${errorText(r.error)}`, 'error');
  bytesSinceFrame += bytes.byteLength;
  requestFrame({});
  // Hidden, no frame notices new poses: the session is still saved now and then.
  if (pageHidden() && performance.now() - lastSaveAt > SAVE_WHILE_FLOWING_MS) saveSoon();
}

/**
 * A break in the stream (unplugged, a stream error, disconnected): the engine
 * drops the cut-off line (counted as cut_off) so it never glues onto the next
 * line, and the recording marks the same place (BREAK_MARK).
 */
function breakStream() {
  if (value('breakLine') === true) recording.append(BREAK_MARK);
}

/**
 * The stream stopped. When the user disconnected (`final`), the engine also
 * closes the cycle and still run in progress, so a pose held at the end
 * counts; after an unplug it does not, so a hold interrupted by a loose cable
 * continues as one pose on reconnect.
 */
function endOfStream(final) {
  breakStream();
  if (final) call('finish');
  scheduleReport(true);
  requestFrame();
}

function sourceActive() {
  return (link && link.connected) || (demo && demo.running) || importAbort !== null;
}

function isEmpty() {
  const s = value('stats');
  return !s || ((s.bytes ?? 0) === 0 && (s.poses ?? 0) === 0);
}

// ------------------------------------------------------------ frame loop

/**
 * A frame soon (www/frame.js decides when: at most 20 a second, none while
 * hidden). By default the numbers are redrawn in it: a change of state
 * (connected, an import done, a pose captured) shows everywhere at once.
 * New bytes ask with `{}`: the numbers follow at their own pace.
 */
function requestFrame(options = { text: true }) {
  frames?.request(options);
}

/**
 * One frame: read the engine once, update the views. The plot follows new
 * bytes on every frame; the numbers and badges only when `text` is due (a
 * few times a second). `returned`: the page is shown again (or a redraw is
 * forced), everything is drawn once from the engine's state.
 */
function frame(now, { text = true, returned = false } = {}) {
  if (!engine) return;
  const flowing = bytesSinceFrame > 0;
  bytesSinceFrame = 0;
  if (flowing) lastDataAt = now;
  checkSilence(now, flowing);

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
  if (returned) {
    for (const draw of deferred.values()) draw();
    deferred.clear();
  }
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
    if (now - lastSaveAt > SAVE_WHILE_FLOWING_MS) saveSoon();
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

/** Connected but nothing arrives for SILENT_MS: say so once, and again when bytes come. */
function checkSilence(now, flowing) {
  if (!link?.connected) {
    silenceNoted = false;
  } else if (flowing) {
    if (silenceNoted) message('Data is arriving from the rod again.');
    silenceNoted = false;
  } else if (!silenceNoted && now - Math.max(lastDataAt, connectedAt) > SILENT_MS) {
    silenceNoted = true;
    message(`No data from the rod for ${SILENT_MS / 1000} s: check that it is powered and sending, that this is its port, and the baud rate.`, 'warn');
  }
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

function refreshPoses() {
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

function removePose(id, index) {
  const r = call('removePose', id);
  if (!r.ok) {
    message(r.error ? `Could not remove the pose: ${errorText(r.error)}` : 'Removing poses needs the engine.', 'error');
    return;
  }
  message(`Pose ${index + 1} removed.`);
  refreshPoses();
  refreshCoverage();
  scheduleReport(!sourceActive());
  saveSoon();
  // Keep the keyboard where it was: the next remove button, or the list's heading.
  const buttons = document.querySelectorAll('#pose-list button');
  (buttons[Math.min(index, buttons.length - 1)] ?? $('#poses-h')).focus?.();
}

function refreshCoverage() {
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
function scheduleReport(exact = false) {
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
    computeReport(exactNow);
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

function computeReport(exact = false) {
  const poses = value('stats')?.poses ?? 0;
  const r = poses === 0 ? null : reportNow(exact);
  renderMotionCal($('#motioncal-figures'), r?.ok ? r.value : null, 0);
  if (resultsMode !== 'report') return;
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

function showPaper() {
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

// ----------------------------------------------------------------- session

function confirmNew(text, okLabel = 'Clear session') {
  const dialog = $('#confirm');
  setText($('#confirm-text'), text);
  setText($('#confirm-ok'), okLabel);
  return new Promise((resolve) => {
    const finish = (ok) => {
      dialog.removeEventListener('close', onClose);
      $('#confirm-ok').removeEventListener('click', onOk);
      $('#confirm-cancel').removeEventListener('click', onCancel);
      if (dialog.open) dialog.close();
      resolve(ok);
    };
    const onOk = () => finish(true);
    const onCancel = () => finish(false);
    const onClose = () => finish(false);
    $('#confirm-ok').addEventListener('click', onOk);
    $('#confirm-cancel').addEventListener('click', onCancel);
    dialog.addEventListener('close', onClose);
    dialog.showModal();
    $('#confirm-cancel').focus();
  });
}

function poseWord(n) {
  return `${n} pose${n === 1 ? '' : 's'}`;
}

function sessionSummary() {
  const s = value('stats');
  return `${poseWord(s?.poses ?? 0)} and ${fmtBytes(s?.bytes ?? 0)} of data`;
}

/** Start over: a fresh engine, an empty recording, the stored session cleared. */
function newSession() {
  demo?.reset();
  importAbort?.abort();
  try {
    engine?.free?.();
  } catch {
    /* already freed */
  }
  engine = new Engine();
  recording.clear();
  recordingCapNoted = false;
  streamErrors = 0;
  settings.source = link?.connected ? 'serial' : null;
  liveView.reset();
  plot.update(null);
  shownRevision = null;
  resultsMode = 'report';
  enqueueStore((s) => s.clear());
  refreshPoses();
  refreshCoverage();
  computeReport();
  frame(performance.now(), { returned: true });
  updateControls();
}

/** Does starting `source` need a fresh session (asked first)? */
function needsNewSession(source) {
  if (isEmpty()) return false;
  if (source === 'import') return true;
  if (source === 'demo') return settings.source !== 'demo' || !demo?.resumable;
  return settings.source !== source && settings.source !== null;
}

// ----------------------------------------------------------------- storage

function enqueueStore(op) {
  if (!store) return Promise.resolve();
  storeQueue = storeQueue.then(() => op(store)).catch((e) => storageUnavailable(e));
  return storeQueue;
}

function storageUnavailable(e) {
  if (storageFailed) return;
  storageFailed = true;
  store = null;
  const b = $('#storage-unavailable');
  b.hidden = false;
  setText(
    b,
    e?.name === 'QuotaExceededError'
      ? 'Storage full: the browser refused to save more, so from now on this session lives only in this tab (Save recording keeps it).'
      : 'Storage unavailable: this session lives only in this tab.',
  );
  setText($('#storage-state'), '');
  if (e) console.warn('rodcal storage:', e);
}

let saveQueued = false;
let saveTimer = 0;
/**
 * Save the session to IndexedDB soon: at most once a second, never during an
 * import (it is saved when the import ends).
 */
function saveSoon() {
  if (!store || saveQueued || saveTimer || typeof engine?.session !== 'function') return;
  if (importAbort) return;
  const wait = Math.max(0, lastSaveAt + SAVE_EVERY_MS - performance.now());
  saveTimer = setTimeout(() => {
    saveTimer = 0;
    saveNow();
  }, wait);
}

function saveNow() {
  lastSaveAt = performance.now();
  if (!store || saveQueued || typeof engine?.session !== 'function') return;
  saveQueued = true;
  enqueueStore(async (s) => {
    saveQueued = false;
    let session;
    try {
      session = engine.session();
    } catch (e) {
      console.warn('rodcal: session() failed', e);
      return;
    }
    await s.save({ session, settings: { ...settings } }, recording);
    const at = new Date().toLocaleTimeString();
    whenShown('storage-state', () => setText($('#storage-state'), `Session saved in this browser at ${at}.`));
  });
}

/**
 * Opens the store and reads the saved state, never rejecting: the open was
 * started by boot.js, the read starts here, before the wasm is instantiated.
 */
async function readSaved() {
  let s;
  try {
    s = await openStore();
  } catch (e) {
    return { error: e };
  }
  try {
    return { store: s, saved: await s.load() };
  } catch (e) {
    return { store: s, error: e };
  }
}

async function restore(reading) {
  const r = await reading;
  if (r.store) store = r.store;
  if (r.error) {
    storageUnavailable(r.error);
    return;
  }
  const saved = r.saved;
  if (!saved) return;
  Object.assign(settings, saved.settings ?? {});
  applySettings();
  if (saved.session && typeof Engine.restore === 'function') {
    try {
      const restored = Engine.restore(saved.session);
      engine?.free?.();
      engine = restored;
      recording.load(saved.recordingBlocks ?? [], saved.tail ?? null, saved.dropped ?? 0);
      // The tab went away mid-line: the stream breaks there (engine and recording alike).
      const tail = recording.tailView();
      const last = tail.length ? tail[tail.length - 1] : recording.blocks.at(-1)?.[BLOCK_LAST];
      if (last !== undefined && last !== 0x0a && !recording.capped) {
        call('breakLine');
        recording.append(BREAK_MARK);
      }
      const n = value('stats')?.poses ?? (value('poses') ?? []).length;
      message(`Session restored: ${poseWord(n)}.`);
      $('#message').dataset.restored = String(n);
    } catch (e) {
      message(`The saved session could not be restored (${errorText(e)}); this is a new one.`, 'warn');
    }
  } else if (saved.session) {
    noteMissing('Engine.restore');
  }
}

function applySettings() {
  $('#baud').value = String(settings.baud);
  if ($('#baud').value !== String(settings.baud)) $('#baud').value = '115200';
  $('#reference').value = String(settings.reference);
  fillDemoForm(settings.demo);
}

// ------------------------------------------------------------------- demo

/** The form's values, kept in the settings, and the Simulator options and speed they stand for. */
function simOptions() {
  settings.demo = readDemoForm();
  return demoPlan(rodcal, settings.demo);
}

let demoAuto = false;

async function toggleDemo() {
  if (!demo) {
    message('engine not available: Simulator', 'error');
    return;
  }
  if (demo.running) {
    demo.stop();
    return;
  }
  if (needsNewSession('demo')) {
    const ok = await confirmNew(`The demo rod starts a new session. The current one (${sessionSummary()}) will be cleared; save what you need first.`);
    if (!ok) return;
    newSession();
  }
  if (link?.connected) await link.disconnect();
  let plan;
  try {
    plan = simOptions();
  } catch (e) {
    message(`The demo rod did not start: ${errorText(e)}`, 'error');
    return;
  }
  const { options, speed, auto } = plan;
  demoAuto = auto;
  settings.source = 'demo';
  if (demo.resumable) {
    demo.setSpeed(speed);
    demo.resume();
    return;
  }
  try {
    demo.start(options, speed);
  } catch (e) {
    message(`The demo rod did not start: ${errorText(e)}`, 'error');
  }
}

function onDemoState(state, detail) {
  const btn = $('#demo');
  btn.setAttribute('aria-pressed', state === 'running' ? 'true' : 'false');
  if (state === 'running') {
    setConnection('demo', 'demo rod running');
    message('Demo rod running: a simulated rod turns through its poses and holds each still. Press Demo rod again to pause.');
    requestFrame();
  } else if (state === 'paused') {
    setConnection('demo-paused', 'demo rod paused');
    message('Demo rod paused. Press Demo rod to go on.');
  } else if (state === 'done') {
    // The simulated stream has ended: flush its last still run into a pose.
    call('finish');
    requestFrame();
    setConnection('demo-done', 'demo rod finished');
    const n = value('stats')?.poses ?? 0;
    message(`The demo rod has held all its poses: ${poseWord(n)} found. The results below are from them.`);
    saveSoon();
    scheduleReport(true);
    if (demoAuto) $('#results').scrollIntoView({ behavior: 'smooth', block: 'start' });
  } else if (state === 'error') {
    setConnection('error', 'demo rod stopped');
    message(`The demo rod stopped: ${detail}`, 'error');
  }
  updateControls();
}

// ------------------------------------------------------------------ serial

function setConnection(state, text) {
  const box = $('#connection-box');
  box.dataset.state = state;
  const c = $('#connection');
  c.dataset.state = state;
  setText(c, text);
}

function onSerialState(state, detail) {
  const baud = settings.baud;
  switch (state) {
    case 'connecting':
      setConnection('connecting', 'connecting…');
      message(detail);
      break;
    case 'connected':
      settings.source = 'serial';
      connectedAt = performance.now();
      silenceNoted = false;
      setConnection('connected', `connected · ${baud} baud`);
      message(`${detail} Hold the rod still in a direction for a few seconds to take a pose.`);
      requestFrame();
      break;
    case 'disconnected':
      endOfStream(false);
      setConnection('disconnected', 'disconnected');
      message(detail, 'warn');
      saveSoon();
      break;
    case 'closed':
      endOfStream(true);
      setConnection('idle', 'not connected');
      message(detail);
      saveSoon();
      break;
    case 'idle':
      message(detail);
      break;
    case 'error':
      setConnection('error', 'not connected');
      message(detail, 'error');
      break;
    default:
      break;
  }
  updateControls();
}

function onStreamError(name, text) {
  // The bytes lost with the old stream leave a partial line behind.
  breakStream();
  streamErrors++;
  message(`Stream error on the port (${name}${text ? `: ${text}` : ''}); reading goes on. Stream errors so far: ${streamErrors}.`, 'warn');
}

async function connect() {
  if (!link) return;
  if (needsNewSession('serial')) {
    const ok = await confirmNew(`Connecting the rod starts a new session. The current one (${sessionSummary()}) will be cleared; save what you need first.`);
    if (!ok) return;
    newSession();
  }
  demo?.stop();
  settings.baud = Number($('#baud').value) || 115200;
  await link.connect(settings.baud);
}

// ---------------------------------------------------------------- controls

function updateControls() {
  const serial = !!link;
  $('#connect').disabled = !serial || link.connected;
  $('#disconnect').disabled = !serial || !link.connected;
  $('#baud').disabled = serial && link.connected;
}

async function onImport(event) {
  const input = event.target;
  const file = input.files?.[0];
  input.value = '';
  if (!file || !engine) return;
  if (file.size > MAX_IMPORT_BYTES) {
    message(`${file.name} is ${fmtBytes(file.size)}; recordings over 2 GB are not imported in the page (use "rodcal solve" on the command line).`, 'error');
    return;
  }
  if (needsNewSession('import')) {
    const ok = await confirmNew(`Importing ${file.name} starts a new session. The current one (${sessionSummary()}) will be cleared; save what you need first.`);
    if (!ok) return;
    newSession();
  }
  demo?.stop();
  if (link?.connected) await link.disconnect();
  settings.source = 'import';
  const box = $('#import-progress');
  const bar = $('#import-bar');
  setText($('#import-name'), file.name);
  bar.value = 0;
  box.hidden = false;
  importAbort = new AbortController();
  const signal = importAbort.signal;
  setConnection('importing', 'importing a recording');
  message(`Importing ${file.name} (${fmtBytes(file.size)})…`);
  requestFrame();
  try {
    await importFile(file, {
      onChunk: ingest,
      signal,
      onProgress: (done, total) => {
        const f = total > 0 ? done / total : 1;
        bar.value = f;
        setText($('#import-pct'), `${Math.floor(f * 100)} %`);
      },
    });
    if (signal.aborted) {
      message(`Import of ${file.name} cancelled.`, 'warn');
    } else {
      call('finish');
      // Every number agrees with the message below from the start.
      frame(performance.now());
      const s = value('stats');
      const capNote = recording.capped ? ` Save recording keeps only the first ${fmtBytes(recording.cap)} of it (the file itself is the full recording).` : '';
      message(`Imported ${file.name}: ${fmtInt(s?.lines)} lines (${fmtInt(s?.rejected_lines)} rejected), ${poseWord(s?.poses ?? 0)}.${capNote}`);
      $('#message').dataset.imported = file.name;
    }
  } catch (e) {
    message(`Could not import ${file.name}: ${errorText(e)}`, 'error');
  } finally {
    if (importAbort?.signal === signal) importAbort = null;
    box.hidden = true;
    setConnection('idle', 'not connected');
    shownRevision = null;
    requestFrame();
    saveSoon();
  }
}

function exportWith(name, method, type, arg = settings.reference) {
  if ((value('stats')?.poses ?? 0) === 0) {
    message('Nothing to export yet: the session has no poses.', 'warn');
    return;
  }
  const r = call(method, arg);
  if (!r.ok) {
    message(r.missing ? `engine not available: Engine.${method}` : `Export failed: ${errorText(r.error)}`, 'error');
    return;
  }
  download(name, r.value, type);
  message(`Saved ${name}.`);
}

function saveRecording() {
  if (recording.length === 0) {
    message('Nothing received yet: the recording is empty.', 'warn');
    return;
  }
  const name = `rodcal-recording-${stamp()}.csv`;
  download(name, recording.toBlob('text/csv'));
  message(
    recording.capped
      ? `Saved ${name}: the first ${fmtBytes(recording.length)} (the page keeps at most ${fmtBytes(recording.cap)}; ${fmtBytes(recording.dropped)} more arrived).`
      : `Saved ${name} (${fmtBytes(recording.length)}). Reproduce it with: rodcal solve ${name}`,
  );
}

function capturePose() {
  const r = call('capturePose');
  if (!r.ok) {
    message(r.missing ? 'engine not available: Engine.capturePose' : `No pose captured: ${errorText(r.error)}`, 'warn');
    return;
  }
  message(`Pose captured.`);
  refreshPoses();
  refreshCoverage();
  scheduleReport(!sourceActive());
  saveSoon();
}

function wire() {
  $('#connect').addEventListener('click', connect);
  $('#disconnect').addEventListener('click', () => link?.disconnect());
  $('#baud').addEventListener('change', () => {
    settings.baud = Number($('#baud').value) || 115200;
  });
  $('#demo').addEventListener('click', toggleDemo);
  $('#sim-speed').addEventListener('change', () => {
    try {
      demo?.setSpeed(simOptions().speed);
    } catch (e) {
      message(`The demo speed did not change: ${errorText(e)}`, 'error');
    }
  });
  $('#import').addEventListener('change', onImport);
  $('#import-cancel').addEventListener('click', () => importAbort?.abort());
  $('#save-recording').addEventListener('click', saveRecording);
  $('#capture').addEventListener('click', capturePose);
  $('#new-session').addEventListener('click', async () => {
    if (!isEmpty()) {
      const ok = await confirmNew(`Clear this session (${sessionSummary()})? Save the recording or the report first if you need them.`);
      if (!ok) return;
    }
    newSession();
    message('New session.');
  });
  $('#export-report').addEventListener('click', () => exportWith('rodcal-report.json', 'reportJson', 'application/json'));
  $('#export-csv').addEventListener('click', () => exportWith('rodcal-report.csv', 'exportCsv', 'text/csv'));
  $('#export-header').addEventListener('click', () => exportWith('rodcal_calibration.h', 'exportCHeader', 'text/x-c'));
  // MotionCal's numbers for one sensor: the reference (sensor 0 of a one-IMU stream).
  $('#export-motioncal').addEventListener('click', () => {
    const k = singleLayout ? 0 : settings.reference;
    exportWith(`rodcal-motioncal-sensor${k}.txt`, 'exportMotionCal', 'text/plain', k);
  });
  $('#paper').addEventListener('click', showPaper);
  $('#reference').addEventListener('change', () => {
    settings.reference = Number($('#reference').value) || 0;
    refreshCoverage();
    lastReportAt = -Infinity;
    scheduleReport(!sourceActive());
    saveSoon();
  });
  $('#results-body').addEventListener('toggle', (e) => {
    const key = e.target?.dataset?.openKey;
    if (!key) return;
    if (e.target.open) openDetails.add(key);
    else openDetails.delete(key);
  }, true);
  document.addEventListener('visibilitychange', () => {
    if (document.visibilityState === 'hidden' && !importAbort) saveNow();
  });
}

// ------------------------------------------------------------------ start

function registerServiceWorker() {
  const state = $('#offline-state');
  if (location.protocol === 'file:') {
    setText(state, 'Single-file page: works from disk with no server and no network.');
    return;
  }
  if (!/^https?:$/.test(location.protocol) || !('serviceWorker' in navigator)) return;
  navigator.serviceWorker
    .register('sw.js')
    .then(() => navigator.serviceWorker.ready)
    .then(() => setText(state, 'Works offline: the page is stored in this browser.'))
    .catch((e) => console.warn('rodcal: no offline support', e));
}

function fatal(text) {
  const m = $('#message');
  m.dataset.level = 'error';
  setText(m, text);
  document.documentElement.dataset.ready = 'error';
}

/**
 * Resolves once the HTML is parsed. index.html loads this module `async`, so
 * main() starts the wasm compile and the IndexedDB read while the parser
 * and the first layout are still busy, and waits for the DOM only when it
 * touches it.
 */
function documentParsed() {
  if (document.readyState !== 'loading') return Promise.resolve();
  return new Promise((resolve) => document.addEventListener('DOMContentLoaded', resolve, { once: true }));
}

async function main() {
  const reading = readSaved();
  const parsed = documentParsed();
  try {
    // Compiling since boot.js ran (null: init() loads it).
    const compiled = await globalThis.__rodcalBoot?.wasm;
    await init(compiled ? { module_or_path: compiled } : wasmSource());
    performance.mark('rodcal-wasm');
  } catch (e) {
    await parsed;
    fatal(`The calibration engine (wasm) could not be loaded: ${errorText(e)}`);
    return;
  }
  await parsed;
  setText($('#version'), typeof rodcal.version === 'function' ? rodcal.version() : '?');

  liveView = new LiveView($('#sensor-grid'), $('#counters'));
  plot = new LivePlot($('#plot'));
  sphere = new CoverageSphere($('#sphere'));
  frames = new FrameScheduler(frame);

  if (typeof rodcal.Engine === 'function') {
    Engine = rodcal.Engine;
    engine = new Engine();
  } else {
    noteMissing('Engine');
  }
  if (typeof rodcal.Simulator === 'function') {
    demo = new DemoRod(rodcal.Simulator, { onBytes: ingest, onState: onDemoState });
  } else {
    noteMissing('Simulator');
    $('#demo').disabled = true;
  }
  if (typeof rodcal.paperExample !== 'function') {
    noteMissing('paperExample');
    $('#paper').disabled = true;
  }

  const why = serialUnavailableReason();
  if (why) {
    const b = $('#serial-unavailable');
    b.hidden = false;
    setText(b, why);
    setConnection('unavailable', 'Web Serial unavailable');
  } else if (engine) {
    link = new SerialLink({ onBytes: ingest, onState: onSerialState, onStreamError });
  }
  if (!engine) {
    for (const id of ['#connect', '#demo', '#capture', '#export-report', '#export-csv', '#export-header', '#export-motioncal', '#save-recording', '#new-session']) $(id).disabled = true;
    $('#import').disabled = true;
  }

  wire();
  updateControls();
  if (engine) await restore(reading);
  performance.mark('rodcal-restored');
  readDemoFormDefaults();
  refreshPoses();
  refreshCoverage();
  computeReport();
  bytesSinceFrame = 1; // draw the restored state once
  requestFrame({ now: true, force: true });

  if (typeof rodcal.SurveyStream === 'function') survey = new Survey(rodcal, { store, sessionReport: () => value('reportJson', settings.reference) });
  document.documentElement.dataset.ready = '1';
  performance.mark('rodcal-ready');
  registerServiceWorker();
}

/** The demo form starts from the engine's values (a restored session's, when there are some, are set by applySettings). */
function readDemoFormDefaults() {
  if (settings.demo) return;
  try {
    fillDemoForm(rodcal.demoDefaults());
  } catch (e) {
    noteMissing('demoDefaults');
  }
  settings.demo = readDemoForm();
}

window.addEventListener('unhandledrejection', (e) => {
  documentParsed().then(() => message(`Unexpected error: ${errorText(e.reason)}`, 'error'));
});

main();
