// The Web Serial port lifecycle, and nothing else: choose, open, read, close.
//
// Bytes go to `onBytes(Uint8Array)` exactly as they arrive. States go to
// `onState(state, detail)`: "connecting", "connected", "disconnected" (the
// device went away or the stream ended), "closed" (the user disconnected),
// "idle" (the chooser was cancelled), "error" (the port could not be opened).
// Non-fatal stream errors go to `onStreamError(name, message)`.

/** Stream errors after which `port.readable` is replaced and reading goes on. */
const RECOVERABLE = new Set(['BufferOverrunError', 'FramingError', 'BreakError', 'ParityError']);

export const PORT_IN_USE =
  'The port is in use by another program (close the Arduino serial monitor or similar) and try again.';

/** Why Web Serial cannot be used here, in one sentence, or null when it can. */
export function serialUnavailableReason() {
  if (typeof navigator !== 'undefined' && navigator.serial) return null;
  const instead = 'The Demo rod and Import recording work here.';
  if (typeof window !== 'undefined' && !window.isSecureContext) {
    return `Web Serial needs a secure page (https, localhost or a file opened from disk), and this page came over plain http. ${instead}`;
  }
  return `This browser has no Web Serial (it needs Chrome, Edge or Opera on a computer). ${instead}`;
}

/** A receive buffer of at least one second of data at the given rate (8N1: 10 bits a byte). */
export function bufferSizeFor(baudRate) {
  const perSecond = Math.ceil(baudRate / 10);
  let size = 1 << 16;
  while (size < perSecond && size < 1 << 24) size <<= 1;
  return size;
}

/**
 * A reader of the port's stream: a BYOB reader where the stream is a byte
 * stream (Chromium's serial port is), else the default reader.
 */
function readerOf(readable) {
  try {
    return { reader: readable.getReader({ mode: 'byob' }), byob: true };
  } catch {
    return { reader: readable.getReader(), byob: false };
  }
}

export class SerialLink {
  constructor({ onBytes, onState, onStreamError }) {
    this.onBytes = onBytes;
    this.onState = onState;
    this.onStreamError = onStreamError ?? (() => {});
    this.port = null;
    this.reader = null;
    this.closing = false;
    this.loop = null;
    this.onDeviceGone = (event) => {
      const gone = event.target === this.port || event.port === this.port;
      if (gone && this.port) this.#lost('The rod was unplugged.', false);
    };
    if (navigator.serial) navigator.serial.addEventListener('disconnect', this.onDeviceGone);
  }

  get connected() {
    return this.port !== null;
  }

  /** Ask for a port (call straight from a click) and start reading it. */
  async connect(baudRate) {
    if (this.port || this.busy) return;
    this.busy = true;
    try {
      await this.#connect(baudRate);
    } finally {
      this.busy = false;
    }
  }

  async #connect(baudRate) {
    let port;
    try {
      port = await navigator.serial.requestPort();
    } catch (e) {
      // Cancelling the chooser is not an error.
      if (e?.name === 'NotFoundError' || e?.name === 'AbortError') {
        this.onState('idle', 'No port chosen.');
        return;
      }
      this.onState('error', `Could not choose a port: ${e?.message ?? e}`);
      return;
    }
    this.onState('connecting', `Opening the port at ${baudRate} baud…`);
    try {
      await port.open({ baudRate, bufferSize: bufferSizeFor(baudRate) });
    } catch (e) {
      const inUse = e?.name === 'NetworkError' || e?.name === 'InvalidStateError';
      this.onState('error', inUse ? PORT_IN_USE : `The port could not be opened: ${e?.message ?? e}`);
      return;
    }
    this.port = port;
    this.closing = false;
    port.addEventListener('disconnect', this.onDeviceGone);
    this.onState('connected', `Connected at ${baudRate} baud.`);
    this.loop = this.#readLoop(port, bufferSizeFor(baudRate));
  }

  /** Release the port: cancel the reader first, since close() fails on a locked stream. */
  async disconnect() {
    const port = this.port;
    if (!port || this.closing) return;
    this.closing = true;
    await this.#stopReading();
    await this.#close(port);
    this.onState('closed', 'Disconnected. The session and its poses are kept.');
  }

  async #readLoop(port, size) {
    // One buffer, as large as the port's: each read takes everything the port
    // holds at that moment (a byte stream's BYOB read fills the view from all
    // the chunks queued), so the engine gets one call per read however the
    // device's bytes were cut. onBytes copies what it keeps before the next read.
    let buffer = new ArrayBuffer(size);
    while (port.readable && !this.closing) {
      // A read that failed kept the buffer it was given (now detached).
      if (buffer.byteLength === 0) buffer = new ArrayBuffer(size);
      const { reader, byob } = readerOf(port.readable);
      this.reader = reader;
      try {
        for (;;) {
          const { value, done } = byob ? await reader.read(new Uint8Array(buffer, 0, size)) : await reader.read();
          if (byob && value) buffer = value.buffer;
          if (done) break;
          if (value && value.byteLength) this.onBytes(value);
        }
      } catch (e) {
        if (RECOVERABLE.has(e?.name)) {
          // port.readable has been replaced with a fresh stream; keep reading.
          this.onStreamError(e.name, e.message);
        } else if (!this.closing) {
          // NetworkError: the device is gone; port.readable is now null.
          this.onStreamError(e?.name ?? 'Error', e?.message ?? String(e));
        }
      } finally {
        reader.releaseLock();
        this.reader = null;
      }
    }
    if (!this.closing && this.port === port) await this.#lost('The connection to the rod was lost.', true);
  }

  /** The device went away (unplugged, or a fatal stream error): release it and say so. */
  async #lost(why, fromLoop) {
    const port = this.port;
    if (!port || this.closing) return;
    this.closing = true;
    if (!fromLoop) await this.#stopReading();
    await this.#close(port);
    this.onState('disconnected', `${why} Everything captured is kept; press Connect to go on with this session.`);
  }

  /** Cancel the reader (close() fails on a locked stream) and wait for the loop to end. */
  async #stopReading() {
    try {
      await this.reader?.cancel();
    } catch {
      /* the stream may already be errored */
    }
    try {
      await this.loop;
    } catch {
      /* reported by the loop */
    }
  }

  async #close(port) {
    port.removeEventListener('disconnect', this.onDeviceGone);
    try {
      await port.close();
    } catch {
      /* already closed, or the device is gone */
    }
    if (this.port === port) this.port = null;
    this.reader = null;
  }
}
