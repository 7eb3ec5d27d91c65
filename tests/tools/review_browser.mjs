// Drives the review page in headless Chromium (Debian's chromium, through playwright-core):
//   node tests/tools/review_browser.mjs BASE_URL SHOTS_DIR CACHE FAILED_SCAN [TAKE]
// Checks: the index lists CACHE and the failed scan FAILED_SCAN with its reason; the viewer of
// CACHE loads its glb without a console error or failed request; moving the jawOpen slider
// changes the pixels of the region jawOpen moves; the wireframe toggle changes the picture;
// with TAKE (a take whose jawOpen rises from 0 to 1), the take loads, its last frame changes the
// jaw region against its first, the jawOpen slider follows, and play advances the clock.
// Screenshots go to SHOTS_DIR. Prints one JSON line of measurements; exits 1 on a failed check.
import { chromium } from 'playwright-core';
import { mkdirSync } from 'node:fs';
import { join } from 'node:path';

const [base, shots, cacheName, failedScan, takeName] = process.argv.slice(2);
if (!failedScan) {
  console.error('usage: review_browser.mjs BASE_URL SHOTS_DIR CACHE FAILED_SCAN');
  process.exit(2);
}
mkdirSync(shots, { recursive: true });
const fail = (why) => {
  console.error(`review_browser: ${why}`);
  process.exitCode = 1;
};

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  headless: true,
  args: [
    '--no-sandbox',
    '--use-angle=swiftshader',
    '--enable-unsafe-swiftshader',
    '--disable-quic',
    '--no-first-run',
    '--disable-background-networking',
    '--disable-component-update',
    '--disable-sync',
  ],
});
const measured = {};
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  const problems = [];
  page.on('console', (m) => { if (m.type() === 'error') problems.push(`console: ${m.text()}`); });
  page.on('pageerror', (e) => problems.push(`page error: ${e}`));
  page.on('requestfailed', (r) => problems.push(`request failed: ${r.url()}`));
  page.on('response', (r) => { if (r.status() >= 400) problems.push(`${r.status()} ${r.url()}`); });

  await page.goto(`${base}/`);
  const cacheBox = page.locator(`.cache[data-cache="${cacheName}"]`);
  if ((await cacheBox.count()) !== 1) fail(`the index does not list ${cacheName}`);
  measured.caches_listed = await page.locator('.cache').count();
  const failure = page.locator('tr.failure', { hasText: failedScan });
  if ((await failure.count()) !== 1) fail(`the index does not list the failed scan ${failedScan}`);
  else measured.failure_reason = (await failure.locator('.reason').innerText()).slice(0, 120);
  if (!measured.failure_reason) fail('the failed scan has no reason');
  const preview = cacheBox.locator('img');
  if ((await preview.count()) === 1 && !(await preview.evaluate((img) => img.complete && img.naturalWidth > 0))) {
    fail('the preview image did not load');
  }
  await page.screenshot({ path: join(shots, 'index.png'), fullPage: true });

  await page.goto(`${base}/cache/${encodeURIComponent(cacheName)}`);
  await page.waitForFunction(() => window.rigsynthViewer && (window.rigsynthViewer.ready || window.rigsynthViewer.error), null, { timeout: 60000 });
  const viewer = await page.evaluate(() => ({ error: window.rigsynthViewer.error, names: window.rigsynthViewer.names }));
  if (viewer.error) fail(`the viewer failed: ${viewer.error}`);
  measured.shapes = viewer.names.length;
  if (!viewer.names.includes('jawOpen')) fail(`no jawOpen slider: ${viewer.names}`);
  for (const g of ['jaw', 'mouth']) {
    if ((await page.locator(`details.group[data-group="${g}"]`).count()) !== 1) fail(`no ${g} group`);
  }
  await page.screenshot({ path: join(shots, 'viewer-neutral.png') });
  const rect = await page.evaluate(() => window.rigsynthViewer.regionOf('jawOpen'));
  if (!rect) fail('jawOpen moves no visible vertex');
  measured.mouth_region = rect;
  const pixels = () => page.evaluate((r) => window.rigsynthViewer.regionPixels(r), rect);
  const changed = (a, b) => {
    let n = 0;
    for (let i = 0; i < a.length; i += 4) {
      if (Math.abs(a[i] - b[i]) + Math.abs(a[i + 1] - b[i + 1]) + Math.abs(a[i + 2] - b[i + 2]) > 24) n++;
    }
    return n / (a.length / 4);
  };
  const before = await pixels();
  await page.locator('input[data-shape="jawOpen"]').fill('1');
  const after = await pixels();
  measured.jaw_open_changed_fraction = changed(before, after);
  if (!(measured.jaw_open_changed_fraction > 0.05)) fail(`jawOpen at 1 changed ${measured.jaw_open_changed_fraction} of the mouth region`);
  await page.screenshot({ path: join(shots, 'viewer-jawOpen.png') });
  // The neutral toggle shows the neutral again.
  await page.locator('#neutral').check();
  measured.neutral_toggle_difference = changed(before, await pixels());
  if (measured.neutral_toggle_difference > 0.01) fail(`the neutral toggle does not show the neutral (${measured.neutral_toggle_difference})`);
  await page.locator('#neutral').uncheck();
  await page.locator('#wireframe').check();
  measured.wireframe_changed_fraction = changed(after, await pixels());
  if (!(measured.wireframe_changed_fraction > 0.05)) fail('the wireframe toggle changed nothing');
  await page.screenshot({ path: join(shots, 'viewer-wireframe.png') });
  await page.locator('#wireframe').uncheck();
  if (takeName) {
    const option = page.locator(`#take option[value*="/takes/"][value*="/${takeName}/"]`);
    if ((await option.count()) !== 1) fail(`the viewer does not offer the take ${takeName}`);
    await page.locator('#take').selectOption(await option.getAttribute('value'));
    await page.waitForFunction(() => window.rigsynthViewer.take.ready || window.rigsynthViewer.take.error, null, { timeout: 60000 });
    const t = await page.evaluate(() => ({ error: window.rigsynthViewer.take.error, duration: window.rigsynthViewer.take.duration, frames: window.rigsynthViewer.take.frames }));
    if (t.error) fail(`the take failed: ${t.error}`);
    measured.take_frames = t.frames;
    await page.evaluate(() => window.rigsynthViewer.setTime(0));
    const first = await pixels();
    await page.evaluate((d) => window.rigsynthViewer.setTime(d), t.duration);
    measured.take_changed_fraction = changed(first, await pixels());
    if (!(measured.take_changed_fraction > 0.05)) fail(`the take's last frame changed ${measured.take_changed_fraction} of the jaw region`);
    measured.take_jaw_slider = Number(await page.locator('input[data-shape="jawOpen"]').inputValue());
    if (!(measured.take_jaw_slider > 0.95)) fail(`the jawOpen slider shows ${measured.take_jaw_slider} at the take's end`);
    await page.screenshot({ path: join(shots, 'viewer-take-end.png') });
    await page.evaluate(() => window.rigsynthViewer.setTime(0));
    await page.locator('#play').click();
    await page.waitForTimeout(400);
    measured.take_clock = await page.locator('#clock').innerText();
    if (measured.take_clock.startsWith('0.00 ')) fail(`play did not advance the clock (${measured.take_clock})`);
    await page.locator('#play').click();
  }
  if (problems.length) fail(`problems:\n  ${problems.join('\n  ')}`);
} finally {
  await browser.close();
}
console.log(JSON.stringify(measured));
