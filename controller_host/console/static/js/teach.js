// The teach panel: choose what to train for the selected robot or controller, then demonstrate.
import { get, post, ApiError } from "./api.js";
import { h, esc, fmt, select, targetPicker, argInputs, argNames } from "./widgets.js";

const OPS_KEYS = { k: "keep", u: "undo", f: "fit", s: "save", r: "release", t: "take_over", Escape: "stop" };

export class TeachPanel {
  constructor(el, store, ctx) {
    this.el = el; this.store = store; this.ctx = ctx;
    this.vocab = null; this.lesson = null; this.status = null; this.target = null;
    this.busy = false; this.visible = false; this.error = "";
    ctx.onUpdate((p) => this.onUpdate(p));
    document.addEventListener("keydown", (ev) => this.onKey(ev));
    setInterval(() => this.poll(), 500);
    this.render();
  }

  async loadVocab(force = false) {
    if (this.vocab && !force) return this.vocab;
    this.vocab = await get("/api/vocabulary");
    return this.vocab;
  }

  onUpdate(p) {
    if (p.tab) { this.visible = p.tab === "teach"; if (this.visible) this.render(); }
    if (p.selection && !this.lesson) this.render();
    if (p.libChanged) { this.vocab = null; if (this.visible && !this.lesson) this.render(); }
    if (p.events && this.lesson) {
      const mine = this.store.events.filter((e) => e.sid === this.lesson.sid);
      if (mine.length && mine[mine.length - 1].kind === "stopped") this.poll(true);
    }
  }

  // -- choosing what to train ---------------------------------------------------------------
  async render() {
    if (this.lesson) return this.renderLesson();
    const sel = this.store.selection;
    this.el.innerHTML = "";
    const card = h("div", { class: "card", id: "teach-card" });
    this.el.append(card);
    if (!sel) {
      card.append(h("h2", {}, "Teach"), h("p", { class: "muted" }, "Select a robot (map, table or tree) or a controller (tree) to teach it."));
      return;
    }
    let vocab;
    try { vocab = await this.loadVocab(); } catch (e) { card.append(h("div", { class: "error-box" }, e.message)); return; }
    if (this.lesson) return;  // a lesson started while we waited
    const isCtrl = sel.kind === "controller";
    const type = isCtrl ? sel.id.split("@")[0] : (this.store.robots[sel.id] || {}).type;
    this.target = { ...sel, type };
    card.append(h("div", { class: "card-head" }, h("h2", {}, "Teach "), h("b", {}, sel.id), h("span", { class: "muted" }, isCtrl ? `controller ${type}` : `robot, ${type}`)));
    const fitsType = (at) => fits(at, type, isCtrl);
    const libHfas = (vocab.hfas || []).filter((x) => fitsType(x.agent_type));
    // what to train: a library behavior (corrective) or a new draft
    const modeLib = h("input", { type: "radio", name: "teach-mode", value: "library", id: "mode-library" });
    const modeNew = h("input", { type: "radio", name: "teach-mode", value: "new", id: "mode-new" });
    card.append(h("div", { class: "row" }, h("b", {}, "What to train:"),
      h("label", {}, modeNew, " a new behavior"), h("label", {}, modeLib, " correct a library behavior")));
    const libBox = h("div", { id: "teach-library" });
    const newBox = h("div", { id: "teach-new" });
    card.append(libBox, newBox);
    // corrective
    const libSel = select(libHfas.map((x) => ({ value: x.name, label: `${x.name} v${x.version} (${x.states.join(", ")})` })), undefined, { id: "lib-behavior", "aria-label": "library behavior" });
    const libBinds = h("div", { class: "row" });
    const redrawLibBinds = () => {
      libBinds.innerHTML = "";
      const hf = libHfas.find((x) => x.name === libSel.value);
      for (const p of (hf && hf.params) || []) libBinds.append(h("span", {}, `${p} = `), (libBinds[`p_${p}`] = targetPicker(vocab, { label: `bind ${p}`, initial: defaultTarget(vocab, type) })));
      libBinds.params = (hf && hf.params) || [];
    };
    libSel.addEventListener("change", redrawLibBinds);
    redrawLibBinds();
    libBox.append(libHfas.length ? h("div", {}, h("div", { class: "row" }, "Behavior ", libSel), libBinds,
      h("div", { class: "row" }, h("button", { class: "primary", id: "start-library", onclick: () => {
        const bindings = {};
        for (const p of libBinds.params) bindings[p] = libBinds[`p_${p}`].value();
        this.start({ library: libSel.value, bindings });
      } }, "Start corrective training")),
      h("p", { class: "hint" }, "The robot or controller runs the behavior; take over to correct it from the state it is in.")) : h("p", { class: "muted" }, `no library behavior fits ${type}`));
    // new draft
    newBox.append(this.draftForm(vocab, type, isCtrl));
    const show = () => { libBox.classList.toggle("hidden", !modeLib.checked); newBox.classList.toggle("hidden", !modeNew.checked); };
    modeLib.addEventListener("change", show); modeNew.addEventListener("change", show);
    (libHfas.length && isCtrl ? modeLib : modeNew).checked = true;
    show();
    if (this.error) card.append(h("div", { class: "error-box", id: "teach-error" }, this.error));
  }

  draftForm(vocab, type, isCtrl) {
    const box = h("div", {});
    const name = h("input", { id: "draft-name", value: isCtrl ? `${type}Control2` : "Guard", size: 16, "aria-label": "behavior name" });
    const params = h("input", { id: "draft-params", value: isCtrl ? "" : "target", size: 12, placeholder: "e.g. target", "aria-label": "parameter slots" });
    const agentType = select([{ value: "*", label: "any type (*)" }, { value: type, label: type }], isCtrl ? type : "*", { id: "draft-type", "aria-label": "agent type" });
    box.append(h("div", { class: "row" }, h("label", { class: "f" }, "name", name), h("label", { class: "f" }, "slots (comma-separated)", params), h("label", { class: "f" }, "runs on", agentType)));
    const slots = () => params.value.split(",").map((s) => s.trim()).filter(Boolean);
    const behaviors = [
      ...(vocab.behaviors || []).map((b) => ({ value: b.name, label: b.name, title: b.doc, group: "atomic behaviors", params: b.params || [] })),
      ...(vocab.hfas || []).filter((x) => fits(x.agent_type, type, isCtrl)).map((x) => ({ value: x.name, label: `${x.name} v${x.version}`, group: "library behaviors", params: x.params || [] })),
      ...(isCtrl ? (vocab.joint || []).filter((j) => j.controller_type === type).map((j) => ({ value: j.name, label: `${j.name} v${j.version}`, group: "joint behaviors", params: [] })) : []),
      { value: "@done", label: "done (flag)", group: "flags", params: [] },
      { value: "@failed", label: "failed (flag)", group: "flags", params: [] },
    ];
    const states = h("div", { id: "draft-states" });
    const features = h("div", { id: "draft-features" });
    const stateRows = [], featRows = [];
    const addState = (sname = "", beh = null) => {
      const nm = h("input", { value: sname || `s${stateRows.length + 1}`, size: 9, "aria-label": "state name", class: "state-name" });
      const bsel = select(behaviors, beh ?? behaviors[0].value, { "aria-label": "state behavior", class: "state-behavior" });
      const binds = h("span", {});
      const row = { nm, bsel, binds, pickers: {} };
      const redraw = () => {
        binds.innerHTML = ""; row.pickers = {};
        const b = behaviors.find((x) => x.value === bsel.value);
        for (const p of (b && b.params) || []) {
          row.pickers[p] = targetPicker(vocab, { slots: slots(), hier: isCtrl, label: `${p} of ${nm.value}`, initial: slots().length ? { kind: "param", name: slots()[0] } : defaultTarget(vocab, type) });
          binds.append(` ${p} = `, row.pickers[p]);
        }
      };
      bsel.addEventListener("change", redraw); params.addEventListener("change", redraw);
      redraw();
      const rm = h("button", { title: "remove this state", onclick: () => { states.removeChild(div); stateRows.splice(stateRows.indexOf(row), 1); } }, "×");
      const div = h("div", { class: "draft-item" }, nm, " runs ", bsel, binds, " ", rm);
      stateRows.push(row); states.append(div);
    };
    const scope = isCtrl ? "controller" : "agent";
    const agentFeats = (vocab.features || []).filter((f) => (f.scope || "agent") === "agent");
    const feats = (vocab.features || []).filter((f) => [scope, "builtin"].includes(f.scope || "agent"));
    const groupsOf = isCtrl ? ((vocab.controllers || {})[type] || {}).groups || [] : [];
    const addFeature = (fname = null) => {
      const lbl = h("input", { value: `f${featRows.length + 1}`, size: 8, "aria-label": "feature label", class: "feature-label" });
      const fsel = select(feats.map((f) => ({ value: f.name, label: f.name, title: f.doc })), fname ?? (feats[0] && feats[0].name), { "aria-label": "feature", class: "feature-name" });
      const binds = h("span", {});
      const row = { lbl, fsel, binds, pickers: {}, args: null };
      const redraw = () => {
        binds.innerHTML = ""; row.pickers = {}; row.args = null;
        const f = feats.find((x) => x.name === fsel.value) || {};
        if (f.name === "Group") {  // a group feature: one agent feature aggregated over a group
          const gsel = select(groupsOf.map((g, i) => ({ value: String(g.index ?? i), label: `group ${g.index ?? i} (${g.of})` })), undefined, { "aria-label": "group" });
          const sub = select(agentFeats.map((x) => ({ value: x.name, title: x.doc })), "DistanceTo", { "aria-label": "group feature" });
          const agg = select((vocab.aggregators || ["max"]).map((a) => ({ value: a })), "max", { "aria-label": "aggregator" });
          const subBinds = h("span", {});
          const rb = () => {
            subBinds.innerHTML = ""; row.pickers = {};
            const sf = agentFeats.find((x) => x.name === sub.value) || {};
            for (const p of sf.params || []) { row.pickers[p] = targetPicker(vocab, { label: `${p} of group feature`, initial: defaultTarget(vocab, "spotter") }); subBinds.append(` ${p} = `, row.pickers[p]); }
          };
          sub.addEventListener("change", rb); rb();
          binds.append(" ", agg, " of ", sub, " over ", gsel, subBinds);
          row.args = { value: () => ({ group: Number(gsel.value), feature: sub.value, agg: agg.value }) };
          if (!lbl.dataset.touched) lbl.value = `g${featRows.indexOf(row) + 1}`;
          return;
        }
        for (const p of f.params || []) {
          row.pickers[p] = targetPicker(vocab, { slots: slots(), hier: isCtrl, label: `${p} of feature`, initial: slots().length ? { kind: "param", name: slots()[0] } : defaultTarget(vocab, type) });
          binds.append(` ${p} = `, row.pickers[p]);
        }
        const an = argNames(f.args);
        row.args = an.length ? argInputs(an, "feature arg") : null;
        if (row.args) binds.append(" args", row.args);
        if (!lbl.dataset.touched) lbl.value = suggestLabel(fsel.value, featRows.indexOf(row));
      };
      lbl.addEventListener("input", () => { lbl.dataset.touched = "1"; });
      fsel.addEventListener("change", redraw); params.addEventListener("change", redraw);
      featRows.push(row);
      redraw();
      const rm = h("button", { title: "remove this feature", onclick: () => { features.removeChild(div); featRows.splice(featRows.indexOf(row), 1); } }, "×");
      const div = h("div", { class: "draft-item" }, lbl, " = ", fsel, binds, " ", rm);
      features.append(div);
    };
    box.append(h("h3", {}, "States ", h("span", { class: "muted small" }, "(start is implicit: where the lesson begins)")), states,
      h("button", { id: "add-state", onclick: () => addState() }, "+ state"));
    box.append(h("h3", {}, "Features ", h("span", { class: "muted small" }, "(what the transitions look at)")), features,
      h("button", { id: "add-feature", onclick: () => addFeature() }, "+ feature"));
    const sessBinds = h("div", { id: "draft-bindings" });
    const redrawSess = () => {
      sessBinds.innerHTML = "";
      sessBinds.pickers = {};
      for (const s of slots()) {
        sessBinds.pickers[s] = targetPicker(vocab, { label: `session ${s}`, hier: isCtrl, initial: defaultTarget(vocab, type) });
        sessBinds.append(h("div", { class: "row" }, `${s} = `, sessBinds.pickers[s]));
      }
      if (!slots().length) sessBinds.append(h("span", { class: "muted" }, "no slots"));
    };
    params.addEventListener("change", redrawSess);
    redrawSess();
    box.append(h("h3", {}, "For this lesson, bind the slots to"), sessBinds);
    // a sensible first draft: go to the target, hold near it
    const has = (n) => behaviors.some((b) => b.value === n);
    if (!isCtrl && has("GoTo") && has("Stop")) { addState("go", "GoTo"); addState("hold", "Stop"); }
    else { addState("a", behaviors[0].value); addState("b", behaviors[Math.min(1, behaviors.length - 1)].value); }
    if (feats.some((f) => f.name === "DistanceTo") && !isCtrl) addFeature("DistanceTo");
    else if (feats.some((f) => f.name === "Group")) addFeature("Group");
    else if (feats.length) addFeature();
    box.append(h("div", { class: "row" }, h("button", { class: "primary", id: "start-draft", onclick: () => {
      const doc = {
        schema: "hitab-swarm/hfa", v: 1, name: name.value.trim(), agent_type: agentType.value, params: slots(),
        states: [{ name: "start", behavior: "" }, ...stateRows.map((r) => {
          const s = { name: r.nm.value.trim(), behavior: r.bsel.value };
          const bind = {};
          for (const [p, pk] of Object.entries(r.pickers)) bind[p] = pk.value();
          if (Object.keys(bind).length) s.bind = bind;
          return s;
        })],
        features: featRows.map((r) => {
          const f = { label: r.lbl.value.trim(), name: r.fsel.value, kind: featureKind(feats, r.fsel.value) };
          const bind = {};
          for (const [p, pk] of Object.entries(r.pickers)) bind[p] = pk.value();
          if (Object.keys(bind).length) f.bind = bind;
          const args = r.args ? r.args.value() : {};
          if (Object.keys(args).length) f.args = args;
          return f;
        }),
        samples: [], models: [], learner: "tree", doc: "taught in the console",
      };
      const bindings = {};
      for (const [s, pk] of Object.entries(sessBinds.pickers || {})) bindings[s] = pk.value();
      this.start({ behavior: doc, bindings });
    } }, "Start teaching")));
    return box;
  }

  async start(what) {
    const t = this.target;
    const body = { ...(t.kind === "controller" ? { controller: t.id } : { agent: t.id }), ...what };
    this.error = "";
    try {
      this.busy = true;
      const st = await post("/api/sessions", body);
      this.lesson = st; this.status = st;
      this.ctx.toast(`lesson ${st.sid} started on ${st.target}`, "ok");
    } catch (e) {
      this.error = e.message;
      this.ctx.toast(e.message);
    } finally { this.busy = false; }
    this.render();
  }

  // -- demonstrating -------------------------------------------------------------------------
  async op(op, body) {
    if (!this.lesson || this.busy) return;
    this.busy = true;
    this.error = "";
    try {
      const out = await post(`/api/sessions/${encodeURIComponent(this.lesson.sid)}/${op}`, body);
      if (op === "save") this.ctx.toast(`saved ${out.name} v${out.version}`, "ok");
      else if (op === "fit") this.ctx.toast(`fitted ${out.states_fitted ?? ""} state(s) on ${Array.isArray(out.samples) ? out.samples.length : out.samples} samples`, "ok");
      if (op === "stop") { this.lesson = null; this.status = null; this.vocab = null; this.busy = false; return this.render(); }
      this.lastOp = { op, out };
    } catch (e) {
      this.error = e.message;
      this.ctx.toast(e.message);
      if (e instanceof ApiError && e.status === 404) { this.lesson = null; this.status = null; }
    } finally { this.busy = false; }
    await this.poll(true);
  }

  async poll(force = false) {
    if (!this.lesson || (!force && (!this.visible || this.busy))) return;
    try {
      this.status = await get(`/api/sessions/${encodeURIComponent(this.lesson.sid)}`);
    } catch (e) {
      if (e instanceof ApiError && (e.status === 404 || e.status === 422)) { this.lesson = null; this.status = null; this.error = `the session ended: ${e.message}`; return this.render(); }
      this.error = e.message;
    }
    this.renderLesson();
  }

  onKey(ev) {
    if (!this.lesson || !this.visible) return;
    const tag = (ev.target && ev.target.tagName) || "";
    if (["INPUT", "SELECT", "TEXTAREA"].includes(tag) || ev.ctrlKey || ev.metaKey || ev.altKey) return;
    const states = this.switchable();
    const n = Number(ev.key);
    if (Number.isInteger(n) && n >= 1 && n <= states.length) { ev.preventDefault(); this.op("switch", { state: states[n - 1] }); return; }
    const op = OPS_KEYS[ev.key];
    if (op) { ev.preventDefault(); this.op(op); }
  }

  switchable() { return ((this.status || this.lesson).states || []).filter((s) => s !== "start"); }

  renderLesson() {
    if (!this.lesson) return;
    const st = this.status || this.lesson;
    let card = this.el.querySelector("#lesson");
    if (!card) {
      this.el.innerHTML = "";
      card = h("div", { class: "card", id: "lesson" });
      this.el.append(card);
    }
    const states = this.switchable();
    const labels = st.features || [];
    const values = st.values || {};
    const samples = st.samples || [];
    const released = !!st.released;
    card.innerHTML = "";
    card.append(h("div", { class: "lesson-head" }, h("h2", {}, "Lesson ", h("code", {}, st.sid)),
      h("span", {}, "teaching ", h("b", {}, st.behavior), " on ", h("b", {}, st.target)),
      h("span", { class: "pill", id: "lesson-state" }, `state: ${st.state}`),
      released ? h("span", { class: "pill released" }, "released: runs on its own") : h("span", { class: "pill" }, "you are in control")));
    const who = st.target_kind === "controller" ? "the controller" : "the robot";
    card.append(h("div", { class: "hint" }, `Press a state's button (or its number key) when ${who} should change to it; `, h("b", {}, "keep"), " records that it should stay in its state."));
    const row = h("div", { class: "row", id: "state-buttons" });
    states.forEach((s, i) => row.append(h("button", { class: `state-btn${s === st.state ? " current" : ""}`, "data-state": s, disabled: released, onclick: () => this.op("switch", { state: s }) }, s, h("kbd", {}, String(i + 1)))));
    card.append(row);
    const btn = (op, label, key, cls = "") => h("button", { id: `op-${op}`, class: cls, onclick: () => this.op(op), disabled: this.busy }, label, h("kbd", {}, key));
    card.append(h("div", { class: "row" }, btn("keep", "keep", "k"), btn("undo", "undo", "u"), btn("fit", "fit", "f"), btn("save", "save", "s", "primary"),
      released ? btn("take_over", "take over", "t") : btn("release", "release", "r"), btn("stop", "stop", "Esc", "danger")));
    card.append(h("div", { class: "values", id: "values" }, h("span", { class: "muted small" }, "now:"),
      ...labels.map((l) => h("span", { class: "feat" }, `${l} `, h("b", {}, fmt(values[l]))))));
    if (this.error) card.append(h("div", { class: "error-box", id: "teach-error" }, this.error));
    const table = h("table", { id: "samples" }, h("thead", {}, h("tr", {}, h("th", {}, "#"), h("th", {}, "in state"), h("th", {}, "→ next"), ...labels.map((l) => h("th", {}, l)))));
    const tb = h("tbody", {});
    samples.forEach((s, i) => {
      const x = s.x || {};
      tb.append(h("tr", {}, h("td", {}, String(i + 1)), h("td", {}, s.state), h("td", {}, s.default ? h("span", { class: "muted" }, `${s.next} (keep)`) : h("b", {}, s.next)),
        ...labels.map((l) => h("td", { class: "x" }, fmt(Array.isArray(x) ? x[labels.indexOf(l)] : x[l])))));
    });
    table.append(tb);
    card.append(h("h3", {}, `Samples `, h("span", { class: "muted", id: "sample-count" }, `${samples.length}`)), h("div", { class: "samples" }, samples.length ? table : h("p", { class: "muted" }, "none yet")));
    const sc = card.querySelector(".samples"); if (sc) sc.scrollTop = sc.scrollHeight;
  }
}

// a controller runs HFAs made for its type; a robot those for its type or any ("*")
const fits = (at, type, isCtrl) => at === type || (!isCtrl && at === "*");

function featureKind(feats, name) {
  const f = feats.find((x) => x.name === name) || {};
  if (typeof f.kind_code === "number") return f.kind_code;  // what the document's kind holds
  if (typeof f.kind === "number") return f.kind;
  const k = Array.isArray(f.kinds) ? f.kinds[0] : f.kind;
  return { categorical: 0, continuous: 1, toroidal: 2 }[k] ?? 1;
}

function suggestLabel(fname, i) {
  const base = { DistanceTo: "dist", AngleTo: "angle" }[fname] || fname.replace(/[^A-Za-z0-9]/g, "").slice(0, 10).toLowerCase();
  return i > 0 ? `${base}${i + 1}` : base;
}

function defaultTarget(vocab, type) {
  const t = (vocab.targets || []).find((x) => x.name === "ClosestAgent");
  if (t) return { kind: "ground", name: "ClosestAgent", args: { type: type === "excavator" ? "infantry" : "excavator" } };
  return { kind: "self" };
}
