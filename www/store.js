// The session in IndexedDB, so it survives a reload or a crashed tab.
//
// Store "kv": key "state" -> {session (the engine's session() bytes, a Uint8Array), settings, savedAt,
// blocks (how many recording blocks are stored), tail (Uint8Array), dropped}.
// Store "blocks": key i -> the i-th full recording block (Uint8Array). Blocks
// never change once full, so each save writes only the new ones. The
// database is opened, and these two stores made, by boot.js.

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

/**
 * The database, opened by boot.js (which the page loads ahead of its
 * modules, so the open overlaps the page's first layout); rejects when
 * IndexedDB is missing, denied, blocked or silent, or boot.js did not run.
 */
export async function openStore() {
  const boot = globalThis.__rodcalBoot;
  if (!boot?.db) throw new Error('the page start script (boot.js) did not run');
  const { db, created } = await boot.db;
  return new Store(db, created);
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
