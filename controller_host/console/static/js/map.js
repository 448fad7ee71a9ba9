// The world map on a canvas: deposits, archers, robots by type (shape) and team (colour).
export const TEAM_COLORS = ["#2f7bd8", "#d8572f", "#3a9b4a", "#9b3ab0", "#c29a12", "#1b9aa0"];
const TYPE_SHAPES = { excavator: "square", infantry: "triangle", spotter: "diamond", shield: "circle" };

export class MapView {
  constructor(canvas, onPick) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.hits = [];
    canvas.addEventListener("click", (ev) => {
      const rect = canvas.getBoundingClientRect();
      const x = (ev.clientX - rect.left) * (canvas.width / rect.width);
      const y = (ev.clientY - rect.top) * (canvas.height / rect.height);
      let best = null, bestD = 14 * 14;
      for (const h of this.hits) {
        const d = (h.x - x) ** 2 + (h.y - y) ** 2;
        if (d < bestD) { best = h; bestD = d; }
      }
      if (best) onPick(best.id);
    });
    this.legendDone = false;
    this.zoomed = true;
    const btn = document.getElementById("map-zoom");
    if (btn) btn.onclick = () => { this.zoomed = !this.zoomed; this._v = null; btn.textContent = this.zoomed ? "whole map" : "zoom to robots"; };
  }

  draw(store) {
    const w = store.world, ctx = this.ctx, W = this.canvas.width, H = this.canvas.height;
    ctx.fillStyle = "#f6f4ee";
    ctx.fillRect(0, 0, W, H);
    this.hits = [];
    if (!w) {
      ctx.fillStyle = "#888"; ctx.font = "15px system-ui";
      ctx.fillText("waiting for the sim's snapshots (sim/<world>/snapshot)…", 20, 30);
      return;
    }
    const size = w.map_size || Math.max(1, ...w.robots.x, ...w.robots.y);
    const [x0, y0, side] = this.view(store, size);
    const s = (W - 20) / side;
    const X = (x) => 10 + (x - x0) * s, Y = (y) => H - 10 - (y - y0) * s;  // world y up
    ctx.save();
    ctx.beginPath(); ctx.rect(10, 10, W - 20, H - 20); ctx.clip();
    this.drawGrid(ctx, X, Y, x0, y0, side, s);
    for (const [, x, y, amount] of w.deposits) {  // deposits: gold, size by ore left
      ctx.beginPath();
      ctx.fillStyle = amount > 0 ? "#e2b33c" : "#ddd5bd";
      ctx.arc(X(x), Y(y), 4 + Math.min(8, Math.sqrt(amount)), 0, 2 * Math.PI);
      ctx.fill();
    }
    ctx.fillStyle = "rgba(120,120,120,0.55)";  // archers: small grey crosses
    for (let i = 0; i < w.archers.x.length; i++) {
      const x = X(w.archers.x[i]), y = Y(w.archers.y[i]);
      ctx.fillStyle = w.archers.disabled[i] ? "rgba(160,160,160,0.25)" : "rgba(90,90,90,0.6)";
      ctx.fillRect(x - 3, y - 0.75, 6, 1.5); ctx.fillRect(x - 0.75, y - 3, 1.5, 6);
    }
    const sel = store.selection && store.selection.kind === "robot" ? store.selection.id : null;
    const selCtrl = store.selection && store.selection.kind === "controller" ? store.selection.id : null;
    const R = w.robots;
    for (let i = 0; i < R.ids.length; i++) {
      const id = R.ids[i], x = X(R.x[i]), y = Y(R.y[i]);
      const agent = store.robots[id];
      const color = TEAM_COLORS[(R.team[i] >= 0 ? R.team[i] : 0) % TEAM_COLORS.length];
      const controlled = !!(agent && agent.alive);
      const r = R.types[i] === "excavator" ? 8 : 6;
      ctx.globalAlpha = R.disabled[i] ? 0.3 : 1;
      shape(ctx, TYPE_SHAPES[R.types[i]] || "circle", x, y, r, R.theta[i], controlled ? color : "#ffffff", color);
      ctx.globalAlpha = 1;
      const underSel = agent && selCtrl && agent.controller === selCtrl;
      if (id === sel || underSel) {
        ctx.beginPath(); ctx.strokeStyle = "#111"; ctx.lineWidth = 2;
        ctx.arc(x, y, r + 5, 0, 2 * Math.PI); ctx.stroke();
      }
      this.hits.push({ id, x, y, r });
    }
    const hit = sel && this.hits.find((h) => h.id === sel);
    if (hit) {  // the selected robot's name on top of everything, on a white halo
      ctx.font = "bold 13px system-ui"; ctx.lineWidth = 4; ctx.strokeStyle = "rgba(255,255,255,0.9)";
      ctx.strokeText(sel, hit.x + hit.r + 7, hit.y - hit.r - 3);
      ctx.fillStyle = "#111"; ctx.fillText(sel, hit.x + hit.r + 7, hit.y - hit.r - 3);
    }
    ctx.restore();
    ctx.strokeStyle = "#d9d4c5"; ctx.lineWidth = 1;
    ctx.strokeRect(10, 10, W - 20, H - 20);
    ctx.fillStyle = "#777"; ctx.font = "11px system-ui";
    ctx.fillText(this.zoomed ? `zoomed on the robots with agents · ${Math.round(side)} units across` : `whole map · ${Math.round(side)} units across`, 16, H - 16);
    if (!this.legendDone) this.legend(R);
  }

  // the square of the world shown: the whole map, or the robots that run agents (and a margin)
  view(store, size) {
    const R = store.world.robots;
    if (!this.zoomed) return [0, 0, size];
    let lo = [Infinity, Infinity], hi = [-Infinity, -Infinity];
    for (let i = 0; i < R.ids.length; i++) {
      const a = store.robots[R.ids[i]];
      if (!a || !a.alive) continue;
      lo = [Math.min(lo[0], R.x[i]), Math.min(lo[1], R.y[i])];
      hi = [Math.max(hi[0], R.x[i]), Math.max(hi[1], R.y[i])];
    }
    if (!isFinite(lo[0])) return [0, 0, size];
    const side = Math.min(size, 50 * Math.ceil(Math.max(200, hi[0] - lo[0] + 120, hi[1] - lo[1] + 120) / 50));
    const want = [(lo[0] + hi[0]) / 2 - side / 2, (lo[1] + hi[1]) / 2 - side / 2];
    // move the view smoothly: a jump every frame is hard to follow
    const cur = this._v && this._v[2] === side ? this._v : [...want, side];
    const k = 0.15;
    const v = [cur[0] + (want[0] - cur[0]) * k, cur[1] + (want[1] - cur[1]) * k, side];
    v[0] = Math.max(0, Math.min(size - side, v[0])); v[1] = Math.max(0, Math.min(size - side, v[1]));
    this._v = v;
    return v;
  }

  drawGrid(ctx, X, Y, x0, y0, side, s) {
    const step = side > 600 ? 100 : 50;
    ctx.strokeStyle = "#ebe7dc"; ctx.lineWidth = 1;
    for (let g = Math.ceil(x0 / step) * step; g <= x0 + side; g += step) { ctx.beginPath(); ctx.moveTo(X(g), Y(y0)); ctx.lineTo(X(g), Y(y0 + side)); ctx.stroke(); }
    for (let g = Math.ceil(y0 / step) * step; g <= y0 + side; g += step) { ctx.beginPath(); ctx.moveTo(X(x0), Y(g)); ctx.lineTo(X(x0 + side), Y(g)); ctx.stroke(); }
  }

  legend(R) {
    const el = document.getElementById("legend");
    const types = [...new Set(R.types)];
    const item = (svg, label) => `<span class="lg">${svg}${label}</span>`;
    const icon = (t) => {
      const c = document.createElement("canvas"); c.width = 16; c.height = 16;
      shape(c.getContext("2d"), TYPE_SHAPES[t] || "circle", 8, 8, 5, -Math.PI / 2, "#555", "#555");
      return `<img src="${c.toDataURL()}" alt="">`;
    };
    el.innerHTML = types.map((t) => item(icon(t), t)).join("") +
      item(`<span class="lg-dep"></span>`, "deposit") + item(`<span class="lg-arch">+</span>`, "archer") +
      item(`<span class="lg-hollow"></span>`, "no agent");
    this.legendDone = true;
  }
}

function shape(ctx, kind, x, y, r, theta, fill, stroke) {
  ctx.save();
  ctx.translate(x, y);
  ctx.rotate(-theta);
  ctx.beginPath();
  if (kind === "square") ctx.rect(-r, -r, 2 * r, 2 * r);
  else if (kind === "triangle") { ctx.moveTo(r * 1.3, 0); ctx.lineTo(-r, r); ctx.lineTo(-r, -r); ctx.closePath(); }
  else if (kind === "diamond") { ctx.moveTo(r * 1.6, 0); ctx.lineTo(0, r * 0.8); ctx.lineTo(-r, 0); ctx.lineTo(0, -r * 0.8); ctx.closePath(); }
  else ctx.arc(0, 0, r, 0, 2 * Math.PI);
  ctx.fillStyle = fill; ctx.fill();
  ctx.strokeStyle = stroke; ctx.lineWidth = 1.5; ctx.stroke();
  ctx.restore();
}
