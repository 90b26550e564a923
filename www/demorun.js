// The Demo rod button: starts, pauses and resumes the simulated rod (www/demo.js
// paces it) from the demo form's values (www/demoform.js), and says on the
// page what the demo is doing. In Calibrate mode the rod is the wasm
// Simulator, turned through its poses; in Survey mode it is the wasm
// SurveyDemo, the same rod carried over a grid through the simulated
// building and calibrated with its own simulated calibration.
//
// May import: dom.js, demo.js, demoform.js, engine.js, notice.js, state.js,
// session.js, loop.js, connection.js.

import { $ } from './dom.js';
import { DemoRod } from './demo.js';
import { fillDemoForm, readDemoForm, demoPlan } from './demoform.js';
import { call, value, errorText, noteMissing } from './engine.js';
import { message } from './notice.js';
import { settings, sources } from './state.js';
import { needsNewSession, confirmNew, sessionSummary, newSession, poseWord, saveSoon } from './session.js';
import { requestFrame, scheduleReport } from './loop.js';
import { setConnection, updateControls } from './connection.js';

let rodcal = null;
let demoAuto = false;
let survey = () => null;
/** The survey demo's DemoRod (made on its first use). */
let surveyRod = null;
/** The survey demo is being calibrated (a second press waits for it). */
let surveyStarting = false;

/**
 * Makes the demo rod (sources.demo) that hands its bytes to `onBytes`, and
 * wires the Demo rod button and the speed; `rodcalModule`: the wasm module
 * (its Simulator, SurveyDemo, demoConfig, demoDefaults); `surveyMode()`:
 * the Survey (www/survey/survey.js) once there is one.
 */
export function startDemo(rodcalModule, onBytes, surveyMode = () => null) {
  rodcal = rodcalModule;
  survey = surveyMode;
  if (typeof rodcal.Simulator === 'function') {
    sources.demo = new DemoRod(rodcal.Simulator, { onBytes, onState: onDemoState });
  } else {
    noteMissing('Simulator');
    $('#demo').disabled = true;
  }
  $('#demo').addEventListener('click', toggleDemo);
  $('#sim-speed').addEventListener('change', () => {
    try {
      const { speed } = simOptions();
      sources.demo?.setSpeed(speed);
      surveyRod?.setSpeed(speed);
    } catch (e) {
      message(`The demo speed did not change: ${errorText(e)}`, 'error');
    }
  });
}

/** simOptions(), or null after saying why the demo rod cannot start. */
function planOrSay() {
  try {
    return simOptions();
  } catch (e) {
    message(`The demo rod did not start: ${errorText(e)}`, 'error');
    return null;
  }
}

/** The form's values, kept in the settings, and the Simulator options and speed they stand for. */
function simOptions() {
  settings.demo = readDemoForm();
  return demoPlan(rodcal, settings.demo);
}

async function toggleDemo() {
  if (survey()?.active) {
    toggleSurveyDemo(survey());
    return;
  }
  const demo = sources.demo;
  if (!demo) {
    message('engine not available: Simulator', 'error');
    return;
  }
  if (demo.running) {
    demo.stop();
    return;
  }
  if (needsNewSession('demo')) {
    const ok = await confirmNew(`The demo rod starts a new session. The current one (${sessionSummary()}) will be cleared; save what you need first.`);
    if (!ok) return;
    newSession();
  }
  if (sources.link?.connected) await sources.link.disconnect();
  const plan = planOrSay();
  if (!plan) return;
  const { options, speed, auto } = plan;
  demoAuto = auto;
  settings.source = 'demo';
  if (demo.resumable) {
    demo.setSpeed(speed);
    demo.resume();
    return;
  }
  try {
    demo.start(options, speed);
  } catch (e) {
    message(`The demo rod did not start: ${errorText(e)}`, 'error');
  }
}

function onDemoState(state, detail) {
  const btn = $('#demo');
  btn.setAttribute('aria-pressed', state === 'running' ? 'true' : 'false');
  if (state === 'running') {
    setConnection('demo', 'demo rod running');
    message('Demo rod running: a simulated rod turns through its poses and holds each still. Press Demo rod again to pause.');
    requestFrame();
  } else if (state === 'paused') {
    setConnection('demo-paused', 'demo rod paused');
    message('Demo rod paused. Press Demo rod to go on.');
  } else if (state === 'done') {
    // The simulated stream has ended: flush its last still run into a pose.
    call('finish');
    requestFrame();
    setConnection('demo-done', 'demo rod finished');
    const n = value('stats')?.poses ?? 0;
    message(`The demo rod has held all its poses: ${poseWord(n)} found. The results below are from them.`);
    saveSoon();
    scheduleReport(true);
    if (demoAuto) $('#results').scrollIntoView({ behavior: 'smooth', block: 'start' });
  } else if (state === 'error') {
    setConnection('error', 'demo rod stopped');
    message(`The demo rod stopped: ${detail}`, 'error');
  }
  updateControls();
}

/** Survey mode's Demo rod: the walk through the simulated building, started, paused or resumed. */
async function toggleSurveyDemo(s) {
  if (typeof rodcal.SurveyDemo !== 'function') {
    noteMissing('SurveyDemo');
    message('engine not available: SurveyDemo', 'error');
    return;
  }
  surveyRod ??= new DemoRod(null, { onBytes: (bytes) => s.ingest(bytes), onState: onSurveyDemoState });
  s.onHide = () => surveyRod.stop();
  if (surveyRod.running) {
    surveyRod.stop();
    return;
  }
  sources.demo?.stop();
  if (sources.link?.connected) await sources.link.disconnect();
  const plan = planOrSay();
  if (!plan) return;
  if (surveyRod.resumable) {
    surveyRod.setSpeed(plan.speed);
    surveyRod.resume();
    return;
  }
  if (surveyStarting) return;
  surveyStarting = true;
  let walk = null;
  try {
    walk = new rodcal.SurveyDemo(plan.options);
    // Said (and painted) before the calibration takes the main thread for a moment.
    message('Calibrating the demo rod with its own simulated calibration stream…');
    await new Promise((resolve) => requestAnimationFrame(() => setTimeout(resolve, 0)));
    s.startDemo(walk, ownCalibration(plan.options));
  } catch (e) {
    walk?.free();
    message(`The survey demo did not start: ${errorText(e)}`, 'error');
    return;
  } finally {
    surveyStarting = false;
  }
  surveyRod.startWith(walk, plan.speed);
}

/**
 * The demo rod's own calibration: the calibration stream of the rod of
 * `options` (a Simulator turned through its poses) through an Engine of its
 * own, as reportJson(0) writes it. A second or so, once, when the survey
 * demo starts.
 */
function ownCalibration(options) {
  const sim = new rodcal.Simulator(options);
  const engine = new rodcal.Engine();
  try {
    engine.feed(sim.next(sim.durationMs() + 1000));
    engine.finish();
    return engine.reportJson(0);
  } finally {
    sim.free();
    engine.free();
  }
}

function onSurveyDemoState(state, detail) {
  $('#demo').setAttribute('aria-pressed', state === 'running' ? 'true' : 'false');
  if (state === 'running') {
    setConnection('demo', 'demo rod surveying');
    message('Demo rod surveying: the simulated rod, calibrated with its own simulated calibration, is carried over the grid of a simulated building and held still on each point. Press Demo rod again to pause.');
  } else if (state === 'paused') {
    setConnection('demo-paused', 'demo rod paused');
    message('Survey demo paused. Press Demo rod in Survey mode to go on.');
  } else if (state === 'done') {
    setConnection('demo-done', 'demo rod finished');
    message('The demo rod has stood on every grid point: the map is of the simulated building.');
  } else if (state === 'error') {
    setConnection('error', 'demo rod stopped');
    message(`The survey demo stopped: ${detail}`, 'error');
  }
  updateControls();
}

/** The demo form starts from the engine's values (a restored session's, when there are some, are set by applySettings). */
export function readDemoFormDefaults() {
  if (settings.demo) return;
  try {
    fillDemoForm(rodcal.demoDefaults());
  } catch (e) {
    noteMissing('demoDefaults');
  }
  settings.demo = readDemoForm();
}

