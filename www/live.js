// The live view: six sensor cards from engine.live(), and the stream counters
// from engine.stats() (rates are differences of the engine's counters over
// the last second, the only arithmetic done here).

import { el, setText, setData, setClass, fmt, fmtInt, fmtBytes, humanize, DASH } from './dom.js';

export const SENSORS = 6;

const QUANTITY_SHORT = { magnetometer: 'mag', accelerometer: 'acc', gyroscope: 'gyro' };

const STATUS_TEXT = {
  ok: 'ok',
  missing: 'missing',
  idle: 'no live data',
  dead: 'dead',
  saturated: 'saturated',
  'no-gyro': 'no gyro data',
};
/** The order of live().sensors[k].quantities. */
const QUANTITIES = ['magnetometer', 'accelerometer', 'gyroscope'];

export class LiveView {
  /**
   * `grid`: container for the sensor cards; `counters`: the element holding
   * the [data-testid] counter outputs.
   */
  constructor(grid, counters) {
    this.counters = counters;
    this.history = [];
    this.lastRateAt = 0;
    /** sensor -> {dead: [quantity], saturated: [quantity]}, from the report's warnings. */
    this.cards = [];
    for (let k = 0; k < SENSORS; k++) {
      const status = el('span', { class: 'status status-missing', 'data-testid': `status-${k}`, text: 'missing' });
      const still = el('span', { class: 'still-dot', 'aria-hidden': 'true' });
      const stillText = el('span', { class: 'still-text', 'data-testid': `still-${k}`, text: DASH });
      const field = el('output', { 'data-testid': `field-${k}`, text: DASH });
      const tilt = el('output', { 'data-testid': `tilt-${k}`, text: DASH });
      const rate = el('output', { 'data-testid': `rate-${k}`, text: DASH });
      const samples = el('output', { 'data-testid': `samples-${k}`, text: '0' });
      const card = el(
        'article',
        { class: 'sensor-card', 'data-testid': `sensor-card-${k}`, 'aria-label': `Sensor ${k}` },
        el('header', {}, el('span', { class: `swatch swatch-${k}`, 'aria-hidden': 'true' }), el('h3', { text: `Sensor ${k}` }), status),
        el(
          'dl',
          { class: 'readings' },
          el('div', {}, el('dt', { text: 'field' }), el('dd', {}, field, el('span', { class: 'unit', text: ' µT' }))),
          el('div', {}, el('dt', { text: 'tilt' }), el('dd', {}, tilt, el('span', { class: 'unit', text: ' °' }))),
          el('div', {}, el('dt', { text: 'rate' }), el('dd', {}, rate, el('span', { class: 'unit', text: ' °/s' }))),
          el('div', {}, el('dt', { text: 'samples' }), el('dd', {}, samples)),
        ),
        el('p', { class: 'still' }, still, stillText),
      );
      grid.appendChild(card);
      this.cards.push({ card, status, still, stillText, field, tilt, rate, samples });
    }
  }

  reset() {
    this.history = [];
    this.lastRateAt = 0;
  }

  /** One IMU: only sensor 0's card is shown (the others would only say "missing"). */
  setSingle(single) {
    this.cards.forEach((c, k) => {
      c.card.hidden = single && k > 0;
    });
    this.cards[0].card.closest('.sensor-grid')?.classList.toggle('single', single);
  }

  /** `stats` from engine.stats(), `live` from engine.live() (either may be null). */
  update(stats, live, now = performance.now()) {
    // Every write below happens only when the value changed: a page that
    // streams for hours must not restyle what did not change.
    const q = (id) => (this.nodes ??= {})[id] ?? (this.nodes[id] = this.counters.querySelector(`[data-testid="${id}"]`));
    if (stats) {
      setText(q('bytes'), fmtBytes(stats.bytes));
      // The exact count, for a tooltip and for tests.
      setData(q('bytes'), 'bytes', stats.bytes ?? 0);
      const title = `${fmtInt(stats.bytes)} bytes`;
      if (q('bytes').title !== title) q('bytes').title = title;
      setText(q('lines'), fmtInt(stats.lines));
      setText(q('rejected'), fmtInt(stats.rejected_lines));
      // MotionCal lines carry no time: the engine holds them until the rod's
      // turns tell their rate (docs/protocol.md), and the poses wait too.
      const untimed = stats.line_rate_pending ? ', no times: turn the rod once to time its lines' : '';
      setText(q('format'), stats.format ? humanize(stats.format) + untimed : DASH);
      this.#reasons(q('rejected-reasons'), stats.rejected_by_reason);
      this.#rates(stats, now, q('bytes-per-s'), q('lines-per-s'));
      const per = stats.samples_per_sensor ?? [];
      this.cards.forEach((c, k) => setText(c.samples, fmtInt(per[k] ?? 0)));
    }
    const sensors = live?.sensors ?? [];
    this.cards.forEach((c, k) => {
      const s = sensors.find((x) => x?.sensor === k) ?? sensors[k] ?? null;
      // The engine decides the status (live(): idle for a restored session,
      // no_gyro for a stream without a gyroscope); the card names the
      // quantities it is about.
      const status = s?.status === 'no_gyro' ? 'no-gyro' : s?.status ?? 'missing';
      let text = STATUS_TEXT[status] ?? humanize(status);
      const which = QUANTITIES.filter((q, i) => s?.quantities?.[i] === status);
      // Only a fault names its quantities ("dead: mag"); "ok" for all three
      // stays one word, so the card's header fits a phone.
      if (status !== 'ok' && which.length && which.length < QUANTITIES.length) text = `${text}: ${which.map((q) => QUANTITY_SHORT[q]).join(', ')}`;
      setText(c.status, text);
      const cls = `status status-${STATUS_TEXT[status] ? status : 'other'}`;
      setClass(c.status, cls);
      setData(c.card, 'status', status);
      setText(c.field, fmt(s?.field_ut, 1));
      setText(c.tilt, fmt(s?.tilt_deg, 1));
      setText(c.rate, fmt(s?.rate_dps, 1));
      const still = s?.still === true;
      const seen = s?.seen !== false && s != null && status !== 'missing';
      setText(c.stillText, !seen ? 'no data' : still ? 'still' : 'moving');
      setClass(c.still, `still-dot ${!seen ? 'none' : still ? 'on' : 'off'}`);
    });
  }

  /** Show zero rates once the source has stopped. */
  idle() {
    this.history = [];
    for (const [id, zero] of [['bytes-per-s', '0 B'], ['lines-per-s', '0']]) {
      const n = this.counters.querySelector(`[data-testid="${id}"]`);
      if (n) setText(n, zero);
    }
  }

  #rates(stats, now, bytesOut, linesOut) {
    const h = this.history;
    h.push({ now, bytes: stats.bytes ?? 0, lines: stats.lines ?? 0 });
    while (h.length > 2 && now - h[1].now > 1000) h.shift();
    if (now - this.lastRateAt < 250) return;
    this.lastRateAt = now;
    const a = h[0];
    const b = h[h.length - 1];
    const dt = (b.now - a.now) / 1000;
    if (dt <= 0.05) return;
    setText(bytesOut, fmtBytes((b.bytes - a.bytes) / dt));
    setText(linesOut, fmtInt((b.lines - a.lines) / dt));
  }

  #reasons(list, byReason) {
    const entries = Object.entries(byReason ?? {}).filter(([, n]) => n > 0);
    const key = entries.map(([r, n]) => `${r}:${n}`).join(',');
    if (list.dataset.key === key) return;
    list.dataset.key = key;
    list.replaceChildren(
      ...(entries.length
        ? entries.map(([r, n]) => el('li', { 'data-reason': r }, el('span', { text: humanize(r) }), el('span', { class: 'num', text: fmtInt(n) })))
        : [el('li', { class: 'muted', text: 'none' })]),
    );
  }
}
