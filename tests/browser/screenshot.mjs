// Open a page in Debian's headless Chromium and save a screenshot once it has drawn.
//   node tests/browser/screenshot.mjs URL OUT.png [SETTLE_SECONDS] [WIDTH] [HEIGHT] [EVERY_SECONDS UNTIL_SECONDS]
// The Rerun web viewer draws with WebGL; headless Chromium has no GPU, so SwiftShader (software
// WebGL) stands in, and the viewer needs tens of seconds to load its wasm and the data (minutes
// on a busy machine). With EVERY_SECONDS, it goes on replacing OUT.png with a new screenshot
// that often until UNTIL_SECONDS after the first, printing a line for each: a caller that
// watches the lines stops it once the page shows what it waits for.
import { renameSync } from "node:fs";
import { chromium } from "playwright-core";

const [url, out, settle = "40", width = "1600", height = "1000", every = "0", until = "0"] = process.argv.slice(2);
if (!url || !out) {
  console.error("usage: node screenshot.mjs URL OUT.png [SETTLE_SECONDS] [WIDTH] [HEIGHT] [EVERY_SECONDS UNTIL_SECONDS]");
  process.exit(2);
}
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  args: ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist", "--no-sandbox"],
});
try {
  const page = await browser.newPage({ viewport: { width: Number(width), height: Number(height) } });
  page.on("pageerror", (err) => console.error(`page error: ${err.message}`));
  await page.goto(url, { waitUntil: "load", timeout: 120_000 });
  await page.waitForSelector("canvas", { timeout: 120_000 });
  await page.waitForTimeout(Number(settle) * 1000);
  const shoot = async () => {
    await page.screenshot({ path: `${out}.part.png` });
    renameSync(`${out}.part.png`, out); // whole or absent, for a caller reading it meanwhile
    console.log(`screenshot: ${out}`);
  };
  await shoot();
  const first = Date.now();
  while (Number(every) > 0 && (Date.now() - first) / 1000 + Number(every) <= Number(until)) {
    await page.waitForTimeout(Number(every) * 1000);
    await shoot();
  }
} finally {
  await browser.close();
}
