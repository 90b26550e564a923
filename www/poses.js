// The pose list (engine.poses()), one row per pose with its remove button.
// Poses are numbered by their place in the list; the button "Remove pose N"
// carries the engine's id. While the rod holds still, the last pose is the
// one in progress (stats().pose_open): it shows "holding…" and grows until
// the rod moves on.

import { el, fmt, DASH } from './dom.js';

const SOURCE = { auto: 'auto', manual: 'manual', table: 'from table' };

/**
 * Rebuild the list; `onRemove(id, index)` is called from the buttons.
 * `open`: the last pose is the still run in progress.
 */
export function renderPoses(list, poses, onRemove, { open = false } = {}) {
  const all = poses ?? [];
  const items = all.map((p, i) => {
    const n = i + 1;
    const holding = open && i === all.length - 1;
    const secs = Number.isFinite(p?.t_end_ms) && Number.isFinite(p?.t_start_ms) ? (p.t_end_ms - p.t_start_ms) / 1000 : null;
    const sensors = Array.isArray(p?.sensors) ? p.sensors.length : 0;
    return el(
      'li',
      { class: `pose${holding ? ' holding' : ''}`, 'data-pose-id': p?.id, 'data-testid': `pose-${n}`, 'data-open': holding ? 'true' : null },
      el('span', { class: 'pose-n', text: String(n) }),
      el(
        'span',
        { class: 'pose-info' },
        el('span', { class: `tag tag-${p?.source ?? 'auto'}`, text: SOURCE[p?.source] ?? String(p?.source ?? DASH) }),
        holding ? el('span', { class: 'tag tag-holding', text: 'holding\u2026' }) : null,
        el('span', { text: secs !== null && p?.source !== 'table' ? `${fmt(secs, 1)} s still` : '' }),
        el('span', { class: 'muted', text: `${sensors} sensor${sensors === 1 ? '' : 's'}` }),
      ),
      el('button', {
        type: 'button',
        class: 'icon-button',
        'aria-label': `Remove pose ${n}`,
        title: `Remove pose ${n}`,
        text: '\u00d7',
        on: { click: () => onRemove(p?.id, i) },
      }),
    );
  });
  list.replaceChildren(...items);
  list.hidden = items.length === 0;
}
