// The ground-station page's own model (the <script id="model"> of aerolearn/daemon/view.html)
// fed by the daemon's WebSocket, as a browser would feed it. Prints one JSON line per
// message: the page's header readout; at close, its authority segments and outcomes.
// Usage: node --experimental-websocket view_client.mjs PAGE_URL  (fetches the page itself)
import vm from "node:vm";

const pageUrl = process.argv[2];
const html = await (await fetch(pageUrl)).text();
const match = html.match(/<script id="model">([\s\S]*?)<\/script>/);
if (!match) { console.error("no model script in the page"); process.exit(3); }
const ctx = { module: { exports: {} } };
vm.runInNewContext(match[1], ctx);
const page = ctx.module.exports;
const model = page.newModel();

const ws = new WebSocket(pageUrl.replace(/^http/, "ws") + "ws");
ws.onopen = () => console.log(JSON.stringify({ open: true }));
ws.onmessage = (ev) => {
  const msg = JSON.parse(ev.data);
  page.applyMessage(model, msg);
  console.log(JSON.stringify({ type: msg.type, readout: page.readout(model) }));
};
ws.onclose = () => {
  console.log(JSON.stringify({ closed: true, segments: page.authSegments(model),
                               outcomes: [...model.outcomes.values()] }));
  process.exit(0);
};
ws.onerror = (e) => { console.error("websocket error", e.message || e); process.exit(4); };
