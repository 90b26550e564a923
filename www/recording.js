// The raw bytes received so far, kept in memory up to a cap, in 1 MiB blocks
// (few objects however small the incoming chunks are).

export const BLOCK = 1 << 20;
export const DEFAULT_CAP = 64 * BLOCK;

export class Recording {
  constructor(cap = DEFAULT_CAP) {
    this.cap = cap;
    this.clear();
  }

  clear() {
    /** Full blocks, each exactly BLOCK bytes. */
    this.blocks = [];
    this.tail = new Uint8Array(BLOCK);
    this.tailLength = 0;
    /** Bytes kept. */
    this.length = 0;
    /** Bytes that arrived after the cap was reached (not kept). */
    this.dropped = 0;
  }

  get capped() {
    return this.dropped > 0;
  }

  append(bytes) {
    let offset = 0;
    while (offset < bytes.byteLength) {
      if (this.length >= this.cap) {
        this.dropped += bytes.byteLength - offset;
        return;
      }
      const room = Math.min(BLOCK - this.tailLength, this.cap - this.length, bytes.byteLength - offset);
      this.tail.set(bytes.subarray(offset, offset + room), this.tailLength);
      this.tailLength += room;
      this.length += room;
      offset += room;
      if (this.tailLength === BLOCK) {
        this.blocks.push(this.tail);
        this.tail = new Uint8Array(BLOCK);
        this.tailLength = 0;
      }
    }
  }

  /** The unfinished last block (a view, copy it before keeping it). */
  tailView() {
    return this.tail.subarray(0, this.tailLength);
  }

  /** Restore from stored blocks: full blocks first, then the tail. */
  load(blocks, tail, dropped = 0) {
    this.clear();
    for (const b of blocks) this.append(b);
    if (tail) this.append(tail);
    this.dropped = dropped;
  }

  toBlob(type = 'text/csv') {
    return new Blob([...this.blocks, this.tailView()], { type });
  }
}
