// The connection: the rod on a serial port (Connect, Disconnect, the baud
// rate), the connection badge every source writes to (setConnection), the
// stream errors and the "no data from the rod" warning. The port's own
// lifecycle (open, read, unplug, close) is www/serial.js's.
//
// May import: dom.js, serial.js, engine.js, notice.js, state.js,
// session.js, loop.js.

import { $, setText } from './dom.js';
import { SerialLink, serialUnavailableReason } from './serial.js';
import { message } from './notice.js';
import { settings, sources } from './state.js';
import { breakStream, saveSoon, needsNewSession, confirmNew, sessionSummary, newSession } from './session.js';
import { endOfStream, requestFrame } from './loop.js';

/** Connected and no byte for this long: the page says so (rod off, wrong port). */
const SILENT_MS = 3000;

let streamErrors = 0;
let connectedAt = -Infinity;
let silenceNoted = false;

/**
 * Makes the serial link (sources.link) that hands its bytes to `onBytes`,
 * or says why there is none (no Web Serial). `enabled`: false without an
 * engine to feed.
 */
export function startConnection(onBytes, enabled) {
  const why = serialUnavailableReason();
  if (why) {
    const b = $('#serial-unavailable');
    b.hidden = false;
    setText(b, why);
    setConnection('unavailable', 'Web Serial unavailable');
  } else if (enabled) {
    sources.link = new SerialLink({ onBytes, onState: onSerialState, onStreamError });
  }
  $('#connect').addEventListener('click', connect);
  $('#disconnect').addEventListener('click', () => sources.link?.disconnect());
  $('#baud').addEventListener('change', () => {
    settings.baud = Number($('#baud').value) || 115200;
  });
}

/** After newSession(): the stream error count starts again. */
export function connectionNewSession() {
  streamErrors = 0;
  updateControls();
}

/** The connection badge: `state` (data-state, styled) and its text. */
export function setConnection(state, text) {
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
  const link = sources.link;
  if (!link) return;
  if (needsNewSession('serial')) {
    const ok = await confirmNew(`Connecting the rod starts a new session. The current one (${sessionSummary()}) will be cleared; save what you need first.`);
    if (!ok) return;
    newSession();
  }
  sources.demo?.stop();
  settings.baud = Number($('#baud').value) || 115200;
  await link.connect(settings.baud);
}

/** Connect, Disconnect and the baud rate, as the link's state allows. */
export function updateControls() {
  const link = sources.link;
  const serial = !!link;
  $('#connect').disabled = !serial || link.connected;
  $('#disconnect').disabled = !serial || !link.connected;
  $('#baud').disabled = serial && link.connected;
}

/** Connected but nothing arrives for SILENT_MS: say so once, and again when bytes come. */
export function checkSilence(now, flowing, lastDataAt) {
  if (!sources.link?.connected) {
    silenceNoted = false;
  } else if (flowing) {
    if (silenceNoted) message('Data is arriving from the rod again.');
    silenceNoted = false;
  } else if (!silenceNoted && now - Math.max(lastDataAt, connectedAt) > SILENT_MS) {
    silenceNoted = true;
    message(`No data from the rod for ${SILENT_MS / 1000} s: check that it is powered and sending, that this is its port, and the baud rate.`, 'warn');
  }
}

