// The page's one status line (#message) and the changes that wait while the
// page is hidden: while document.visibilityState is 'hidden' nothing is
// drawn, and the latest change of each kind is made when the page returns
// (the frame loop calls drawDeferred()).
//
// May import: dom.js and frame.js (pageHidden) only.

import { $, setText } from './dom.js';
import { pageHidden } from './frame.js';

const deferred = new Map();

/** Shows `text` in the status line; `level`: 'info' | 'warn' | 'error'. */
export function message(text, level = 'info') {
  whenShown('message', () => {
    const m = $('#message');
    m.dataset.level = level;
    setText(m, text);
  });
}

/**
 * While the page is hidden nothing is drawn: a change to the page waits for
 * the page's return (the latest one of each `key`); else it happens now.
 */
export function whenShown(key, draw) {
  if (pageHidden()) deferred.set(key, draw);
  else {
    deferred.delete(key);
    draw();
  }
}

/** Makes the changes that waited while the page was hidden. */
export function drawDeferred() {
  for (const draw of deferred.values()) draw();
  deferred.clear();
}
