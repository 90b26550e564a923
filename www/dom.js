// DOM building and number formatting helpers.
//
// Everything that comes from a device, a file or the engine goes into the page
// through textContent (via `el`'s string children), never through innerHTML.

/**
 * Create an element. `attrs` keys: `class`, `text`, `dataset` (object),
 * `on` (object of event listeners), anything else becomes an attribute
 * (booleans: present when true). Children: nodes, strings (as text), or
 * null/undefined/false (skipped), arrays of those.
 */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs ?? {})) {
    if (value === undefined || value === null || value === false) continue;
    if (key === 'class') node.className = value;
    else if (key === 'text') node.textContent = String(value);
    else if (key === 'dataset') Object.assign(node.dataset, value);
    else if (key === 'on') {
      for (const [type, fn] of Object.entries(value)) node.addEventListener(type, fn);
    } else if (value === true) node.setAttribute(key, '');
    else node.setAttribute(key, String(value));
  }
  append(node, children);
  return node;
}

function append(node, children) {
  for (const child of children) {
    if (child === undefined || child === null || child === false) continue;
    if (Array.isArray(child)) append(node, child);
    else if (child instanceof Node) node.appendChild(child);
    else node.appendChild(document.createTextNode(String(child)));
  }
}

/**
 * Set an element's text only when it changed (cheap to call every frame). An
 * element holding one text node keeps it and changes its data: no node is
 * made, nor a box for it.
 */
export function setText(node, text) {
  const s = String(text);
  const only = node.firstChild;
  if (s !== '' && only && only.nodeType === 3 && only === node.lastChild) {
    if (only.data !== s) only.data = s;
  } else if (node.textContent !== s) node.textContent = s;
}

/** Set `hidden` only when it changes (setting it, even to the value it has, is a DOM change). */
export function setHidden(node, hidden) {
  if (node.hidden !== hidden) node.hidden = hidden;
}

/** Set `data-KEY` only when it changes. */
export function setData(node, key, value) {
  const s = String(value);
  if (node.dataset[key] !== s) node.dataset[key] = s;
}

/** Set the class list only when it changes. */
export function setClass(node, cls) {
  if (node.className !== cls) node.className = cls;
}

/** `document.querySelector` that fails loudly on a missing element. */
export function $(selector, root = document) {
  const node = root.querySelector(selector);
  if (!node) throw new Error(`page element missing: ${selector}`);
  return node;
}

export const DASH = '\u2014';

export function isNum(x) {
  return typeof x === 'number' && Number.isFinite(x);
}

/** Fixed decimals, ASCII minus (copy-pastes into code), dash for missing. */
export function fmt(x, digits = 3) {
  if (!isNum(x)) return DASH;
  const s = x.toFixed(digits);
  // "-0.000" reads as a sign that is not there.
  return /^-0\.?0*$/.test(s) ? s.slice(1) : s;
}

/**
 * Integer with thin thousands separators ("12 345"), grouped here rather than
 * by toLocaleString: its first call in a page sets up the locale's number
 * formatting, 40-60 ms of the first frame of a fresh load (the counters).
 */
export function fmtInt(x) {
  if (!isNum(x)) return DASH;
  const n = Math.round(x);
  // From 1e21 up, String() writes "1.5e+22": its digits, then zeros (as toLocaleString).
  const [m, e] = String(Math.abs(n)).split('e+');
  const digits = e === undefined ? m : m.replace('.', '').padEnd(Number(e) + 1, '0');
  return `${n < 0 || Object.is(n, -0) ? '-' : ''}${digits.replace(/\B(?=(\d{3})+$)/g, '\u2009')}`;
}

/** Bytes as B / kB / MB / GB (decimal). */
export function fmtBytes(n) {
  if (!isNum(n)) return DASH;
  if (n < 1000) return `${Math.round(n)} B`;
  if (n < 1e6) return `${(n / 1e3).toFixed(1)} kB`;
  if (n < 1e9) return `${(n / 1e6).toFixed(1)} MB`;
  return `${(n / 1e9).toFixed(2)} GB`;
}

export function fmtVec(v, digits = 3) {
  if (!Array.isArray(v)) return DASH;
  return `[${v.map((x) => fmt(x, digits)).join(', ')}]`;
}

/** "not_a_number" -> "not a number". */
export function humanize(code) {
  return String(code ?? '').replace(/_/g, ' ');
}

/** Save a Blob (or text) as a download with the given file name. */
export function download(name, data, type = 'application/octet-stream') {
  const blob = data instanceof Blob ? data : new Blob([data], { type });
  const url = URL.createObjectURL(blob);
  const a = el('a', { href: url, download: name, hidden: true });
  document.body.appendChild(a);
  a.click();
  a.remove();
  // Give the browser time to start the download before the URL goes away.
  setTimeout(() => URL.revokeObjectURL(url), 30_000);
}

/** Local date and time for file names: 2024-05-01-1432. */
export function stamp(date = new Date()) {
  const p = (n) => String(n).padStart(2, '0');
  return `${date.getFullYear()}-${p(date.getMonth() + 1)}-${p(date.getDate())}-${p(date.getHours())}${p(date.getMinutes())}`;
}
