// The scrolling plots (uPlot, vendored): ||e_i|| over the last 30 s and the velocity-estimate
// error, decimated to one point per 50 ms of run time and redrawn at most 10 times a second;
// and the wheel speeds as bars (saturated robots in red).

import { FIELDS, EX, EY, WR, WL } from "./frames.js";

const WINDOW = 30; // s of run time shown
const EVERY = 0.05; // s between plotted points
const REDRAW_MS = 100;
const MAX_SERIES = 20; // robots drawn one by one; above it, max / mean / median
const PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b",
  "#e377c2", "#7f7f7f", "#bcbd22"];

/** Columns of a uPlot data set: times and one array per series, trimmed to the window. */
class Columns {
  constructor(series) { this.cols = Array.from({ length: series + 1 }, () => []); this.lastT = -Infinity; }
  due(t) {
    if (t < this.lastT) { for (const c of this.cols) c.length = 0; this.lastT = -Infinity; } // a new run
    return t - this.lastT >= EVERY;
  }
  add(t, values) {
    this.lastT = t; this.cols[0].push(t);
    for (let j = 0; j < values.length; j++) this.cols[j + 1].push(values[j]);
    let drop = 0;
    while (drop < this.cols[0].length && this.cols[0][drop] < t - WINDOW) drop++;
    if (drop) for (const c of this.cols) c.splice(0, drop);
  }
}

/** The x range: the last WINDOW s of the times shown (0..WINDOW until then). */
function lastWindow(times) {
  const last = times && times.length ? times[times.length - 1] : 0;
  return last < WINDOW ? [0, WINDOW] : [last - WINDOW, last];
}

function makePlot(el, labels, stroke) {
  if (typeof window.uPlot !== "function") return null;
  const series = [{ label: "t (s)" }].concat(labels.map((label, j) => ({
    label, stroke: stroke(j), width: 1.25, points: { show: false },
  })));
  return new window.uPlot({
    width: Math.max(200, el.clientWidth), height: 110, series,
    scales: {
      x: { time: false, range: (u) => lastWindow(u.data[0]) },
      y: { range: (u, lo, hi) => [0, Math.max(0.01, 1.1 * hi || 0)] } }, // from 0, at least 1 cm
    legend: { show: labels.length <= 6, live: false },
    cursor: { drag: { x: false, y: false } },
    axes: [{ size: 28 }, { size: 52 }],
  }, [[]].concat(labels.map(() => [])), el);
}

export class Plots {
  constructor(errorsEl, deltaEl, wheelsCanvas, wheelsNote) {
    this.errorsEl = errorsEl; this.deltaEl = deltaEl;
    this.wheels = wheelsCanvas; this.wheelsNote = wheelsNote;
    this.errors = null; this.delta = null; this.n = 0;
    this.eCols = null; this.dCols = new Columns(1);
    this.lastRedraw = 0; this.wheelMax = 0.05; this.norms = new Float64Array(0);
  }

  setInfo(info) {
    this.n = info.n | 0;
    this.norms = new Float64Array(this.n);
    const each = this.n <= MAX_SERIES;
    const labels = each
      ? Array.from({ length: this.n }, (_, i) => ((info.parents || [])[i] < 0 ? `R${i + 1} (leader)` : `R${i + 1}`))
      : ["max", "mean", "median"];
    this.errorsEl.replaceChildren(); this.deltaEl.replaceChildren();
    this.errors = makePlot(this.errorsEl, labels, (j) => PALETTE[j % PALETTE.length]);
    this.delta = makePlot(this.deltaEl, ["‖δ‖"], () => "#7b3fa0");
    this.eCols = new Columns(labels.length); this.dCols = new Columns(1);
  }

  push(state) {
    if (!this.eCols || state.n !== this.n) return;
    const t = state.header.t, d = state.data, n = state.n, norms = this.norms;
    if (this.eCols.due(t)) {
      for (let i = 0; i < n; i++) norms[i] = Math.hypot(d[i * FIELDS + EX], d[i * FIELDS + EY]);
      if (n <= MAX_SERIES) {
        this.eCols.add(t, Array.from(norms));
      } else {
        const sorted = Float64Array.from(norms).sort();
        let sum = 0; for (let i = 0; i < n; i++) sum += norms[i];
        this.eCols.add(t, [sorted[n - 1], sum / n, sorted[n >> 1]]);
      }
    }
    const dn = state.header.delta_norm;
    if (this.dCols.due(t)) this.dCols.add(t, [Number.isFinite(dn) ? dn : null]);
  }

  /** Redraw if due (from requestAnimationFrame); `state` for the wheel bars. */
  draw(now, state) {
    if (now - this.lastRedraw < REDRAW_MS) return;
    this.lastRedraw = now;
    if (this.errors && this.eCols) this.errors.setData(this.eCols.cols);
    if (this.delta) this.delta.setData(this.dCols.cols);
    if (state) this.drawWheels(state);
  }

  resize() {
    for (const [plot, el] of [[this.errors, this.errorsEl], [this.delta, this.deltaEl]]) {
      if (plot && el.clientWidth) plot.setSize({ width: el.clientWidth, height: 110 });
    }
  }

  drawWheels(state) {
    const c = this.wheels, r = c.getBoundingClientRect(), dpr = window.devicePixelRatio || 1;
    const W = Math.max(1, Math.round(r.width)), H = Math.max(1, Math.round(r.height));
    if (c.width !== Math.round(W * dpr) || c.height !== Math.round(H * dpr)) {
      c.width = Math.round(W * dpr); c.height = Math.round(H * dpr);
    }
    const ctx = c.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, W, H);
    const d = state.data, n = state.n;
    if (!n || !Number.isFinite(d[WR])) { this.wheelsNote.textContent = "(point robots: no wheels)"; return; }
    let nsat = 0, top = 0;
    for (let i = 0; i < n; i++) {
      nsat += state.saturated[i];
      top = Math.max(top, Math.abs(d[i * FIELDS + WR]), Math.abs(d[i * FIELDS + WL]));
    }
    this.wheelMax = Math.max(this.wheelMax, top);
    this.wheelsNote.textContent = `max |w| ${top.toFixed(3)} · ${nsat} of ${n} saturated`;
    const mid = H / 2, k = (mid - 4) / this.wheelMax;
    const slots = Math.min(n, Math.floor(W / 3)); // robots per column when n is large
    const per = n / slots, bw = Math.min(24, W / slots);
    for (let s = 0; s < slots; s++) {
      let wr = 0, wl = 0, sat = 0;
      for (let i = Math.floor(s * per); i < Math.floor((s + 1) * per); i++) {
        const o = i * FIELDS;
        if (Math.abs(d[o + WR]) > Math.abs(wr)) wr = d[o + WR];
        if (Math.abs(d[o + WL]) > Math.abs(wl)) wl = d[o + WL];
        sat |= state.saturated[i];
      }
      const x = s * bw, half = Math.max(1, bw / 2 - 1);
      ctx.fillStyle = sat ? "#c8102e" : "#1f5fa8";
      ctx.fillRect(x, Math.min(mid, mid - k * wr), half, Math.abs(k * wr));
      ctx.fillStyle = sat ? "#e8707f" : "#7fa6d4";
      ctx.fillRect(x + half, Math.min(mid, mid - k * wl), half, Math.abs(k * wl));
    }
    ctx.fillStyle = "#999"; ctx.fillRect(0, mid, W, 1);
  }
}
