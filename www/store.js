// The session in IndexedDB, so it survives a reload or a crashed tab.
//
// Store "kv": key "state" -> {session (engine JSON text), settings, savedAt,
// blocks (how many recording blocks are stored), tail (Uint8Array), dropped}.
// Store "blocks": key i -> the i-th full recording block (Uint8Array). Blocks
// never change once full, so each save writes only the new ones.

const DB_NAME = 'rodcal';
const DB_VERSION = 1;

function request(req) {
  return new Promise((resolve, reject) => {
    req.onsuccess = () => resolve(req.result);
    req.onerror = () => reject(req.error);
  });
}

function done(tx) {
  return new Promise((resolve, reject) => {
    tx.oncomplete = () => resolve();
    tx.onerror = () => reject(tx.error);
    tx.onabort = () => reject(tx.error ?? new DOMException('transaction aborted', 'AbortError'));
  });
}

/** Open the database; rejects when IndexedDB is missing, denied or stuck. */
export function openStore(timeoutMs = 4000) {
  return new Promise((resolve, reject) => {
    if (typeof indexedDB === 'undefined' || !indexedDB) {
      reject(new Error('IndexedDB is not available'));
      return;
    }
    const timer = setTimeout(() => reject(new Error('IndexedDB did not answer')), timeoutMs);
    let req;
    try {
      req = indexedDB.open(DB_NAME, DB_VERSION);
    } catch (e) {
      clearTimeout(timer);
      reject(e);
      return;
    }
    let created = false;
    req.onupgradeneeded = (e) => {
      created = e.oldVersion === 0;
      const db = req.result;
      if (!db.objectStoreNames.contains('kv')) db.createObjectStore('kv');
      if (!db.objectStoreNames.contains('blocks')) db.createObjectStore('blocks');
    };
    req.onsuccess = () => {
      clearTimeout(timer);
      resolve(new Store(req.result, created));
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

export class Store {
  /** `created`: the database was made by this open, so nothing is saved in it yet. */
  constructor(db, created = false) {
    this.db = db;
    this.created = created;
    /** Recording blocks already written. */
    this.savedBlocks = 0;
    // Another tab upgrading the database: let it, we go on in memory.
    db.onversionchange = () => db.close();
  }

  /** The saved state with the recording blocks, or null. */
  async load() {
    // A first visit: no transaction to wait for (it costs a round trip).
    if (this.created) return null;
    const tx = this.db.transaction(['kv', 'blocks'], 'readonly');
    const state = await request(tx.objectStore('kv').get('state'));
    if (!state) return null;
    const blocks = [];
    for (let i = 0; i < (state.blocks ?? 0); i++) {
      const b = await request(tx.objectStore('blocks').get(i));
      if (!(b instanceof Uint8Array)) break;
      blocks.push(b);
    }
    this.savedBlocks = blocks.length;
    return { ...state, recordingBlocks: blocks };
  }

  /**
   * Save the session state and the part of the recording not yet stored.
   * `state`: {session, settings}; `recording`: a Recording.
   */
  async save(state, recording) {
    const tx = this.db.transaction(['kv', 'blocks'], 'readwrite');
    const blocks = tx.objectStore('blocks');
    if (this.savedBlocks > recording.blocks.length) {
      blocks.clear();
      this.savedBlocks = 0;
    }
    const from = this.savedBlocks;
    for (let i = from; i < recording.blocks.length; i++) blocks.put(recording.blocks[i], i);
    tx.objectStore('kv').put(
      {
        ...state,
        savedAt: Date.now(),
        blocks: recording.blocks.length,
        tail: recording.tailView().slice(),
        dropped: recording.dropped,
      },
      'state',
    );
    await done(tx);
    this.created = false;
    this.savedBlocks = recording.blocks.length;
  }

  async clear() {
    const tx = this.db.transaction(['kv', 'blocks'], 'readwrite');
    tx.objectStore('kv').clear();
    tx.objectStore('blocks').clear();
    await done(tx);
    this.savedBlocks = 0;
  }
}
