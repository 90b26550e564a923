// A fake Web Serial for the page tests. The harness adds this file with
// `context.addInitScript` (never through the page), so it runs before the
// page's own scripts and the product code meets `navigator.serial` exactly as
// in Chromium: the real code path runs on bytes the test supplies.
//
// It follows what Chromium does (and what the Web Serial spec says):
// - requestPort() needs a user gesture (SecurityError otherwise) and rejects
//   with NotFoundError when the user cancels the chooser.
// - open({baudRate, bufferSize}) rejects with TypeError on a missing or zero
//   baud rate, InvalidStateError when already open, NetworkError when the
//   port cannot be opened (in use, unplugged).
// - port.readable is a byte stream. After a non-fatal error (buffer overrun,
//   framing, break, parity) the stream is errored and the next read of
//   port.readable gives a fresh one; after a fatal one (device lost) it is null.
// - close() rejects with TypeError while a reader or writer holds a stream
//   locked, and with InvalidStateError when the port is not open.
// - 'connect' and 'disconnect' are fired at the port and reach
//   navigator.serial with the port as event.target.
//
// Test controls, on window.__fakeSerial (call them through page.evaluate):
//   push(bytesOrString)   bytes from the device (string: UTF-8); returns the number delivered
//                         (0 when the port is not open: a real device's bytes are lost then)
//   streamError(name?)    error the current readable (default BufferOverrunError); a new one follows
//   unplug()              the device goes away: stream errors, 'disconnect' fires, opens fail
//   plug()                the device comes back: 'connect' fires, opens work again
//   failOpen(message?)    the next open() rejects with NetworkError (default 'Failed to open serial port.')
//   cancelChooser()       the next requestPort() rejects with NotFoundError, as when the user cancels
//   grant()               the port is already permitted, so getPorts() lists it
//   written()             what the page wrote to the port, as text
//   counters: opened, closed, requested, baudRate, bufferSize, isOpen, readerLocked, pushedBytes,
//             queued (bytes pushed and not yet read by the page)
(() => {
  if (Object.prototype.hasOwnProperty.call(window, '__fakeSerial')) return;

  const encoder = new TextEncoder();
  const decoder = new TextDecoder();
  const MAX_BUFFER_SIZE = 16 * 1024 * 1024;
  const tick = () => new Promise((resolve) => setTimeout(resolve, 0));
  const rejectNow = (error) => Promise.reject(error);

  const counters = { opened: 0, closed: 0, requested: 0, baudRate: null, bufferSize: null, pushedBytes: 0 };
  let info = { usbVendorId: 0x303a, usbProductId: 0x1001 };
  let plugged = true;
  let granted = false;
  let nextOpenFailure = null;
  let cancelNextChooser = false;
  const written = [];

  // The port's internal state, as the spec names it.
  let state = 'closed'; // 'closed' | 'opening' | 'opened' | 'closing'
  let readable = null;
  let readController = null;
  let readFatal = false;
  let writable = null;
  let writeFatal = false;

  const token = Symbol('fake-serial');

  /** Sets an `on<type>` attribute handler the way EventTarget attributes work. */
  function handlerAttribute(target, type) {
    let handler = null;
    Object.defineProperty(target, `on${type}`, {
      get: () => handler,
      set: (fn) => {
        if (handler) target.removeEventListener(type, handler);
        handler = typeof fn === 'function' ? fn : null;
        if (handler) target.addEventListener(type, handler);
      },
      enumerable: true,
      configurable: true,
    });
  }

  function newReadable() {
    const stream = new ReadableStream({
      type: 'bytes',
      start(controller) {
        readController = controller;
      },
      cancel() {
        // A cancelled stream is dropped; the next port.readable gives a new one.
        if (readable === stream) {
          readable = null;
          readController = null;
        }
      },
    });
    readable = stream;
    return stream;
  }

  function newWritable() {
    writable = new WritableStream({
      write(chunk) {
        if (!ArrayBuffer.isView(chunk) && !(chunk instanceof ArrayBuffer)) {
          throw new TypeError("Failed to execute 'write' on 'UnderlyingSinkBase': The provided value is not of type '(ArrayBuffer or ArrayBufferView)'.");
        }
        const bytes = chunk instanceof ArrayBuffer ? new Uint8Array(chunk) : new Uint8Array(chunk.buffer, chunk.byteOffset, chunk.byteLength);
        written.push(bytes.slice());
      },
      close() {
        writable = null;
      },
      abort() {
        writable = null;
      },
    });
    return writable;
  }

  function errorReadable(error, fatal) {
    if (readController) {
      try {
        readController.error(error);
      } catch {
        /* already closed */
      }
    }
    readable = null;
    readController = null;
    if (fatal) readFatal = true;
  }

  class SerialPort extends EventTarget {
    constructor(key) {
      if (key !== token) throw new TypeError('Illegal constructor');
      super();
      handlerAttribute(this, 'connect');
      handlerAttribute(this, 'disconnect');
    }

    get connected() {
      return plugged;
    }

    get readable() {
      if (readable) return readable;
      if (state !== 'opened' || readFatal) return null;
      return newReadable();
    }

    get writable() {
      if (writable) return writable;
      if (state !== 'opened' || writeFatal) return null;
      return newWritable();
    }

    getInfo() {
      return { ...info };
    }

    open(options) {
      if (!options || options.baudRate === undefined) {
        return rejectNow(new TypeError("Failed to execute 'open' on 'SerialPort': Failed to read the 'baudRate' property from 'SerialOptions': Required member is undefined."));
      }
      const baudRate = Math.trunc(Number(options.baudRate));
      if (!(baudRate > 0)) return rejectNow(new TypeError("Failed to execute 'open' on 'SerialPort': Requested baud rate must be greater than zero."));
      const bufferSize = options.bufferSize === undefined ? 255 : Math.trunc(Number(options.bufferSize));
      if (!(bufferSize > 0)) return rejectNow(new TypeError("Failed to execute 'open' on 'SerialPort': Requested buffer size must be greater than zero."));
      if (bufferSize > MAX_BUFFER_SIZE) {
        return rejectNow(new TypeError(`Failed to execute 'open' on 'SerialPort': Requested buffer size (${bufferSize} bytes) is greater than the maximum allowed (${MAX_BUFFER_SIZE} bytes).`));
      }
      if (state !== 'closed') return rejectNow(new DOMException('The port is already open.', 'InvalidStateError'));
      state = 'opening';
      return tick().then(() => {
        const failure = nextOpenFailure ?? (plugged ? null : 'Failed to open serial port.');
        nextOpenFailure = null;
        if (failure !== null) {
          state = 'closed';
          throw new DOMException(failure, 'NetworkError');
        }
        state = 'opened';
        readFatal = false;
        writeFatal = false;
        counters.opened += 1;
        counters.baudRate = baudRate;
        counters.bufferSize = bufferSize;
      });
    }

    close() {
      if (state !== 'opened') return rejectNow(new DOMException('The port is already closed.', 'InvalidStateError'));
      if ((readable && readable.locked) || (writable && writable.locked)) {
        return rejectNow(new TypeError("Failed to execute 'close' on 'SerialPort': Cannot cancel a locked stream"));
      }
      state = 'closing';
      if (readController) {
        try {
          readController.close();
        } catch {
          /* errored already */
        }
      }
      readable = null;
      readController = null;
      writable = null;
      return tick().then(() => {
        state = 'closed';
        counters.closed += 1;
      });
    }

    forget() {
      granted = false;
      return tick();
    }

    setSignals() {
      if (state !== 'opened') return rejectNow(new DOMException('The port is closed.', 'InvalidStateError'));
      return tick();
    }

    getSignals() {
      if (state !== 'opened') return rejectNow(new DOMException('The port is closed.', 'InvalidStateError'));
      return tick().then(() => ({ dataCarrierDetect: true, clearToSend: true, ringIndicator: false, dataSetReady: true }));
    }
  }
  Object.defineProperty(SerialPort.prototype, Symbol.toStringTag, { value: 'SerialPort' });

  class Serial extends EventTarget {
    constructor(key) {
      if (key !== token) throw new TypeError('Illegal constructor');
      super();
      handlerAttribute(this, 'connect');
      handlerAttribute(this, 'disconnect');
    }

    requestPort(options = {}) {
      counters.requested += 1;
      if (navigator.userActivation && !navigator.userActivation.isActive) {
        return rejectNow(new DOMException("Failed to execute 'requestPort' on 'Serial': Must be handling a user gesture to show a permission request.", 'SecurityError'));
      }
      return tick().then(() => {
        const filters = options?.filters ?? [];
        const matches = filters.length === 0 || filters.some((f) => (f.usbVendorId === undefined || f.usbVendorId === info.usbVendorId) && (f.usbProductId === undefined || f.usbProductId === info.usbProductId));
        if (cancelNextChooser || !plugged || !matches) {
          cancelNextChooser = false;
          throw new DOMException('No port selected by the user.', 'NotFoundError');
        }
        granted = true;
        return port;
      });
    }

    getPorts() {
      return tick().then(() => (granted && plugged ? [port] : []));
    }
  }
  Object.defineProperty(Serial.prototype, Symbol.toStringTag, { value: 'Serial' });

  const port = new SerialPort(token);
  const serial = new Serial(token);

  /** Fires `type` at the port, then at navigator.serial with the port as its target (the event path of a real port). */
  function fire(type) {
    port.dispatchEvent(new Event(type));
    const event = new Event(type);
    Object.defineProperty(event, 'target', { value: port });
    serial.dispatchEvent(event);
  }

  const controls = {
    push(data) {
      const bytes = typeof data === 'string' ? encoder.encode(data) : new Uint8Array(data);
      if (state !== 'opened' || !plugged || readFatal) return 0;
      if (!readable) newReadable();
      readController.enqueue(bytes.slice());
      counters.pushedBytes += bytes.byteLength;
      return bytes.byteLength;
    },
    streamError(name = 'BufferOverrunError') {
      const messages = {
        BufferOverrunError: 'A buffer overrun has been detected.',
        FramingError: 'A framing error has been detected.',
        BreakError: 'A break condition has been detected.',
        ParityError: 'A parity error has been detected.',
      };
      errorReadable(new DOMException(messages[name] ?? 'A stream error has been detected.', name), false);
    },
    unplug() {
      if (!plugged) return;
      plugged = false;
      if (state === 'opened') {
        errorReadable(new DOMException('The device has been lost.', 'NetworkError'), true);
        writeFatal = true;
        writable = null;
      }
      fire('disconnect');
    },
    plug() {
      if (plugged) return;
      plugged = true;
      fire('connect');
    },
    failOpen(message = 'Failed to open serial port.') {
      nextOpenFailure = String(message);
    },
    cancelChooser() {
      cancelNextChooser = true;
    },
    grant() {
      granted = true;
    },
    setInfo(next) {
      info = { ...next };
    },
    written() {
      return written.map((b) => decoder.decode(b)).join('');
    },
    get isOpen() {
      return state === 'opened';
    },
    get readerLocked() {
      return Boolean(readable && readable.locked);
    },
    get queued() {
      // A byte stream's desiredSize is its high-water mark (0) less the bytes queued.
      return readController ? Math.max(0, -(readController.desiredSize ?? 0)) : 0;
    },
  };
  for (const key of Object.keys(counters)) {
    Object.defineProperty(controls, key, { get: () => counters[key], enumerable: true });
  }

  Object.defineProperty(Navigator.prototype, 'serial', { get: () => serial, enumerable: true, configurable: true });
  Object.defineProperty(window, 'SerialPort', { value: SerialPort, writable: true, configurable: true });
  Object.defineProperty(window, 'Serial', { value: Serial, writable: true, configurable: true });
  Object.defineProperty(window, '__fakeSerial', { value: Object.freeze(controls), enumerable: false });
})();
