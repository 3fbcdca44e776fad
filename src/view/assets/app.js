// swarmrig live view: draws the scene and state streamed on /ws and sends
// the operator's controls back. No external code: this file is embedded in
// the binary. `window.swarmrig` exposes the page's state (used by the
// end-to-end test and handy in the browser console).
"use strict";

const TRAIL_S = 4;        // seconds of trail behind each robot
const HISTORY_S = 180;    // seconds kept in the plots
const PAD = 28;           // canvas padding around the arena, px

const view = {
  scene: null, state: null, connected: false, messages: 0, errors: [],
  goalTeam: 0, trails: [], history: [], drawn: 0, rateHz: 0, arrivals: [],
};
window.swarmrig = view;

const $ = (id) => document.getElementById(id);
const arena = $("arena");
const ctx = arena.getContext("2d");

// Floor metres <-> canvas pixels (floor y up, canvas y down).
function transform() {
  const s = view.scene;
  const k = Math.min((arena.width - 2 * PAD) / s.width, (arena.height - 2 * PAD) / s.height);
  const ox = (arena.width - k * s.width) / 2, oy = (arena.height - k * s.height) / 2;
  return {
    k,
    px: (x) => ox + k * x,
    py: (y) => arena.height - oy - k * y,
    fx: (px) => (px - ox) / k,
    fy: (py) => (arena.height - oy - py) / k,
  };
}

// Where floor point (x, y) is on screen (client coordinates).
view.floorToClient = (x, y) => {
  const t = transform(), r = arena.getBoundingClientRect();
  return { x: r.left + t.px(x) * r.width / arena.width, y: r.top + t.py(y) * r.height / arena.height };
};

function send(msg) {
  if (view.socket && view.socket.readyState === WebSocket.OPEN) view.socket.send(JSON.stringify(msg));
}

// The session's access token, when the view needs one (a non-loopback
// bind): it comes in the page's URL (`/?token=…`) and goes on the WebSocket.
const TOKEN = new URLSearchParams(location.search).get("token");

// An element with optional class and text. Nothing from the config or the
// robots ever reaches the page as HTML: names are text, colours are style
// properties (the Content-Security-Policy forbids inline markup styles).
function el(tag, cls, text) {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  if (text !== undefined) e.textContent = text;
  return e;
}

function swatch(colour) {
  const s = el("span", "swatch");
  s.style.background = colour;
  return s;
}

function connect() {
  const query = TOKEN ? `?token=${encodeURIComponent(TOKEN)}` : "";
  const ws = new WebSocket(`ws://${location.host}/ws${query}`);
  view.socket = ws;
  ws.onopen = () => { view.connected = true; };
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    view.messages += 1;
    if (msg.type === "scene") setScene(msg);
    else if (msg.type === "state") setState(msg);
    else if (msg.type === "history") setHistory(msg.entries);
    else if (msg.type === "error") showError(msg.message);
  };
  ws.onclose = () => {
    view.connected = false;
    if (!(view.state && view.state.ended)) {
      setStatus("offline", "disconnected");
      setTimeout(connect, 1000);
    }
  };
}

function showError(text) {
  view.errors.push(text);
  $("message").textContent = text;
  setTimeout(() => { if ($("message").textContent === text) $("message").textContent = ""; }, 5000);
}

function setStatus(kind, text) {
  const el = $("status");
  el.className = "status " + kind;
  el.textContent = text;
}

// The live camera image (`capture`): fetched again as soon as one arrives,
// at most every 150 ms; the server keeps only the latest.
function refreshCamera() {
  if (view.state && view.state.ended) return;
  const img = $("camera");
  view.cameraImages = (view.cameraImages || 0) + 1;
  const query = new URLSearchParams({ n: String(view.cameraImages) });
  if (TOKEN) query.set("token", TOKEN);
  img.onload = () => setTimeout(refreshCamera, 150);
  img.onerror = () => setTimeout(refreshCamera, 1000);
  img.src = `/api/camera.jpg?${query}`;
}

function setScene(scene) {
  view.scene = scene;
  if (scene.preview && $("camera").hidden) {
    // A camera view (capture): the image and what is being done; no arena,
    // robots or plots to show.
    $("camera").hidden = false;
    const panes = [".controls", "aside", ".plots", ".clock"].map((q) => document.querySelector(q));
    for (const hide of [arena, ...panes]) hide.hidden = true;
    // "controller capture chessboard" → "capture chessboard".
    $("controller").previousSibling.textContent = "";
    refreshCamera();
  }
  view.trails = scene.robots.map(() => []);
  view.history = [];
  $("lab").textContent = scene.lab;
  $("controller").textContent = scene.controller;
  $("source").textContent = scene.source;
  arena.height = Math.round(arena.width * Math.min(1.2, (scene.height + 0.12) / (scene.width + 0.12)));
  const teams = $("teams");
  teams.replaceChildren();
  scene.teams.forEach((t, i) => {
    const label = el("label");
    const input = el("input");
    input.type = "radio";
    input.name = "goal-team";
    input.value = String(i);
    input.checked = i === view.goalTeam;
    input.onchange = () => { view.goalTeam = i; };
    label.append(input, swatch(t.colour), t.name);
    teams.appendChild(label);
  });
  const body = $("robots").querySelector("tbody");
  body.replaceChildren();
  scene.robots.forEach((r) => {
    const tr = el("tr");
    tr.dataset.robot = r.name;
    const team = scene.teams[r.team];
    const teamCell = el("td");
    teamCell.append(swatch(team.colour), team.name);
    tr.append(el("td", "", r.name), teamCell, el("td", "state"), el("td", "link"), el("td", "battery"));
    body.appendChild(tr);
  });
}

// The recent past, sent on connecting: the plots and trails start full.
function setHistory(entries) {
  if (!view.scene || !entries.length) return;
  view.history = entries.map((e) => ({ t: e.t, d: e.d_avg, m: e.m }));
  const end = entries[entries.length - 1].t;
  view.trails = view.scene.robots.map((_, i) =>
    entries.filter((e) => end - e.t <= TRAIL_S && e.poses[i]).map((e) => [e.t, e.poses[i][0], e.poses[i][1]]));
}

function setState(state) {
  if (!view.scene) return;
  const now = performance.now();
  view.arrivals.push(now);
  while (view.arrivals.length && now - view.arrivals[0] > 1000) view.arrivals.shift();
  view.rateHz = view.arrivals.length;
  const fresh = !view.state || state.t !== view.state.t;
  view.state = state;
  $("note").textContent = state.note || "";
  if (fresh) {
    state.robots.forEach((r, i) => {
      const trail = view.trails[i];
      if (r.pose && !r.lost) trail.push([state.t, r.pose[0], r.pose[1]]);
      while (trail.length && (state.t - trail[0][0] > TRAIL_S || trail[0][0] > state.t + 1)) trail.shift();
    });
    const last = view.history[view.history.length - 1];
    if (!last || state.t - last.t >= 0.1 || state.t < last.t - 1) {
      if (last && state.t < last.t - 1) view.history = [];
      view.history.push({ t: state.t, d: state.d_avg, m: state.m });
      while (view.history.length && state.t - view.history[0].t > HISTORY_S) view.history.shift();
    }
  }
  render();
}

// Several cameras: one badge each, red while the camera is silent.
function drawCameras(cameras) {
  const el = $("cameras");
  el.replaceChildren(...cameras.map((c) => {
    const span = document.createElement("span");
    span.className = "camera " + (c.up ? "up" : "down");
    const dropped = c.dropped ? `, ${c.dropped} dropped` : "";
    span.textContent = `${c.name}${c.remote ? " (node)" : ""}: ${c.up ? `${c.fps.toFixed(0)} fps${dropped}` : c.frames ? "SILENT" : "waiting"}`;
    return span;
  }));
}

function render() {
  const { scene, state } = view;
  if (scene.preview) {
    // A camera view: its image refreshes itself; only the status changes.
    setStatus(state.ended ? "ended" : "running", state.ended ? `ended: ${state.ended}` : "capturing");
    return;
  }
  $("clock").textContent = `t = ${state.t.toFixed(1)} s`;
  $("frames").textContent = state.frames;
  $("rate").textContent = `${view.rateHz} Hz`;
  drawCameras(state.cameras || []);
  if (state.ended) setStatus("ended", `ended: ${state.ended}`);
  else if (state.estop) setStatus("estop", "E-STOP");
  else if (state.startup) setStatus("startup", "start-up checks");
  else if (state.paused) setStatus("paused", "paused");
  else setStatus("running", "running");
  const pause = $("pause"), estop = $("estop");
  pause.textContent = state.paused ? "Resume" : "Pause";
  pause.classList.toggle("engaged", state.paused);
  estop.textContent = state.estop ? "Release e-stop" : "E-STOP";
  estop.classList.toggle("engaged", state.estop);
  drawArena();
  updateTable();
  drawDavg();
  drawM();
}

function drawArena() {
  const { scene, state } = view;
  const t = transform();
  ctx.clearRect(0, 0, arena.width, arena.height);
  // Floor, grid every 0.1 m, margin.
  ctx.fillStyle = "#fff";
  ctx.fillRect(t.px(0), t.py(scene.height), t.k * scene.width, t.k * scene.height);
  ctx.strokeStyle = "#eee";
  ctx.lineWidth = 1;
  ctx.beginPath();
  for (let x = 0.1; x < scene.width - 1e-9; x += 0.1) { ctx.moveTo(t.px(x), t.py(0)); ctx.lineTo(t.px(x), t.py(scene.height)); }
  for (let y = 0.1; y < scene.height - 1e-9; y += 0.1) { ctx.moveTo(t.px(0), t.py(y)); ctx.lineTo(t.px(scene.width), t.py(y)); }
  ctx.stroke();
  ctx.strokeStyle = "#333";
  ctx.strokeRect(t.px(0), t.py(scene.height), t.k * scene.width, t.k * scene.height);
  ctx.setLineDash([4, 4]);
  ctx.strokeStyle = "#aaa";
  const m = scene.margin;
  ctx.strokeRect(t.px(m), t.py(scene.height - m), t.k * (scene.width - 2 * m), t.k * (scene.height - 2 * m));
  ctx.setLineDash([]);
  ctx.fillStyle = "#666";
  ctx.font = "11px system-ui";
  ctx.fillText(`${scene.width} m × ${scene.height} m`, t.px(0), t.py(0) + 16);
  // Goals.
  state.goals.forEach((g, i) => {
    const team = scene.teams[i];
    ctx.fillStyle = team.colour + "22";
    ctx.strokeStyle = team.colour;
    ctx.setLineDash([6, 4]);
    ctx.beginPath();
    ctx.arc(t.px(g[0]), t.py(g[1]), t.k * team.goal_radius, 0, 2 * Math.PI);
    ctx.fill();
    ctx.stroke();
    ctx.setLineDash([]);
    ctx.beginPath();
    ctx.moveTo(t.px(g[0]) - 6, t.py(g[1])); ctx.lineTo(t.px(g[0]) + 6, t.py(g[1]));
    ctx.moveTo(t.px(g[0]), t.py(g[1]) - 6); ctx.lineTo(t.px(g[0]), t.py(g[1]) + 6);
    ctx.stroke();
    ctx.fillStyle = team.colour;
    ctx.font = "bold 12px system-ui";
    ctx.fillText(`goal ${team.name}`, t.px(g[0]) + 8, t.py(g[1]) - 8);
  });
  // Trails.
  view.trails.forEach((trail, i) => {
    if (trail.length < 2) return;
    ctx.strokeStyle = scene.teams[scene.robots[i].team].colour + "88";
    ctx.lineWidth = 2;
    ctx.beginPath();
    trail.forEach(([, x, y], j) => (j ? ctx.lineTo(t.px(x), t.py(y)) : ctx.moveTo(t.px(x), t.py(y))));
    ctx.stroke();
  });
  // Robots.
  let drawn = 0;
  state.robots.forEach((r, i) => {
    if (!r.pose) return;
    const info = scene.robots[i], colour = scene.teams[info.team].colour;
    const [x, y, th] = r.pose, cx = t.px(x), cy = t.py(y), rad = Math.max(4, t.k * info.radius);
    ctx.globalAlpha = r.lost ? 0.35 : 1;
    ctx.fillStyle = colour;
    ctx.strokeStyle = "#222";
    ctx.lineWidth = 1;
    ctx.beginPath();
    ctx.arc(cx, cy, rad, 0, 2 * Math.PI);
    ctx.fill();
    ctx.stroke();
    ctx.strokeStyle = "#fff";
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.moveTo(cx, cy);
    ctx.lineTo(cx + rad * Math.cos(th), cy - rad * Math.sin(th));
    ctx.stroke();
    ctx.globalAlpha = 1;
    if (r.lost) {
      ctx.strokeStyle = "#c62828";
      ctx.lineWidth = 3;
      ctx.setLineDash([4, 3]);
      ctx.beginPath();
      ctx.arc(cx, cy, rad + 6, 0, 2 * Math.PI);
      ctx.stroke();
      ctx.setLineDash([]);
    }
    ctx.fillStyle = r.lost ? "#c62828" : "#333";
    ctx.font = r.lost ? "bold 11px system-ui" : "10px system-ui";
    ctx.fillText(info.name.replace(/^[a-z]+-/, "") + (r.lost ? " LOST" : ""), cx + rad + 2, cy + rad + 9);
    drawn += 1;
  });
  view.drawn = drawn;
  arena.dataset.robotsDrawn = String(drawn);
}

function updateTable() {
  const { scene, state } = view;
  const rows = $("robots").querySelectorAll("tbody tr");
  state.robots.forEach((r, i) => {
    const tr = rows[i];
    if (!tr) return;
    tr.classList.toggle("lost", r.lost);
    tr.classList.toggle("stopped", !!r.stopped);
    tr.querySelector(".state").textContent = r.lost ? "lost" : r.stopped ? `stopped (${r.stopped})` : "moving";
    const link = tr.querySelector(".link");
    const kind = scene.robots[i].link;
    if (r.connected === null || r.connected === undefined) link.textContent = kind;
    else link.textContent = (r.connected ? "connected" : "down") + (r.rtt_ms != null ? ` ${r.rtt_ms.toFixed(0)} ms` : "");
    link.classList.toggle("down", r.connected === false);
    link.title = kind;
    tr.querySelector(".battery").textContent = r.battery != null ? r.battery : "–";
  });
  const goals = $("goals");
  goals.replaceChildren();
  state.goals.forEach((g, i) => {
    const li = el("li");
    li.id = `goal-${i}`;
    li.dataset.x = g[0];
    li.dataset.y = g[1];
    li.append(swatch(scene.teams[i].colour), `${scene.teams[i].name}: (${g[0].toFixed(3)}, ${g[1].toFixed(3)}) m`);
    goals.appendChild(li);
  });
}

// A line plot of `series` ([{colour, dash, points: [[t, v]]}]) on `canvas`.
function plot(canvas, series, yLabel, vmin) {
  const c = canvas.getContext("2d"), W = canvas.width, H = canvas.height;
  const L = 46, R = 10, T = 10, B = 24;
  c.clearRect(0, 0, W, H);
  const pts = series.flatMap((s) => s.points);
  if (!pts.length) return;
  const t0 = Math.min(...pts.map((p) => p[0])), t1 = Math.max(t0 + 1, ...pts.map((p) => p[0]));
  const vmax = Math.max(vmin, ...pts.map((p) => p[1])) * 1.1;
  const X = (tt) => L + (W - L - R) * (tt - t0) / (t1 - t0), Y = (v) => H - B - (H - T - B) * v / vmax;
  c.strokeStyle = "#999";
  c.lineWidth = 1;
  c.strokeRect(L, T, W - L - R, H - T - B);
  c.fillStyle = "#666";
  c.font = "10px system-ui";
  for (let i = 0; i <= 4; i++) {
    const v = vmax * i / 4;
    c.fillText(v.toPrecision(2), 4, Y(v) + 3);
  }
  c.fillText(`${t0.toFixed(0)} s`, L, H - 8);
  c.fillText(`${t1.toFixed(0)} s`, W - R - 30, H - 8);
  c.fillText(yLabel, L + 4, T + 12);
  for (const s of series) {
    if (s.points.length < 1) continue;
    c.strokeStyle = s.colour;
    c.lineWidth = 2;
    c.setLineDash(s.dash ? [6, 4] : []);
    c.beginPath();
    s.points.forEach(([tt, v], j) => (j ? c.lineTo(X(tt), Y(v)) : c.moveTo(X(tt), Y(v))));
    c.stroke();
  }
  c.setLineDash([]);
  // Legend, top right.
  let lx = W - R - 8;
  c.font = "11px system-ui";
  for (const s of series.filter((s) => s.label).reverse()) {
    const w = c.measureText(s.label).width;
    lx -= w + 34;
    c.strokeStyle = s.colour;
    c.lineWidth = 2;
    c.setLineDash(s.dash ? [6, 4] : []);
    c.beginPath();
    c.moveTo(lx, T + 12);
    c.lineTo(lx + 22, T + 12);
    c.stroke();
    c.fillStyle = "#333";
    c.fillText(s.label, lx + 26, T + 16);
  }
  c.setLineDash([]);
}

function drawDavg() {
  const { scene, history } = view;
  const k = scene.teams.length, series = [];
  for (let a = 0; a < k; a++) {
    for (let b = a; b < k; b++) {
      const points = history.filter((h) => h.d[a][b] != null).map((h) => [h.t, h.d[a][b]]);
      const colour = a === b ? scene.teams[a].colour : "#555";
      const label = a === b ? scene.teams[a].name : `${scene.teams[a].name}–${scene.teams[b].name}`;
      series.push({ colour, dash: a !== b, points, label });
    }
  }
  plot($("plot-davg"), series, "d_avg (m)", 0.1);
}

function drawM() {
  plot($("plot-m"), [{ colour: "#37474f", points: view.history.map((h) => [h.t, h.m]) }], "M (m²)", 0.01);
}

arena.addEventListener("click", (ev) => {
  if (!view.scene) return;
  const r = arena.getBoundingClientRect(), t = transform();
  const px = (ev.clientX - r.left) * arena.width / r.width, py = (ev.clientY - r.top) * arena.height / r.height;
  send({ op: "goal", team: view.goalTeam, x: t.fx(px), y: t.fy(py) });
});
$("pause").addEventListener("click", () => send({ op: view.state && view.state.paused ? "resume" : "pause" }));
$("estop").addEventListener("click", () => send({ op: view.state && view.state.estop ? "release" : "estop" }));
document.addEventListener("keydown", (ev) => {
  if (ev.key === " " || ev.key === "Escape") { ev.preventDefault(); send({ op: "estop" }); }
});

connect();
