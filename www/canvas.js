// A canvas that redraws at most once per animation frame, sized to its CSS box
// times devicePixelRatio (tracked, so it stays sharp when zoomed or moved to
// another screen).

export class Surface {
  /** `draw(ctx, width, height)` paints in CSS pixels. */
  constructor(canvas, draw) {
    this.canvas = canvas;
    this.drawFn = draw;
    this.ctx = canvas.getContext('2d');
    this.pending = false;
    this.dpr = 0;
    // The CSS size as the resize observer last saw it: read there, painting
    // never asks for a layout (clientWidth would force one mid-frame).
    this.size = null;
    // (Read in the observer's callback, where layout is up to date and
    // reading it costs nothing; clientWidth is the pixel-snapped width.)
    new ResizeObserver(() => {
      this.size = { w: canvas.clientWidth, h: canvas.clientHeight };
      this.request();
    }).observe(canvas);
    this.#watchDpr();
  }

  #watchDpr() {
    const dpr = window.devicePixelRatio || 1;
    const mq = window.matchMedia(`(resolution: ${dpr}dppx)`);
    mq.addEventListener(
      'change',
      () => {
        this.#watchDpr();
        this.request();
      },
      { once: true },
    );
  }

  request() {
    if (this.pending) return;
    this.pending = true;
    requestAnimationFrame(() => {
      this.pending = false;
      this.paint();
    });
  }

  paint() {
    const { canvas, ctx } = this;
    const dpr = window.devicePixelRatio || 1;
    const w = this.size ? this.size.w : canvas.clientWidth;
    const h = this.size ? this.size.h : canvas.clientHeight;
    if (w === 0 || h === 0) return;
    const pw = Math.round(w * dpr);
    const ph = Math.round(h * dpr);
    if (canvas.width !== pw || canvas.height !== ph) {
      canvas.width = pw;
      canvas.height = ph;
    }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, w, h);
    this.drawFn(ctx, w, h);
  }

  /** Draw now (inside a frame the caller is already in), instead of at the next animation frame. */
  paintNow() {
    this.paint();
  }
}

// The colours change only with the colour scheme and the page's layout (one
// IMU or the rod): read once per change, not on every redraw
// (getComputedStyle would bring a style pass forward).
let scheme = 0;
if (typeof matchMedia === 'function') matchMedia('(prefers-color-scheme: dark)').addEventListener('change', () => scheme++);

/** The page changed what its CSS colours are (its layout): canvases read them again. */
export function coloursChanged() {
  scheme++;
}
const colourCache = new WeakMap();

/** Read CSS custom properties (colours) from an element, for canvas drawing. */
export function cssVars(node, names) {
  const key = names.join();
  const hit = colourCache.get(node);
  if (hit && hit.scheme === scheme && hit.key === key) return hit.out;
  const style = getComputedStyle(node);
  const out = {};
  for (const n of names) out[n] = style.getPropertyValue(`--${n}`).trim() || '#888';
  colourCache.set(node, { scheme, key, out });
  return out;
}
