// rodcal page: wiring between the controls, the byte sources (serial port,
// demo rod, imported file) and the wasm engine. JS moves bytes and draws
// pixels; every number, threshold and decision comes from the engine.
//
// WASM INITIALISATION
//
//   import init, * as rodcal from './pkg/rodcal.js';
//   await init(wasmSource());
//
// Served (dist/ or www/): boot.js (inline in dist/index.html) has begun compiling pkg/rodcal_bg.wasm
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
//
// THE MODULES (docs/architecture.md, "The page"). app.js keeps the wiring:
// it starts the pieces in order, routes every source's bytes (ingest()), and
// holds the buttons that are one engine call each (import, exports, capture).
//   engine.js      the engine client: the current Engine, call/value, missing exports
//   notice.js      the status line, and what waits while the page is hidden
//   state.js       the settings and the byte sources the modules share
//   session.js     the recording, save and restore in IndexedDB, a new session
//   loop.js        the frame loop (what each frame draws) and the report's scheduling
//   connection.js  Connect/Disconnect, the connection badge, the silence warning
//   demorun.js     the Demo rod button (demo.js paces the Simulator, demoform.js the form)
//   survey/        Survey mode, which takes the bytes while its tab is shown;
//                  loaded when that tab is first opened (openSurvey()), so a
//                  calibration's first load does not fetch, run or lay it out
// Imports run one way, down this list (app.js imports them all, none imports
// app.js); a lower module reaches a higher one only through a callback
// given to it here (startLoop's onFrameData, onNewSession).

import init, * as rodcal from './pkg/rodcal.js';
import { $, setText, fmtBytes, fmtInt, download, stamp } from './dom.js';
import { pageHidden } from './frame.js';
import { importFile, MAX_IMPORT_BYTES } from './importer.js';
import { LiveView } from './live.js';
import { LivePlot } from './plot.js';
import { CoverageSphere } from './sphere.js';
import { call, value, errorText, noteMissing, wasmSource, currentEngine, useEngineClass } from './engine.js';
import { message } from './notice.js';
import { settings, sources } from './state.js';
import { recording, record, isEmpty, poseWord, sessionSummary, confirmNew, newSession, onNewSession, needsNewSession, saveSoon, saveNow, saveWhileFlowing, readSaved, restore, sessionStore } from './session.js';
import { startLoop, requestFrame, frame, noteBytes, noteDataArrived, drawAll, resetViews, forgetPoses, posesEdited, referenceChanged, refreshPoses, refreshCoverage, computeReport, showPaper, isSingleLayout } from './loop.js';
import { startConnection, connectionNewSession, setConnection, updateControls, checkSilence } from './connection.js';
import { startDemo, readDemoFormDefaults } from './demorun.js';
let survey = null; // Survey mode (www/survey/): takes the bytes while its tab is shown
let surveyLoading = null; // its module's import and restore, once begun

/**
 * Survey mode, loaded on first use: the Survey tab's first press imports
 * www/survey/ (its own chunk of dist/, precached by the service worker, so
 * it opens offline too), restores the saved survey, then shows it. Resolves
 * to the Survey; rejects when the module cannot load or the engine has no
 * SurveyStream.
 */
function openSurvey() {
  surveyLoading ??= (async () => {
    if (typeof rodcal.SurveyStream !== 'function') throw new Error('this engine build has no SurveyStream');
    const { Survey } = await import('./survey/survey.js');
    const s = new Survey(rodcal, { store: sessionStore(), sessionReport: () => value('reportJson', settings.reference) });
    await s.restored;
    survey = s;
    return s;
  })();
  surveyLoading.catch(() => {
    surveyLoading = null; // a later press tries again
  });
  return surveyLoading;
}

function wireSurveyTab() {
  const tab = $('#tab-survey');
  const first = () => {
    if (survey) return; // the Survey's own listener shows it
    tab.setAttribute('aria-busy', 'true');
    openSurvey()
      .then((s) => s.show(true))
      .catch((e) => message(`Survey mode could not be opened: ${errorText(e)}`, 'error'))
      .finally(() => tab.removeAttribute('aria-busy'));
  };
  tab.addEventListener('click', first);
}

// ------------------------------------------------------------ bytes in

/** Every source's bytes come through here: serial, demo rod, imported file. */
function ingest(bytes) {
  if (survey?.active) {
    noteDataArrived(); // bytes do arrive: no "no data from the rod" warning
    return survey.ingest(bytes);
  }
  if (!currentEngine()) return;
  record(bytes);
  const r = call('feed', bytes);
  if (!r.ok && r.error) message(`The engine refused the data: ${errorText(r.error)}`, 'error');
  noteBytes(bytes.byteLength);
  // Hidden, no frame notices new poses: the session is still saved now and then.
  if (pageHidden()) saveWhileFlowing(performance.now());
}

// ---------------------------------------------------------------- controls

async function onImport(event) {
  const input = event.target;
  const file = input.files?.[0];
  input.value = '';
  if (!file || !currentEngine()) return;
  if (file.size > MAX_IMPORT_BYTES) {
    message(`${file.name} is ${fmtBytes(file.size)}; recordings over 2 GB are not imported in the page (use "rodcal solve" on the command line).`, 'error');
    return;
  }
  if (needsNewSession('import')) {
    const ok = await confirmNew(`Importing ${file.name} starts a new session. The current one (${sessionSummary()}) will be cleared; save what you need first.`);
    if (!ok) return;
    newSession();
  }
  sources.demo?.stop();
  if (sources.link?.connected) await sources.link.disconnect();
  settings.source = 'import';
  const box = $('#import-progress');
  const bar = $('#import-bar');
  setText($('#import-name'), file.name);
  bar.value = 0;
  box.hidden = false;
  sources.importAbort = new AbortController();
  const signal = sources.importAbort.signal;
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
    if (sources.importAbort?.signal === signal) sources.importAbort = null;
    box.hidden = true;
    setConnection('idle', 'not connected');
    forgetPoses();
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
  posesEdited();
}

function wire() {
  $('#import').addEventListener('change', onImport);
  $('#import-cancel').addEventListener('click', () => sources.importAbort?.abort());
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
    const k = isSingleLayout() ? 0 : settings.reference;
    exportWith(`rodcal-motioncal-sensor${k}.txt`, 'exportMotionCal', 'text/plain', k);
  });
  $('#paper').addEventListener('click', () => showPaper(rodcal));
  $('#reference').addEventListener('change', () => {
    settings.reference = Number($('#reference').value) || 0;
    referenceChanged();
    saveSoon();
  });
  document.addEventListener('visibilitychange', () => {
    if (document.visibilityState === 'hidden' && !sources.importAbort) saveNow();
  });
}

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
  performance.mark('rodcal-module'); // this module runs (bench/browser.mjs reads the marks)
  const reading = readSaved();
  const parsed = documentParsed();
  try {
    // Compiling since boot.js ran (null: init() loads it).
    const compiled = await globalThis.__rodcalBoot?.wasm;
    performance.mark('rodcal-wasm-compiled');
    await init(compiled ? { module_or_path: compiled } : wasmSource());
    performance.mark('rodcal-wasm');
  } catch (e) {
    await parsed;
    fatal(`The calibration engine (wasm) could not be loaded: ${errorText(e)}`);
    return;
  }
  await parsed;
  setText($('#version'), typeof rodcal.version === 'function' ? rodcal.version() : '?');

  const views = { liveView: new LiveView($('#sensor-grid'), $('#counters')), plot: new LivePlot($('#plot')), sphere: new CoverageSphere($('#sphere')) };
  startLoop(views, { onFrameData: checkSilence });
  onNewSession(() => {
    resetViews();
    connectionNewSession();
  });

  if (typeof rodcal.Engine === 'function') {
    useEngineClass(rodcal.Engine);
  } else {
    noteMissing('Engine');
  }
  startDemo(rodcal, ingest, () => survey);
  wireSurveyTab();
  if (typeof rodcal.paperExample !== 'function') {
    noteMissing('paperExample');
    $('#paper').disabled = true;
  }

  startConnection(ingest, currentEngine() !== null);
  if (!currentEngine()) {
    for (const id of ['#connect', '#demo', '#capture', '#export-report', '#export-csv', '#export-header', '#export-motioncal', '#save-recording', '#new-session']) $(id).disabled = true;
    $('#import').disabled = true;
  }

  wire();
  updateControls();
  if (currentEngine()) await restore(reading);
  performance.mark('rodcal-restored');
  readDemoFormDefaults();
  refreshPoses();
  refreshCoverage();
  computeReport();
  drawAll(); // the restored state once

  document.documentElement.dataset.ready = '1';
  performance.mark('rodcal-ready');
  registerServiceWorker();
}

window.addEventListener('unhandledrejection', (e) => {
  documentParsed().then(() => message(`Unexpected error: ${errorText(e.reason)}`, 'error'));
});

main();
