// formtrack console page: the WebSocket client of docs/console.md, the operator's inputs, the
// status line, and the requestAnimationFrame loop that draws the arena and the plots.
//
// For tests and benchmarks the page exposes `window.formtrackConsole` (read-only use):
//   frames          number of arena frames drawn (at a requestAnimationFrame after a change: a new
//                   state, the info, the end, a resize; at least every 250 ms)
//   fps             frames drawn per second, measured over the last ~0.5 s
//   drawMs          time (ms) one frame's drawing takes (arena and plots), a running mean
//   states          number of state messages decoded
//   lastState       the last state's JSON header ({seq, t, state, m, dm, target, n, e_tilde, ...})
//   role            "control" | "watch" | null (not connected yet)
//   info            the session's info() from the hello message
//   connected       true while the WebSocket is open
//   ended           the server's {"type": "end", state, reason, folder} message, or null
//   lastError       the last {"type": "error"} message text, or null
//   lastEvent       the last session event (a dict as in events.jsonl), or null
//   sent            the client messages sent, as a count
//   sentOps         the same by op: {"target": 12, "velocity": 3, "ping": 2, ...}
//   inputLatency    event-to-send latencies (ms) of the last 1000 inputs (drag, click, keys, gamepad):
//                   performance.now() at ws.send minus the input event's timeStamp
//   inputLog        the same inputs as [message, event time, send time] (ms since the Unix epoch,
//                   by Date.now() at the send), to match them with what the server received
//   toScreen(x, y)  world (m) -> [px, py] CSS pixels relative to the arena canvas' top-left corner
//   toWorld(px, py) the inverse
//   colors          the arena's colours (COLORS in arena.js)
//   decode(buf)     the binary state decoder (frames.js)
//   benchDraw(k)    draw the arena k times at once, each rasterised (getImageData forces it), the
//                   trails' layer redrawn in one frame of 6 as at 60 frames/s: {min, median, mean,
//                   max} ms per frame, the drawing cost without the frame clock

import { Arena, COLORS } from "./arena.js";
import { decodeState } from "./frames.js";
import { Plots } from "./plots.js";

const $ = (id) => document.getElementById(id);
const token = new URLSearchParams(location.search).get("token");
const RESEND_MS = 100; // velocity re-sent while held (the server's dead man is 0.5 s)
const STATUS_MS = 100; // DOM status refresh
const DEADZONE = 0.15; // gamepad stick
const KEYS = {
  ArrowUp: [0, 1], ArrowDown: [0, -1], ArrowLeft: [-1, 0], ArrowRight: [1, 0],
  KeyW: [0, 1], KeyS: [0, -1], KeyA: [-1, 0], KeyD: [1, 0],
};

const arena = new Arena($("arena"));
const plots = new Plots($("plot-errors"), $("plot-delta"), $("wheels"), $("wheels-note"));
const api = {
  frames: 0, fps: 0, drawMs: 0, states: 0, lastState: null, role: null, info: null, connected: false,
  ended: null, lastError: null, lastEvent: null, sent: 0, sentOps: {}, inputLatency: [], inputLog: [],
  toScreen: (x, y) => arena.toScreen(x, y),
  toWorld: (px, py) => arena.toWorld(px, py),
  colors: COLORS,
  decode: decodeState,
  benchDraw,
};
window.formtrackConsole = api;

function benchDraw(k = 30) {
  const ctx = $("arena").getContext("2d"), times = [];
  for (let i = 0; i < k; i++) {
    const t0 = performance.now();
    if (i % 6 === 0) arena.backStale = true; // the trails change 10 times a second: 1 frame in 6
    arena.draw();
    ctx.getImageData(0, 0, 1, 1);
    times.push(performance.now() - t0);
  }
  const mean = times.reduce((a, b) => a + b, 0) / k;
  times.sort((a, b) => a - b);
  return { min: times[0], median: times[k >> 1], mean, max: times[k - 1] };
}

let ws = null;
let state = null; // the last decoded state
// Drawing is the page's largest cost (headless Chromium rasterises the canvas in software, on
// the cores the control loop also needs): a frame is drawn when something changed (a state,
// the run's info or end, a resize), and at least every REDRAW_MS, not at every display frame.
let dirty = true;
const REDRAW_MS = 250;
let lastDraw = -Infinity;
let reconnectMs = 500;
let rtt = null;

// ---------------------------------------------------------------- connection

function connect() {
  const url = `${location.protocol === "https:" ? "wss:" : "ws:"}//${location.host}/ws` +
    (token ? `?token=${encodeURIComponent(token)}` : "");
  ws = new WebSocket(url);
  ws.binaryType = "arraybuffer";
  ws.onopen = () => {
    api.connected = true; reconnectMs = 500;
    document.body.classList.remove("disconnected", "connecting");
    send({ op: "subscribe", format: "binary", rate: 60 });
  };
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") onText(ev.data);
    else onState(safeDecode(ev.data));
  };
  ws.onclose = () => {
    api.connected = false; setRole(null); updateStatus();
    document.body.classList.add("disconnected");
    if (api.ended) return;
    $("role-badge").textContent = "disconnected: reconnecting…";
    setTimeout(connect, reconnectMs);
    reconnectMs = Math.min(5000, reconnectMs * 2);
  };
}

function safeDecode(buffer) {
  try { return decodeState(buffer); } catch (err) { showError(String(err.message || err)); return null; }
}

/** Send one client message; `timeStamp` (an input event's) records the event-to-send latency. */
function send(msg, timeStamp) {
  if (!ws || ws.readyState !== WebSocket.OPEN) return false;
  ws.send(JSON.stringify(msg));
  api.sent++;
  api.sentOps[msg.op] = (api.sentOps[msg.op] || 0) + 1;
  if (timeStamp !== undefined) {
    const now = performance.now();
    api.inputLatency.push(now - timeStamp);
    const wall = Date.now(); // the system clock (performance.timeOrigin may drift from it)
    api.inputLog.push([msg, wall - (now - timeStamp), wall]);
    if (api.inputLatency.length > 1000) { api.inputLatency.shift(); api.inputLog.shift(); }
  }
  return true;
}

function onText(text) {
  let msg;
  try { msg = JSON.parse(text); } catch { showError("server sent a text frame that is not JSON"); return; }
  switch (msg.type) {
    case "hello": onHello(msg); break;
    case "role": setRole(msg.role); break;
    case "event": onEvent(msg.event); break;
    case "error": showError(msg.error); break;
    case "end": onEnd(msg); break;
    case "pong": if (typeof msg.id === "number") rtt = performance.now() - msg.id; break;
    default: break;
  }
}

function onHello(msg) {
  const info = msg.info || {};
  api.info = info;
  arena.setInfo(info); plots.setInfo(info);
  dirty = true;
  document.body.classList.toggle("not-drivable", !info.drivable);
  showHint(info);
  if (info.name) $("title").textContent = `formtrack console · ${info.name}`;
  fillParams(info.params || {}, info.shapes);
  setRole(msg.role);
}

function showHint(info) {
  $("hint").textContent = info.drivable
    ? "drag or click: target · arrows / WASD / gamepad: drive · Space: STOP"
    : "this run's path is not an operator path: watch, pause and stop (Space)";
}

function onState(st) {
  if (!st) return;
  state = st; api.states++; api.lastState = st.header;
  arena.push(st); plots.push(st);
  dirty = true;
  if (st.header.event) api.lastEvent = st.header.event;
}

function onEvent(ev) {
  api.lastEvent = ev;
  if (ev && ev.event === "set" && typeof ev.path === "string") {
    const el = document.querySelector(`[data-path="${CSS.escape(ev.path)}"]`);
    if (el && document.activeElement !== el) el.value = String(ev.value);
  }
}

function onEnd(msg) {
  api.ended = msg;
  dirty = true;
  const banner = $("end-banner");
  banner.hidden = false;
  banner.classList.toggle("stopped", msg.state === "stopped");
  $("end-title").textContent = msg.state === "finished" ? "Run finished" : `Run ${msg.state || "ended"}`;
  $("end-reason").textContent = msg.reason ? `(${msg.reason})` : "";
  $("end-folder").textContent = msg.folder || "(no folder)";
  document.body.classList.add("ended");
  releaseAll(false);
  updateEnabled();
  updateStatus();
}

function setRole(role) {
  api.role = role;
  document.body.classList.toggle("role-control", role === "control");
  document.body.classList.toggle("role-watch", role === "watch");
  $("role-badge").textContent = role === "control" ? "in control" : role === "watch" ? "watching" : api.ended ? "ended" : "connecting";
  if (role === "watch") $("hint").textContent = "watching: Take control to drive · Space: STOP (anyone may stop)";
  else if (role === "control" && api.info) showHint(api.info);
  if (role !== "control") releaseAll(false);
  updateEnabled();
}

function updateEnabled() {
  const control = api.role === "control" && !api.ended;
  for (const el of document.querySelectorAll(".needs-control")) el.disabled = !control;
  $("btn-take").disabled = api.role !== "watch" || !!api.ended;
}

let errorTimer = null;
function showError(text) {
  api.lastError = text;
  $("st-error").textContent = text;
  clearTimeout(errorTimer);
  errorTimer = setTimeout(() => { $("st-error").textContent = ""; }, 8000);
}

// ---------------------------------------------------------------- controls

const driving = () => api.role === "control" && !api.ended && !!(api.info && api.info.drivable);

$("btn-start").addEventListener("click", (e) => send({ op: "start" }, e.timeStamp));
$("btn-pause").addEventListener("click", (e) => send({ op: "pause" }, e.timeStamp));
$("btn-finish").addEventListener("click", (e) => send({ op: "finish" }, e.timeStamp));
$("btn-take").addEventListener("click", (e) => send({ op: "take_control" }, e.timeStamp));
$("btn-stop").addEventListener("click", (e) => stop(e.timeStamp));

function stop(timeStamp) {
  releaseAll(false);
  if (!send({ op: "stop" }, timeStamp)) showError("not connected: STOP could not be sent");
}

function fillParams(params, shapes) {
  if (Array.isArray(shapes) && shapes.length) {
    $("sel-shape").replaceChildren(...shapes.map((s) => new Option(s, s)));
  }
  const set = (id, v) => { if (v !== undefined && v !== null) $(id).value = String(v); };
  set("sel-law", params.law); set("sel-velocities", params.velocities);
  set("in-k", params.k); set("in-km", params.km); set("in-tau", params.tau);
  set("sel-shape", params.shape);
}

for (const el of document.querySelectorAll("[data-path]")) {
  el.addEventListener("change", (e) => {
    if (api.role !== "control") return;
    let value = el.value;
    if (el.type === "number") {
      value = Number(el.value);
      if (el.value.trim() === "" || !Number.isFinite(value)) {
        showError(`${el.dataset.path} must be a finite number, got '${el.value}'`);
        return;
      }
    }
    send({ op: "set", path: el.dataset.path, value }, e.timeStamp);
  });
}
$("param-form").addEventListener("submit", (e) => e.preventDefault());

// ---------------------------------------------------------------- target: drag and click

const canvas = $("arena");
let dragging = false;
let pendingTarget = null; // {x, y, timeStamp}: throttled to the display rate
let lastTargetSent = -Infinity;
let displayInterval = 1000 / 60;
// Targets go out at once unless one went out less than half a frame ago (and never more than
// ~166/s, under the server's 200 messages/s); a held-back one goes at the next frame. Browsers
// deliver pointer moves frame-aligned, so in practice that is one target per displayed frame.
const targetSpacing = () => Math.max(displayInterval / 2, 6);

function worldAt(e) {
  const r = canvas.getBoundingClientRect();
  return arena.toWorld(e.clientX - r.left, e.clientY - r.top);
}

function queueTarget(e) {
  const [x, y] = worldAt(e);
  if (!Number.isFinite(x) || !Number.isFinite(y)) return;
  pendingTarget = { x, y, timeStamp: e.timeStamp };
  if (performance.now() - lastTargetSent >= targetSpacing()) flushTarget();
}

let lastTarget = null; // [x, y] sent last: the same point is not sent twice in a row
function flushTarget() {
  if (!pendingTarget) return;
  const p = pendingTarget;
  pendingTarget = null;
  if (!driving() || (lastTarget && lastTarget[0] === p.x && lastTarget[1] === p.y)) return;
  lastTargetSent = performance.now();
  lastTarget = [p.x, p.y];
  send({ op: "target", x: p.x, y: p.y }, p.timeStamp);
}

canvas.addEventListener("pointerdown", (e) => {
  if (e.button !== 0) return;
  canvas.focus();
  dragging = true;
  canvas.setPointerCapture(e.pointerId);
  queueTarget(e);
  e.preventDefault();
});
// pointerrawupdate (Chromium, secure contexts such as localhost) is delivered as the input
// arrives, not aligned to the next animation frame as pointermove is: up to a frame sooner.
const MOVE = "onpointerrawupdate" in window ? "pointerrawupdate" : "pointermove";
canvas.addEventListener(MOVE, (e) => { if (dragging) queueTarget(e); });
const endDrag = (e) => {
  if (!dragging) return;
  dragging = false;
  queueTarget(e); flushTarget(); // the point released on is always sent
};
canvas.addEventListener("pointerup", endDrag);
canvas.addEventListener("pointercancel", () => { dragging = false; pendingTarget = null; });

// ---------------------------------------------------------------- velocity: keys and gamepad

const held = new Set();
let resendTimer = null;
let padActive = false, lastPadSend = -Infinity;

function keyVelocity() {
  let vx = 0, vy = 0;
  for (const code of held) { vx += KEYS[code][0]; vy += KEYS[code][1]; }
  const norm = Math.hypot(vx, vy);
  if (norm === 0) return null;
  const v = +api.info.max_speed || 0;
  return { vx: (v * vx) / norm, vy: (v * vy) / norm };
}

function sendKeys(timeStamp) {
  const vel = keyVelocity();
  if (vel) send({ op: "velocity", vx: vel.vx, vy: vel.vy }, timeStamp);
  else send({ op: "hold" }, timeStamp);
}

/** Forget every held key (and the resend timer); `hold` sends a hold if a key was driving. */
function releaseAll(hold) {
  const was = held.size > 0;
  held.clear();
  if (resendTimer !== null) { clearInterval(resendTimer); resendTimer = null; }
  if (hold && was && api.role === "control") send({ op: "hold" });
}

const typing = (el) => el && (el.tagName === "INPUT" || el.tagName === "SELECT" || el.tagName === "TEXTAREA");

window.addEventListener("keydown", (e) => {
  if (e.code === "Space" || e.key === " ") { // STOP, always, whatever has focus
    e.preventDefault();
    if (!e.repeat) stop(e.timeStamp);
    return;
  }
  const code = KEYS[e.code] ? e.code : KEYS[e.key] ? e.key : null;
  if (!code || e.ctrlKey || e.metaKey || e.altKey || typing(document.activeElement)) return;
  e.preventDefault();
  if (e.repeat || held.has(code) || !driving()) return;
  held.add(code);
  sendKeys(e.timeStamp);
  if (resendTimer === null) resendTimer = setInterval(() => { if (driving()) sendKeys(); }, RESEND_MS);
}, true);

window.addEventListener("keyup", (e) => {
  if (e.code === "Space" || e.key === " ") { e.preventDefault(); return; } // no button "click"
  const code = KEYS[e.code] ? e.code : KEYS[e.key] ? e.key : null;
  if (!code || !held.has(code)) return;
  held.delete(code);
  if (held.size === 0) {
    clearInterval(resendTimer); resendTimer = null;
    if (driving()) send({ op: "hold" }, e.timeStamp);
  } else if (driving()) {
    sendKeys(e.timeStamp);
  }
}, true);

window.addEventListener("blur", () => releaseAll(true));
document.addEventListener("visibilitychange", () => { if (document.hidden) releaseAll(true); });

function pollGamepad(now) {
  if (!navigator.getGamepads || held.size || !driving()) return;
  const pad = Array.from(navigator.getGamepads()).find((p) => p && p.connected && p.axes.length >= 2);
  if (!pad) return;
  const ax = pad.axes[0], ay = -pad.axes[1]; // stick y points down
  const mag = Math.hypot(ax, ay);
  if (mag < DEADZONE) {
    if (padActive) { padActive = false; send({ op: "hold" }, now); }
    return;
  }
  if (now - lastPadSend < RESEND_MS) return;
  const speed = (+api.info.max_speed || 0) * Math.min(1, (mag - DEADZONE) / (1 - DEADZONE));
  padActive = true; lastPadSend = now;
  send({ op: "velocity", vx: (speed * ax) / mag, vy: (speed * ay) / mag }, pad.timestamp || now);
}

// ---------------------------------------------------------------- status and drawing

const fmt = (v, digits = 3) => (typeof v === "number" && Number.isFinite(v) ? v.toFixed(digits) : "–");

function formatEvent(ev) {
  if (!ev) return "–";
  const rest = Object.entries(ev).filter(([k]) => !["event", "t", "wall_time"].includes(k))
    .map(([k, v]) => `${k}=${typeof v === "object" ? JSON.stringify(v) : v}`).join(" ");
  return `${ev.event ?? "event"}${rest ? ` ${rest}` : ""}${typeof ev.t === "number" ? ` (t=${ev.t.toFixed(2)} s)` : ""}`;
}

function updateStatus() {
  const h = state && state.header;
  $("st-state").textContent = api.ended ? api.ended.state : h ? h.state : "–";
  $("st-role").textContent = api.role === "control" ? "control" : api.role === "watch" ? "watching" : "–";
  $("st-t").textContent = h ? `${fmt(h.t, 2)} s` : "–";
  $("st-etilde").textContent = h ? `${fmt(h.e_tilde)} m·s` : "–";
  $("st-worst").textContent = h && Number.isInteger(h.worst) ? `R${h.worst + 1}: ${fmt(h.worst_error)} m` : "–";
  const tm = (h && h.timing) || {};
  $("st-latency").textContent = `p50 ${fmt(tm.latency_ms_p50, 1)} · p99 ${fmt(tm.latency_ms_p99, 1)} ms`;
  $("st-misses").textContent = tm.deadline_misses ?? "–";
  $("st-dropped").textContent = tm.dropped_frames ?? "–";
  $("st-page").textContent = `${api.fps.toFixed(0)} fps${rtt === null ? "" : ` · rtt ${rtt.toFixed(0)} ms`}`;
  $("st-event").textContent = formatEvent(api.lastEvent);
}

let fpsT0 = performance.now(), fpsFrames = 0, lastStatus = -Infinity, rafs = 0, fpsRafs = 0;

function frame(now) {
  if (performance.now() - lastTargetSent >= targetSpacing()) flushTarget();
  pollGamepad(now);
  if (dirty || now - lastDraw >= REDRAW_MS) {
    dirty = false; lastDraw = now;
    const t0 = performance.now();
    arena.draw();
    plots.draw(now, state);
    api.drawMs = 0.9 * api.drawMs + 0.1 * (performance.now() - t0);
    api.frames++;
  }
  rafs++;
  if (now - fpsT0 >= 500) {
    api.fps = ((api.frames - fpsFrames) * 1000) / (now - fpsT0);
    const refresh = ((rafs - fpsRafs) * 1000) / (now - fpsT0); // the display's rate
    fpsT0 = now; fpsFrames = api.frames; fpsRafs = rafs;
    if (refresh > 20) displayInterval = 1000 / Math.min(120, refresh);
  }
  if (now - lastStatus >= STATUS_MS) { lastStatus = now; updateStatus(); }
  requestAnimationFrame(frame);
}

window.addEventListener("resize", () => { plots.resize(); dirty = true; });
setInterval(() => { if (api.connected) send({ op: "ping", id: performance.now() }); }, 2000);
updateEnabled();
connect();
requestAnimationFrame(frame);
