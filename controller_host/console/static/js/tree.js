// The scaled hierarchy as a tree: controllers (state path, features by label), agents, unallocated.
const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);
const fmt = (v) => (typeof v === "number" ? (Math.abs(v) >= 1e5 ? v.toExponential(1) : +v.toFixed(2)) : v);

let lastKey = "";

export function renderTree(el, store, select) {
  const h = store.hierarchy;
  const sel = store.selection ? `${store.selection.kind}:${store.selection.id}` : "";
  // re-render only when something shown changed (keeps clicks and scrolling stable)
  const ctrlKey = Object.values(store.controllers).map((c) => c.id + c.stack.join("/") + JSON.stringify(c.features)).join("|");
  const robKey = Object.values(store.robots).map((r) => r.id + r.alive + r.controller + (r.stack[0] || "") + r.status).join("|");
  const key = `${h ? h.version : -1}#${ctrlKey}#${robKey}#${sel}`;
  if (key === lastKey) return;
  lastKey = key;
  if (!h || !h.root) {
    el.innerHTML = `<p class="muted">${h ? "the hierarchy cannot be formed with the robots live now" : "waiting for the host's hierarchy…"}</p>` + unallocated(store, new Set(), sel);
    bind(el, select);
    return;
  }
  const placed = new Set();
  el.innerHTML = `<div class="muted small">hierarchy v${h.version}</div>` + node(h.root, store, placed, sel) + unallocated(store, placed, sel);
  bind(el, select);
}

function node(n, store, placed, sel) {
  const cid = `${n.type}@${n.path}`;
  const c = store.controllers[cid];
  const state = c ? c.stack.join(" › ") : "no state yet";
  const feats = c ? Object.entries(c.features).map(([k, v]) => `<span class="feat">${esc(k)} <b>${fmt(v)}</b></span>`).join("") : "";
  const groups = n.groups.map((g) => {
    const max = g.max === null ? "∞" : g.max;
    const head = `<div class="grp-head">group ${g.index}: ${esc(g.of)} <span class="muted">${g.members.length} (min ${g.min}, pref ${g.pref}, max ${max})</span></div>`;
    const members = g.kind === "agent"
      ? g.members.map((aid) => { placed.add(aid); return agent(aid, store, sel); }).join("")
      : g.members.map((m) => node(m, store, placed, sel)).join("");
    return `<li class="grp">${head}<ul>${members}</ul></li>`;
  }).join("");
  const cls = sel === `controller:${cid}` ? " selected" : "";
  return `<ul class="tnode"><li><div class="ctrl${cls}" data-kind="controller" data-id="${esc(cid)}">
    <span class="dot cdot"></span><b>${esc(cid)}</b> <code class="state">${esc(state)}</code>
    <div class="feats">${feats}</div></div><ul>${groups}</ul></li></ul>`;
}

function agent(aid, store, sel) {
  const r = store.robots[aid];
  const cls = sel === `robot:${aid}` ? " selected" : "";
  const beh = r ? r.stack.join(" › ") : "";
  const status = r && r.status !== "ok" ? ` <span class="status s-${r.status.split(":")[0]}">${esc(r.status)}</span>` : "";
  const dead = r && !r.alive ? " gone" : "";
  return `<li class="agent${cls}${dead}" data-kind="robot" data-id="${esc(aid)}"><span class="dot type-${r ? r.type : ""}"></span>${esc(aid)} <code>${esc(beh)}</code>${r && r.version ? ` <span class="ver">v${r.version}</span>` : ""}${status}</li>`;
}

function unallocated(store, placed, sel) {
  const rest = Object.values(store.robots).filter((r) => r.alive && !placed.has(r.id)).sort((a, b) => a.id.localeCompare(b.id));
  return `<div class="unalloc"><div class="grp-head">unallocated <span class="muted">${rest.length}</span></div><ul>${rest.map((r) => agent(r.id, store, sel)).join("")}</ul></div>`;
}

function bind(el, select) {
  for (const item of el.querySelectorAll("[data-kind]")) {
    item.onclick = (ev) => { ev.stopPropagation(); select(item.dataset.kind, item.dataset.id); };
  }
}
