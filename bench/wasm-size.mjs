#!/usr/bin/env node
// What the shipped wasm is made of (twiggy is not installed: a small parser).
//
//   node bench/wasm-size.mjs SHIPPED.wasm NAMED.wasm OUT.json
//
// SHIPPED is dist/pkg/rodcal_bg.wasm: its sections and their gzip sizes.
// NAMED is the same module built the same way but with its name section kept
// (wasm-bindgen, then wasm-opt with the same flags plus -g), so each function
// body can be attributed to a crate/module by its (demangled) name. Sizes are
// raw bytes of code; the gzip share is estimated by gzipping each group's
// function bodies together.

import fs from 'node:fs';
import zlib from 'node:zlib';

const [shippedPath, namedPath, outPath] = process.argv.slice(2);
if (!shippedPath || !namedPath || !outPath) {
  console.error('usage: node bench/wasm-size.mjs SHIPPED.wasm NAMED.wasm OUT.json');
  process.exit(2);
}

function reader(buf) {
  let pos = 0;
  const r = {
    get pos() {
      return pos;
    },
    set pos(p) {
      pos = p;
    },
    u8: () => buf[pos++],
    uleb() {
      let result = 0;
      let shift = 0;
      for (;;) {
        const b = buf[pos++];
        result += (b & 0x7f) * 2 ** shift;
        shift += 7;
        if (!(b & 0x80)) return result;
      }
    },
    bytes(n) {
      const s = buf.subarray(pos, pos + n);
      pos += n;
      return s;
    },
    name() {
      const n = r.uleb();
      return Buffer.from(r.bytes(n)).toString('utf8');
    },
  };
  return r;
}

const SECTION = ['custom', 'type', 'import', 'function', 'table', 'memory', 'global', 'export', 'start', 'element', 'code', 'data', 'datacount', 'tag'];

function parse(buf) {
  const r = reader(buf);
  r.pos = 8;
  const sections = [];
  let importedFuncs = 0;
  const bodies = [];
  const names = new Map();
  while (r.pos < buf.length) {
    const id = r.u8();
    const size = r.uleb();
    const start = r.pos;
    const end = start + size;
    let label = SECTION[id] ?? `id${id}`;
    if (id === 0) {
      const nm = r.name();
      label = `custom:${nm}`;
      if (nm === 'name') {
        while (r.pos < end) {
          const sub = r.u8();
          const len = r.uleb();
          const subEnd = r.pos + len;
          if (sub === 1) {
            const count = r.uleb();
            for (let i = 0; i < count; i++) {
              const idx = r.uleb();
              names.set(idx, r.name());
            }
          }
          r.pos = subEnd;
        }
      }
    } else if (id === 2) {
      const count = r.uleb();
      for (let i = 0; i < count; i++) {
        r.name();
        r.name();
        const kind = r.u8();
        if (kind === 0) {
          r.uleb();
          importedFuncs++;
        } else if (kind === 1) {
          r.u8();
          const flags = r.uleb();
          r.uleb();
          if (flags & 1) r.uleb();
        } else if (kind === 2) {
          const flags = r.uleb();
          r.uleb();
          if (flags & 1) r.uleb();
        } else if (kind === 3) {
          r.u8();
          r.u8();
        } else if (kind === 4) {
          r.u8();
          r.uleb();
        }
      }
    } else if (id === 10) {
      const count = r.uleb();
      for (let i = 0; i < count; i++) {
        const len = r.uleb();
        bodies.push({ index: importedFuncs + i, bytes: buf.subarray(r.pos, r.pos + len) });
        r.pos += len;
      }
    }
    sections.push({ section: label, bytes: size, gzip9: zlib.gzipSync(buf.subarray(start, end), { level: 9 }).length });
    r.pos = end;
  }
  return { sections, bodies, names, importedFuncs };
}

/** A group for a demangled Rust symbol: the crate, and for rodcal its module. */
function group(raw) {
  if (!raw) return '(unnamed)';
  const n = raw.replace(/\[[0-9a-f]{8,}\]/g, '').replace(/::h[0-9a-f]{16}$/, '');
  // wasm-bindgen's export shims, with the conversions to JS objects inlined.
  if (/ multivalue shim$/.test(n) || /^[a-z][a-z0-9]*_[A-Za-z0-9_]+$/.test(n)) return 'exports (wasm-bindgen shims, inlined to-JS conversion)';
  const m = n.match(/([A-Za-z_][A-Za-z0-9_]*)::(?:([A-Za-z_][A-Za-z0-9_]*))?/);
  const crate = m ? m[1] : n;
  const sub = m ? m[2] : undefined;
  const serdeImpl = /impl serde|as serde(_core)?::/.test(n);
  if (crate === 'rodcal') return `rodcal::${sub ?? ''}${serdeImpl ? ' (serde impls)' : ''}`;
  if (crate === 'serde_core' || crate === 'serde') return 'serde';
  if (['core', 'alloc', 'std'].includes(crate)) {
    if (/flt2dec|dec2flt|fmt::float|as core::fmt::(LowerExp|Display|Debug)>::fmt/.test(n) && /f64|f32|flt|float/.test(n)) return 'core float formatting/parsing';
    if (/fmt/.test(n)) return `${crate}::fmt`;
    if (/slice::sort/.test(n)) return 'core::slice::sort';
    if (/btree/.test(n)) return 'alloc::collections::btree';
    return crate;
  }
  if (/^f(32|64)$/.test(crate)) return 'core float formatting/parsing';
  if (/dlmalloc|__rust|__rdl|__rg_|rust_/.test(crate)) return 'allocator / runtime';
  if (/compiler_builtins/.test(crate)) return 'compiler_builtins (libm, int division)';
  if (/^(__wbg|__wbindgen|wasm_bindgen|js_sys|web_sys)/.test(crate)) return 'wasm-bindgen / js-sys glue';
  return crate;
}

const shipped = fs.readFileSync(shippedPath);
const named = fs.readFileSync(namedPath);
const s = parse(shipped);
const n = parse(named);

const groups = new Map();
let unnamed = 0;
for (const b of n.bodies) {
  const name = n.names.get(b.index);
  if (!name) unnamed++;
  const g = group(name);
  const e = groups.get(g) ?? { group: g, functions: 0, bytes: 0, parts: [], largest: [] };
  e.functions++;
  e.bytes += b.bytes.length;
  e.parts.push(b.bytes);
  e.largest.push({ name: (name ?? '?').replace(/::h[0-9a-f]{16}$/, ''), bytes: b.bytes.length });
  groups.set(g, e);
}
const codeTotal = n.bodies.reduce((a, b) => a + b.bytes.length, 0);
const rows = [...groups.values()]
  .map((e) => ({
    group: e.group,
    functions: e.functions,
    bytes: e.bytes,
    share: e.bytes / codeTotal,
    gzip9_alone: zlib.gzipSync(Buffer.concat(e.parts), { level: 9 }).length,
    largest: e.largest.sort((a, b) => b.bytes - a.bytes).slice(0, 5),
  }))
  .sort((a, b) => b.bytes - a.bytes);

const topFunctions = n.bodies
  .map((b) => ({ name: (n.names.get(b.index) ?? '?').replace(/::h[0-9a-f]{16}$/, ''), bytes: b.bytes.length }))
  .sort((a, b) => b.bytes - a.bytes)
  .slice(0, 25);

const out = {
  shipped: { file: shippedPath, bytes: shipped.length, gzip9: zlib.gzipSync(shipped, { level: 9 }).length, sections: s.sections, functions: s.bodies.length },
  named: { file: namedPath, bytes: named.length, code_bytes: codeTotal, functions: n.bodies.length, unnamed, same_function_count: n.bodies.length === s.bodies.length },
  groups: rows,
  top_functions: topFunctions,
};
fs.writeFileSync(outPath, JSON.stringify(out, null, 2) + '\n');
const kib = (x) => `${(x / 1024).toFixed(1)} KiB`;
console.error(`wasm-size: shipped ${kib(shipped.length)} (gzip ${kib(out.shipped.gzip9)}); code by group (named build, ${kib(codeTotal)} of code):`);
for (const g of rows.slice(0, 15)) console.error(`  ${kib(g.bytes).padStart(10)}  ${(100 * g.share).toFixed(1).padStart(5)} %  ${g.group}`);
