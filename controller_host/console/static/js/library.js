// The library panel: behaviors with versions, roll back, what controllers run, new joint behaviors.
import { get, post, cidPath } from "./api.js";
import { h, select, targetPicker } from "./widgets.js";

export class LibraryPanel {
  constructor(el, store, ctx) {
    this.el = el; this.store = store; this.ctx = ctx;
    this.index = null; this.vocab = null; this.visible = false; this.error = "";
    ctx.onUpdate((p) => {
      if (p.tab) { this.visible = p.tab === "library"; if (this.visible) this.refresh(); }
      else if (p.libChanged && this.visible) this.refresh();
    });
  }

  async refresh() {
    try {
      [this.index, this.vocab] = await Promise.all([get("/api/library"), get("/api/vocabulary")]);
      this.error = "";
    } catch (e) { this.error = e.message; }
    this.render();
  }

  render() {
    this.el.innerHTML = "";
    if (this.error) this.el.append(h("div", { class: "card" }, h("div", { class: "error-box" }, this.error)));
    if (!this.index) { this.el.append(h("div", { class: "card muted" }, "loading the library…")); return; }
    this.el.append(this.behaviors(), this.controllersCard(), this.jointForm());
  }

  behaviors() {
    const card = h("div", { class: "card", id: "lib-list" }, h("div", { class: "card-head" }, h("h2", {}, "Behaviors"), h("span", { class: "muted" }, `${this.index.length} in the library`)));
    for (const b of [...this.index].sort((a, c) => a.name.localeCompare(c.name))) {
      const running = Object.values(this.store.robots).filter((r) => r.alive && r.stack[0] === b.name);
      const ctrls = Object.values(this.store.controllers).filter((c) => c.stack[0] === b.name).map((c) => c.id);
      const item = h("div", { class: "lib-item", "data-name": b.name },
        h("div", { class: "lib-title" }, h("b", {}, b.name), h("span", { class: "kind" }, b.kind), h("span", { class: "ver" }, `latest v${b.latest}`),
          running.length ? h("span", { class: "muted small" }, `running on ${running.length} robot(s): ${summarise(running)}`) : null,
          ctrls.length ? h("span", { class: "muted small" }, `running on ${ctrls.join(", ")}`) : null));
      const table = h("table", { class: "versions" }, h("thead", {}, h("tr", {}, h("th", {}, "version"), h("th", {}, "samples"), h("th", {}, "states"), h("th", {}, "saved"), h("th", {}, "sha256"), h("th", {}, ""))));
      const tb = h("tbody", {});
      for (const v of [...b.versions].sort((x, y) => y.version - x.version)) {
        const latest = v.version === b.latest;
        tb.append(h("tr", { "data-version": v.version },
          h("td", {}, `v${v.version}`, latest ? h("span", { class: "muted small" }, " (latest)") : null, v.note ? h("span", { class: "muted small" }, ` ${v.note}`) : null),
          h("td", {}, b.kind === "joint" ? "–" : String(v.samples ?? "–")), h("td", {}, (v.states || []).join(", ") || "–"),
          h("td", {}, v.saved_at ? new Date(v.saved_at * 1000).toLocaleTimeString() : "–"),
          h("td", {}, h("code", {}, (v.sha256 || "").slice(0, 10))),
          h("td", {}, latest ? "" : h("button", { class: "rollback", onclick: () => this.rollback(b.name, v.version) }, `roll back to v${v.version}`))));
      }
      table.append(tb);
      item.append(table);
      card.append(item);
    }
    return card;
  }

  async rollback(name, version) {
    try {
      const out = await post(`/api/library/${encodeURIComponent(name)}/rollback`, { version });
      this.ctx.toast(`${name}: v${out.from ?? version} is now v${out.version}, sent to every agent`, "ok");
    } catch (e) { this.ctx.toast(e.message); }
    this.refresh();
  }

  controllersCard() {
    const card = h("div", { class: "card", id: "lib-controllers" }, h("h2", {}, "What each controller runs"));
    const ids = Object.keys(this.store.controllers).sort();
    if (!ids.length) card.append(h("p", { class: "muted" }, "no controller states received yet"));
    for (const cid of ids) {
      const c = this.store.controllers[cid];
      const hfas = (this.vocab.hfas || []).filter((x) => x.agent_type === c.type);
      const sel = select(hfas.map((x) => ({ value: x.name, label: `${x.name} v${x.version}` })), c.stack[0], { "aria-label": `behavior of ${cid}` });
      card.append(h("div", { class: "row", "data-controller": cid }, h("b", {}, cid), h("span", { class: "muted" }, "runs"), h("code", {}, c.stack.join(" › ") || "nothing"), sel,
        h("button", { disabled: !hfas.length, onclick: async () => {
          try { await post(`/api/controllers/${cidPath(cid)}/behavior`, { behavior: sel.value }); this.ctx.toast(`${cid} now runs ${sel.value}`, "ok"); } catch (e) { this.ctx.toast(e.message); }
        } }, "run")));
    }
    return card;
  }

  jointForm() {
    const vocab = this.vocab;
    const card = h("div", { class: "card", id: "lib-joint" }, h("h2", {}, "New joint behavior"),
      h("p", { class: "hint" }, "One behavior per group of a controller type; a controller HFA's states can then run it."));
    const types = Object.keys(vocab.controllers || {});
    if (!types.length) { card.append(h("p", { class: "muted" }, "the host reports no controller types")); return card; }
    const name = h("input", { value: "", placeholder: "e.g. SquadHold", size: 14, id: "joint-name", "aria-label": "joint behavior name" });
    const ctype = select(types.map((t) => ({ value: t })), types[0], { id: "joint-type", "aria-label": "controller type" });
    const groups = h("div", {});
    const rows = [];
    const behaviors = [
      ...(vocab.behaviors || []).map((b) => ({ value: b.name, group: "atomic behaviors", params: b.params || [] })),
      ...(vocab.hfas || []).map((x) => ({ value: x.name, label: `${x.name} v${x.version}`, group: "library behaviors", params: x.params || [] })),
    ];
    const redraw = () => {
      groups.innerHTML = ""; rows.length = 0;
      (vocab.controllers[ctype.value].groups || []).forEach((g, i) => {
        const bsel = select(behaviors, "Stop", { "aria-label": `group ${i} behavior` });
        const binds = h("span", {});
        const row = { group: i, bsel, pickers: {} };
        const rb = () => {
          binds.innerHTML = ""; row.pickers = {};
          const b = behaviors.find((x) => x.value === bsel.value);
          for (const p of (b && b.params) || []) { row.pickers[p] = targetPicker(vocab, { hier: true, label: `group ${i} ${p}` }); binds.append(` ${p} = `, row.pickers[p]); }
        };
        bsel.addEventListener("change", rb); rb();
        rows.push(row);
        groups.append(h("div", { class: "draft-item" }, h("b", {}, `group ${i}`), h("span", { class: "muted" }, ` (${g.of}) runs `), bsel, binds));
      });
    };
    ctype.addEventListener("change", redraw); redraw();
    card.append(h("div", { class: "row" }, h("label", { class: "f" }, "name", name), h("label", { class: "f" }, "controller type", ctype)), groups,
      h("button", { class: "primary", id: "joint-create", onclick: async () => {
        const doc = { schema: "hitab-swarm/joint", v: 1, name: name.value.trim(), controller_type: ctype.value, doc: "made in the console",
          groups: rows.map((r) => { const bind = {}; for (const [p, pk] of Object.entries(r.pickers)) bind[p] = pk.value(); return { group: r.group, behavior: r.bsel.value, bind }; }) };
        try { const out = await post("/api/joint", doc); this.ctx.toast(`joint behavior ${out.name} v${out.version} saved`, "ok"); this.refresh(); } catch (e) { this.ctx.toast(e.message); }
      } }, "create joint behavior"));
    return card;
  }
}

function summarise(robots) {
  const byV = {};
  for (const r of robots) byV[`v${r.version || "?"}`] = (byV[`v${r.version || "?"}`] || 0) + 1;
  return Object.entries(byV).map(([v, n]) => `${n}× ${v}`).join(", ");
}
