// The engine client: the page's one handle on the wasm module's Engine. It
// holds the current Engine (a new session or a restored one replaces it),
// calls its methods so that a missing export is reported once on the page
// (#engine-missing) and an error comes back as a value instead of a throw,
// and finds the wasm bytes an embedder may have set (wasmSource).
//
// May import: dom.js only. Everything else on the page reaches the engine
// through here.

import { $, setText } from './dom.js';

/** The wasm Engine class (null until the module is instantiated, or when it lacks one). */
let Engine = null;
/** This session's Engine instance. */
let engine = null;
const missing = new Set();

/** Set once the wasm module is instantiated: its Engine class and a first engine. */
export function useEngineClass(EngineClass) {
  Engine = EngineClass;
  engine = new Engine();
}

/** The wasm Engine class, or null. */
export function engineClass() {
  return Engine;
}

/** The current engine, or null (no wasm Engine). */
export function currentEngine() {
  return engine;
}

/** Frees the current engine and makes `next` the current one (a fresh engine when omitted). */
export function replaceEngine(next) {
  try {
    engine?.free?.();
  } catch {
    /* already freed */
  }
  engine = next ?? new Engine();
}

/** Says once, on the page, that an export the page uses is missing. */
export function noteMissing(name) {
  if (missing.has(name)) return;
  missing.add(name);
  const b = $('#engine-missing');
  b.hidden = false;
  setText(b, `engine not available: ${[...missing].join(', ')}. The page shows what it can.`);
}

/** Call an engine method; a missing export is reported once, errors are returned. */
export function call(name, ...args) {
  if (!engine) return { ok: false, missing: true };
  if (typeof engine[name] !== 'function') {
    noteMissing(`Engine.${name}`);
    return { ok: false, missing: true };
  }
  try {
    return { ok: true, value: engine[name](...args) };
  } catch (e) {
    return { ok: false, error: e };
  }
}

/** An engine method's value, or null when it is missing or failed. */
export function value(name, ...args) {
  const r = call(name, ...args);
  return r.ok ? r.value : null;
}

/** The text of an error thrown across the boundary (wasm-bindgen keeps its message). */
export function errorText(e) {
  return e?.message ?? String(e);
}

/**
 * The wasm bytes an embedder set in a global __RODCAL_WASM__ (bytes, a
 * WebAssembly.Module or base64), as init()'s argument; undefined otherwise.
 */
export function wasmSource() {
  let w = globalThis.__RODCAL_WASM__;
  if (!w) return undefined;
  if (typeof w === 'string') {
    const bin = atob(w);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    w = bytes;
  }
  return { module_or_path: w };
}
