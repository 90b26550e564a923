// Import a recording: stream a File in chunks to `onChunk`, yielding to the
// event loop between chunks so a big file never freezes the tab.

export const MAX_IMPORT_BYTES = 2 * 1024 ** 3;
/** Largest piece handed to the engine at once. */
const PIECE = 256 * 1024;
/** Work time between two yields to the event loop, in ms. */
const SLICE_MS = 12;

/**
 * Let the page draw a frame, then go on. (scheduler.yield() would resume
 * before rendering, and the page would draw only when Chromium's starvation
 * guard steps in, every 100 ms or so.) A hidden tab draws no frames, so there
 * a plain task hop is enough.
 */
function yieldToLoop() {
  return new Promise((resolve) => {
    if (document.hidden) setTimeout(resolve, 0);
    else requestAnimationFrame(() => setTimeout(resolve, 0));
  });
}

/**
 * Feed `file` to `onChunk(Uint8Array)`; `onProgress(done, total)` after each
 * slice. Resolves to the bytes read; rejects on a read error. Stops early
 * (resolving) when `signal.aborted`.
 */
export async function importFile(file, { onChunk, onProgress, signal }) {
  if (file.size > MAX_IMPORT_BYTES) {
    throw new Error(`The file is ${(file.size / 1e9).toFixed(1)} GB; recordings over 2 GB are not imported in the page (use "rodcal solve" on the command line).`);
  }
  const reader = file.stream().getReader();
  let done = 0;
  let sliceStart = performance.now();
  try {
    for (;;) {
      if (signal?.aborted) {
        await reader.cancel();
        break;
      }
      const { value, done: end } = await reader.read();
      if (end) break;
      for (let off = 0; off < value.byteLength; off += PIECE) {
        onChunk(value.subarray(off, Math.min(off + PIECE, value.byteLength)));
        done += Math.min(PIECE, value.byteLength - off);
        if (performance.now() - sliceStart > SLICE_MS) {
          onProgress?.(done, file.size);
          await yieldToLoop();
          sliceStart = performance.now();
          if (signal?.aborted) break;
        }
      }
    }
  } finally {
    reader.releaseLock?.();
  }
  onProgress?.(done, file.size);
  return done;
}
