// Opens the served Rerun web viewer in headless Debian Chromium, lets it
// stream for a while, and writes a screenshot.
//
// Usage: node screenshot.js URL OUT.png [SECONDS] [START_TIMEOUT_SECONDS]
//
// The viewer starts in three steps: the page loads, its 40 MB WebAssembly
// module is fetched and compiled, then the app creates its WebGL renderer
// (SwiftShader, on the CPU) and shows its canvas. On a loaded two-core
// machine the last two take minutes, so the start gets its own, generous
// limit (default 300 s); SECONDS of streaming are counted from the start.
//
// Every request to a host other than 127.0.0.1 / localhost is blocked (and
// counted). On success the script prints one JSON line: requests made to the
// web viewer and to the gRPC proxy, requests blocked, console errors, and
// how long each start-up step took. On failure it says which step it was
// stuck in, what the page showed, the last console lines, and writes what
// the page looked like next to OUT.png (OUT.png's name with `-failed`).
const { chromium } = require("playwright-core");

async function main() {
  const [url, out, seconds = "12", startTimeout = "300"] = process.argv.slice(2);
  if (!url || !out) {
    throw new Error("usage: node screenshot.js URL OUT.png [SECONDS] [START_TIMEOUT_SECONDS]");
  }
  const t0 = Date.now();
  const since = () => Date.now() - t0;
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
  try {
    await shoot(browser, url, out, Number(seconds), 1000 * Number(startTimeout), since);
  } finally {
    await browser.close();
  }
}

async function shoot(browser, url, out, seconds, limit, since) {
  const page = await browser.newPage({ viewport: { width: 1600, height: 1000 } });
  const seen = { viewer: 0, proxy: 0, blocked: [], errors: [], ms: {} };
  const consoleTail = [];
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
    const text = m.text();
    if (m.type() === "error") seen.errors.push(text.slice(0, 300));
    // index.html says this once the module is compiled and instantiated.
    if (text.startsWith("Wasm loaded") && seen.ms.wasm === undefined) seen.ms.wasm = since();
    consoleTail.push(`[${m.type()} ${(since() / 1000).toFixed(1)} s] ${text.slice(0, 300)}`);
    if (consoleTail.length > 20) consoleTail.shift();
  });
  const step = async (name, action) => {
    try {
      await action();
      seen.ms[name] = since();
    } catch (e) {
      const shown = await page
        .evaluate(() => document.getElementById("center_text")?.innerText ?? "")
        .catch(() => "(the page could not be read)");
      const failed = out.replace(/\.png$/, "") + "-failed.png";
      await page.screenshot({ path: failed }).catch(() => {});
      throw new Error(
        `the web viewer did not get past "${name}" in ${(since() / 1000).toFixed(0)} s ` +
          `(steps done, ms since launch: ${JSON.stringify(seen.ms)}).\n` +
          `The page showed: ${JSON.stringify(shown.trim())}\n` +
          `Last console lines:\n  ${consoleTail.join("\n  ") || "(none)"}\n` +
          `Requests: ${seen.viewer} to the viewer, ${seen.proxy} to the proxy; ` +
          `the page as it was: ${failed}\n${e.message}`,
      );
    }
  };
  await step("page load", () => page.goto(url, { waitUntil: "load", timeout: limit }));
  // The canvas stays hidden until the app has started (index.html's
  // on_app_started); a crash removes it and shows the panic instead.
  await step("app start", () =>
    page.waitForSelector("#the_canvas_id", { state: "visible", timeout: Math.max(limit - since(), 1000) }),
  );
  await page.waitForTimeout(1000 * seconds);
  await page.screenshot({ path: out });
  console.log(JSON.stringify(seen));
}

main().catch((e) => {
  console.error(e.stack || String(e));
  process.exit(1);
});
