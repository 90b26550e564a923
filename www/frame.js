// When the page draws: the frame scheduling of the live view, apart from
// what is drawn (app.js's frame()).
//
// The rod streams for hours, so the page must not redraw itself at the
// display's frame rate. A frame runs at most every DRAW_EVERY_MS (the plot
// and the sphere move smoothly at that rate), only when something asked for
// one (new bytes, a state change), inside an animation frame so the canvas
// and the text land in one commit. Numbers and badges change at most every
// TEXT_EVERY_MS: a person cannot read them faster, and each change of text
// costs a style and layout pass. While the page is hidden
// (document.visibilityState) no frame runs at all; the bytes go on being
// read and fed to the engine, and on return one frame draws the state the
// engine has then.

/**
 * Least time between two frames: the plot and the sphere redraw at most this
 * often (10 a second). At 20 a second, with the plot's lines on its canvas,
 * the plot alone took a fifth of a core (bench, "page cost"); its lines are
 * SVG paths now (www/plot.js), and the rate stays at what reads smoothly.
 */
export const DRAW_EVERY_MS = 100;
/** Least time between two updates of the numbers and badges (4 a second). */
export const TEXT_EVERY_MS = 250;

export function pageHidden() {
  return typeof document !== 'undefined' && document.visibilityState === 'hidden';
}

export class FrameScheduler {
  /**
   * `onFrame(now, {text, returned})`: draws; `now` is the animation frame's
   * time; `text`: the numbers are due too; `returned`: the first frame after
   * the page was hidden (or a forced one), which redraws everything once.
   */
  constructor(onFrame) {
    this.onFrame = onFrame;
    this.timer = 0;
    this.raf = 0;
    this.lastFrameAt = -Infinity;
    this.lastTextAt = -Infinity;
    /** A frame was asked for while hidden: one runs on return. */
    this.missed = false;
    this.forced = false;
    this.textNow = false;
    document.addEventListener('visibilitychange', () => {
      if (pageHidden()) {
        this.#cancel();
        this.missed = true;
      } else if (this.missed) {
        this.missed = false;
        this.request({ now: true, force: true });
      }
    });
  }

  /** True while onFrame runs: a canvas may draw at once instead of at the next frame. */
  get inFrame() {
    return this.running === true;
  }

  /**
   * Asks for a frame: no sooner than DRAW_EVERY_MS after the last one (or
   * `after` ms from now, when that is later: a slower tick while nothing
   * arrives), none while the page is hidden. `now`: as soon as the next
   * animation frame. `text`: the numbers too, whenever they were last
   * drawn (after a change of state, so what the page says agrees). `force`:
   * every view redraws, the numbers too.
   */
  request({ now = false, after = 0, text = false, force = false } = {}) {
    if (force) this.forced = true;
    if (text) this.textNow = true;
    if (pageHidden()) {
      this.missed = true;
      return;
    }
    if (this.raf) return;
    const t = performance.now();
    const due = now ? t : Math.max(this.lastFrameAt + DRAW_EVERY_MS, t + after);
    if (this.timer) {
      if (due >= this.timerDue) return;
      clearTimeout(this.timer);
      this.timer = 0;
    }
    // The timer wakes a little early: the animation frame that follows ends the wait.
    const wait = due - t - 8;
    if (wait <= 0) {
      this.raf = requestAnimationFrame((now) => this.#run(now));
      return;
    }
    this.timerDue = due;
    this.timer = setTimeout(() => {
      this.timer = 0;
      if (pageHidden()) {
        this.missed = true;
        return;
      }
      this.raf = requestAnimationFrame((now) => this.#run(now));
    }, wait);
  }

  #cancel() {
    if (this.timer) clearTimeout(this.timer);
    if (this.raf) cancelAnimationFrame(this.raf);
    this.timer = 0;
    this.raf = 0;
  }

  #run(now) {
    this.raf = 0;
    if (pageHidden()) {
      this.missed = true;
      return;
    }
    const returned = this.forced;
    this.forced = false;
    const t = performance.now();
    const text = returned || this.textNow || t - this.lastTextAt >= TEXT_EVERY_MS - 4;
    this.textNow = false;
    this.lastFrameAt = t;
    if (text) this.lastTextAt = t;
    this.running = true;
    try {
      this.onFrame(now, { text, returned });
    } finally {
      this.running = false;
    }
  }
}
