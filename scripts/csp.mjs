// The Content-Security-Policy of the page, in one place: scripts/build.mjs
// writes it into dist/index.html as a <meta> tag (so a static host that sets
// no headers still applies it) and scripts/serve.mjs sends the same text as a
// header.
//
// 'wasm-unsafe-eval' lets WebAssembly compile; it does not allow eval() or
// new Function(), and neither policy allows 'unsafe-eval' or 'unsafe-inline':
// the one inline script of dist/index.html (the start script, www/boot.js),
// its inline stylesheet (www/style.css) and those of the single file are
// allowed by their hashes.

/** The policy of the site in dist/: everything from the page's own origin. */
export const SITE_CSP = [
  "default-src 'self'",
  "script-src 'self' 'wasm-unsafe-eval'",
  "style-src 'self'",
  "img-src 'self' data: blob:",
  "connect-src 'self'",
  "worker-src 'self'",
  "manifest-src 'self'",
  "object-src 'none'",
  "base-uri 'none'",
  "form-action 'none'",
].join('; ');

/**
 * The policy of dist/index.html: SITE_CSP, plus the page's inline start
 * script and its inline stylesheet, each allowed by its hash ('sha256-...',
 * base64) and by nothing else.
 */
export function siteCsp(scriptHashes, styleHashes = []) {
  const hashes = (list) => list.map((h) => ` 'sha256-${h}'`).join('');
  return SITE_CSP.replace("script-src 'self' 'wasm-unsafe-eval'", `script-src 'self' 'wasm-unsafe-eval'${hashes(scriptHashes)}`).replace("style-src 'self'", `style-src 'self'${hashes(styleHashes)}`);
}

/**
 * The policy of dist/rodcal.html: nothing from outside the file. The inline
 * scripts (the start script, the module) and styles are allowed by their hashes
 * ('sha256-...' sources, base64), images only as data: or blob: URLs.
 */
export function singleFileCsp(scriptHashes, styleHashes) {
  const src = (hashes) => hashes.map((h) => `'sha256-${h}'`).join(' ');
  return [
    "default-src 'none'",
    `script-src ${src(scriptHashes)} 'wasm-unsafe-eval'`,
    styleHashes.length ? `style-src ${src(styleHashes)}` : "style-src 'none'",
    'img-src data: blob:',
    "connect-src 'none'",
    "object-src 'none'",
    "base-uri 'none'",
    "form-action 'none'",
  ].join('; ');
}

/** The policy an HTML document states in its <meta http-equiv> tag, or null. */
export function metaCsp(html) {
  const tag = html.match(/<meta\s[^>]*http-equiv\s*=\s*["']?Content-Security-Policy["']?[^>]*>/i);
  if (!tag) return null;
  const content = tag[0].match(/content\s*=\s*"([^"]*)"|content\s*=\s*'([^']*)'/i);
  return content ? (content[1] ?? content[2]).replace(/&quot;/g, '"').replace(/&amp;/g, '&') : null;
}
