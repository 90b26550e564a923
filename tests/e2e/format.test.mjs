// The page's number formatting (www/dom.js), in Node: no page needed.
import assert from 'node:assert/strict';
import { test } from 'node:test';
import { fmtInt, DASH } from '../../www/dom.js';

test('fmtInt groups digits with thin spaces exactly as toLocaleString("en-US") did', () => {
  const locale = (x) => Math.round(x).toLocaleString('en-US').replace(/,/g, '\u2009');
  const xs = [0, -0, 0.4, -0.4, 0.5, -0.5, 1, -1, 7.5, 12, 999, 999.5, 1000, -1000, 1234.5, -1234.5, 999_999.4, 1e6, 123_456_789, -987_654_321, 2 ** 53, 1e21, 1.5e22, -3e25, Number.MAX_VALUE, -Number.MAX_VALUE, Number.MIN_VALUE];
  // And a spread of magnitudes from 1 to 1e40, both signs (a fixed sequence, no randomness).
  for (let i = 0; i < 4000; i++) xs.push((i % 2 ? -1 : 1) * 10 ** ((i * 0.01) % 40) * (1 + (i % 7) / 7));
  for (const x of xs) assert.equal(fmtInt(x), locale(x), `fmtInt(${x})`);
  assert.equal(fmtInt(12345), '12\u2009345');
  for (const x of [NaN, Infinity, -Infinity, null, undefined, '12']) assert.equal(fmtInt(x), DASH);
});
