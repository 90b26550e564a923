// The session: the engine's state, the recording of the bytes that made it
// and the settings, saved to IndexedDB (www/store.js) and restored on load;
// starting a new one; and the confirmation asked before a session is
// cleared. The views the session feeds reset themselves through
// onNewSession() listeners (registered by app.js), so this module never
// imports the frame loop or the connection.
//
// May import: dom.js, engine.js, notice.js, state.js, store.js,
// recording.js, demoform.js.

import { $, setText, fmtBytes } from './dom.js';
import { call, value, errorText, currentEngine, engineClass, replaceEngine, noteMissing } from './engine.js';
import { message, whenShown } from './notice.js';
import { settings, sources } from './state.js';
import { openStore } from './store.js';
import { Recording, DEFAULT_CAP, BLOCK } from './recording.js';
import { fillDemoForm } from './demoform.js';

/** Least time between two saves when poses arrive. */
const SAVE_EVERY_MS = 1000;
/** Least time between two saves while bytes flow and no pose changes. */
const SAVE_WHILE_FLOWING_MS = 5000;
/**
 * Written into the recording where the engine dropped a cut-off line
 * (breakLine()): CAN ("cancel") and a newline. The partial line then ends in
 * a byte that is not text, so `rodcal solve` on the saved recording rejects
 * it too (as not_text) instead of reading a cut number as a number, and the
 * next line starts clean: the CLI sees the same samples as the page.
 */
const BREAK_MARK = new Uint8Array([0x18, 0x0a]);
const BLOCK_LAST = BLOCK - 1;

/** The bytes of this session, as received (Save recording writes them). */
export const recording = new Recording(DEFAULT_CAP);
let recordingCapNoted = false;
let store = null;
let storeQueue = Promise.resolve();
let storageFailed = false;
let lastSaveAt = 0;
let saveQueued = false;
let saveTimer = 0;
const newSessionListeners = [];

/** The session store (www/store.js), or null when storage is unavailable. */
export function sessionStore() {
  return store;
}

/** Keeps `bytes` in the recording; says once when the recording's cap is reached. */
export function record(bytes) {
  recording.append(bytes);
  if (recording.capped && !recordingCapNoted) {
    recordingCapNoted = true;
    message(`The recording kept in the page stops at ${fmtBytes(recording.cap)}; calibration goes on, but Save recording will hold only the first ${fmtBytes(recording.cap)}.`, 'warn');
  }
}

/**
 * A break in the stream (unplugged, a stream error, disconnected): the engine
 * drops the cut-off line (counted as cut_off) so it never glues onto the next
 * line, and the recording marks the same place (BREAK_MARK).
 */
export function breakStream() {
  if (value('breakLine') === true) recording.append(BREAK_MARK);
}

export function isEmpty() {
  const s = value('stats');
  return !s || ((s.bytes ?? 0) === 0 && (s.poses ?? 0) === 0);
}

export function poseWord(n) {
  return `${n} pose${n === 1 ? '' : 's'}`;
}

export function sessionSummary() {
  const s = value('stats');
  return `${poseWord(s?.poses ?? 0)} and ${fmtBytes(s?.bytes ?? 0)} of data`;
}

/** Asks before a session is cleared (the #confirm dialog); resolves true to go on. */
export function confirmNew(text, okLabel = 'Clear session') {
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

/** `listener()` runs after every newSession(), in the order registered (the views reset). */
export function onNewSession(listener) {
  newSessionListeners.push(listener);
}

/** Start over: a fresh engine, an empty recording, the stored session cleared. */
export function newSession() {
  sources.demo?.reset();
  sources.importAbort?.abort();
  replaceEngine();
  recording.clear();
  recordingCapNoted = false;
  settings.source = sources.link?.connected ? 'serial' : null;
  enqueueStore((s) => s.clear());
  for (const listener of newSessionListeners) listener();
}

/** Does starting `source` need a fresh session (asked first)? */
export function needsNewSession(source) {
  if (isEmpty()) return false;
  if (source === 'import') return true;
  if (source === 'demo') return settings.source !== 'demo' || !sources.demo?.resumable;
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

/**
 * Save the session to IndexedDB soon: at most once a second, never during an
 * import (it is saved when the import ends).
 */
export function saveSoon() {
  if (!store || saveQueued || saveTimer || typeof currentEngine()?.session !== 'function') return;
  if (sources.importAbort) return;
  const wait = Math.max(0, lastSaveAt + SAVE_EVERY_MS - performance.now());
  saveTimer = setTimeout(() => {
    saveTimer = 0;
    saveNow();
  }, wait);
}

/** While bytes flow: a save when the last one is SAVE_WHILE_FLOWING_MS old (`now`: ms, performance.now's clock). */
export function saveWhileFlowing(now) {
  if (now - lastSaveAt > SAVE_WHILE_FLOWING_MS) saveSoon();
}

export function saveNow() {
  lastSaveAt = performance.now();
  if (!store || saveQueued || typeof currentEngine()?.session !== 'function') return;
  saveQueued = true;
  enqueueStore(async (s) => {
    saveQueued = false;
    let session;
    try {
      session = currentEngine().session();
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
export async function readSaved() {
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

/** Restores the session `reading` (readSaved()'s promise) holds, if any: engine, recording, settings. */
export async function restore(reading) {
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
  const Engine = engineClass();
  if (saved.session && !(saved.session instanceof Uint8Array)) {
    // An earlier version of the page saved the engine as JSON text, which
    // this one does not read: the engine is rebuilt from the bytes the rod
    // sent, which the recording kept (poses captured or removed by hand are
    // not in them).
    rebuildFromRecording(Engine, saved);
    return;
  }
  if (saved.session && typeof Engine.restore === 'function') {
    try {
      replaceEngine(Engine.restore(saved.session));
      recording.load(saved.recordingBlocks ?? [], saved.tail ?? null, saved.dropped ?? 0);
      breakIfCut();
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

/** The tab went away mid-line: the restored stream breaks there (engine and recording alike). */
function breakIfCut() {
  const tail = recording.tailView();
  const last = tail.length ? tail[tail.length - 1] : recording.blocks.at(-1)?.[BLOCK_LAST];
  if (last !== undefined && last !== 0x0a && !recording.capped) {
    call('breakLine');
    recording.append(BREAK_MARK);
  }
}

/** A session of an earlier version: a new engine fed the saved recording. */
function rebuildFromRecording(Engine, saved) {
  try {
    recording.load(saved.recordingBlocks ?? [], saved.tail ?? null, saved.dropped ?? 0);
    replaceEngine(new Engine());
    for (const b of recording.blocks) call('feed', b);
    const tail = recording.tailView();
    if (tail.length) call('feed', tail);
    breakIfCut();
    const n = value('stats')?.poses ?? 0;
    $('#message').dataset.restored = String(n);
    message(
      recording.length
        ? `The saved session was written by an earlier version of the page; it was rebuilt from its recording (${fmtBytes(recording.length)}): ${poseWord(n)}. Poses captured or removed by hand are not in the recording: check them.`
        : 'The saved session was written by an earlier version of the page and kept no recording to rebuild it from; this is a new one.',
      'warn',
    );
  } catch (e) {
    message(`The saved session could not be rebuilt from its recording (${errorText(e)}); this is a new one.`, 'warn');
  }
}

function applySettings() {
  $('#baud').value = String(settings.baud);
  if ($('#baud').value !== String(settings.baud)) $('#baud').value = '115200';
  $('#reference').value = String(settings.reference);
  fillDemoForm(settings.demo);
}
