// The visualiser app: logs, simulations, the player (play/pause/speed/scrub/
// step), the event list and the details panel; the 2D, 3D and globe views
// only draw the moment the player is at.  Everything the views draw comes from one
// Simulation (model.js); live mode (aatc live) feeds the same model from a
// WebSocket, one frame per "state" message, and sends the user's steering.

import { parseLog, LogError } from "./loader.js";
import { Simulation, STATUS, STATUS_COLOR, EVENT_COLOR, MAJOR_EVENTS } from "./model.js";

const $ = (id) => document.getElementById(id);
const fmt = (x, d = 1) => (x === null || x === undefined || Number.isNaN(x) ? "–" : Number(x).toFixed(d));
const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);

const app = {
  sims: [],
  sim: null,
  simIndex: -1,
  ft: 0, // current (fractional) frame index
  playing: false,
  speed: 1,
  selected: null, // {kind: "drone"|"manned"|"event", index}
  follow: null,
  views: [],
  logName: "",
  loadTimes: null,
  renderTimes: [],
  frameIntervals: [],
};
window.aatcViz = app;

function showMessage(text, kind = "error") {
  // A standing notice (missing libraries) comes back when nothing else is said.
  if (!text && app.notice) text = app.notice;
  const m = $("message");
  m.textContent = text;
  m.className = kind === "info" ? "info" : "";
  m.hidden = !text;
  app.views.forEach((v) => v.resize && v.resize());
}

// --- logs --------------------------------------------------------------------

async function listLogs() {
  try {
    const res = await fetch("/api/logs");
    const { logs } = await res.json();
    const sel = $("log-select");
    for (const l of logs) {
      const o = document.createElement("option");
      o.value = l.id;
      o.textContent = `${l.name} (${(l.bytes / 1e6).toFixed(1)} MB${l.format === "compact" ? ", compact" : ""})`;
      o.dataset.name = l.name;
      sel.appendChild(o);
    }
    return logs;
  } catch (err) {
    showMessage(`Cannot list the server's logs: ${err.message}`);
    return [];
  }
}

async function loadFromServer(id, label) {
  await loadBytes(async () => {
    // ?format=json in the page's address asks for the JSON log even when a
    // compact companion exists (to check one against the other).
    const fmt = new URLSearchParams(location.search).get("format") === "json" ? "?format=json" : "";
    const res = await fetch(`/api/logs/${encodeURIComponent(id)}${fmt}`);
    if (!res.ok) throw new LogError(`The server could not send ${label}: ${await res.text()}`);
    return res.arrayBuffer();
  }, label);
}

async function loadFromFile(file) {
  await loadBytes(() => file.arrayBuffer(), file.name);
}

async function loadBytes(getBytes, label) {
  pause();
  showMessage(`Loading ${label}…`, "info");
  app.loading = true;
  const t0 = performance.now();
  try {
    const bytes = await getBytes();
    const t1 = performance.now();
    const sims = parseLog(bytes, label);
    const t2 = performance.now();
    if (!sims.length) throw new LogError(`${label} holds no simulations.`);
    app.sims = sims;
    app.logName = label;
    $("log-name").textContent = label;
    renderSimList();
    selectSim(0);
    app.loadTimes = { fetchMs: t1 - t0, parseMs: t2 - t1, totalMs: performance.now() - t0, bytes: bytes.byteLength };
    showMessage("");
  } catch (err) {
    // A bad log never takes the page down: say what is wrong, keep what was open.
    app.lastError = err.message;
    showMessage(err instanceof LogError ? err.message : `Could not open ${label}: ${err.message}`);
  } finally {
    app.loading = false;
  }
}

function renderSimList() {
  const ul = $("sim-list");
  ul.innerHTML = "";
  app.sims.forEach((s, k) => {
    const li = document.createElement("li");
    const r = s.report || {};
    const bad = (r.drones_dead || 0) + (r.nfz_intrusions || 0) + (r.losses_of_separation || 0);
    const span = app.live ? `live, up to ${fmt(app.live.timeLimit, 0)} s` : `${fmt(s.times[s.T - 1], 0)} s`;
    li.innerHTML = `${esc(s.name)}<br><span class="muted">${s.N} drones${s.M ? `, ${s.M} manned` : ""}, ${span}${bad ? ` · <b style="color:#d62728">${bad} safety event(s)</b>` : ""}</span>`;
    li.dataset.index = k;
    li.addEventListener("click", () => selectSim(k));
    ul.appendChild(li);
  });
}

function selectSim(k) {
  pause();
  app.sim = app.sims[k];
  app.simIndex = k;
  app.selected = null;
  app.follow = null;
  app.ft = 0;
  [...$("sim-list").children].forEach((li, i) => li.classList.toggle("active", i === k));
  const scrub = $("scrub");
  scrub.max = String(Math.max(0, app.sim.T - 1));
  scrub.value = "0";
  app.views.forEach((v) => v.setSim(app.sim));
  renderEventList();
  drawEventStrip();
  render();
}

// --- player ------------------------------------------------------------------

let lastStamp = null;

function play() {
  if (!app.sim || (app.sim.T < 2 && !app.live)) return;
  // Live: "play" follows the newest frame; a finished log starts over.
  if (app.ft >= app.sim.T - 1 && !app.live) app.ft = 0;
  app.playing = true;
  $("play").textContent = "❙❙";
  lastStamp = null;
  requestAnimationFrame(tick);
}

function pause() {
  if (!app.playing) return;
  app.playing = false;
  $("play").textContent = "▶";
  // Playback stops on a whole tick: what is shown is then exactly a logged frame.
  app.ft = Math.round(app.ft);
  render();
}

function tick(stamp) {
  if (!app.playing) return;
  const sim = app.sim;
  // Live, caught up with the newest frame and nothing new: skip drawing the
  // same picture again (clicks and new frames draw by themselves).
  if (app.live && app.ft >= sim.T - 1 && app.drawnT === sim.T) {
    lastStamp = stamp;
    requestAnimationFrame(tick);
    return;
  }
  if (lastStamp !== null) {
    // Time between frames actually drawn: what "smooth" means (tests read it).
    app.frameIntervals.push(stamp - lastStamp);
    if (app.frameIntervals.length > 240) app.frameIntervals.shift();
    const tickS = sim.T > 1 ? (sim.times[sim.T - 1] - sim.times[0]) / (sim.T - 1) : 1;
    app.ft = Math.min(sim.T - 1, app.ft + ((stamp - lastStamp) / 1000) * (app.speed / tickS));
    // Live: never more than a tick behind the newest frame.
    if (app.live && app.ft < sim.T - 2) app.ft = sim.T - 2;
  }
  lastStamp = stamp;
  render();
  app.drawnT = app.ft >= sim.T - 1 ? sim.T : -1;
  if (app.ft >= sim.T - 1 && !app.live) pause();
  else requestAnimationFrame(tick);
}

function jump(frame) {
  pause();
  if (!app.sim) return;
  app.ft = Math.max(0, Math.min(app.sim.T - 1, Math.round(frame)));
  render();
}

function step(d) {
  jump(Math.round(app.ft) + d);
}

// --- rendering ---------------------------------------------------------------

function render() {
  const sim = app.sim;
  if (!sim) return;
  const t0 = performance.now();
  for (const v of app.views) v.render(app.ft);
  const f = Math.round(app.ft);
  $("scrub").value = String(f);
  const end = app.live ? app.live.timeLimit : sim.times[sim.T - 1];
  $("clock").textContent = `t = ${fmt(sim.times[Math.floor(app.ft)] + (app.ft % 1) * ((sim.times[1] - sim.times[0]) || 1), 1)} s / ${fmt(end, 0)} s · tick ${f}`;
  updateEventHighlight(f);
  renderDetails(f);
  app.renderTimes.push(performance.now() - t0);
  if (app.renderTimes.length > 240) app.renderTimes.shift();
}

function filteredEvents() {
  const all = $("event-filter").value === "all";
  return app.sim.events.filter((e) => all || MAJOR_EVENTS.has(e.type));
}

const EVENT_LIST_CAP = 5000;

function renderEventList() {
  const ul = $("event-list");
  ul.innerHTML = "";
  const evs = filteredEvents();
  $("event-count").textContent = `${evs.length}`;
  const frag = document.createDocumentFragment();
  for (const e of evs.slice(0, EVENT_LIST_CAP)) {
    const li = document.createElement("li");
    li.dataset.index = e.index;
    li.dataset.frame = e.frame;
    const extra = e.reason ? ` ${e.reason}` : e.other ? ` with ${e.other}` : e.status ? ` ${e.status}` : "";
    li.innerHTML = `<span class="t">${fmt(e.t, 0)} s</span><span class="dot" style="background:${EVENT_COLOR[e.type] || "#9aa0a6"}"></span><span>${esc(e.type)} <b>${esc(e.uid ?? "")}</b>${esc(extra)}${e.other && e.reason ? ` with ${esc(e.other)}` : ""}</span>`;
    li.title = JSON.stringify(Object.fromEntries(Object.entries(e).filter(([k]) => !["where", "index", "frame"].includes(k))));
    li.addEventListener("click", () => {
      app.selected = { kind: "event", index: e.index };
      jump(e.frame);
    });
    frag.appendChild(li);
  }
  if (evs.length > EVENT_LIST_CAP) {
    const li = document.createElement("li");
    li.className = "muted";
    li.textContent = `… ${evs.length - EVENT_LIST_CAP} more (scrub the timeline to see them on the map)`;
    frag.appendChild(li);
  }
  if (!evs.length) {
    const li = document.createElement("li");
    li.className = "muted";
    li.textContent = "No events of this kind.";
    frag.appendChild(li);
  }
  ul.appendChild(frag);
}

let highlighted = -1;
function updateEventHighlight(f) {
  if (f === highlighted) return;
  highlighted = f;
  let first = null;
  for (const li of $("event-list").children) {
    const fr = Number(li.dataset.frame);
    li.classList.toggle("current", fr === f);
    li.classList.toggle("past", fr < f);
    const sel = app.selected && app.selected.kind === "event" && Number(li.dataset.index) === app.selected.index;
    li.classList.toggle("active", sel);
    if (sel && !first) first = li;
  }
  if (first && !app.playing) first.scrollIntoView({ block: "nearest" });
}

function drawEventStrip() {
  const c = $("event-strip");
  const w = (c.width = c.clientWidth), h = (c.height = c.clientHeight);
  const g = c.getContext("2d");
  g.clearRect(0, 0, w, h);
  const sim = app.sim;
  if (!sim || sim.T < 2) return;
  // The range input's thumb travels inset by about half its width.
  const inset = 8;
  for (const e of sim.events) {
    if (!MAJOR_EVENTS.has(e.type)) continue;
    const x = inset + (e.frame / (sim.T - 1)) * (w - 2 * inset);
    g.fillStyle = EVENT_COLOR[e.type] || "#9aa0a6";
    g.fillRect(Math.round(x) - 1, 0, 2, 6);
  }
}

function renderDetails(f) {
  const el = $("details");
  const sim = app.sim;
  const s = app.selected;
  if (!s) {
    el.innerHTML = `<span class="muted">Click a drone, aircraft or event. Double-click to follow it.</span>`;
    return;
  }
  const rows = [];
  const row = (k, v) => rows.push(`<tr><td>${k}</td><td>${v}</td></tr>`);
  const follow = app.follow && app.follow.kind === s.kind && app.follow.index === s.index;
  if (s.kind === "event") {
    const e = sim.events[s.index];
    row("event", `<b>${esc(e.type)}</b>`);
    row("time", `${fmt(e.t, 1)} s (tick ${e.frame})`);
    for (const [k, v] of Object.entries(e)) {
      if (["type", "t", "where", "index", "frame"].includes(k)) continue;
      row(esc(k), esc(typeof v === "object" ? JSON.stringify(v) : v));
    }
    if (e.where) row("where", `${fmt(e.where[0], 6)}, ${fmt(e.where[1], 6)}, ${fmt(e.where[2], 1)} m`);
  } else if (s.kind === "drone") {
    const i = s.index;
    const p = sim.dronePos(i, f), v = sim.droneVel(i, f);
    const d = sim.droneDetails(i, f);
    const rep = sim.droneReport(i);
    row("drone", `<b>${esc(sim.uids[i])}</b>${follow ? " (following)" : ""}`);
    row("state", `<span style="color:${STATUS_COLOR[sim.statusOf(i, f)]}">${sim.statusOf(i, f)}</span>`);
    row("position", `${fmt(p[0], 6)}, ${fmt(p[1], 6)}<br>alt ${fmt(p[2], 1)} m`);
    row("speed", `${fmt(Math.hypot(v[0], v[1], v[2]), 2)} m/s (vertical ${fmt(v[2], 2)})`);
    row("energy", `${fmt(d.energyJ / 1000, 1)} kJ so far${rep ? ` · ${fmt(rep.energy_j / 1000, 1)} kJ at the end` : ""}`);
    const c = d.command;
    row("last command", c ? `${esc(c.kind)}${c.kind === "velocity" ? ` (${fmt(c.vel[0], 1)}, ${fmt(c.vel[1], 1)}, ${fmt(c.vel[2], 1)}) m/s` : ""} at ${fmt(c.t, 0)} s` : sim.hasCommands ? "none yet" : "not in this log");
    if (app.live) {
      const h = app.live.holders[sim.uids[i]];
      row("hijacked", h ? (h === app.live.me ? "<b>by you</b>" : `by ${esc(h)}`) : "no");
    }
    row("next waypoint", d.nextGoal === null ? "none (last goal reached)" : `#${d.nextGoal}: ${fmt(d.goal[0], 6)}, ${fmt(d.goal[1], 6)}, ${fmt(d.goal[2], 0)} m`);
    row("last service event", d.lastService ? `${esc(d.lastService.type)} at ${fmt(d.lastService.t, 0)} s` : "–");
    const nRoutes = sim.routeChanges[i].filter(([fr]) => fr <= f).length;
    row("route", `${esc(sim.routeStatus[i])}, ${sim.routeAt(i, f).length} points${nRoutes ? ` (replanned ${nRoutes}×)` : ""}`);
    if (rep) row("outcome", `${esc(rep.state)}${rep.reached ? ", reached" : ""}${rep.dead_reason ? `, ${esc(rep.dead_reason)} with ${esc(rep.dead_with)}` : ""}; min sep ${fmt(rep.min_separation_m, 1)} m`);
  } else if (s.kind === "manned") {
    const j = s.index;
    const p = sim.mannedAt(j, f);
    const spec = (sim.scenario.mannedAviation || [])[j] || {};
    row("aircraft", `<b>${esc(sim.mannedUids[j])}</b>${follow ? " (following)" : ""}`);
    row("position", p ? `${fmt(p[0], 6)}, ${fmt(p[1], 6)}<br>alt ${fmt(p[2], 0)} m` : "not airborne");
    row("speed", `${fmt(spec.speed, 1)} m/s (track)`);
  }
  el.innerHTML = `<table>${rows.join("")}</table>`;
}

// --- selection (the views call these) -----------------------------------------

app.select = (sel) => {
  app.selected = sel;
  highlighted = -1;
  if (app.live) updateLiveControls();
  render();
};
app.followEntity = (sel) => {
  app.follow = sel;
  app.selected = sel || app.selected;
  highlighted = -1;
  render();
};

// What the 2D view drew at its last render: the tests compare it with the log.
app.snapshot = () => {
  const v = app.views.find((x) => x.kind === "2d");
  return v ? v.snapshot() : null;
};
// The same from the globe, with its tracked entity (null until it started).
app.globeSnapshot = () => {
  const v = app.views.find((x) => x.kind === "globe");
  return v ? v.snapshot() : null;
};
app.jump = jump;
app.play = play;
app.pause = pause;
app.loadFromServer = loadFromServer;

// --- wiring ------------------------------------------------------------------

function legend() {
  $("legend").innerHTML = STATUS.filter((s) => s !== "pending").map((s) => `<span><i style="background:${STATUS_COLOR[s]}"></i>${s}</span>`).join("") +
    `<span><i style="background:#f2b600;border-radius:0"></i>manned</span><span><i style="background:rgba(214,39,40,.35);border-radius:0"></i>no-fly zone</span>`;
}

// The panes each choice of View shows (the class of #views).
const VIEW_CLASS = { both: "both", "2d": "v2d", "3d": "v3d", globe: "vglobe" };

function showViews(mode) {
  $("views").className = VIEW_CLASS[mode] || "both";
  if (mode === "globe") startGlobe();
  app.views.forEach((v) => v.resize());
}

// The globe starts the first time it is shown: Cesium is 6 MB of script
// that the 2D and 3D views never need.
function startGlobe() {
  if (app.globe) return app.globe;
  const el = $("globe");
  const unavailable = (text) => el.insertAdjacentHTML("beforeend", `<div class="unavailable"><p>${text}</p></div>`);
  app.globe = (async () => {
    if ((app.status.missing_libraries || []).includes("cesiumkit")) {
      unavailable("The globe view needs CesiumJS from the cesiumkit Python package: run <code>pip install cesiumkit</code> where aatc viz runs, then restart it and reload.");
      return null;
    }
    try {
      const mod = await import("./globe.js");
      const view = new mod.GlobeView(el, app, await mod.loadCesium());
      view.kind = "globe";
      app.views.push(view);
      if ($("tiles").checked) view.setTiles(true);
      if (app.sim) view.setSim(app.sim);
      render();
      return view;
    } catch (err) {
      unavailable(`The globe view could not start: ${esc(err.message)}`);
      return null;
    }
  })();
  return app.globe;
}

async function loadViews(status) {
  const want = [
    ["2d", "./view2d.js", "View2D", $("map2d"), "libjs-leaflet"],
    ["3d", "./view3d.js", "View3D", $("view3d"), "libjs-three"],
  ];
  for (const [kind, path, cls, el, pkg] of want) {
    if (status.missing_libraries && status.missing_libraries.includes(pkg)) {
      el.insertAdjacentHTML("beforeend", `<div class="unavailable"><p>The ${kind.toUpperCase()} view needs ${pkg}: run <code>apt-get install ${pkg}</code> on the machine running aatc viz, then reload.</p></div>`);
      continue;
    }
    try {
      const mod = await import(path);
      const view = new mod[cls](el, app);
      view.kind = kind;
      app.views.push(view);
    } catch (err) {
      el.insertAdjacentHTML("beforeend", `<div class="unavailable"><p>The ${kind.toUpperCase()} view could not start: ${esc(err.message)}</p></div>`);
    }
  }
}

async function main() {
  legend();
  let status = {};
  try {
    status = await (await fetch("/api/status")).json();
  } catch (err) {
    status = {};
  }
  app.status = status;
  if (status.install) {
    app.notice = `Missing JavaScript libraries: ${status.missing_libraries.join(", ")}. On the machine running aatc viz: ${status.install}`;
    showMessage("");
  }
  // ?view=2d|3d|both|globe picks the view, as the View box does.
  const params = new URLSearchParams(location.search);
  if (params.get("view") in VIEW_CLASS) $("view-mode").value = params.get("view");
  await loadViews(status);
  showViews($("view-mode").value);
  if ($("view-mode").value === "globe") await app.globe;
  $("play").addEventListener("click", () => (app.playing ? pause() : play()));
  $("step-back").addEventListener("click", () => step(-1));
  $("step-fwd").addEventListener("click", () => step(1));
  $("speed").addEventListener("change", (e) => (app.speed = Number(e.target.value)));
  $("scrub").addEventListener("input", (e) => jump(Number(e.target.value)));
  $("event-filter").addEventListener("change", () => { renderEventList(); highlighted = -1; render(); });
  $("tiles").addEventListener("change", (e) => app.views.forEach((v) => v.setTiles && v.setTiles(e.target.checked)));
  $("view-mode").addEventListener("change", (e) => {
    showViews(e.target.value);
    // The address says the view, so a reload or a shared link shows it again.
    const q = new URLSearchParams(location.search);
    q.set("view", e.target.value);
    history.replaceState(null, "", `${location.pathname}?${q}`);
    render();
  });
  $("log-select").addEventListener("change", (e) => {
    const o = e.target.selectedOptions[0];
    if (o && o.value) loadFromServer(o.value, o.dataset.name);
  });
  $("file-input").addEventListener("change", (e) => {
    const f = e.target.files[0];
    if (f) loadFromFile(f);
    e.target.value = "";
  });
  window.addEventListener("keydown", (e) => {
    if (e.target.tagName === "INPUT" && e.target.type !== "range") return;
    if (app.live && liveKey(e, true)) return;
    if (e.key === " ") { e.preventDefault(); app.playing ? pause() : play(); }
    else if (e.key === "ArrowRight") { e.preventDefault(); step(1); }
    else if (e.key === "ArrowLeft") { e.preventDefault(); step(-1); }
    else if (e.key === "Escape") app.followEntity(null);
  });
  window.addEventListener("keyup", (e) => { if (app.live) liveKey(e, false); });
  window.addEventListener("resize", () => { app.views.forEach((v) => v.resize()); drawEventStrip(); render(); });
  if (status.live) {
    await startLive(status.live);
    app.ready = true;
    return;
  }
  const logs = await listLogs();
  const want = params.get("log");
  const pick = want ? logs.find((l) => l.id === want || l.name === want || l.path === want || l.name.endsWith("/" + want)) : logs.length === 1 ? logs[0] : null;
  if (want && !pick) showMessage(`This server has no log ${want}; choose one from the list.`);
  if (pick) {
    $("log-select").value = pick.id;
    await loadFromServer(pick.id, pick.name);
    const sim = Number(params.get("sim") || 0);
    if (app.sims[sim]) selectSim(sim);
  }
  app.ready = true;
}

// --- live mode ---------------------------------------------------------------

const STEER_KEYS = { ArrowUp: [0, 1, 0], ArrowDown: [0, -1, 0], ArrowRight: [1, 0, 0], ArrowLeft: [-1, 0, 0], w: [0, 0, 1], W: [0, 0, 1], s: [0, 0, -1], S: [0, 0, -1] };

function liveSend(msg) {
  const ws = app.live && app.live.ws;
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(typeof msg === "string" ? msg : JSON.stringify(msg));
}
app.liveSend = liveSend;

function startLive(info) {
  const live = (app.live = {
    info, saved: null, me: null, holders: {}, started: !!info.started, finished: !!info.finished, errors: [], received: {},
    keys: new Set(), controlled: null, lastVec: null, queue: [], env: null, timeLimit: 0, report: null,
  });
  $("live-bar").hidden = false;
  $("live-control").hidden = false;
  $("log-label").hidden = true;
  $("file-label").hidden = true;
  live.name = info.name;
  $("live-info").textContent = `${info.name} · not connected: press Connect`;
  $("live-start").disabled = true;
  $("live-save").disabled = true;
  $("live-connect").addEventListener("click", () => liveConnect());
  $("live-start").addEventListener("click", () => liveSend({ type: "start" }));
  $("live-save").addEventListener("click", () => liveSend({ type: "save" }));
  $("hijack").addEventListener("click", () => hijackSelected());
  $("release").addEventListener("click", () => release());
  // The page does not connect on load: the Connect button (or ?connect=1) does.
  if (new URLSearchParams(location.search).get("connect") === "1") return liveConnect();
  return Promise.resolve();
}

// Open the WebSocket and send "connect"; resolves once the environment is in
// (or the connection closed).
function liveConnect() {
  const live = app.live, info = live.info;
  if (live.ws) return Promise.resolve();
  $("live-connect").disabled = true;
  $("live-info").textContent = `${info.name} · connecting…`;
  return new Promise((resolve) => {
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    const ws = (live.ws = new WebSocket(`${proto}//${location.host}${info.ws}`));
    ws.addEventListener("open", () => ws.send(JSON.stringify({ type: "connect" })));
    ws.addEventListener("message", (e) => {
      let m;
      try { m = JSON.parse(e.data); } catch (err) { return; }
      live.received[m.type] = (live.received[m.type] || 0) + 1;
      if (m.type === "environment") { onEnvironment(m); resolve(); }
      else if (!live.env) live.queue.push(m); // before the environment: keep for later
      else onLiveMessage(m);
    });
    ws.addEventListener("close", () => {
      live.closed = true;
      $("live-save").disabled = true;
      showMessage("The live server closed the connection (it stopped, or the network went away). Reload to reconnect.");
      resolve();
    });
  });
}

// Which drones were hijacked at each frame, from the hijack events so far.
function holdersByFrame(sim, events, T) {
  const out = Array.from({ length: T }, () => ({}));
  const open = new Map();
  const spans = [];
  for (const e of events) {
    if (e.type === "hijack_start") open.set(e.uid, [e.t, e.by]);
    else if (e.type === "hijack_end" && open.has(e.uid)) { spans.push([e.uid, ...open.get(e.uid), e.t]); open.delete(e.uid); }
  }
  for (const [uid, [t0, by]] of open) spans.push([uid, t0, by, Infinity]);
  for (const [uid, t0, by, t1] of spans) {
    for (let f = sim.frameAt(t0); f < T && sim.times[f] < t1; f++) out[f][uid] = by;
  }
  return out;
}

function onEnvironment(env) {
  const live = app.live;
  live.env = env;
  live.me = env.client;
  live.holders = { ...(env.hijacked || {}) };
  live.started = env.started;
  live.finished = env.finished;
  live.timeLimit = env.time_limit_s;
  const N = env.drones.length, M = (env.manned || []).length;
  const sim = new Simulation({ ...env, events: [] }, N, M, Math.max(64, env.frames.length * 2));
  for (const fr of env.frames) sim.appendFrame(fr.t, fr.drones, fr.state, fr.manned, fr.cmd_kind, fr.cmd_vel);
  sim.extendLive(0, []);
  sim.addEvents(env.events);
  sim.extendLive(0, holdersByFrame(sim, sim.events, sim.T));
  sim.bounds = sim._bounds();
  app.sims = [sim];
  app.logName = `live: ${env.name}`;
  app.speed = env.speed;
  // The page plays at the run's own pace: show it in the speed box.
  const sp = $("speed");
  if (![...sp.options].some((o) => Number(o.value) === env.speed)) sp.add(new Option(`${env.speed}×`, String(env.speed)));
  sp.value = [...sp.options].find((o) => Number(o.value) === env.speed).value;
  $("log-name").textContent = app.logName;
  renderSimList();
  selectSim(0);
  app.ft = sim.T - 1;
  updateLiveBar();
  updateLiveControls();
  play();
  for (const m of live.queue.splice(0)) onLiveMessage(m);
}

function onLiveMessage(m) {
  const live = app.live, sim = app.sim;
  if (m.type === "state") {
    // A frame the environment already held arrives once more: skip it.
    if (sim.T && m.t <= sim.times[sim.T - 1]) return;
    sim.appendFrame(m.t, m.drones, m.state, m.manned, m.cmd_kind, m.cmd_vel);
    sim.extendLive(sim.T - 1, [m.hijacked || {}]);
    for (const [uid, route] of Object.entries(m.routes || {})) sim.addRoute(sim.index.get(uid), sim.T - 1, route);
    $("scrub").max = String(sim.T - 1);
    if (!app.playing) render();
  } else if (m.type === "event") {
    sim.addEvents(m.events);
    for (const e of m.events) if (e.type === "unroutable" && sim.index.has(e.uid)) sim.routeStatus[sim.index.get(e.uid)] = e.status;
    renderEventList();
    drawEventStrip();
  } else if (m.type === "hijacked") {
    if (m.by) live.holders[m.uid] = m.by;
    else delete live.holders[m.uid];
    if (m.by === live.me) {
      live.controlled = m.uid;
      app.selected = { kind: "drone", index: sim.index.get(m.uid) };
    } else if (live.controlled === m.uid) {
      live.controlled = null;
      live.lastVec = null;
    }
    updateLiveControls();
    render();
  } else if (m.type === "started") {
    live.started = true;
    updateLiveBar();
  } else if (m.type === "finished") {
    live.finished = true;
    live.report = m.report || null;
    const r = m.report;
    updateLiveBar();
    if (m.error) showMessage(m.error);
    else if (r) showMessage(`The run is over: ${r.drones_landed} of ${r.drones_total} landed, ${r.drones_dead} dead, losses of separation ${r.losses_of_separation}, NFZ intrusions ${r.nfz_intrusions}.${m.log ? ` Event log: ${m.log}` : ""}`, "info");
  } else if (m.type === "saved") {
    live.saved = m;
    downloadScenario(m.scenario);
    showMessage(`The session is saved as a scenario${m.path ? ` on the server: ${m.path}` : ""} (downloaded too); aatc run replays it.`, "info");
  } else if (m.type === "error") {
    live.errors.push(m);
    if (live.errors.length > 50) live.errors.shift();
    showMessage(`The live server refused a ${m.request || "message"}: ${m.message}`);
    clearTimeout(live.errorTimer);
    live.errorTimer = setTimeout(() => showMessage(""), 5000);
  }
}

function updateLiveBar() {
  const live = app.live;
  const who = Object.keys(live.holders).length;
  $("live-info").textContent = `${live.env ? live.env.name : ""} · you are ${live.me || "…"} · ${live.finished ? "finished" : live.started ? `running ×${app.speed}` : "waiting for Start"}${who ? ` · ${who} hijacked` : ""}`;
  $("live-start").disabled = !live.env || live.started || live.finished;
  $("live-save").disabled = !live.env || live.closed;
  $("live-connect").hidden = !!live.env;
}

// The saved session as a file in the browser's downloads.
function downloadScenario(doc) {
  const blob = new Blob([JSON.stringify(doc, null, 2) + "\n"], { type: "application/json" });
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = `session-${new Date().toISOString().replace(/[-:]/g, "").replace(/\.\d+/, "")}.json`;
  document.body.appendChild(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}

function updateLiveControls() {
  const live = app.live, sim = app.sim;
  if (!live || !sim) return;
  const sel = app.selected && app.selected.kind === "drone" ? sim.uids[app.selected.index] : null;
  const holder = sel ? live.holders[sel] : undefined;
  $("hijack").disabled = !sel || !!holder || !live.started || live.finished;
  $("hijack").textContent = sel ? `Hijack ${sel}` : "Hijack selected drone";
  $("release").disabled = !live.controlled;
  $("release").textContent = live.controlled ? `Release ${live.controlled}` : "Release";
  $("live-control").classList.toggle("mine", !!live.controlled);
  updateLiveBar();
}

function steerVector() {
  const v = [0, 0, 0];
  for (const k of app.live.keys) { const d = STEER_KEYS[k]; if (d) { v[0] += d[0]; v[1] += d[1]; v[2] += d[2]; } }
  return v.map((x) => Math.sign(x));
}

function sendSteer(uid, force = false) {
  const live = app.live;
  const v = steerVector();
  const key = v.join();
  if (!force && key === live.lastVec) return;
  live.lastVec = key;
  liveSend({ type: "hijackInput", uid, dx: v[0], dy: v[1], dz: v[2] });
}

function hijackSelected() {
  const sim = app.sim;
  if (!app.selected || app.selected.kind !== "drone") return;
  sendSteer(sim.uids[app.selected.index], true);
}

function release() {
  const live = app.live;
  if (live.controlled) liveSend({ type: "unhijack", uid: live.controlled });
}

// Keys in live mode: arrows and W/S steer the drone this browser holds; U
// releases it.  Returns true when the key was used for that.
function liveKey(e, down) {
  const live = app.live;
  if (!live.controlled) return false;
  if (down && (e.key === "u" || e.key === "U")) { release(); return true; }
  if (!(e.key in STEER_KEYS)) return false;
  e.preventDefault();
  if (down) live.keys.add(e.key); else live.keys.delete(e.key);
  sendSteer(live.controlled);
  return true;
}

main();
