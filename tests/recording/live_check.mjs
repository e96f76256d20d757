// Opens a live run in Lichtblick's web build (headless Chromium) the way a user does:
// ?ds=foxglove-websocket&ds.url=WS (the viewer retries until the server is up, so the
// caller may start the run once this prints "layout imported"), imports a layout (Layouts > Import from file…, the OS
// file dialog stood in for by a stub), waits until the Log panel shows --until (or
// --timeout s), then reads the Problems and Topics tabs and screenshots the page and
// every panel. Writes summary.json in --out.
//
// usage: node live_check.mjs --app DIR --ws ws://127.0.0.1:PORT --layout L.json --out DIR
//        [--until "formation switch to column"] [--timeout 90] [--chromium /usr/bin/chromium]
import fs from "node:fs";
import fsp from "node:fs/promises";
import http from "node:http";
import path from "node:path";
import { chromium } from "playwright-core";

const a = { chromium: "/usr/bin/chromium", timeout: 90, until: "" };
for (let i = 2; i < process.argv.length; i += 2) a[process.argv[i].replace(/^--/, "")] = process.argv[i + 1];
await fsp.mkdir(a.out, { recursive: true });
const summary = { ok: false, steps: [], problemsFound: [], pageErrors: [], panels: {}, problemsTab: [], topicsTab: [], logSeenUntil: false };
const watchdog = setTimeout(() => { console.error("watchdog"); process.exit(2); }, (Number(a.timeout) + 300) * 1000);

const MIME = { ".html": "text/html", ".js": "text/javascript", ".css": "text/css", ".json": "application/json", ".wasm": "application/wasm", ".svg": "image/svg+xml", ".png": "image/png", ".woff2": "font/woff2", ".ttf": "font/ttf" };
const server = http.createServer(async (req, res) => {
  let file = path.join(a.app, path.normalize(decodeURIComponent(new URL(req.url, "http://x").pathname)).replace(/^(\.\.[/\\])+/, ""));
  try { if ((await fsp.stat(file)).isDirectory()) file = path.join(file, "index.html"); } catch { file = path.join(a.app, "index.html"); }
  res.writeHead(200, { "Content-Type": MIME[path.extname(file)] ?? "application/octet-stream", "Cache-Control": "no-store" });
  fs.createReadStream(file).on("error", () => res.destroy()).pipe(res);
});
await new Promise((r) => server.listen(0, "127.0.0.1", r));
const base = `http://127.0.0.1:${server.address().port}`;
const browser = await chromium.launch({ executablePath: a.chromium, headless: true, args: ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist", "--disable-dev-shm-usage"] });
const context = await browser.newContext({ viewport: { width: 1600, height: 1000 }, deviceScaleFactor: 1 });
const layoutText = await fsp.readFile(a.layout, "utf8");
await context.addInitScript((t) => {
  window.showOpenFilePicker = async () => [{ kind: "file", name: "layout.json", getFile: async () => new File([t], "layout.json", { type: "application/json" }) }];
}, layoutText);
const page = await context.newPage();
// a live page renders every frame it receives; on two busy cores a click can wait long for
// the main thread: every action gets the screenshots' bound, not playwright's 30 s
page.setDefaultTimeout(90000);
page.on("pageerror", (e) => summary.pageErrors.push(String(e).slice(0, 1000)));
const panels = page.locator('[data-testid^="panel-mouseenter-container"]');
const panelIdList = () => panels.evaluateAll((els) => els.map((e) => (e.getAttribute("data-testid") ?? "").replace("panel-mouseenter-container", "").trim()));
const step = (s) => { console.log(s); summary.steps.push(s); };
try {
  await page.goto(`${base}/?ds=foxglove-websocket&ds.url=${encodeURIComponent(a.ws)}`, { waitUntil: "load" });
  await page.getByText("Layouts", { exact: true }).first().waitFor({ timeout: 60000 });
  step("app loaded, connecting to " + a.ws);
  await page.waitForTimeout(3000);
  await page.getByText("Layouts", { exact: true }).first().click();
  await page.getByText("Import from file…", { exact: true }).first().click();
  const discard = page.getByRole("button", { name: /discard/i });
  if (await discard.isVisible({ timeout: 1500 }).catch(() => false)) await discard.click();
  const want = Object.keys(JSON.parse(layoutText).configById);
  for (let i = 0; i < 40; i++) {
    await page.waitForTimeout(500);
    const ids = await panels.evaluateAll((els) => els.map((e) => (e.getAttribute("data-testid") ?? "").replace("panel-mouseenter-container", "").trim()));
    if (want.every((w) => ids.includes(w))) break;
    if (i === 39) throw new Error(`layout did not take effect: ${JSON.stringify(ids)}`);
  }
  step("layout imported");
  await page.getByText("Panel", { exact: true }).first().click().catch(() => {});
  const log = page.locator('[data-testid^="panel-mouseenter-container RosOut!"]').first();
  const t0 = Date.now();
  while (Date.now() - t0 < Number(a.timeout) * 1000) {
    await page.waitForTimeout(1000);
    if (a.until && (await log.innerText().catch(() => "")).includes(a.until)) { summary.logSeenUntil = true; break; }
  }
  step(`log ${summary.logSeenUntil ? "shows" : "does not show"} "${a.until}" after ${Math.round((Date.now() - t0) / 1000)} s`);
  await page.waitForTimeout(1500);
  await page.screenshot({ path: path.join(a.out, "live-full.png"), timeout: 90000 }).catch((e) => summary.problemsFound.push(`live-full: ${e}`));
  for (const [i, id] of (await panelIdList()).entries()) summary.panels[id] = (await panels.nth(i).innerText().catch(() => "")).slice(0, 4000);
  const panelLines = new Set(Object.values(summary.panels).flatMap((t) => t.split("\n")));
  const sidebar = async () => (await page.locator("body").innerText()).split("\n").map((l) => l.trim()).filter((l) => l && !panelLines.has(l) && !l.startsWith("["));  // "[ INFO]...": a log line that came since
  await page.getByRole("tab", { name: /Problems/ }).first().click();
  await page.waitForTimeout(1000);
  summary.problemsTab = (await sidebar()).filter((l) => /error|expected|unsupported|missing|channel|schema|failed|connection|lost/i.test(l));
  await page.screenshot({ path: path.join(a.out, "live-problems-tab.png"), timeout: 90000 }).catch((e) => summary.problemsFound.push(`problems tab: ${e}`));
  await page.getByRole("tab", { name: /Topics/ }).first().click();
  await page.waitForTimeout(1000);
  summary.topicsTab = (await sidebar()).filter((l) => /^\/[A-Za-z]/.test(l));
  await page.screenshot({ path: path.join(a.out, "live-topics-tab.png"), timeout: 90000 }).catch((e) => summary.problemsFound.push(`topics tab: ${e}`));
  await page.getByText("Panel", { exact: true }).first().click().catch(() => {});
  const n = await panels.count();
  for (let i = 0; i < n; i++) {
    const c = panels.nth(i);
    const id = ((await c.getAttribute("data-testid")) ?? "").replace("panel-mouseenter-container", "").trim();
    summary.panels[id] = (await c.innerText().catch(() => "")).slice(0, 4000);
    await c.screenshot({ path: path.join(a.out, `live-${id.replace(/[^A-Za-z0-9_-]+/g, "_")}.png`), timeout: 90000 }).catch((e) => summary.problemsFound.push(`${id}: ${e}`));
  }
  summary.ok = true;
} catch (e) {
  summary.fatal = String(e).slice(0, 3000);
  await page.screenshot({ path: path.join(a.out, "live-failure.png") }).catch(() => {});
} finally {
  await fsp.writeFile(path.join(a.out, "summary.json"), JSON.stringify(summary, null, 2));
  await browser.close().catch(() => {});
  server.close();
  clearTimeout(watchdog);
}
process.exit(summary.ok ? 0 : 1);
