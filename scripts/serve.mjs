#!/usr/bin/env node
// A static file server for dist/ (no dependencies), bound to loopback only.
//
//   node scripts/serve.mjs [DIR]      DIR defaults to dist/; PORT (default 8080),
//                                     HOST (default 127.0.0.1); PORT=0 picks a free port
//
// It prints `serving DIR at http://localhost:PORT/` once listening (the e2e
// harness waits for that line). Every response has Cache-Control: no-cache
// (the service worker does the caching) and the page's CSP: for an HTML file
// the policy in its own <meta> tag, for everything else the site policy of
// scripts/csp.mjs (a service worker script takes its CSP from its headers).

import fs from 'node:fs';
import http from 'node:http';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { SITE_CSP, metaCsp } from './csp.mjs';

const ROOT = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..');
const dir = path.resolve(process.argv[2] ?? path.join(ROOT, 'dist'));
const port = Number(process.env.PORT ?? 8080);
const host = process.env.HOST ?? '127.0.0.1';

const MIME = {
  '.html': 'text/html; charset=utf-8',
  '.js': 'text/javascript; charset=utf-8',
  '.mjs': 'text/javascript; charset=utf-8',
  '.css': 'text/css; charset=utf-8',
  '.wasm': 'application/wasm',
  '.webmanifest': 'application/manifest+json',
  '.json': 'application/json',
  '.svg': 'image/svg+xml',
  '.png': 'image/png',
  '.ico': 'image/x-icon',
  '.webp': 'image/webp',
  '.txt': 'text/plain; charset=utf-8',
  '.csv': 'text/csv; charset=utf-8',
  '.map': 'application/json',
};

if (!fs.existsSync(path.join(dir, 'index.html'))) {
  console.error(`serve: ${dir}/index.html is missing; run \`make dist\` first`);
  process.exit(1);
}

const server = http.createServer((req, res) => {
  const send = (status, headers, body) => {
    res.writeHead(status, { 'Cache-Control': 'no-cache', 'X-Content-Type-Options': 'nosniff', 'Content-Security-Policy': SITE_CSP, ...headers });
    res.end(req.method === 'HEAD' ? undefined : body);
  };
  if (req.method !== 'GET' && req.method !== 'HEAD') return send(405, { Allow: 'GET, HEAD', 'Content-Type': 'text/plain' }, 'method not allowed\n');

  let pathname;
  try {
    pathname = decodeURIComponent(new URL(req.url, 'http://localhost').pathname);
  } catch {
    return send(400, { 'Content-Type': 'text/plain' }, 'bad request\n');
  }
  let file = path.join(dir, pathname);
  if (file !== dir && !file.startsWith(dir + path.sep)) return send(403, { 'Content-Type': 'text/plain' }, 'forbidden\n');
  try {
    if (fs.statSync(file).isDirectory()) file = path.join(file, 'index.html');
  } catch {
    // Reported as 404 below.
  }
  fs.readFile(file, (err, body) => {
    if (err) return send(404, { 'Content-Type': 'text/plain' }, 'not found\n');
    const ext = path.extname(file).toLowerCase();
    const headers = { 'Content-Type': MIME[ext] ?? 'application/octet-stream' };
    if (ext === '.html') headers['Content-Security-Policy'] = metaCsp(body.toString('utf8')) ?? SITE_CSP;
    send(200, headers, body);
  });
});

server.on('error', (e) => {
  console.error(`serve: cannot listen on ${host}:${port}: ${e.message}${e.code === 'EADDRINUSE' ? ' (set PORT=... to use another port)' : ''}`);
  process.exit(1);
});
server.listen(port, host, () => {
  const { port: actual } = server.address();
  const name = host === '127.0.0.1' || host === '::1' ? 'localhost' : host;
  console.log(`serving ${path.relative(process.cwd(), dir) || '.'} at http://${name}:${actual}/  (Ctrl-C stops)`);
});
for (const sig of ['SIGINT', 'SIGTERM']) {
  process.on(sig, () => {
    server.close(() => process.exit(0));
    server.closeAllConnections();
  });
}
