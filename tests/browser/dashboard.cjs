// End-to-end check of the dashboard in headless Chromium (run by .ci/run):
// upload the example profile through the form, submit a small survey job
// (0.6 m segments, 2 patches each), watch it finish in the live job list,
// open its page and check its results and segments tables and the plots.
// With WETGRIP_KEY set (CI sets it) the server wants an API key: the page
// must ask for it, refuse a wrong one and go on with the right one.
// Screenshots go to $ARTIFACTS. Any console error fails the run.
"use strict";
const path = require("path");
const { chromium } = require(process.env.PLAYWRIGHT_CORE || "playwright-core");

const base = process.env.WETGRIP_URL;
const out = process.env.ARTIFACTS || "ci-artifacts";
const example = path.resolve(__dirname, "../../data/profiles/captif/20211011_aylesbury_dec_station_0.dat");

async function main() {
  const started = Date.now();
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
      "--disable-background-networking", "--disable-component-update", "--disable-sync"],
  });
  const page = await browser.newPage({ viewport: { width: 1366, height: 900 } });
  const errors = [];
  // With WETGRIP_KEY the server wants a key: the dashboard must ask for it.
  // Until signed in, the 401s it gets are expected console noise.
  const key = process.env.WETGRIP_KEY;
  let signedIn = !key;
  page.on("console", (m) => {
    if (m.type() === "error" && (signedIn || !/401/.test(m.text()))) errors.push(`console: ${m.text()}`);
  });
  page.on("pageerror", (e) => errors.push(`page: ${e}`));
  const shot = (name) => page.screenshot({ path: path.join(out, `${name}.png`), fullPage: true });

  await page.goto(`${base}/`);
  if (key) {
    await page.waitForSelector("#key-form");
    await shot("00-sign-in");
    await page.fill("#api-key", "wg_not_a_key");
    await page.click('#key-form button[type="submit"]');
    await page.waitForSelector("#error:not([hidden])");
    const why = await page.textContent("#error");
    if (!/not valid/.test(why)) throw new Error(`a wrong key should say so: ${why}`);
    await page.fill("#api-key", key);
    await page.click('#key-form button[type="submit"]');
    signedIn = true;
  }
  await page.waitForSelector("#jobs");
  await shot("01-jobs");

  // Upload the example profile through the form's file picker.
  await page.goto(`${base}/#/profiles`);
  await page.waitForSelector("#profile-form");
  await page.setInputFiles('#profile-form input[name="file"]', example);
  await page.fill('#profile-form input[name="name"]', "browser upload");
  await page.fill('#profile-form input[name="crop_start_mm"]', "62.32");
  await page.fill('#profile-form input[name="crop_end_mm"]', "1870.388");
  await page.fill('#profile-form input[name="spike_alpha"]', "6");
  await page.click('#profile-form button[type="submit"]');
  await page.waitForURL(/#\/profiles\/[0-9a-f-]{36}$/);
  const profileId = page.url().split("/").pop();
  await page.waitForSelector("text=MPD");
  const mpd = await page.textContent("dl");
  if (!/3\.27\d\d mm/.test(mpd)) throw new Error(`unexpected MPD on the profile page: ${mpd}`);
  await page.waitForFunction(() => [...document.querySelectorAll(".plots img")].every((i) => i.complete && i.naturalWidth > 0));
  await shot("02-profile");

  // Submit a small survey job with the form.
  await page.goto(`${base}/#/new`);
  await page.waitForSelector("#job-form");
  await page.selectOption('#job-form select[name="profile"]', profileId);
  await page.fill('#job-form input[name="velocities_m_s"]', "1,10");
  await page.fill('#job-form input[name="elements"]', "300");
  await page.fill('#job-form input[name="spacing_um"]', "10");
  await page.fill('#job-form input[name="slide_mm"]', "0.5");
  await page.fill('#job-form input[name="patches"]', "2");
  await page.fill('#job-form input[name="segment_m"]', "0.6");
  await page.fill('#job-form input[name="start_chainage_m"]', "100");
  await page.fill('#job-form input[name="mu_threshold"]', "0.5");
  await page.click('#job-form button[type="submit"]');
  await page.waitForURL(/#\/jobs\/[0-9a-f-]{36}$/);
  const jobId = page.url().split("/").pop();

  // Watch it finish in the live list (statusInfo over server-sent events).
  await page.goto(`${base}/#/jobs`);
  try {
    await page.waitForSelector(`tr[data-job="${jobId}"] [data-status="successful"]`, { timeout: 120000 });
  } catch (e) {
    await shot("03-jobs-timeout");
    const row = await page.evaluate((id) => document.querySelector(`tr[data-job="${id}"]`)?.outerHTML, jobId);
    throw new Error(`the job did not show as successful in the list: ${row}; ${e}`);
  }
  await shot("03-jobs-done");

  // The job page opens with its results table (one row per velocity, mu
  // with its interval), the segments table (4 segments x 2 velocities: the
  // 8 mm rest of the 1.808 m line is a short fourth one), then the six
  // plots: the road, the spread and the four of a patch.
  await page.click(`tr[data-job="${jobId}"] a`);
  await page.waitForSelector("#results-table");
  const rows = await page.$$eval("#results-table tbody tr", (r) => r.map((x) => x.textContent));
  if (rows.length !== 2 || !rows.every((t) => /\[-?\d+\.\d+, -?\d+\.\d+\]/.test(t))) throw new Error(`results table: ${rows}`);
  const segs = await page.$$eval("#segments-table tbody tr", (r) => r.length);
  if (segs !== 8) throw new Error(`segments table has ${segs} rows, expected 8`);
  await page.waitForSelector("#plots img");
  await page.waitForFunction(() => {
    const imgs = [...document.querySelectorAll("#plots img")];
    return imgs.length === 6 && imgs.every((i) => i.complete && i.naturalWidth > 0);
  }, null, { timeout: 60000 });
  await shot("04-job");

  await browser.close();
  if (errors.length) throw new Error(`console errors:\n${errors.join("\n")}`);
  console.log(`browser test passed in ${((Date.now() - started) / 1000).toFixed(1)} s: profile ${profileId}, job ${jobId}; screenshots in ${out}`);
}

main().catch((e) => {
  console.error(e);
  process.exit(1);
});
