// Small form widgets shared by the teach and library panels.
export const esc = (s) => String(s ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
export const fmt = (v) => (typeof v === "number" ? (Math.abs(v) >= 1e5 ? v.toExponential(2) : String(+v.toFixed(2))) : v === null ? "–" : String(v));

export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k.startsWith("on")) el.addEventListener(k.slice(2), v);
    else if (k === "class") el.className = v;
    else if (k === "html") el.innerHTML = v;
    else if (v !== undefined && v !== null && v !== false) el.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children.flat()) if (c !== null && c !== undefined) el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return el;
}

export function select(options, value, attrs = {}) {
  // options: [{value, label, group?}]
  const el = h("select", attrs);
  const groups = new Map();
  for (const o of options) {
    const opt = h("option", { value: o.value }, o.label ?? o.value);
    if (o.title) opt.title = o.title;
    if (o.group) {
      if (!groups.has(o.group)) { const g = h("optgroup", { label: o.group }); groups.set(o.group, g); el.append(g); }
      groups.get(o.group).append(opt);
    } else el.append(opt);
  }
  if (value !== undefined) el.value = value;
  return el;
}

export const argNames = (args) => (Array.isArray(args) ? args : args && typeof args === "object" ? Object.keys(args) : []);

function scalar(text) {
  const t = text.trim();
  if (t === "true") return true;
  if (t === "false") return false;
  if (t !== "" && !isNaN(Number(t))) return Number(t);
  return t;
}

// A target picker: slot of the draft, self, a ground target (with its args) or a hierarchy target.
// value(): the target-ref dict as TargetRef.to_dict() makes it.
export function targetPicker(vocab, { slots = [], hier = false, initial = null, label = "" } = {}) {
  const opts = [
    ...slots.map((s) => ({ value: `param:${s}`, label: `slot ${s}`, group: "this behavior's slots" })),
    { value: "self", label: "self", group: "other" },
    ...(vocab.targets || []).map((t) => ({ value: `ground:${t.name}`, label: t.name, title: t.doc, group: "ground targets" })),
  ];
  if (hier) opts.push({ value: "hier", label: "hierarchy (level, subpath)", group: "other" });
  const wrap = h("span", { class: "tpick" });
  const sel = select(opts, undefined, { "aria-label": label || "target" });
  const extra = h("span", { class: "targs" });
  wrap.append(sel, extra);
  const inputs = {};
  function redraw() {
    extra.innerHTML = "";
    for (const k of Object.keys(inputs)) delete inputs[k];
    const v = sel.value;
    if (v.startsWith("ground:")) {
      const t = (vocab.targets || []).find((x) => x.name === v.slice(7));
      for (const a of argNames(t && (t.params || t.args))) {
        inputs[a] = h("input", { placeholder: a, size: 9, "aria-label": `${label} ${a}`, title: a });
        extra.append(" ", inputs[a]);
      }
    } else if (v === "hier") {
      inputs.level = h("input", { type: "number", value: "0", min: 0, "aria-label": "level", title: "level (0: the parent controller)" });
      inputs.subpath = h("input", { value: "0[*]", size: 8, "aria-label": "subpath", title: "subpath, e.g. 0[*]" });
      extra.append(" level ", inputs.level, " subpath ", inputs.subpath);
    }
  }
  sel.addEventListener("change", redraw);
  if (initial) setValue(initial);
  else redraw();
  function setValue(t) {
    if (t.kind === "param") sel.value = `param:${t.name}`;
    else if (t.kind === "ground") sel.value = `ground:${t.name}`;
    else sel.value = t.kind;
    redraw();
    for (const [k, v] of Object.entries(t.args || {})) if (inputs[k]) inputs[k].value = v;
    if (t.kind === "hier") { inputs.level.value = t.level; inputs.subpath.value = t.subpath; }
  }
  wrap.value = () => {
    const v = sel.value;
    if (v.startsWith("param:")) return { kind: "param", name: v.slice(6) };
    if (v === "self") return { kind: "self" };
    if (v === "hier") return { kind: "hier", level: Number(inputs.level.value) || 0, subpath: inputs.subpath.value, select: "closest" };
    const args = {};
    for (const [k, inp] of Object.entries(inputs)) if (inp.value.trim() !== "") args[k] = scalar(inp.value);
    const out = { kind: "ground", name: v.slice(7) };
    if (Object.keys(args).length) out.args = args;
    return out;
  };
  wrap.setValue = setValue;
  wrap.select = sel;
  return wrap;
}

export function argInputs(names, label) {
  const wrap = h("span", { class: "fargs" });
  const inputs = {};
  for (const a of names) {
    inputs[a] = h("input", { placeholder: a, size: 9, "aria-label": `${label} ${a}`, title: a });
    wrap.append(" ", inputs[a]);
  }
  wrap.value = () => {
    const out = {};
    for (const [k, inp] of Object.entries(inputs)) if (inp.value.trim() !== "") out[k] = scalar(inp.value);
    return out;
  };
  wrap.inputs = inputs;
  return wrap;
}
