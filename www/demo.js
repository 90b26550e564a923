// The demo rod: paces the engine's Simulator in real time (or faster) and
// hands its protocol bytes to `onBytes`, the same path serial bytes take.

export class DemoRod {
  /** `Simulator`: the wasm class; `onBytes(Uint8Array)`; `onState(state, message)`: "running" | "paused" | "done" | "error". */
  constructor(Simulator, { onBytes, onState }) {
    this.Simulator = Simulator;
    this.onBytes = onBytes;
    this.onState = onState;
    this.sim = null;
    this.speed = 1;
    this.frame = 0;
    this.last = 0;
  }

  get running() {
    return this.frame !== 0;
  }

  /** A simulator that has not finished yet, so the demo can resume. */
  get resumable() {
    return this.sim !== null && !this.#done();
  }

  /** Start a fresh simulated rod with the given SimConfig options. Throws on bad options. */
  start(options, speed) {
    this.stop();
    this.#free();
    this.sim = new this.Simulator(options);
    this.speed = speed;
    this.resume();
  }

  /** Start `sim`, a simulator already made (one with `next`, `done` and `free`: the survey walk). */
  startWith(sim, speed) {
    this.stop();
    this.#free();
    this.sim = sim;
    this.speed = speed;
    this.resume();
  }

  resume() {
    if (!this.sim || this.running) return;
    this.last = performance.now();
    this.frame = requestAnimationFrame((t) => this.#tick(t));
    this.onState('running');
  }

  /** Pause (the simulator keeps its place). */
  stop() {
    if (!this.running) return;
    cancelAnimationFrame(this.frame);
    this.frame = 0;
    this.onState('paused');
  }

  /** Forget the simulator (new session). */
  reset() {
    if (this.running) {
      cancelAnimationFrame(this.frame);
      this.frame = 0;
    }
    this.#free();
  }

  setSpeed(speed) {
    this.speed = speed;
  }

  #tick(now) {
    // After a pause in the frames (a hidden tab) do not dump a burst: at most
    // a quarter second of real time per frame.
    const dt = Math.min(Math.max(now - this.last, 0), 250);
    this.last = now;
    let bytes;
    try {
      bytes = this.sim.next(dt * this.speed);
    } catch (e) {
      this.frame = 0;
      this.onState('error', e?.message ?? String(e));
      return;
    }
    if (bytes && bytes.byteLength) this.onBytes(bytes);
    if (this.#done()) {
      this.frame = 0;
      this.onState('done');
      return;
    }
    this.frame = requestAnimationFrame((t) => this.#tick(t));
  }

  #done() {
    try {
      return this.sim ? this.sim.done() : true;
    } catch {
      return true;
    }
  }

  #free() {
    try {
      this.sim?.free?.();
    } catch {
      /* already freed */
    }
    this.sim = null;
  }
}
