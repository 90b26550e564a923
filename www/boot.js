// rodcal page start: the two slow asynchronous steps, begun as early as the
// page can begin them. A classic script (not a module), so that it runs as
// soon as it has arrived, ahead of the first style and layout of the page.
//
// A fresh page spends most of its first 300 ms waiting: for the wasm module
// to compile, for IndexedDB to open (tens of milliseconds in a new profile),
// and for its main thread, busy with the first layout. Started from app.js
// (a larger module, fetched, compiled and run after that layout) both
// waits would begin late; started here they overlap the layout.
//
// It leaves globalThis.__rodcalBoot = {wasm, db}:
//   wasm  Promise<WebAssembly.Module | null>: pkg/rodcal_bg.wasm compiled while
//         it downloads; null where that is not done (from disk, where the
//         single-file page has the wasm inlined; an old browser; a server
//         sending another MIME type), and app.js's init() then loads it itself.
//   db    Promise<{db: IDBDatabase, created: boolean}>, the session store
//         (www/store.js wraps it); rejects when IndexedDB is missing, denied,
//         blocked or silent. `created`: this open made the database, so
//         nothing is saved in it yet.
// Nothing here touches the DOM.

(() => {
  'use strict';
  const DB_NAME = 'rodcal';
  const DB_VERSION = 1;
  const DB_TIMEOUT_MS = 4000;

  function compileWasm() {
    if (!/^https?:$/.test(location.protocol) || globalThis.__RODCAL_WASM__) return Promise.resolve(null);
    if (typeof WebAssembly !== 'object' || typeof WebAssembly.compileStreaming !== 'function') return Promise.resolve(null);
    const url = new URL('pkg/rodcal_bg.wasm', document.baseURI);
    // Credentials and mode as the preload link in dist/index.html, so this
    // fetch takes the preloaded response.
    return WebAssembly.compileStreaming(fetch(url, { credentials: 'same-origin' })).catch(() => null);
  }

  function openDb() {
    return new Promise((resolve, reject) => {
      if (typeof indexedDB === 'undefined' || !indexedDB) {
        reject(new Error('IndexedDB is not available'));
        return;
      }
      const timer = setTimeout(() => reject(new Error('IndexedDB did not answer')), DB_TIMEOUT_MS);
      let req;
      try {
        req = indexedDB.open(DB_NAME, DB_VERSION);
      } catch (e) {
        clearTimeout(timer);
        reject(e);
        return;
      }
      let created = false;
      // Store "kv": key "state" -> the saved state; store "blocks": key i ->
      // the i-th full recording block (www/store.js).
      req.onupgradeneeded = (e) => {
        created = e.oldVersion === 0;
        const db = req.result;
        if (!db.objectStoreNames.contains('kv')) db.createObjectStore('kv');
        if (!db.objectStoreNames.contains('blocks')) db.createObjectStore('blocks');
      };
      req.onsuccess = () => {
        clearTimeout(timer);
        resolve({ db: req.result, created });
      };
      req.onerror = () => {
        clearTimeout(timer);
        reject(req.error ?? new Error('IndexedDB refused'));
      };
      req.onblocked = () => {
        clearTimeout(timer);
        reject(new Error('IndexedDB is blocked by another tab'));
      };
    });
  }

  if (globalThis.__rodcalBoot) return;
  const db = openDb();
  db.catch(() => {}); // reported by the page when it reads the store
  globalThis.__rodcalBoot = { wasm: compileWasm(), db };
})();
