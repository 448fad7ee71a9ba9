// The robots table: one row per robot, kept in place (rows updated, not rebuilt).
import { serverNow } from "./app.js";

const rows = new Map();

function age(r) {
  if (!r.recv) return "–";
  const a = Math.max(0, serverNow() - r.recv);
  return a < 10 ? `${a.toFixed(1)} s` : `${Math.round(a)} s`;
}

function health(r) {
  if (r.health === null || r.health === undefined) return "–";
  const frac = r.max_health ? Math.max(0, Math.min(1, r.health / r.max_health)) : 1;
  return `<span class="hbar"><span style="width:${Math.round(frac * 100)}%"></span></span> ${Math.round(r.health)}`;
}

function commander(r) {
  if (r.status && r.status.startsWith("training:")) return `training <code>${r.status.slice(9)}</code>`;
  if (r.commander) return r.commander.startsWith("trainer:") ? `training <code>${r.commander.slice(8)}</code>` : r.commander;
  return r.controller || "–";
}

export function renderTable(tbody, store, select) {
  const robots = Object.values(store.robots).sort((a, b) => a.id.localeCompare(b.id));
  const seen = new Set();
  for (const r of robots) {
    seen.add(r.id);
    let tr = rows.get(r.id);
    if (!tr) {
      tr = document.createElement("tr");
      tr.dataset.id = r.id;
      tr.onclick = () => select("robot", r.id);
      rows.set(r.id, tr);
    }
    const cells = [
      r.id, r.type, r.team ?? "–", `<code>${r.stack.join(" › ") || "–"}</code>`,
      r.version ? `v${r.version}` : "–",
      `<span class="status s-${r.alive ? r.status.split(":")[0] : "gone"}">${r.alive ? r.status : "gone"}</span>`,
      commander(r), health(r), age(r),
    ];
    if (!tr._cells) {
      tr.innerHTML = cells.map((_, i) => `<td class="c${i}"></td>`).join("");
      tr._cells = [...tr.children]; tr._html = [];
    }
    cells.forEach((c, i) => {  // only cells whose content changed are touched
      const v = String(c);
      if (tr._html[i] !== v) { tr._cells[i].innerHTML = v; tr._html[i] = v; }
    });
    tr.classList.toggle("selected", !!(store.selection && store.selection.kind === "robot" && store.selection.id === r.id));
  }
  for (const [id, tr] of rows) if (!seen.has(id)) { tr.remove(); rows.delete(id); }
  // keep DOM order = sorted order
  let prev = null;
  for (const r of robots) {
    const tr = rows.get(r.id);
    if ((prev ? prev.nextSibling : tbody.firstChild) !== tr) tbody.insertBefore(tr, prev ? prev.nextSibling : tbody.firstChild);
    prev = tr;
  }
}
