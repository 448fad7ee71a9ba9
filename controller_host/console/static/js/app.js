// The console page: one WebSocket of coalesced deltas -> one store -> every view.
import { wsUrl, get } from "./api.js";
import { MapView } from "./map.js";
import { renderTree } from "./tree.js";
import { renderTable } from "./table.js";
import { TeachPanel } from "./teach.js";
import { LibraryPanel } from "./library.js";

export const store = {
  robots: {}, controllers: {}, hierarchy: null, world: null, stats: {},
  events: [], clockOffset: 0, frames: 0, lastFrame: 0, librarySeq: 0,
  selection: null,  // {kind: "robot"|"controller", id}
};

const $ = (sel) => document.querySelector(sel);
const listeners = [];
export const onUpdate = (fn) => listeners.push(fn);

export function toast(message, kind = "error") {
  const el = $("#toast");
  el.textContent = message;
  el.className = `toast ${kind}`;
  clearTimeout(toast.timer);
  toast.timer = setTimeout(() => el.classList.add("hidden"), kind === "error" ? 9000 : 3000);
}

export function serverNow() { return Date.now() / 1000 + store.clockOffset; }

export function select(kind, id) {
  store.selection = id ? { kind, id } : null;
  renderSelection();
  schedule({ frame: {}, libChanged: false, selection: true });  // redraw with the selection
  for (const fn of listeners) fn({ selection: true });
}

function apply(frame) {
  store.clockOffset = frame.now - Date.now() / 1000;
  store.frames += 1;
  store.lastFrame = Date.now();
  if (frame.full) { store.robots = {}; store.controllers = {}; }
  Object.assign(store.robots, frame.robots || {});
  Object.assign(store.controllers, frame.controllers || {});
  for (const id of (frame.removed && frame.removed.robots) || []) delete store.robots[id];
  for (const id of (frame.removed && frame.removed.controllers) || []) delete store.controllers[id];
  if (frame.hierarchy) store.hierarchy = frame.hierarchy;
  if (frame.world) store.world = frame.world;
  if (frame.stats) store.stats = frame.stats;
  if (frame.events) {
    store.events.push(...frame.events);
    store.events = store.events.slice(-100);
  }
  const libChanged = frame.library_seq !== undefined && frame.library_seq !== store.librarySeq;
  if (libChanged) store.librarySeq = frame.library_seq;
  return { frame, libChanged };
}

function connect() {
  const ws = new WebSocket(wsUrl());
  const conn = $("#conn");
  ws.onopen = () => { conn.textContent = "live"; conn.className = "conn on"; };
  ws.onclose = () => {
    conn.textContent = "reconnecting…"; conn.className = "conn off";
    setTimeout(connect, 1000);
  };
  ws.onmessage = (ev) => {
    const change = apply(JSON.parse(ev.data));
    window.__consoleFrames = store.frames;  // read by the browser tests and the benchmark
    if (window.__onFrame) window.__onFrame(change.frame);
    schedule(change);
  };
}

let pending = null;
function schedule(change) {
  // render at most once per animation frame, whatever the push rate
  const first = pending === null;
  pending = pending || { libChanged: false, events: false, selection: false };
  pending.libChanged ||= change.libChanged;
  pending.selection ||= change.selection === true;
  pending.events ||= !!change.frame.events;
  if (first) requestAnimationFrame(() => { const p = pending; pending = null; render(p); });
}

const map = new MapView($("#map"), (id) => select("robot", id));

// the map follows every frame; the tree and the table are text for people: a few times a
// second is enough, and rebuilding them on every frame of a 100-robot fleet costs the page
// more than the frames themselves (a selection change shows at once)
const slow = { tree: 0, table: 0 };
function render(p) {
  map.draw(store);
  const now = performance.now();
  const selChanged = p.selection === true;
  if (selChanged || now - slow.tree > 500) { renderTree($("#tree"), store, select); slow.tree = now; }
  if (selChanged || now - slow.table > 250) { renderTable($("#robots tbody"), store, select); slow.table = now; }
  renderStats();
  renderSelection();
  if (p.events) renderEvents();
  for (const fn of listeners) fn({ ...p, selection: false });  // select() told them already
}

function chip(label, value, title = "") {
  return `<span class="stat" title="${title}"><b>${value}</b> ${label}</span>`;
}

function renderStats() {
  const s = store.stats || {};
  const robots = Object.values(store.robots);
  const live = robots.filter((r) => r.alive).length;
  const allocated = robots.filter((r) => r.alive && r.controller).length;
  const rejects = s.rejects || {};
  const byReason = Object.entries(rejects)
    .map(([k, v]) => `${k}: ${typeof v === "object" ? JSON.stringify(v) : v}`).join(", ");
  const ore = store.world ? store.world.ore.map((o) => o.toFixed(1)).join(" / ") : "–";
  $("#stats").innerHTML = [
    chip("live", `${live}`, "robots with a liveliness token"),
    chip("roster", s.roster ?? "–", "agents in the host's roster"),
    chip("allocated", `${allocated}`, "robots placed in the hierarchy"),
    chip("rescales", s.rescales ?? "–"),
    chip("host tick", s.tick ?? "–"),
    chip("rejects", s.rejects_total ?? "–", byReason || "no rejected messages"),
    chip("ore", ore, "ore mined per team"),
  ].join("");
  $("#stats").dataset.rejects = byReason;
  const info = $("#map-info");
  info.textContent = store.world ? `tick ${store.world.tick} · ${store.world.robots.ids.length} robots · ${store.world.archers.x.length} archers · ${store.world.deposits.length} deposits` : "no snapshot yet";
  $("#robots-info").textContent = `${live} live · ${allocated} allocated`;
}

function renderSelection() {
  const el = $("#selection");
  const sel = store.selection;
  if (!sel) {
    el.innerHTML = `<span class="muted">Click a robot on the map, in the table or in the tree to select it; click a controller in the tree.</span>`;
    return;
  }
  if (sel.kind === "robot") {
    const r = store.robots[sel.id];
    if (!r) { el.innerHTML = `<b>${sel.id}</b> <span class="muted">(gone)</span>`; return; }
    el.innerHTML = `<div class="sel-title"><span class="dot type-${r.type}"></span><b>${r.id}</b> <span class="muted">${r.type}${r.team !== null ? " · team " + r.team : ""}</span>
      <button class="link" id="sel-clear" title="clear the selection">×</button></div>
      <div class="sel-body">runs <code>${(r.stack || []).join(" › ") || "nothing"}</code> ${r.version ? `<span class="ver">v${r.version}</span>` : ""}
      · ${r.status} · under <code>${r.controller || "no controller"}</code></div>`;
  } else {
    const c = store.controllers[sel.id];
    el.innerHTML = `<div class="sel-title"><span class="dot cdot"></span><b>${sel.id}</b> <span class="muted">controller</span>
      <button class="link" id="sel-clear" title="clear the selection">×</button></div>
      <div class="sel-body">state <code>${c ? (c.stack || []).join(" › ") : "?"}</code></div>`;
  }
  el.querySelector("#sel-clear").onclick = () => select(null, null);
}

function renderEvents() {
  const el = $("#events");
  el.innerHTML = store.events.slice(-12).reverse().map((e) => {
    const d = e.data || {};
    const extra = [d.state && `state ${d.state}`, d.samples !== undefined && `${Array.isArray(d.samples) ? d.samples.length : d.samples} samples`,
      d.version && `v${d.version}`, d.name].filter(Boolean).join(" · ");
    const t = e.ts ? new Date(e.ts * 1000).toLocaleTimeString() : "";
    return `<li><span class="muted small">${t}</span> <code>${e.sid}</code> <b>${e.kind}</b> <span class="muted">${extra}</span></li>`;
  }).join("") || `<li class="muted">none yet</li>`;
}

for (const b of document.querySelectorAll(".tab")) {
  b.onclick = () => showTab(b.dataset.tab);
}
export function showTab(name) {
  for (const b of document.querySelectorAll(".tab")) b.classList.toggle("active", b.dataset.tab === name);
  for (const t of document.querySelectorAll(".tab-body")) t.classList.toggle("hidden", t.id !== `tab-${name}`);
  for (const fn of listeners) fn({ tab: name });
}

const teach = new TeachPanel($("#teach"), store, { toast, onUpdate, showTab });
const library = new LibraryPanel($("#library"), store, { toast, onUpdate });
window.__console = { store, teach, library, select, showTab, map };

get("/api/stats").then((s) => {
  $("#fleet-name").textContent = `fleet ${s.host.fleet || "?"}`;
}).catch((e) => toast(e.message));
setInterval(() => {  // ages tick even when nothing changes
  if (Date.now() - store.lastFrame > 3000) { $("#conn").textContent = "stale"; $("#conn").className = "conn off"; }
  renderTable($("#robots tbody"), store, select);
}, 1000);
connect();
