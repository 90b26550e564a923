#!/usr/bin/env node
// The site's weight: what a first visit transfers, gzip -9, against the
// budget. One definition for `make size` and for the bench's page row
// (bench/browser.mjs, bench/report.py).
//
//   node scripts/site-size.mjs [DIST] [--check]   a table of dist/'s files;
//                                                 --check exits 1 over the budget
//
// Every file of dist/ counts (the page, its bundle, the wasm-bindgen glue, the
// wasm, the service worker, the manifest and icon: the service worker
// precaches them all on the first visit, the survey's code included), except
// dist/rodcal.html, the single-file copy of the same page for use from disk.

import fs from 'node:fs';
import path from 'node:path';
import zlib from 'node:zlib';
import { fileURLToPath } from 'node:url';

/** The budget, in bytes of gzip -9 summed over the files (issue 14: 250 kB with the survey included). */
export const SITE_BUDGET_GZIP9 = 250_000;

/** The file of dist/ that is not part of the served site. */
const SINGLE_FILE = 'rodcal.html';

function walk(dir) {
  return fs
    .readdirSync(dir, { withFileTypes: true })
    .flatMap((e) => {
      const p = path.join(dir, e.name);
      return e.isDirectory() ? walk(p) : e.isFile() ? [p] : [];
    })
    .sort();
}

/**
 * Sizes of the served site in `dist`: each file's bytes, gzip -9, gzip -6 and
 * brotli (quality 11), their sums, the single file's, and the budget.
 */
export function siteSize(dist) {
  if (!fs.existsSync(path.join(dist, 'index.html'))) throw new Error(`${dist}/index.html is missing: run \`make dist\` first`);
  const files = walk(dist)
    .filter((p) => path.relative(dist, p) !== SINGLE_FILE)
    .map((p) => {
      const body = fs.readFileSync(p);
      return {
        file: path.relative(dist, p).split(path.sep).join('/'),
        bytes: body.length,
        gzip9: zlib.gzipSync(body, { level: 9 }).length,
        gzip6: zlib.gzipSync(body, { level: 6 }).length,
        brotli: zlib.brotliCompressSync(body, { params: { [zlib.constants.BROTLI_PARAM_QUALITY]: 11 } }).length,
      };
    })
    .sort((a, b) => b.gzip9 - a.gzip9);
  const sum = (k) => files.reduce((a, f) => a + f[k], 0);
  const singlePath = path.join(dist, SINGLE_FILE);
  const single = fs.existsSync(singlePath) ? fs.readFileSync(singlePath) : null;
  return {
    note: `every file of dist/ except the single-file ${SINGLE_FILE} (the service worker precaches them all on the first visit)`,
    files,
    bytes: sum('bytes'),
    gzip9: sum('gzip9'),
    gzip6: sum('gzip6'),
    brotli: sum('brotli'),
    budget_gzip9: SITE_BUDGET_GZIP9,
    single_file: single && { bytes: single.length, gzip9: zlib.gzipSync(single, { level: 9 }).length },
  };
}

if (process.argv[1] && path.resolve(process.argv[1]) === fileURLToPath(import.meta.url)) {
  const args = process.argv.slice(2);
  const check = args.includes('--check');
  const dist = path.resolve(args.find((a) => !a.startsWith('--')) ?? 'dist');
  let s;
  try {
    s = siteSize(dist);
  } catch (e) {
    console.error(`site-size: ${e.message}`);
    process.exit(2);
  }
  const kB = (b) => `${(b / 1000).toFixed(1)} kB`;
  for (const f of s.files) console.log(`${kB(f.gzip9).padStart(10)}  ${kB(f.bytes).padStart(10)}  ${f.file}`);
  const over = s.gzip9 > s.budget_gzip9;
  console.log(`site-size: ${s.files.length} files, ${kB(s.gzip9)} gzip -9 (${s.gzip9} B; brotli ${kB(s.brotli)}), budget ${kB(s.budget_gzip9)}: ${over ? `OVER by ${kB(s.gzip9 - s.budget_gzip9)}` : 'within'}`);
  if (check && over) process.exit(1);
}
