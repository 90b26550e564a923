// The survey row of bench/page-cost.mjs (issue 14: "a refit of 5 000 points
// never blocks input for more than 50 ms"): the built page with a saved
// survey of 4 999 grid points (tests/e2e/survey-stream.mjs's largeSurvey),
// the 5 000th recorded from the rod through the fake port, and the
// main-thread tasks of 50 ms or more (Long Tasks API) from then until the
// map refitted on 5 000 points is shown; with the fit's own time, as the
// page reports it.

import fs from 'node:fs';
import path from 'node:path';
import { FAKE_SERIAL } from '../tests/e2e/harness.mjs';
import { run, scratch } from '../tests/e2e/scenario.mjs';
import { largeSurvey, saveSurvey } from '../tests/e2e/survey-stream.mjs';

/** Waits until `locator`'s text matches `re`; returns the text. */
async function textMatching(locator, re, timeout) {
  const until = Date.now() + timeout;
  for (;;) {
    const text = (await locator.textContent()) ?? '';
    if (re.test(text)) return text;
    if (Date.now() > until) throw new Error(`waited ${timeout} ms for ${re}, the text is: ${text}`);
    await new Promise((r) => setTimeout(r, 100));
  }
}

/** One run in `browser` against the site at `url`: { label, points, fit_ms, where, long_tasks, longest_task_ms }. */
export async function surveyRefit(browser, url) {
  const dir = scratch();
  let context;
  try {
    const cal = path.join(dir, 'cal.csv');
    fs.writeFileSync(cal, run(['simulate', '--seed', '3']));
    const reportText = run(['solve', cal, '--json']).toString('utf8');
    const big = largeSurvey(reportText, (args) => run(['simulate', 'building', ...args]).toString('utf8'));
    context = await browser.newContext({ viewport: { width: 1400, height: 900 } });
    await context.addInitScript({ path: FAKE_SERIAL });
    const page = await context.newPage();
    const ready = () => page.locator('html[data-ready="1"]').waitFor({ state: 'attached', timeout: 20_000 });
    await page.goto(url);
    await ready();
    await saveSurvey(page, big.state);
    await page.reload();
    await ready();
    await page.getByRole('tab', { name: 'Survey' }).click();
    const fitText = page.getByTestId('survey-fit');
    await textMatching(fitText, new RegExp(`on ${big.points - 1} points`), 180_000);
    await page.getByRole('button', { name: 'Connect', exact: true }).click();
    await textMatching(page.getByTestId('connection'), /^connected/, 20_000);
    await page.evaluate(() => {
      window.__longTasks = [];
      new PerformanceObserver((list) => window.__longTasks.push(...list.getEntries().map((e) => e.duration))).observe({ type: 'longtask' });
    });
    await page.evaluate((text) => window.__fakeSerial.push(new TextEncoder().encode(text)), big.stream);
    const fit = await textMatching(fitText, new RegExp(`on ${big.points} points`), 180_000);
    const m = fit.match(/\(([\d.]+) ms (in a worker|on the main thread)\)/);
    const long = await page.evaluate(() => window.__longTasks);
    return {
      label: 'survey refit 5000',
      points: big.points,
      samples: big.points * 6,
      fit_ms: m ? Number(m[1]) : null,
      where: m ? m[2] : null,
      long_tasks: long.length,
      longest_task_ms: long.length ? Math.max(...long) : 0,
    };
  } finally {
    await context?.close();
    fs.rmSync(dir, { recursive: true, force: true });
  }
}
