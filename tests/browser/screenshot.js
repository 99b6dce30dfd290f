// Opens the served Rerun web viewer in headless Debian Chromium, lets it
// stream for a while, and writes a screenshot.
//
// Usage: node screenshot.js URL OUT.png [SECONDS]
//
// Every request to a host other than 127.0.0.1 / localhost is blocked (and
// counted); the script prints one JSON line: requests made to the web
// viewer and to the gRPC proxy, requests blocked, console errors.
const { chromium } = require("playwright-core");

async function main() {
  const [url, out, seconds = "12"] = process.argv.slice(2);
  if (!url || !out) throw new Error("usage: node screenshot.js URL OUT.png [SECONDS]");
  const browser = await chromium.launch({
    executablePath: process.env.SELFSENSE_CHROMIUM || "/usr/bin/chromium",
    headless: true,
    args: [
      "--no-sandbox",
      "--use-gl=angle",
      "--use-angle=swiftshader",
      "--enable-unsafe-swiftshader",
      "--ignore-gpu-blocklist",
    ],
  });
  const page = await browser.newPage({ viewport: { width: 1600, height: 1000 } });
  const seen = { viewer: 0, proxy: 0, blocked: [], errors: [] };
  await page.route("**/*", (route) => {
    const host = new URL(route.request().url()).hostname;
    if (host === "127.0.0.1" || host === "localhost") return route.continue();
    seen.blocked.push(route.request().url());
    return route.abort();
  });
  page.on("request", (r) => {
    if (r.url().includes("/proxy") || r.url().includes(":9876")) seen.proxy += 1;
    else seen.viewer += 1;
  });
  page.on("console", (m) => {
    if (m.type() === "error") seen.errors.push(m.text().slice(0, 300));
  });
  await page.goto(url, { waitUntil: "load", timeout: 60000 });
  await page.waitForSelector("canvas", { timeout: 60000 });
  await page.waitForTimeout(1000 * Number(seconds));
  await page.screenshot({ path: out });
  await browser.close();
  console.log(JSON.stringify(seen));
}

main().catch((e) => {
  console.error(e.stack || String(e));
  process.exit(1);
});
