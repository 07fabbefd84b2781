// The ground-station page, fetched from the daemon and run as it is (both of its scripts:
// the model and the drawing code, its own connect() on the daemon's WebSocket) in Node,
// with a small stand-in for the DOM and the canvas (no browser here). After each message
// it draws a frame, as the browser's requestAnimationFrame would, and prints one JSON line:
// what the page's header then shows, and the model's readout. At close: the authority
// segments and outcomes the page holds.
// Usage: node --experimental-websocket view_client.mjs PAGE_URL
import vm from "node:vm";

const pageUrl = new URL(process.argv[2]);
const html = await (await fetch(pageUrl)).text();
const scripts = [...html.matchAll(/<script(?: id="model")?>([\s\S]*?)<\/script>/g)].map((m) => m[1]);
if (scripts.length !== 2) { console.error(`expected 2 scripts, found ${scripts.length}`); process.exit(3); }

// A canvas context that accepts every drawing call (what is drawn is not checked here).
const context = () => new Proxy({}, { get: (t, k) => (k in t ? t[k] : () => undefined), set: (t, k, v) => { t[k] = v; return true; } });
const elements = {};
function element(id) {
  if (!elements[id]) {
    const classes = new Set();
    elements[id] = { id, width: 400, height: 200, textContent: "", innerHTML: "", style: {},
      classList: { add: (c) => classes.add(c), remove: (c) => classes.delete(c),
                   toggle: (c, on) => (on ? classes.add(c) : classes.delete(c)), has: (c) => classes.has(c) },
      getContext: context };
  }
  return elements[id];
}
let drawFrame = null;
let socket = null;
class PageSocket extends WebSocket {  // the page's own socket, remembered to print after it
  constructor(url) { super(url); socket = this; }
}
const ctx = vm.createContext({
  document: { getElementById: element, documentElement: {} },
  getComputedStyle: () => ({ getPropertyValue: () => "#888" }),
  location: { protocol: pageUrl.protocol, host: pageUrl.host },
  WebSocket: PageSocket, setTimeout: () => 0, requestAnimationFrame: (f) => { drawFrame = f; },
  console, JSON, Math, Array, String, Map, Object, Number,
});
for (const code of scripts) vm.runInContext(code, ctx);
vm.runInContext("globalThis.page = { model, readout, authSegments }", ctx);

const shown = () => ({
  uncertainty: element("uncertainty").textContent, authority: element("authority").textContent,
  episode: element("episode").textContent, leds: (element("leds").innerHTML.match(/led on/g) || []).length,
  buzzer: element("buzzer").classList.has("on"), outcomes: (element("outcomes").innerHTML.match(/<tr>/g) || []).length,
});
const pageOnMessage = socket.onmessage;
socket.onmessage = (ev) => {
  pageOnMessage(ev);
  drawFrame();  // one animation frame: the page draws what it has
  console.log(JSON.stringify({ type: JSON.parse(ev.data).type, readout: ctx.page.readout(ctx.page.model), shown: shown() }));
};
socket.addEventListener("open", () => console.log(JSON.stringify({ open: true })));
socket.addEventListener("close", () => {
  console.log(JSON.stringify({ closed: true, segments: ctx.page.authSegments(ctx.page.model),
                               outcomes: [...ctx.page.model.outcomes.values()] }));
  process.exit(0);
});
