// The ground-station page in a real headless Chromium (@sparticuz/chromium, driven by
// puppeteer-core): opens PAGE_URL and, until the daemon closes the page's WebSocket,
// samples inside an animation frame - right after the page's own frame() has drawn - what
// the page shows (header text, LEDs, buzzer, outcomes table) together with the model's
// readout of the newest tick, one JSON line per sample. With --screenshot PATH it saves a
// PNG of the whole page once a policy is flying (uncertainty measured), the table holds
// --after N outcomes and the episode is --min-ep-s S old.
// Usage: node view_page.mjs PAGE_URL [--screenshot PATH] [--after N] [--min-ep-s S] [--timeout-s S]
// Exit 0 when the page saw its socket open and close, 3 without a browser, 4 on timeout.
import chromium from "@sparticuz/chromium";
import puppeteer from "puppeteer-core";

const argv = process.argv.slice(2);
const opt = (name, dflt) => { const i = argv.indexOf(name); return i < 0 ? dflt : argv[i + 1]; };
const url = argv[0];
const shotPath = opt("--screenshot", null);
const shotAfter = Number(opt("--after", "1"));
const shotEpS = Number(opt("--min-ep-s", "0"));
const timeoutMs = 1000 * Number(opt("--timeout-s", "120"));
const out = (obj) => console.log(JSON.stringify(obj));

// Runs in the page, inside requestAnimationFrame: frame() was registered before this
// callback, so it has drawn the newest message and no message can arrive in between.
const SAMPLE = () => new Promise((resolve) => requestAnimationFrame(() => {
  const $ = (id) => document.getElementById(id);
  const rows = [...$("outcomes").querySelectorAll("tr")].map((tr) =>
    [...tr.querySelectorAll("td")].map((td) => td.textContent));
  resolve({
    conn: $("conn").classList.contains("on"),
    readout: readout(model),  // eslint-disable-line no-undef
    shown: { uncertainty: $("uncertainty").textContent, authority: $("authority").textContent,
             episode: $("episode").textContent, leds: $("leds").querySelectorAll(".led.on").length,
             n_leds: $("leds").querySelectorAll(".led").length,
             buzzer: $("buzzer").classList.contains("on"), outcomes: rows },
  });
}));

let browser;
try {
  browser = await puppeteer.launch({ executablePath: await chromium.executablePath(),
                                     args: chromium.args, headless: "shell",
                                     defaultViewport: { width: 1440, height: 520 } });
} catch (exc) {
  console.error(`no browser: ${exc.message.split("\n")[0]}`);
  process.exit(3);
}
const timer = setTimeout(() => { console.error("timeout"); process.exit(4); }, timeoutMs);
try {
  const page = await browser.newPage();
  page.on("pageerror", (err) => out({ error: String(err.message || err) }));
  page.on("console", (msg) => { if (msg.type() === "error") out({ error: msg.text() }); });
  await page.goto(url, { waitUntil: "load" });
  out({ user_agent: await browser.userAgent() });
  let opened = false, shot = shotPath === null;
  for (;;) {
    const s = await page.evaluate(SAMPLE);
    if (!s.conn && opened) {  // the daemon closed the socket: the session is over
      out({ closed: true, outcomes: s.shown.outcomes });
      break;
    }
    if (s.conn && !opened) { opened = true; out({ open: true }); }
    if (s.readout) out({ readout: s.readout, shown: s.shown });
    if (!shot && s.readout && s.readout.u !== null && s.shown.outcomes.length >= shotAfter
        && s.readout.ep_t_s >= shotEpS) {
      await page.screenshot({ path: shotPath, fullPage: true });
      shot = true;
      out({ shot: shotPath, readout: s.readout });
    }
    await new Promise((r) => setTimeout(r, 20));
  }
} finally {
  clearTimeout(timer);
  await browser.close();
}
