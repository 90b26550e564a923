// What the page's modules share: the settings kept with the session, and
// the byte sources that may feed the engine (the serial link, the demo rod,
// an import in progress).
//
// May import: nothing (app.js, connection.js and demorun.js set the sources;
// the other modules only read them).

/** The page's settings, saved and restored with the session. */
export const settings = {
  baud: 115200,
  reference: 0,
  source: null, // 'serial' | 'demo' | 'import' | null: where this session's bytes came from
  demo: null, // the demo form's values
};

/** The byte sources: set once the page has started (link, demo), or while a file is imported. */
export const sources = {
  /** SerialLink (www/serial.js), or null where Web Serial is unavailable. */
  link: null,
  /** DemoRod (www/demo.js), or null without a wasm Simulator. */
  demo: null,
  /** The AbortController of the import in progress, or null. */
  importAbort: null,
};

/** Is any source delivering bytes now (connected, demo running, importing)? */
export function sourceActive() {
  return (sources.link && sources.link.connected) || (sources.demo && sources.demo.running) || sources.importAbort !== null;
}
