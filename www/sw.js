// Service worker: the page works offline after one visit.
//
// The dist builder replaces the version string below with a content hash, so
// each release gets its own cache; every other rodcal cache is deleted on
// activate. Same-origin GET requests only, cache first; cross-origin and
// non-GET requests are left alone. Unbuilt (a development server on www/),
// the version is still the placeholder and requests go network first, so an
// edited file is seen on the next reload and the page still works offline.

const VERSION = '__VERSION__';
const CACHE = 'rodcal-' + VERSION;
const DEV = /^_+VERSION_+$/.test(VERSION);

// Relative to this file (the site root). A missing file does not stop the
// install; anything else the page fetches is cached on first use.
const PRECACHE = [
  './',
  'index.html',
  'boot.js',
  'app.js',
  'engine.js',
  'notice.js',
  'state.js',
  'session.js',
  'loop.js',
  'connection.js',
  'demorun.js',
  'demoform.js',
  'dom.js',
  'serial.js',
  'demo.js',
  'recording.js',
  'importer.js',
  'live.js',
  'frame.js',
  'plot.js',
  'sphere.js',
  'canvas.js',
  'poses.js',
  'render.js',
  'store.js',
  'survey/survey.js',
  'survey/plan.js',
  'survey/positions.js',
  'survey/exports.js',
  'survey/compare.js',
  'survey/mapview.js',
  'survey/fitter.js',
  'survey/fitjob.js',
  'survey/fitworker.js',
  'style.css',
  'manifest.webmanifest',
  'icon.svg',
  'pkg/rodcal.js',
  'pkg/rodcal_bg.wasm',
];

self.addEventListener('install', (event) => {
  event.waitUntil(
    (async () => {
      const cache = await caches.open(CACHE);
      await Promise.allSettled(PRECACHE.map((url) => cache.add(new Request(url, { cache: 'reload' }))));
      await self.skipWaiting();
    })(),
  );
});

self.addEventListener('activate', (event) => {
  event.waitUntil(
    (async () => {
      const names = await caches.keys();
      await Promise.all(names.filter((n) => n !== CACHE).map((n) => caches.delete(n)));
      await self.clients.claim();
    })(),
  );
});

self.addEventListener('fetch', (event) => {
  const req = event.request;
  if (req.method !== 'GET') return;
  const url = new URL(req.url);
  if (url.origin !== self.location.origin) return;
  event.respondWith(DEV ? networkFirst(req) : cacheFirst(req));
});

async function cacheFirst(req) {
  const cache = await caches.open(CACHE);
  const hit = await cache.match(req, { ignoreSearch: req.mode === 'navigate' });
  if (hit) return hit;
  try {
    const res = await fetch(req);
    if (res.ok && res.type === 'basic') cache.put(req, res.clone());
    return res;
  } catch (e) {
    if (req.mode === 'navigate') {
      const page = (await cache.match('index.html')) || (await cache.match('./'));
      if (page) return page;
    }
    throw e;
  }
}

async function networkFirst(req) {
  const cache = await caches.open(CACHE);
  try {
    const res = await fetch(req);
    if (res.ok && res.type === 'basic') cache.put(req, res.clone());
    return res;
  } catch (e) {
    const hit = (await cache.match(req, { ignoreSearch: req.mode === 'navigate' })) || (req.mode === 'navigate' && (await cache.match('index.html')));
    if (hit) return hit;
    throw e;
  }
}
