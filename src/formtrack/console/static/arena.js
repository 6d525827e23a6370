// The arena to scale on a canvas: grid in metres, arena boundary, trails, m(t), links, ghosts at
// z*, robots (disc, heading and the two marks for unicycles), the worst robot and the target.
// Every kind of shape is one path drawn in one batch, so 10^3 robots cost a few fill/stroke calls.

import { FIELDS, X, Y, TH, ZX, ZY } from "./frames.js";

export const COLORS = {
  background: "#ffffff",
  grid: "#e9e9ee",
  gridLabel: "#8a8a92",
  arena: "#2b2b30",
  trail: "rgba(31, 95, 168, 0.28)",
  mTrail: "rgba(123, 63, 160, 0.75)",
  link: "#a3abb5",
  ghost: "rgba(31, 95, 168, 0.55)",
  robot: "#1f5fa8",
  leader: "#d4380d",
  saturated: "#e0a100",
  heading: "#0d2f57",
  rearMark: "#111111",
  frontMark: "#ffffff",
  worst: "#ff7a00",
  m: "#7b3fa0",
  target: "#c0187a",
};

const MARGIN = 28; // px around the view
const MAX_TRAILS = 200; // robots that get a trail
// One trail point per 100 ms of run time: the trails change ten times a second, so they are
// drawn into the background layer then, not in every frame.
const TRAIL_SECONDS = 10, TRAIL_POINTS = 100;
const M_SECONDS = 30, M_POINTS = 300;

/** A ring of 2-D points sampled at most every `seconds / cap` s of run time. */
class Ring {
  constructor(rows, cap, seconds) {
    this.rows = rows; this.cap = cap; this.every = seconds / cap;
    this.xs = new Float32Array(rows * cap); this.ys = new Float32Array(rows * cap);
    this.len = 0; this.head = 0; this.lastT = -Infinity;
  }
  due(t) {
    if (t < this.lastT) { this.len = 0; this.head = 0; this.lastT = -Infinity; } // a new run
    return t - this.lastT >= this.every;
  }
  commit(t) {
    this.lastT = t; this.head = (this.head + 1) % this.cap; this.len = Math.min(this.len + 1, this.cap);
  }
  set(row, x, y) { const k = row * this.cap + this.head; this.xs[k] = x; this.ys[k] = y; }
  /** Add row's polyline (oldest first) to the current path of ctx, through `map`. */
  trace(ctx, row, sx, sy) {
    if (this.len < 2) return;
    const base = row * this.cap;
    let k = (this.head - this.len + this.cap) % this.cap; // the oldest point
    ctx.moveTo(sx(this.xs[base + k]), sy(this.ys[base + k]));
    for (let j = 1; j < this.len; j++) {
      k = (k + 1) % this.cap;
      ctx.lineTo(sx(this.xs[base + k]), sy(this.ys[base + k]));
    }
  }
}

function niceStep(span) {
  const raw = span / 8;
  const p = 10 ** Math.floor(Math.log10(raw));
  for (const f of [1, 2, 5, 10]) if (f * p >= raw) return f * p;
  return 10 * p;
}

export class Arena {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d", { alpha: false });
    this.grid = document.createElement("canvas"); // grid, labels, arena boundary
    this.back = document.createElement("canvas"); // the grid and the trails
    this.info = null; this.view = null; this.state = null; this.px = null; this.py = null;
    this.cssW = 0; this.cssH = 0; this.dpr = 1;
    this.scale = 1; this.left = 0; this.top = 0;
    this.gridStale = true; this.backStale = true;
    this.trailRows = new Int32Array(0);
    this.trails = null; this.mRing = new Ring(1, M_POINTS, M_SECONDS);
  }

  setInfo(info) {
    this.info = info;
    const n = info.n | 0;
    const rows = [];
    if (n <= MAX_TRAILS) {
      for (let i = 0; i < n; i++) rows.push(i);
    } else { // evenly spaced robots, and the leader(s)
      const leaders = (info.parents || []).map((p, i) => (p < 0 ? i : -1)).filter((i) => i >= 0);
      const stride = n / (MAX_TRAILS - leaders.length);
      for (let j = 0; rows.length < MAX_TRAILS - leaders.length; j++) rows.push(Math.floor(j * stride));
      for (const i of leaders) if (!rows.includes(i)) rows.push(i);
    }
    this.trailRows = Int32Array.from(rows);
    this.trails = new Ring(rows.length, TRAIL_POINTS, TRAIL_SECONDS);
    this.mRing = new Ring(1, M_POINTS, M_SECONDS);
    this.view = Array.isArray(info.view) && info.view.length === 4 ? info.view.slice() : null;
    this.gridStale = true;
  }

  /** Take a decoded state: remember it, feed the trails (decimated in time). */
  push(state) {
    this.state = state;
    if (!this.info) return;
    if (!this.view) this.view = this.fitView(state);
    const t = state.header.t;
    const d = state.data, l = this.offset();
    if (this.trails && this.trails.due(t)) {
      for (let j = 0; j < this.trailRows.length; j++) {
        const o = this.trailRows[j] * FIELDS, th = d[o + TH];
        this.trails.set(j, l ? d[o + X] + l * Math.cos(th) : d[o + X], l ? d[o + Y] + l * Math.sin(th) : d[o + Y]);
      }
      this.trails.commit(t);
      this.backStale = true;
    }
    const m = state.header.m;
    if (m && this.mRing.due(t)) { this.mRing.set(0, m[0], m[1]); this.mRing.commit(t); this.backStale = true; }
    if (!Array.isArray(this.info.arena)) this.growView(state);
  }

  /** Without an arena the operator may drive anywhere: widen the view (never narrow it) to
   *  keep the robots, m and the target on the canvas. */
  growView(state) {
    const v = this.view, d = state.data, h = state.header;
    let x0 = v[0], y0 = v[1], x1 = v[2], y1 = v[3];
    const grow = (x, y) => {
      if (!Number.isFinite(x) || !Number.isFinite(y)) return;
      x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y);
    };
    for (let i = 0; i < state.n; i++) grow(d[i * FIELDS + X], d[i * FIELDS + Y]);
    if (h.m) grow(h.m[0], h.m[1]);
    if (h.target) grow(h.target[0], h.target[1]);
    if (x0 === v[0] && y0 === v[1] && x1 === v[2] && y1 === v[3]) return;
    const pad = 0.25 * Math.max(x1 - x0, y1 - y0);
    this.view = [
      x0 < v[0] ? x0 - pad : v[0], y0 < v[1] ? y0 - pad : v[1],
      x1 > v[2] ? x1 + pad : v[2], y1 > v[3] ? y1 + pad : v[3],
    ];
    this.gridStale = true;
  }

  offset() { return this.info && this.info.model === "unicycle" ? +this.info.offset_distance || 0 : 0; }

  /** A view around the first state's robots and targets when the session gives none. */
  fitView(state) {
    let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
    const grow = (x, y) => {
      if (Number.isFinite(x) && Number.isFinite(y)) {
        x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y);
      }
    };
    for (let i = 0; i < state.n; i++) {
      const o = i * FIELDS;
      grow(state.data[o + X], state.data[o + Y]); grow(state.data[o + ZX], state.data[o + ZY]);
    }
    for (const p of this.info.arena || []) grow(p[0], p[1]);
    if (state.header.m) grow(state.header.m[0], state.header.m[1]);
    if (!Number.isFinite(x0)) return [-5, -5, 5, 5];
    const pad = Math.max(1, 0.15 * Math.max(x1 - x0, y1 - y0));
    return [x0 - pad, y0 - pad, x1 + pad, y1 + pad];
  }

  resize() {
    const r = this.canvas.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(r.width)), h = Math.max(1, Math.round(r.height));
    if (w === this.cssW && h === this.cssH && dpr === this.dpr) return;
    this.cssW = w; this.cssH = h; this.dpr = dpr;
    this.canvas.width = Math.round(w * dpr); this.canvas.height = Math.round(h * dpr);
    this.gridStale = true;
  }

  layout() {
    const v = this.view || [-5, -5, 5, 5];
    const dx = Math.max(v[2] - v[0], 1e-9), dy = Math.max(v[3] - v[1], 1e-9);
    const s = Math.max(1e-9, Math.min((this.cssW - 2 * MARGIN) / dx, (this.cssH - 2 * MARGIN) / dy));
    this.scale = s;
    this.left = (this.cssW - s * dx) / 2 - s * v[0]; // screen x = left + s x
    this.top = (this.cssH - s * dy) / 2 + s * v[3]; // screen y = top - s y (y up)
  }

  /** World (m) -> CSS pixels relative to the canvas' top-left corner. */
  toScreen(x, y) { return [this.left + this.scale * x, this.top - this.scale * y]; }

  /** CSS pixels relative to the canvas -> world (m). */
  toWorld(px, py) { return [(px - this.left) / this.scale, (this.top - py) / this.scale]; }

  drawGrid() {
    const g = this.grid, c = g.getContext("2d");
    g.width = this.canvas.width; g.height = this.canvas.height;
    c.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    c.fillStyle = COLORS.background; c.fillRect(0, 0, this.cssW, this.cssH);
    const [wx0, wy1] = this.toWorld(0, 0), [wx1, wy0] = this.toWorld(this.cssW, this.cssH);
    const step = niceStep(Math.max(wx1 - wx0, wy1 - wy0) * 0.6);
    const digits = Math.max(0, -Math.floor(Math.log10(step)));
    const label = (u) => (Math.abs(u) < step * 1e-6 ? 0 : u).toFixed(digits); // no "-0.0"
    c.strokeStyle = COLORS.grid; c.lineWidth = 1; c.beginPath();
    for (let x = Math.ceil(wx0 / step) * step; x <= wx1; x += step) {
      const px = Math.round(this.toScreen(x, 0)[0]) + 0.5; c.moveTo(px, 0); c.lineTo(px, this.cssH);
    }
    for (let y = Math.ceil(wy0 / step) * step; y <= wy1; y += step) {
      const py = Math.round(this.toScreen(0, y)[1]) + 0.5; c.moveTo(0, py); c.lineTo(this.cssW, py);
    }
    c.stroke();
    c.fillStyle = COLORS.gridLabel; c.font = "11px system-ui, sans-serif"; c.textBaseline = "top";
    for (let x = Math.ceil(wx0 / step) * step; x <= wx1; x += step) {
      const px = this.toScreen(x, 0)[0];
      if (px > 44) c.fillText(`${label(x)} m`, px + 3, this.cssH - 14); // clear of y labels
    }
    for (let y = Math.ceil(wy0 / step) * step; y <= wy1; y += step) {
      const py = this.toScreen(0, y)[1];
      if (py < this.cssH - 30) c.fillText(`${label(y)} m`, 3, py + 2); // clear of x labels
    }
    const arena = this.info && this.info.arena;
    if (Array.isArray(arena) && arena.length >= 3) {
      c.strokeStyle = COLORS.arena; c.lineWidth = 2; c.beginPath();
      arena.forEach((p, i) => { const [sx, sy] = this.toScreen(p[0], p[1]); i ? c.lineTo(sx, sy) : c.moveTo(sx, sy); });
      c.closePath(); c.stroke();
    }
    this.gridStale = false; this.backStale = true;
  }

  /** The background layer: the grid, then the trails and m(t)'s trail. */
  drawBack() {
    const b = this.back, c = b.getContext("2d", { alpha: false });
    if (b.width !== this.canvas.width || b.height !== this.canvas.height) {
      b.width = this.canvas.width; b.height = this.canvas.height;
    }
    c.setTransform(1, 0, 0, 1, 0, 0); c.drawImage(this.grid, 0, 0);
    c.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    const s = this.scale, L = this.left, T = this.top;
    const sx = (x) => L + s * x, sy = (y) => T - s * y;
    c.lineWidth = 1; c.strokeStyle = COLORS.trail; c.beginPath();
    if (this.trails) for (let j = 0; j < this.trailRows.length; j++) this.trails.trace(c, j, sx, sy);
    c.stroke();
    c.lineWidth = 1.5; c.strokeStyle = COLORS.mTrail; c.beginPath();
    this.mRing.trace(c, 0, sx, sy); c.stroke();
    this.backStale = false;
  }

  /** Draw one frame (called from requestAnimationFrame). */
  draw() {
    this.resize(); this.layout();
    if (this.gridStale) this.drawGrid();
    if (this.backStale) this.drawBack();
    const ctx = this.ctx;
    ctx.setTransform(1, 0, 0, 1, 0, 0); ctx.drawImage(this.back, 0, 0);
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    const st = this.state;
    if (!st || !this.info) {
      ctx.fillStyle = COLORS.gridLabel; ctx.font = "14px system-ui, sans-serif";
      ctx.fillText("waiting for the first sample…", MARGIN, MARGIN);
      return;
    }
    const s = this.scale, L = this.left, T = this.top;
    const sx = (x) => L + s * x, sy = (y) => T - s * y;
    const d = st.data, n = st.n, l = this.offset(), uni = l !== 0;
    const parents = this.info.parents || [];
    const big = n > MAX_TRAILS;

    // Screen positions of the controlled points, once (buffers kept between frames).
    if (!this.px || this.px.length !== n) { this.px = new Float32Array(n); this.py = new Float32Array(n); }
    const px = this.px, py = this.py;
    for (let i = 0; i < n; i++) {
      const o = i * FIELDS, th = d[o + TH];
      px[i] = sx(uni ? d[o + X] + l * Math.cos(th) : d[o + X]);
      py[i] = sy(uni ? d[o + Y] + l * Math.sin(th) : d[o + Y]);
    }
    ctx.lineWidth = 1; ctx.strokeStyle = COLORS.link; ctx.beginPath();
    for (let i = 0; i < n; i++) {
      const p = parents[i];
      if (p >= 0 && p < n) { ctx.moveTo(px[i], py[i]); ctx.lineTo(px[p], py[p]); }
    }
    ctx.stroke();

    const rGhost = Math.max(3, Math.min(8, 0.05 * s));
    ctx.strokeStyle = COLORS.ghost; ctx.beginPath();
    for (let i = 0; i < n; i++) {
      const o = i * FIELDS, gx = sx(d[o + ZX]), gy = sy(d[o + ZY]);
      if (big) ctx.rect(gx - 1.5, gy - 1.5, 3, 3); // a filled dot: cheaper than 10^3 outlines
      else { ctx.moveTo(gx + rGhost, gy); ctx.arc(gx, gy, rGhost, 0, 2 * Math.PI); }
    }
    if (big) { ctx.fillStyle = COLORS.ghost; ctx.fill(); } else ctx.stroke();

    this.drawBodies(st, sx, sy, uni, l, parents);
    this.drawMarkers(st, px, py, sx, sy);
  }

  /** Disc sprites of radius r (CSS px) for the robot, saturated and leader colours. */
  sprites(r) {
    const key = `${r}@${this.dpr}`;
    if (this.spriteKey === key) return this.spriteCache;
    const rr = r * this.dpr, size = Math.ceil(2 * rr + 2);
    const images = [COLORS.robot, COLORS.saturated, COLORS.leader].map((color) => {
      const c = document.createElement("canvas");
      c.width = size; c.height = size;
      const g = c.getContext("2d");
      g.fillStyle = color; g.beginPath(); g.arc(size / 2, size / 2, rr, 0, 2 * Math.PI); g.fill();
      return c;
    });
    this.spriteKey = key; this.spriteCache = { images, size };
    return this.spriteCache;
  }

  drawBodies(st, sx, sy, uni, l, parents) {
    const ctx = this.ctx, d = st.data, n = st.n, s = this.scale;
    // To scale, but never wider than a third of the mean spacing of a dense fleet.
    const v = this.view || [-5, -5, 5, 5];
    const spacing = Math.sqrt(((v[2] - v[0]) * (v[3] - v[1])) / Math.max(1, n)) * s;
    const r = Math.max(2, Math.min(14, spacing / 3, (uni ? Math.max(l, 0.08) : 0.06) * s));
    // Discs are stamped from a sprite per colour: a bitmap copy is far cheaper to raster
    // than 10^3 antialiased arcs in one path.
    const sprites = this.sprites(r);
    const kind = (i) => ((parents[i] ?? 0) < 0 ? 2 : st.saturated[i] ? 1 : 0);
    const half = sprites.size / 2;
    ctx.setTransform(1, 0, 0, 1, 0, 0); // the sprites are in device pixels
    const k = this.dpr;
    for (let i = 0; i < n; i++) {
      const o = i * FIELDS;
      ctx.drawImage(sprites.images[kind(i)], Math.round(k * sx(d[o + X]) - half), Math.round(k * sy(d[o + Y]) - half));
    }
    ctx.setTransform(k, 0, 0, k, 0, 0);
    if (!uni) return;
    // Heading line from the rear mark (x, y) to the front mark (x, y) + l (cos, sin).
    ctx.lineWidth = Math.max(1, r / 5); ctx.strokeStyle = COLORS.heading; ctx.beginPath();
    const ls = l * s;
    for (let i = 0; i < n; i++) {
      const o = i * FIELDS, x = sx(d[o + X]), y = sy(d[o + Y]), th = d[o + TH];
      ctx.moveTo(x, y); ctx.lineTo(x + ls * Math.cos(th), y - ls * Math.sin(th));
    }
    ctx.stroke();
    if (r < 4 || n > MAX_TRAILS) return; // marks too small to see
    const q = Math.max(1.5, r / 4);
    ctx.fillStyle = COLORS.rearMark; ctx.beginPath();
    for (let i = 0; i < n; i++) {
      const o = i * FIELDS; ctx.rect(sx(d[o + X]) - q, sy(d[o + Y]) - q, 2 * q, 2 * q);
    }
    ctx.fill();
    ctx.fillStyle = COLORS.frontMark; ctx.strokeStyle = COLORS.heading; ctx.lineWidth = 1; ctx.beginPath();
    for (let i = 0; i < n; i++) {
      const o = i * FIELDS, th = d[o + TH];
      const fx = sx(d[o + X]) + ls * Math.cos(th), fy = sy(d[o + Y]) - ls * Math.sin(th);
      ctx.moveTo(fx + q, fy); ctx.arc(fx, fy, q, 0, 2 * Math.PI);
    }
    ctx.fill(); ctx.stroke();
  }

  drawMarkers(st, px, py, sx, sy) {
    const ctx = this.ctx, h = st.header;
    const w = h.worst;
    if (Number.isInteger(w) && w >= 0 && w < st.n && st.n > 1) {
      ctx.strokeStyle = COLORS.worst; ctx.lineWidth = 2; ctx.beginPath();
      ctx.arc(px[w], py[w], 10, 0, 2 * Math.PI); ctx.stroke();
    }
    if (h.m) {
      const mx = sx(h.m[0]), my = sy(h.m[1]);
      ctx.fillStyle = COLORS.m; ctx.beginPath();
      ctx.moveTo(mx, my - 6); ctx.lineTo(mx + 6, my); ctx.lineTo(mx, my + 6); ctx.lineTo(mx - 6, my);
      ctx.closePath(); ctx.fill();
      if (h.dm) { // dm/dt as an arrow of one second
        ctx.strokeStyle = COLORS.m; ctx.lineWidth = 1.5; ctx.beginPath();
        ctx.moveTo(mx, my); ctx.lineTo(sx(h.m[0] + h.dm[0]), sy(h.m[1] + h.dm[1])); ctx.stroke();
      }
    }
    if (h.target) {
      const tx = sx(h.target[0]), ty = sy(h.target[1]);
      ctx.strokeStyle = COLORS.target; ctx.lineWidth = 2; ctx.beginPath();
      ctx.arc(tx, ty, 8, 0, 2 * Math.PI);
      ctx.moveTo(tx - 12, ty); ctx.lineTo(tx + 12, ty); ctx.moveTo(tx, ty - 12); ctx.lineTo(tx, ty + 12);
      ctx.stroke();
    }
  }
}
