#!/usr/bin/env node
// Builds the wasm module and the static site. Run through the Makefile:
//
//   node scripts/build.mjs wasm [--dev]   cargo -> wasm-bindgen -> wasm-opt, into www/pkg/
//   node scripts/build.mjs dist           www/ -> dist/ and the single file dist/rodcal.html
//
// The settings (wasm-bindgen target, out-dir, out-name, cargo profile,
// wasm-opt flags) come from wasm-pack.toml. wasm-pack itself is not used: it
// would only wrap the same three tools, and it tries to download binaryen
// when no wasm-opt is on PATH.

import { spawnSync } from 'node:child_process';
import { createHash } from 'node:crypto';
import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { parse as parseToml } from 'smol-toml';
import { SITE_CSP, metaCsp, siteCsp, singleFileCsp } from './csp.mjs';

const ROOT = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..');
const WWW = path.join(ROOT, 'www');
const DIST = path.join(ROOT, 'dist');
const BIN = path.join(ROOT, 'node_modules', '.bin');

class BuildError extends Error {}
const fail = (message) => {
  throw new BuildError(message);
};
const rel = (p) => path.relative(ROOT, p) || '.';
const log = (line) => console.log(`build: ${line}`);
const kib = (bytes) => `${(bytes / 1024).toFixed(1)} KiB`;

// --- wasm-pack.toml ---------------------------------------------------------

/** Reads a TOML file with smol-toml; a syntax error names the file, line and column. */
function readToml(file) {
  try {
    return parseToml(fs.readFileSync(file, 'utf8'));
  } catch (e) {
    fail(`${rel(file)}: ${e.message}`);
  }
}

function readConfig(profileName) {
  const file = path.join(ROOT, 'wasm-pack.toml');
  const toml = readToml(file);
  const build = toml.build ?? fail('wasm-pack.toml: no [build] table');
  const profile = toml.profile?.[profileName] ?? fail(`wasm-pack.toml: no [profile.${profileName}] table`);
  const need = (table, key, name, type) => {
    const v = table[key];
    if (typeof v !== type) fail(`wasm-pack.toml: [${name}] ${key} must be a ${type}`);
    return v;
  };
  const wasmOpt = profile['wasm-opt'];
  if (!(wasmOpt === false || (Array.isArray(wasmOpt) && wasmOpt.every((f) => typeof f === 'string')))) {
    fail(`wasm-pack.toml: [profile.${profileName}] wasm-opt must be false or an array of flags`);
  }
  const rustflags = profile.rustflags ?? [];
  if (!(Array.isArray(rustflags) && rustflags.every((f) => typeof f === 'string'))) {
    fail(`wasm-pack.toml: [profile.${profileName}] rustflags must be an array of flags`);
  }
  return {
    target: need(build, 'target', 'build', 'string'),
    outDir: path.resolve(ROOT, need(build, 'out-dir', 'build', 'string')),
    outName: need(build, 'out-name', 'build', 'string'),
    cargoProfile: need(profile, 'cargo-profile', `profile.${profileName}`, 'string'),
    wasmOpt,
    rustflags,
  };
}

// --- helpers ------------------------------------------------------------------

function run(cmd, args, opts = {}) {
  console.log(`+ ${[cmd, ...args].map((a) => (/[\s'"]/.test(a) ? JSON.stringify(a) : a)).join(' ')}`);
  const r = spawnSync(cmd, args, { cwd: ROOT, stdio: 'inherit', ...opts });
  if (r.error) fail(`cannot run ${cmd}: ${r.error.message} (run \`make setup\`)`);
  if (r.status !== 0) fail(`${cmd} exited with ${r.status ?? r.signal}`);
}

function capture(cmd, args) {
  const r = spawnSync(cmd, args, { cwd: ROOT, encoding: 'utf8', maxBuffer: 64 << 20 });
  if (r.error) fail(`cannot run ${cmd}: ${r.error.message}`);
  if (r.status !== 0) fail(`${cmd} ${args.join(' ')} exited with ${r.status}:\n${r.stderr}`);
  return r.stdout;
}

const sha256 = (data, encoding = 'hex') => createHash('sha256').update(data).digest(encoding);

function walk(dir) {
  const out = [];
  for (const entry of fs.readdirSync(dir, { withFileTypes: true })) {
    const p = path.join(dir, entry.name);
    if (entry.isDirectory()) out.push(...walk(p));
    else if (entry.isFile()) out.push(p);
  }
  return out.sort();
}

// --- wasm ----------------------------------------------------------------------

function buildWasm(dev) {
  const cfg = readConfig(dev ? 'dev' : 'release');
  const meta = JSON.parse(capture('cargo', ['metadata', '--format-version', '1', '--no-deps']));
  // The module is the workspace member with a cdylib target (wasm/, rodcal-wasm).
  const pkg = meta.packages.find((p) => p.targets.some((t) => t.kind.includes('cdylib'))) ?? fail('Cargo.toml: no workspace member has a cdylib target');
  const lib = pkg.targets.find((t) => t.kind.includes('cdylib'));
  const profileDir = { dev: 'debug', test: 'debug', bench: 'release' }[cfg.cargoProfile] ?? cfg.cargoProfile;
  const input = path.join(meta.target_directory, 'wasm32-unknown-unknown', profileDir, `${lib.name.replace(/-/g, '_')}.wasm`);

  // Panic locations name source files. Without remapping they would carry
  // this machine's paths (the checkout, cargo's registry directory) into the
  // shipped module; remapped they read `rodcal/src/...` and `deps/<crate>/...`.
  const cargoHome = process.env.CARGO_HOME || path.join(process.env.HOME || '', '.cargo');
  const remap = [`--remap-path-prefix=${ROOT}=rodcal`];
  const registry = path.join(cargoHome, 'registry', 'src');
  if (fs.existsSync(registry)) for (const d of fs.readdirSync(registry)) remap.push(`--remap-path-prefix=${path.join(registry, d)}=deps`);
  // CARGO_ENCODED_RUSTFLAGS overrides RUSTFLAGS, so a caller's RUSTFLAGS go in too.
  const callerFlags = process.env.CARGO_ENCODED_RUSTFLAGS ?? (process.env.RUSTFLAGS || '').split(/\s+/).filter(Boolean).join('\x1f');
  const flags = [callerFlags, ...cfg.rustflags, ...remap].filter(Boolean).join('\x1f');
  // `cargo rustc --crate-type cdylib`: the module alone. The crate is also an
  // rlib (for its wasm-bindgen tests); built as both at once, the module came
  // out 20 kB of gzip larger (208 against 187 kB, same code and profile).
  run('cargo', ['rustc', '--package', pkg.name, '--lib', '--crate-type', 'cdylib', '--target', 'wasm32-unknown-unknown', '--profile', cfg.cargoProfile], { env: { ...process.env, CARGO_ENCODED_RUSTFLAGS: flags } });

  // wasm-bindgen and wasm-opt (about 15 s for a release build) run again only
  // when cargo's output or the settings changed since the last build.
  const wasm = path.join(cfg.outDir, `${cfg.outName}_bg.wasm`);
  const stampPath = path.join(cfg.outDir, '.build-stamp');
  const stamp = JSON.stringify({ input: sha256(fs.readFileSync(input)), cfg, dev, bindgen: capture('wasm-bindgen', ['--version']).trim() });
  const outputs = [wasm, path.join(cfg.outDir, `${cfg.outName}.js`)];
  if (fs.existsSync(stampPath) && fs.readFileSync(stampPath, 'utf8') === stamp && outputs.every((f) => fs.existsSync(f))) {
    log(`${rel(wasm)} is up to date (${kib(fs.statSync(wasm).size)})`);
    return;
  }

  fs.rmSync(cfg.outDir, { recursive: true, force: true });
  run('wasm-bindgen', ['--target', cfg.target, '--out-dir', cfg.outDir, '--out-name', cfg.outName, ...(dev ? ['--debug', '--keep-debug'] : []), input]);

  const before = fs.statSync(wasm).size;
  if (cfg.wasmOpt) {
    const wasmOpt = path.join(BIN, 'wasm-opt');
    if (!fs.existsSync(wasmOpt)) fail(`${rel(wasmOpt)} is missing (npm package binaryen; run \`make setup\`)`);
    run(wasmOpt, [...cfg.wasmOpt, wasm, '-o', wasm]);
    log(`wasm-opt: ${kib(before)} -> ${kib(fs.statSync(wasm).size)}`);
  }
  fs.writeFileSync(stampPath, stamp);
  log(`${rel(wasm)} ${kib(fs.statSync(wasm).size)} (cargo profile ${cfg.cargoProfile}, wasm-bindgen --target ${cfg.target})`);
}

// --- dist ----------------------------------------------------------------------

// The page's module workers (made with `new Worker(url, {type: 'module'})`,
// so no script tag names them): each is bundled into its own place in dist/.
const WORKERS = ['survey/fitworker.js'];

// Files of www/pkg that only editors and bundlers read.
const SKIP = [/\.d\.ts$/, /(^|\/)package\.json$/, /(^|\/)\.[^/]*$/, /(^|\/)README\.md$/];

// The placeholder the service worker carries in www/sw.js; dist/sw.js gets a
// hash of the whole site instead, so each deploy gets its own cache name.
const VERSION_PLACEHOLDER = '__VERSION__';

async function buildDist() {
  const cfg = readConfig('release');
  for (const required of ['index.html', 'sw.js']) {
    if (!fs.existsSync(path.join(WWW, required))) fail(`www/${required} is missing`);
  }
  const glue = path.join(cfg.outDir, `${cfg.outName}.js`);
  const wasm = path.join(cfg.outDir, `${cfg.outName}_bg.wasm`);
  if (!fs.existsSync(glue) || !fs.existsSync(wasm)) fail(`${rel(glue)} is missing: run \`make wasm\` first`);
  if (!cfg.outDir.startsWith(WWW + path.sep)) fail('wasm-pack.toml: out-dir must be inside www/ for the site to load it');

  fs.rmSync(DIST, { recursive: true, force: true });
  const files = walk(WWW).filter((f) => !SKIP.some((re) => re.test(path.relative(WWW, f).split(path.sep).join('/'))));
  for (const f of files) {
    const to = path.join(DIST, path.relative(WWW, f));
    fs.mkdirSync(path.dirname(to), { recursive: true });
    fs.copyFileSync(f, to);
  }

  // The page's modules become one minified module (one request instead of a
  // waterfall of imports, and one gzip stream), the wasm-bindgen glue staying
  // its own file (pkg/rodcal.js is the documented JS API, docs/js-api.md).
  // Styles are minified; www/ stays readable source.
  const esbuild = await import('esbuild').catch(() => fail('npm package esbuild is missing (run `make setup`)'));
  const indexPath = path.join(DIST, 'index.html');
  let index = fs.readFileSync(indexPath, 'utf8');
  const sourceIndex = index;
  const before = walk(DIST).filter((f) => /\.(js|css)$/.test(f)).reduce((a, f) => a + fs.statSync(f).size, 0);
  const bundled = new Set();
  const entries = [];
  // The classic scripts (boot.js) import nothing: minified and written into
  // the page itself, each allowed by its hash in the CSP. boot.js starts the
  // wasm compile and the IndexedDB open; from a file of its own it would
  // wait for its own request and hold the parser until it came (a quarter
  // of a fresh load's time before DOMContentLoaded, bench/RESULTS.md).
  const inlineHashes = [];
  for (const m of [...index.matchAll(/<script\b[^>]*>\s*<\/script>/gi)]) {
    const src = attr(m[0], 'src');
    if (src === null || !isLocal(src)) continue;
    if ((attr(m[0], 'type') ?? '').toLowerCase() !== 'module') {
      const file = path.join(DIST, stripQuery(src));
      const code = inlineScriptText(minify(esbuild, fs.readFileSync(file, 'utf8'), 'js', { charset: 'ascii' }).trim());
      inlineHashes.push(sha256(code, 'base64'));
      index = index.replace(m[0], () => `<script>${code}</script>`);
      fs.rmSync(file);
      continue;
    }
    entries.push(path.join(WWW, stripQuery(src)));
  }
  const pageEntries = new Set(entries);
  /** dist/-relative URLs of the chunks the page's module imports statically (preloaded with it). */
  const pageChunks = [];
  // Module workers the page starts with new Worker(): bundled the same way.
  for (const w of WORKERS) {
    if (!fs.existsSync(path.join(WWW, w))) fail(`www/${w} is missing`);
    entries.push(path.join(WWW, w));
  }
  for (const entry of entries) {
    const outdir = path.join(DIST, path.dirname(path.relative(WWW, entry)));
    const result = await esbuild.build({
      entryPoints: [entry],
      bundle: true,
      format: 'esm',
      minify: true,
      target: 'es2022',
      legalComments: 'none',
      write: false,
      metafile: true,
      // A module the page loads with import() (Survey mode, www/survey/)
      // becomes a chunk of its own under chunks/, fetched when first used;
      // the code it shares with the entry goes to a chunk both import.
      splitting: true,
      outdir,
      entryNames: '[name]',
      chunkNames: 'chunks/[name]-[hash]',
      plugins: [
        {
          name: 'glue-external',
          setup(build) {
            build.onResolve({ filter: /.*/ }, (args) => {
              if (args.kind === 'entry-point') return undefined;
              const resolved = path.resolve(args.resolveDir, args.path);
              // Same relative path from dist/ as from www/: the bundle sits where the entry was.
              if (resolved.startsWith(cfg.outDir + path.sep)) return { path: args.path, external: true };
              return undefined;
            });
          },
        },
      ],
    });
    for (const out of result.outputFiles) {
      fs.mkdirSync(path.dirname(out.path), { recursive: true });
      fs.writeFileSync(out.path, out.text);
    }
    if (pageEntries.has(entry)) {
      const main = Object.entries(result.metafile.outputs).find(([, o]) => o.entryPoint && path.resolve(ROOT, o.entryPoint) === entry);
      if (!main) fail(`esbuild wrote no output for ${rel(entry)}`);
      for (const imp of main[1].imports) {
        if (imp.kind === 'import-statement' && !imp.external) pageChunks.push(path.relative(DIST, path.resolve(ROOT, imp.path)).split(path.sep).join('/'));
      }
    }
    for (const input of Object.keys(result.metafile.inputs)) {
      const abs = path.resolve(ROOT, input);
      if (abs !== entry) bundled.add(abs);
    }
  }
  for (const f of bundled) {
    if (!f.startsWith(WWW + path.sep)) continue;
    const copy = path.join(DIST, path.relative(WWW, f));
    fs.rmSync(copy, { force: true });
  }
  for (const f of walk(DIST)) {
    const ext = path.extname(f);
    if (ext !== '.css' && !(ext === '.js' && f.startsWith(path.join(DIST, 'pkg') + path.sep))) continue;
    const code = fs.readFileSync(f, 'utf8');
    fs.writeFileSync(f, minify(esbuild, code, ext.slice(1)));
  }
  // The page's stylesheet is written into it too, allowed by its hash. From
  // a file of its own it arrived after the parser had finished (its request
  // went out with the modules' and the wasm's), and Chromium, which styles
  // and lays out the form controls when the document is parsed (to know
  // which can take the focus), did that first layout without the styles and
  // all of it again once they came: 217 elements styled and 264 boxes laid
  // out for nothing, in traces of fresh loads.
  const styleHashes = [];
  for (const m of [...index.matchAll(/<link\b[^>]*>/gi)]) {
    const rels = (attr(m[0], 'rel') ?? '').toLowerCase().split(/\s+/);
    const href = attr(m[0], 'href');
    if (!rels.includes('stylesheet') || !isLocal(href)) continue;
    const file = path.join(DIST, stripQuery(href));
    if (!fs.existsSync(file)) fail(`index.html: stylesheet ${href} is missing`);
    const css = fs.readFileSync(file, 'utf8').trim().replace(/<\/(style)/gi, '<\\/$1');
    // Its url()s would resolve against the page instead of the stylesheet.
    if (path.dirname(file) !== DIST && /url\(/i.test(css)) fail(`index.html: ${href} has url()s and is not beside the page; it cannot be inlined`);
    styleHashes.push(sha256(css, 'base64'));
    index = index.replace(m[0], () => `<style>${css}</style>`);
    fs.rmSync(file);
  }
  const after = walk(DIST).filter((f) => /\.(js|css)$/.test(f)).reduce((a, f) => a + fs.statSync(f).size, 0);
  log(`dist/: ${bundled.size} page modules bundled into their entry; scripts and styles minified, ${kib(before)} -> ${kib(after)}`);

  // A decorative SVG image (alt="", the brand mark) is written into the page
  // as inline SVG: an <img> of an SVG file is a document of its own, which a
  // fresh page builds on its main thread when the file arrives, ahead of the
  // page's module (10 ms of a cold load in a trace). The file stays in dist/
  // for the favicon and the manifest.
  index = inlineDecorativeSvgs(index, DIST);

  // Start the glue and the wasm downloading with the HTML, not after the
  // page module has been fetched and parsed: init() then finds them in
  // the preload cache (same URL, same credentials mode as its fetch()).
  const glueUrl = path.relative(DIST, path.join(DIST, path.relative(WWW, cfg.outDir), `${cfg.outName}.js`)).split(path.sep).join('/');
  const wasmUrl = glueUrl.replace(/\.js$/, '_bg.wasm');
  // Ahead of the first script: boot.js's fetch of the wasm then takes the
  // preloaded response (a fetch made before the parser has reached the link
  // would not, and the wasm would be downloaded twice).
  // The page's own module and the chunks it imports are preloaded too: the
  // parser reaches its <script> only after the first style, and a fresh
  // renderer's preload scanner does not fetch an async module ahead of it.
  const modules = [...pageEntries].map((e) => path.relative(WWW, e).split(path.sep).join('/'));
  const preloads = [...modules, ...pageChunks, glueUrl].map((u) => `<link rel="modulepreload" href="${u}">`).join('\n');
  index = index.replace(
    /(<script\b[^>]*>)/i,
    `${preloads}\n<link rel="preload" href="${wasmUrl}" as="fetch" type="application/wasm" crossorigin>\n$1`,
  );

  // The site's CSP goes into dist/index.html. www/index.html may state it too
  // (for a development server on www/), but then it must be the same policy
  // that scripts/serve.mjs sends, or the two would silently differ.
  // The inline start script is allowed by its hash, added to that policy.
  const stated = metaCsp(index);
  const policy = siteCsp(inlineHashes, styleHashes);
  if (stated === null) {
    index = insertInHead(index, `<meta http-equiv="Content-Security-Policy" content="${policy}">`);
  } else if (stated !== SITE_CSP) {
    fail(`www/index.html states a CSP that differs from SITE_CSP in scripts/csp.mjs; make them the same.\n  index.html: ${stated}\n  csp.mjs:    ${SITE_CSP}`);
  } else {
    index = index.replace(/(<meta\s[^>]*http-equiv\s*=\s*["']?Content-Security-Policy["']?[^>]*content\s*=\s*")[^"]*(")/i, (_, a, b) => `${a}${policy}${b}`);
    if (metaCsp(index) !== policy) fail('could not write the CSP into dist/index.html');
  }
  fs.writeFileSync(indexPath, index);

  // The service worker precaches exactly the files of dist/ (www/sw.js
  // lists www/'s for a development server), and its cache is named after a
  // hash of them all.
  const swPath = path.join(DIST, 'sw.js');
  let sw = fs.readFileSync(swPath, 'utf8');
  if (!sw.includes(VERSION_PLACEHOLDER)) fail(`www/sw.js has no ${VERSION_PLACEHOLDER} placeholder to stamp the cache version into`);
  const list = sw.match(/PRECACHE\s*=\s*\[[^\]]*\]/) ?? fail('www/sw.js has no PRECACHE = [...] list to fill in');
  const served = walk(DIST)
    .map((f) => path.relative(DIST, f).split(path.sep).join('/'))
    .filter((f) => f !== 'sw.js' && f !== 'rodcal.html');
  sw = sw.replace(list[0], `PRECACHE = ${JSON.stringify(['./', ...served])}`);
  sw = minify(esbuild, sw, 'js');
  const siteHash = createHash('sha256');
  for (const f of walk(DIST)) {
    if (f === swPath) continue;
    siteHash.update(path.relative(DIST, f)).update('\0').update(fs.readFileSync(f)).update('\0');
  }
  siteHash.update(sw);
  const version = siteHash.digest('hex').slice(0, 16);
  fs.writeFileSync(swPath, sw.split(VERSION_PLACEHOLDER).join(version));
  log(`dist/sw.js cache version ${version}, ${served.length + 1} URLs precached`);

  await buildSingleFile(cfg, sourceIndex);

  let total = 0;
  for (const f of walk(DIST)) total += fs.statSync(f).size;
  log(`dist/: ${walk(DIST).length} files, ${kib(total)}`);
}

function insertInHead(html, tag) {
  // Right after <meta charset>, which must stay within the first 1024 bytes;
  // the CSP has to come before any script or style it governs.
  const charset = html.match(/<meta\s+charset\s*=[^>]*>/i);
  if (charset) return html.replace(charset[0], `${charset[0]}\n${tag}`);
  const head = html.match(/<head[^>]*>/i) ?? fail('index.html has no <head>');
  return html.replace(head[0], `${head[0]}\n<meta charset="utf-8">\n${tag}`);
}

const attr = (tag, name) => {
  const m = tag.match(new RegExp(`\\s${name}\\s*=\\s*(?:"([^"]*)"|'([^']*)'|([^\\s>]+))`, 'i'));
  return m ? (m[1] ?? m[2] ?? m[3]) : null;
};
const isLocal = (url) => url !== null && !/^(data:|blob:|#|[a-z][a-z0-9+.-]*:)/i.test(url);
const stripQuery = (url) => url.split(/[?#]/)[0];

/**
 * The SVG file `file` as inline markup standing for the decorative <img> tag
 * `img`: its width, height and class carried over, hidden from assistive
 * technology as alt="" hides the image (aria-hidden, and not focusable), the
 * root's own role and name dropped; comments and the whitespace between tags
 * removed.
 */
function inlineSvg(file, img) {
  if (!fs.existsSync(file)) fail(`${rel(file)} is missing`);
  const svg = fs
    .readFileSync(file, 'utf8')
    .replace(/<\?xml[^>]*>|<!--[\s\S]*?-->/g, '')
    .replace(/>\s+</g, '><')
    .trim();
  const root = svg.match(/^<svg\b[^>]*>/i) ?? fail(`${rel(file)} does not start with <svg>`);
  let open = root[0].replace(/\s(role|aria-label|aria-labelledby|width|height|class)\s*=\s*("[^"]*"|'[^']*')/gi, '');
  const extra = ['width', 'height', 'class'].map((a) => [a, attr(img, a)]).filter(([, v]) => v !== null);
  open = open.replace(/^<svg\b/i, `<svg${extra.map(([a, v]) => ` ${a}="${v}"`).join('')} aria-hidden="true" focusable="false"`);
  return open + svg.slice(root[0].length);
}

/** `html` with each decorative (alt="") local SVG <img> written in as inline SVG (by `inlineSvg`); `dir` is where its src resolves. */
function inlineDecorativeSvgs(html, dir) {
  for (const m of [...html.matchAll(/<img\b[^>]*>/gi)]) {
    const src = attr(m[0], 'src');
    if (isLocal(src) && /\.svg$/i.test(stripQuery(src)) && attr(m[0], 'alt') === '') html = html.replace(m[0], () => inlineSvg(path.join(dir, stripQuery(src)), m[0]));
  }
  return html;
}

const MIME = { '.svg': 'image/svg+xml', '.png': 'image/png', '.ico': 'image/x-icon', '.webp': 'image/webp', '.jpg': 'image/jpeg' };
const dataUrl = (file) => {
  const mime = MIME[path.extname(file).toLowerCase()] ?? fail(`${rel(file)}: unknown image type, cannot inline it`);
  if (!fs.existsSync(file)) fail(`${rel(file)} is missing`);
  return `data:${mime};base64,${fs.readFileSync(file).toString('base64')}`;
};

/**
 * dist/rodcal.html: the page as one file that works from disk. Every module
 * script is bundled (esbuild) into one inline module with the wasm bytes in
 * it, stylesheets are inlined, icons become data: URLs, and the manifest link
 * is dropped (a manifest cannot be inline). The CSP allows exactly that inline
 * script and those styles by hash.
 */
/** `code` minified by esbuild (the settings of every minified file of dist/). */
function minify(esbuild, code, loader, extra = {}) {
  return esbuild.transformSync(code, { loader, minify: true, target: 'es2022', legalComments: 'none', ...extra }).code;
}

/** Script text safe inside <script>...</script>: the HTML parser would end the script early at these sequences. */
function inlineScriptText(js) {
  return js.replace(/<\/(script)/gi, '<\\/$1').replace(/<!--/g, '<\\!--');
}

async function buildSingleFile(cfg, index) {
  const esbuild = await import('esbuild').catch(() => fail('npm package esbuild is missing (run `make setup`)'));
  const wasmPath = path.join(cfg.outDir, `${cfg.outName}_bg.wasm`);
  const gluePath = path.join(cfg.outDir, `${cfg.outName}.js`);

  // Any import of the glue gets a wrapper whose init() always instantiates the
  // inlined bytes, so the page's `await init()` works unchanged from file://.
  const inlineWasm = {
    name: 'inline-wasm',
    setup(build) {
      build.onResolve({ filter: /.*/ }, (args) => {
        if (args.namespace === 'inline-wasm' || args.kind === 'entry-point') return undefined;
        const resolved = path.resolve(args.resolveDir, args.path);
        return resolved === gluePath ? { path: gluePath, namespace: 'inline-wasm' } : undefined;
      });
      build.onLoad({ filter: /.*/, namespace: 'inline-wasm' }, () => ({
        resolveDir: path.dirname(gluePath),
        loader: 'js',
        contents: [
          `import bytes from ${JSON.stringify(wasmPath)};`,
          `import init from ${JSON.stringify(gluePath)};`,
          `export * from ${JSON.stringify(gluePath)};`,
          'export default function initInlined() { return init({ module_or_path: bytes }); }',
        ].join('\n'),
      }));
    },
  };

  let html = index.replace(/<meta\s[^>]*http-equiv\s*=\s*["']?Content-Security-Policy[^>]*>\s*/i, '');
  const scriptHashes = [];
  const styleHashes = [];

  // Module scripts, in document order, become one bundle at the first one's
  // place; a classic script (boot.js) is inlined, minified, at its own.
  const scripts = [...html.matchAll(/<script\b[^>]*>[\s\S]*?<\/script\s*>/gi)];
  const entries = [];
  const classic = new Map();
  for (const m of scripts) {
    const open = m[0].match(/^<script\b[^>]*>/i)[0];
    const src = attr(open, 'src');
    if (src === null) fail(`index.html: inline <script> is not supported, move it into a file (${open})`);
    if (!isLocal(src)) fail(`index.html: external script ${src} cannot go into a self-contained file`);
    const type = (attr(open, 'type') ?? '').toLowerCase();
    if (type === 'module') {
      entries.push(path.join(WWW, stripQuery(src)));
    } else if (type === '' || type === 'text/javascript') {
      const code = fs.readFileSync(path.join(WWW, stripQuery(src)), 'utf8');
      classic.set(m[0], inlineScriptText(minify(esbuild, code, 'js', { charset: 'ascii' }).trim()));
    } else {
      fail(`index.html: ${src} has a script type (${type}) the single file cannot take`);
    }
  }
  if (entries.length === 0) fail('index.html: no <script type="module" src=...>');
  const entry = entries.map((e) => `import ${JSON.stringify(e)};`).join('\n');
  const result = await esbuild.build({
    stdin: { contents: entry, resolveDir: WWW, sourcefile: 'rodcal-single-file.js', loader: 'js' },
    bundle: true,
    format: 'esm',
    platform: 'browser',
    target: 'es2022',
    minify: true,
    legalComments: 'none',
    charset: 'ascii',
    write: false,
    logLevel: 'warning',
    loader: { '.wasm': 'binary' },
    plugins: [inlineWasm],
  });
  let js = result.outputFiles[0].text.trim();
  js = inlineScriptText(js);
  scriptHashes.push(sha256(js, 'base64'));
  let first = true;
  for (const m of scripts) {
    const inline = classic.get(m[0]);
    if (inline !== undefined) {
      scriptHashes.push(sha256(inline, 'base64'));
      html = html.replace(m[0], () => `<script>${inline}</script>`);
      continue;
    }
    html = html.replace(m[0], first ? () => `<script type="module">${js}</script>` : '');
    first = false;
  }

  // Stylesheets, with url() assets as data: URLs.
  for (const m of [...html.matchAll(/<link\b[^>]*>/gi)]) {
    const tag = m[0];
    const relAttr = (attr(tag, 'rel') ?? '').toLowerCase().split(/\s+/);
    const href = attr(tag, 'href');
    if (relAttr.includes('stylesheet')) {
      if (!isLocal(href)) fail(`index.html: external stylesheet ${href} cannot go into a self-contained file`);
      const css = await esbuild.build({
        entryPoints: [path.join(WWW, stripQuery(href))],
        bundle: true,
        minify: true,
        write: false,
        charset: 'ascii',
        logLevel: 'warning',
        loader: { '.svg': 'dataurl', '.png': 'dataurl', '.woff2': 'dataurl', '.woff': 'dataurl' },
      });
      const text = css.outputFiles[0].text.trim().replace(/<\/(style)/gi, '<\\/$1');
      styleHashes.push(sha256(text, 'base64'));
      html = html.replace(tag, () => `<style>${text}</style>`);
    } else if (relAttr.includes('manifest') || relAttr.includes('modulepreload') || relAttr.includes('preload') || relAttr.includes('prefetch')) {
      html = html.replace(tag, '');
    } else if (relAttr.some((r) => r === 'icon' || r === 'apple-touch-icon' || r === 'mask-icon') && isLocal(href)) {
      html = html.replace(tag, () => tag.replace(href, dataUrl(path.join(WWW, stripQuery(href)))));
    } else if (isLocal(href)) {
      fail(`index.html: <link rel="${relAttr.join(' ')}" href="${href}"> would load a file next to rodcal.html`);
    }
  }
  for (const m of [...html.matchAll(/<style\b[^>]*>([\s\S]*?)<\/style\s*>/gi)]) {
    const hash = sha256(m[1], 'base64');
    if (!styleHashes.includes(hash)) styleHashes.push(hash);
  }

  // Decorative SVG images inline, as in dist/index.html; other images become data: URLs.
  html = inlineDecorativeSvgs(html, WWW);
  for (const m of [...html.matchAll(/<img\b[^>]*>/gi)]) {
    const src = attr(m[0], 'src');
    if (!isLocal(src)) continue;
    html = html.replace(m[0], () => m[0].replace(src, dataUrl(path.join(WWW, stripQuery(src)))));
  }

  // Nothing else may point at a file beside it: the page must work alone.
  const withoutScripts = html.replace(/<script\b[^>]*>[\s\S]*?<\/script\s*>/gi, '').replace(/<style\b[^>]*>[\s\S]*?<\/style\s*>/gi, '');
  for (const m of withoutScripts.matchAll(/<(img|source|iframe|embed|object|audio|video|track|input)\b[^>]*>/gi)) {
    const src = attr(m[0], 'src') ?? attr(m[0], 'data') ?? attr(m[0], 'srcset');
    if (isLocal(src)) fail(`index.html: ${m[0]} would load a file next to rodcal.html`);
  }
  if (/\sstyle\s*=/i.test(withoutScripts)) fail('index.html: a style="" attribute is blocked by the CSP; use a class');

  html = insertInHead(html, `<meta http-equiv="Content-Security-Policy" content="${singleFileCsp(scriptHashes, styleHashes)}">`);
  const out = path.join(DIST, 'rodcal.html');
  fs.writeFileSync(out, html);
  log(`${rel(out)} ${kib(Buffer.byteLength(html))} (self-contained: wasm ${kib(fs.statSync(wasmPath).size)} inlined)`);
}

// --- main ----------------------------------------------------------------------

const [step, ...flags] = process.argv.slice(2);
try {
  if (step === 'wasm') buildWasm(flags.includes('--dev'));
  else if (step === 'dist') await buildDist();
  else fail('usage: node scripts/build.mjs wasm [--dev] | dist');
} catch (e) {
  if (!(e instanceof BuildError)) throw e;
  console.error(`build: error: ${e.message}`);
  process.exit(1);
}
