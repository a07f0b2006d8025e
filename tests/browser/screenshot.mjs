// Open a page in Debian's headless Chromium and save a screenshot once it has drawn.
//   node tests/browser/screenshot.mjs URL OUT.png [SETTLE_SECONDS] [WIDTH] [HEIGHT]
// The Rerun web viewer draws with WebGL; headless Chromium has no GPU, so SwiftShader (software
// WebGL) stands in, and the viewer needs tens of seconds to load its wasm and the data.
import { chromium } from "playwright-core";

const [url, out, settle = "40", width = "1600", height = "1000"] = process.argv.slice(2);
if (!url || !out) {
  console.error("usage: node screenshot.mjs URL OUT.png [SETTLE_SECONDS] [WIDTH] [HEIGHT]");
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
  await page.screenshot({ path: out });
  console.log(`screenshot: ${out}`);
} finally {
  await browser.close();
}
