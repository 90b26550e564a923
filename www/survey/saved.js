// The survey session in the page's IndexedDB store (object store "kv", key
// "survey"): saved by survey.js after every change, read back on load, so a
// reload loses no point. The points are packed into one Float64Array (a
// structured clone of thousands of point objects would block the page).
//
// May import: ./exports.js only.

import { packPoints, unpackPoints } from './exports.js';

/** One request on the store "kv" (null without a database). */
function kv(store, mode, fn) {
  if (!store?.db) return Promise.resolve(null);
  return new Promise((resolve, reject) => {
    const req = fn(store.db.transaction('kv', mode).objectStore('kv'));
    req.onsuccess = () => resolve(req.result);
    req.onerror = () => reject(req.error);
  });
}

/** Saves `{ calibration: {text, source} | null, points, skipped (a Set), area, heights (text) }`; a failure is not fatal. */
export function saveSurvey(store, { calibration, points, skipped, area, heights }) {
  const state = { calibration: calibration && { text: calibration.text, source: calibration.source }, points: packPoints(points, { sort: false }), skipped: [...skipped], area, heights };
  return kv(store, 'readwrite', (o) => o.put(state, 'survey')).catch(() => {});
}

/** The saved survey, its points unpacked (or the objects an earlier version saved) and `skipped` a Set; null when there is none. */
export async function loadSurvey(store) {
  const s = await kv(store, 'readonly', (o) => o.get('survey')).catch(() => null);
  if (!s) return null;
  return { ...s, points: s.points instanceof Float64Array ? unpackPoints(s.points) : (s.points ?? []), skipped: new Set(s.skipped ?? []) };
}
