// The demo form: its fields, filled from the engine's starting values
// (demoDefaults()) or from a restored session's, and read back as the
// engine's DemoForm, which demoConfig() turns into Simulator options and a
// playback speed. No demo number is written here.

import { $ } from './dom.js';

/** Each form control and the DemoForm field it holds. */
const FIELDS = [
  ['#sim-rod', 'rod'],
  ['#sim-misalignment', 'misalignment_deg'],
  ['#sim-noise', 'mag_noise_ut'],
  ['#sim-hard-iron', 'hard_iron_ut'],
  ['#sim-gain', 'gain_error_pct'],
  ['#sim-poses', 'poses'],
  ['#sim-seed', 'seed'],
  ['#sim-speed', 'speed'],
  ['#sim-iron', 'iron'],
  ['#sim-yaw', 'yaw_only'],
  ['#sim-auto', 'auto'],
];

/** Sets the controls from a DemoForm (or part of one); fields it lacks stay as they are. */
export function fillDemoForm(values) {
  if (!values) return;
  for (const [id, key] of FIELDS) {
    const input = $(id);
    if (!input || !(key in values)) continue;
    if (input.type === 'checkbox') input.checked = !!values[key];
    else if (input.tagName === 'SELECT') input.value = [...input.options].some((o) => o.value === String(values[key])) ? String(values[key]) : input.options[0].value;
    else input.value = String(values[key]);
  }
}

/** The form's values as a DemoForm. */
export function readDemoForm() {
  const d = {};
  for (const [id, key] of FIELDS) {
    const input = $(id);
    d[key] = input.type === 'checkbox' ? input.checked : key === 'rod' ? input.value : Number(input.value);
  }
  return d;
}

/** What the form stands for: `{ options, speed, auto }` (throws the engine's error on a bad form). */
export function demoPlan(rodcal, form) {
  const { options, speed } = rodcal.demoConfig(form);
  return { options, speed, auto: !!form.auto };
}
