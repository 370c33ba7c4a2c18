// The in-memory model of one simulation: typed columns over ticks, the same
// whichever way the frames arrived (JSON log, compact log, or -- in live
// mode -- state messages over a WebSocket, through appendFrame() and
// extendLive()).

// The drone model's numbers, served from aatc.drone by the visualiser's
// server (never copied here, so the page computes what the bench computes).
import { DRONE_MODEL } from "/api/drone-model.js";

export const STATUS = ["pending", "flying", "landed", "dead", "stuck", "unrouted", "rogue", "silent", "hijacked"];
export const STATUS_CODE = Object.fromEntries(STATUS.map((s, i) => [s, i]));
export const STATUS_COLOR = {
  pending: "#9aa0a6",
  flying: "#1f6fd1",
  landed: "#2e9d46",
  dead: "#d62728",
  stuck: "#8c564b",
  unrouted: "#5f6368",
  rogue: "#ff7f0e",
  silent: "#9467bd",
  hijacked: "#e6007e",
};

// Events worth a marker on the map and a highlight in the list; the rest
// (takeoff, route, land, ...) are listed but drawn small.
export const MAJOR_EVENTS = new Set([
  "dead", "nfz_intrusion", "stuck", "timeout", "missed_command", "landed", "landed_off_goal", "replan",
  "unroutable", "no_route", "replan_failed", "telemetry_rejected", "rogue", "lost",
  "move_start", "silence_start", "hijack_start", "hijack_end",
]);
export const EVENT_COLOR = {
  dead: "#d62728", nfz_intrusion: "#b00020", stuck: "#8c564b", timeout: "#8c564b",
  missed_command: "#e6a800", landed: "#2e9d46", landed_off_goal: "#e6a800",
  unroutable: "#5f6368", no_route: "#5f6368", replan_failed: "#b00020",
  rogue: "#ff7f0e", move_start: "#ff7f0e", move_end: "#ff7f0e", silence_start: "#9467bd",
  silence_end: "#9467bd", lost: "#9467bd", takeoff: "#1f6fd1", telemetry_rejected: "#e6a800",
  replan: "#5f6368", hijack_start: "#e6007e", hijack_end: "#e6007e",
};

const WGS84_A = 6378137.0;
const WGS84_E2 = 6.69437999014e-3;

export class Simulation {
  constructor(meta, N, M, capacity = 16) {
    this.name = meta.name;
    this.scenario = meta.scenario || {};
    this.stateNames = meta.state_names;
    this.commandKinds = meta.command_kinds || ["velocity", "land", "hold"];
    this.uids = meta.drones.map((d) => d.uid);
    this.routes = meta.drones.map((d) => d.route || []);
    this.routeStatus = meta.drones.map((d) => d.route_status);
    this.mannedUids = meta.manned || [];
    this.events = meta.events || [];
    this.report = meta.report || null;
    this.N = N;
    this.M = M;
    this.origin = meta.origin || guessOrigin(meta);
    this.T = 0;
    this._cap = 0;
    this._grow(capacity);
    // Local metres (east, north) around the origin: the 3D view and every
    // distance use this tangent plane, with the WGS84 radii of curvature at
    // the origin (so it agrees with the bench's UTM metres to ~0.05 % over
    // a 40 km area; a sphere would be 0.3 % off east-west at London).
    const phi = (this.origin[1] * Math.PI) / 180;
    const w = 1 - WGS84_E2 * Math.sin(phi) ** 2;
    this.mPerDegLat = (Math.PI / 180) * ((WGS84_A * (1 - WGS84_E2)) / w ** 1.5);
    this.mPerDegLng = (Math.PI / 180) * (WGS84_A / Math.sqrt(w)) * Math.cos(phi);
    this.index = new Map(this.uids.map((u, i) => [u, i]));
    this.mannedIndex = new Map(this.mannedUids.map((u, i) => [u, i]));
    // Route changes (replans) per drone: [frame, route] in frame order.
    this.routeChanges = this.uids.map(() => []);
    this.routeVersionFrames = [];
  }

  _grow(cap) {
    const { N, M } = this;
    const copy = (Old, Kind, per) => {
      const a = new Kind(cap * per);
      if (Old) a.set(Old.subarray(0, this.T * per));
      return a;
    };
    this.times = copy(this.times, Float64Array, 1);
    this.pos = copy(this.pos, Float64Array, N * 3);
    this.vel = copy(this.vel, Float32Array, N * 3);
    this.state = copy(this.state, Uint8Array, N);
    this.mannedPos = copy(this.mannedPos, Float64Array, M * 3);
    this.cmdKind = copy(this.cmdKind, Int8Array, N);
    if (this.T === 0) this.cmdKind.fill(-1);
    else this.cmdKind.fill(-1, this.T * N);
    this.cmdVel = copy(this.cmdVel, Float32Array, N * 3);
    if (this.status) this.status = copy(this.status, Uint8Array, N);
    this._cap = cap;
  }

  // One tick's state. drones: [[lng, lat, alt, ve, vn, vu], ...] (N rows),
  // state: N codes into stateNames, manned: M rows of [lng, lat, alt] or null;
  // cmdKind / cmdVel (optional): the command each drone heard (-1: none).
  appendFrame(t, drones, state, manned, cmdKind, cmdVel) {
    if (this.T === this._cap) this._grow(this._cap * 2);
    const { N, M, T } = this;
    const [lng0, lat0] = this.origin;
    this.times[T] = t;
    const p = this.pos, v = this.vel, s = this.state;
    for (let i = 0; i < N; i++) {
      const r = drones[i], k = (T * N + i) * 3;
      p[k] = r[0] - lng0; p[k + 1] = r[1] - lat0; p[k + 2] = r[2];
      v[k] = r[3]; v[k + 1] = r[4]; v[k + 2] = r[5];
      s[T * N + i] = state[i];
    }
    for (let j = 0; j < M; j++) {
      const r = manned ? manned[j] : null, k = (T * M + j) * 3;
      if (r) { this.mannedPos[k] = r[0] - lng0; this.mannedPos[k + 1] = r[1] - lat0; this.mannedPos[k + 2] = r[2]; }
      else this.mannedPos[k] = this.mannedPos[k + 1] = this.mannedPos[k + 2] = NaN;
    }
    if (Array.isArray(cmdKind) && Array.isArray(cmdVel)) {
      this.hasCommands = true;
      for (let i = 0; i < N; i++) {
        this.cmdKind[T * N + i] = cmdKind[i];
        const c = cmdVel[i] || [0, 0, 0], k = (T * N + i) * 3;
        this.cmdVel[k] = c[0]; this.cmdVel[k + 1] = c[1]; this.cmdVel[k + 2] = c[2];
      }
    }
    this.T = T + 1;
  }

  // Live mode: display states for frames [from, T) (hijacked: uids held by
  // someone at each of them), without the whole-log pass of finish().
  extendLive(from, hijackedByFrame) {
    const { N, T } = this;
    if (!this.status || this.status.length < this._cap * N) {
      const a = new Uint8Array(this._cap * N);
      if (this.status) a.set(this.status.subarray(0, Math.min(this.status.length, a.length)));
      this.status = a;
    }
    const code = this.stateNames.map((n) => STATUS_CODE[n] ?? STATUS_CODE.flying);
    for (let f = from; f < T; f++) {
      for (let i = 0; i < N; i++) this.status[f * N + i] = code[this.state[f * N + i]];
      const held = hijackedByFrame[f - from] || {};
      for (const uid of Object.keys(held)) {
        const i = this.index.get(uid);
        if (i !== undefined && this.status[f * N + i] === STATUS_CODE.flying) this.status[f * N + i] = STATUS_CODE.hijacked;
      }
    }
  }

  // Live mode: events of a tick, placed like finish() places them.
  addEvents(evs) {
    for (const e of evs) {
      e.index = this.events.length;
      e.frame = this.frameAt(e.t);
      this._place(e);
      this.events.push(e);
      if (e.type === "replan" && Array.isArray(e.route)) this.addRoute(this.index.get(e.uid), e.frame, e.route);
    }
  }

  // A drone's route from frame f on (a replan), or its first route.
  addRoute(i, f, route) {
    if (i === undefined) return;
    if (!this.routes[i] || !this.routes[i].length) {
      this.routes[i] = route;
      if (this.routeStatus[i] === "pending") this.routeStatus[i] = "ok";
      this.routeVersionFrames.push(f);
      return;
    }
    const ch = this.routeChanges[i];
    if (ch.length && ch[ch.length - 1][1] === route) return;
    ch.push([f, route]);
    this.routeVersionFrames.push(f);
  }

  // The route drone i follows at frame f: its latest replan by then.
  routeAt(i, f) {
    const ch = this.routeChanges[i];
    let r = this.routes[i];
    for (let k = 0; k < ch.length && ch[k][0] <= f; k++) r = ch[k][1];
    return r;
  }

  // Changes to the drawn routes up to frame f (views rebuild when it moves).
  routeVersion(f) {
    let n = 0;
    for (const x of this.routeVersionFrames) if (x <= f) n++;
    return n;
  }

  // The last command drone i heard at or before frame f: {kind, vel, t} or null.
  lastCommand(i, f) {
    if (!this.hasCommands) return null;
    const N = this.N;
    for (let k = Math.min(f, this.T - 1); k >= 0; k--) {
      const kind = this.cmdKind[k * N + i];
      if (kind >= 0) {
        const q = (k * N + i) * 3;
        return { kind: this.commandKinds[kind] || String(kind), vel: [this.cmdVel[q], this.cmdVel[q + 1], this.cmdVel[q + 2]], t: this.times[k], frame: k };
      }
    }
    return null;
  }

  _place(e) {
    const i = this.index.get(e.uid);
    const f = Math.min(e.frame, this.T - 1);
    if (i !== undefined && f >= 0) e.where = this.dronePos(i, f);
    else if (this.mannedIndex.has(e.uid) && f >= 0) e.where = this.mannedAt(this.mannedIndex.get(e.uid), f);
    else e.where = null;
  }

  // Columns straight from a compact log (offsets already relative to origin).
  setColumns(times, pos, vel, state, mannedPos, cmdKind, cmdVel) {
    this.times = times; this.pos = pos; this.vel = vel; this.state = state; this.mannedPos = mannedPos;
    this.T = times.length;
    this._cap = this.T;
    if (cmdKind && cmdVel) { this.cmdKind = cmdKind; this.cmdVel = cmdVel; this.hasCommands = true; }
  }

  // Called once all frames are in: derived status and event positions.
  finish() {
    const { N, T } = this;
    const code = this.stateNames.map((n) => STATUS_CODE[n] ?? STATUS_CODE.flying);
    this.status = new Uint8Array(Math.max(T, this._cap) * N);
    for (let k = 0; k < T * N; k++) this.status[k] = code[this.state[k]];
    // A flying drone inside a scripted move (or flagged rogue by the service)
    // is shown rogue; inside a silence action, silent.
    const overlay = (startType, endTypes, status, sourceFilter) => {
      const open = new Map();
      const spans = [];
      for (const e of this.events) {
        if (sourceFilter && !sourceFilter(e)) continue;
        const i = this.index.get(e.uid);
        if (i === undefined) continue;
        if (e.type === startType && !open.has(i)) open.set(i, e.t);
        else if (endTypes.includes(e.type) && open.has(i)) { spans.push([i, open.get(i), e.t]); open.delete(i); }
      }
      for (const [i, t0] of open) spans.push([i, t0, Infinity]);
      const flying = STATUS_CODE.flying;
      for (const [i, t0, t1] of spans) {
        for (let f = this.frameAt(t0); f < T && this.times[f] < t1; f++) {
          if (this.status[f * N + i] === flying) this.status[f * N + i] = status;
        }
      }
    };
    // Steered by a person in live mode (logged as hijack_start / hijack_end);
    // first, so that the service's "rogue" flag for it does not hide it.
    overlay("hijack_start", ["hijack_end"], STATUS_CODE.hijacked);
    overlay("silence_start", ["silence_end"], STATUS_CODE.silent);
    overlay("rogue", ["cooperative", "lost"], STATUS_CODE.rogue, (e) => e.source === "service");
    overlay("move_start", ["move_end"], STATUS_CODE.rogue);
    this.events.forEach((e, k) => {
      e.index = k;
      e.frame = this.frameAt(e.t);
      this._place(e);
      if (e.type === "replan" && Array.isArray(e.route)) this.addRoute(this.index.get(e.uid), e.frame, e.route);
    });
    this.bounds = this._bounds();
    return this;
  }

  // The first frame at or after time t (frames are in time order).
  frameAt(t) {
    let lo = 0, hi = this.T;
    while (lo < hi) { const mid = (lo + hi) >> 1; if (this.times[mid] < t - 1e-9) lo = mid + 1; else hi = mid; }
    return lo;
  }

  dronePos(i, f) {
    const k = (f * this.N + i) * 3;
    return [this.origin[0] + this.pos[k], this.origin[1] + this.pos[k + 1], this.pos[k + 2]];
  }

  droneVel(i, f) {
    const k = (f * this.N + i) * 3;
    return [this.vel[k], this.vel[k + 1], this.vel[k + 2]];
  }

  // Position at a fractional tick, interpolated between frames (smooth
  // playback); at a whole tick it is exactly the logged position.
  dronePosAt(i, ft, out) {
    const f0 = Math.floor(ft), a = ft - f0, N = this.N;
    const k0 = (f0 * N + i) * 3;
    const [lng0, lat0] = this.origin;
    if (a === 0 || f0 + 1 >= this.T) {
      out[0] = lng0 + this.pos[k0]; out[1] = lat0 + this.pos[k0 + 1]; out[2] = this.pos[k0 + 2];
      return out;
    }
    const k1 = k0 + N * 3, p = this.pos;
    out[0] = lng0 + p[k0] + a * (p[k1] - p[k0]);
    out[1] = lat0 + p[k0 + 1] + a * (p[k1 + 1] - p[k0 + 1]);
    out[2] = p[k0 + 2] + a * (p[k1 + 2] - p[k0 + 2]);
    return out;
  }

  mannedAt(j, f) {
    const k = (f * this.M + j) * 3, p = this.mannedPos;
    if (Number.isNaN(p[k])) return null;
    return [this.origin[0] + p[k], this.origin[1] + p[k + 1], p[k + 2]];
  }

  statusOf(i, f) { return STATUS[this.status[f * this.N + i]]; }

  // Per-position caches the views draw trails from (computed once, extended
  // as frames arrive): mercator(lat) for the map, scene metres for 3D.
  mercY() {
    const { N } = this;
    if (!this._merc || this._merc.length < this.T * N) {
      const old = this._merc, done = old ? old.length / Math.max(1, N) : 0;
      const a = new Float64Array(this._cap * N);
      if (old) a.set(old);
      for (let k = done * N; k < this.T * N; k++) {
        a[k] = Math.log(Math.tan(Math.PI / 4 + ((this.origin[1] + this.pos[k * 3 + 1]) * Math.PI) / 360));
      }
      this._merc = a.subarray(0, this.T * N);
    }
    return this._merc;
  }

  sceneXYZ() {
    const { N } = this;
    if (!this._scene || this._scene.length < this.T * N * 3) {
      const old = this._scene, done = old ? old.length / Math.max(1, N * 3) : 0;
      const a = new Float32Array(this._cap * N * 3);
      if (old) a.set(old);
      const p = this.pos, kx = this.mPerDegLng, ky = this.mPerDegLat;
      for (let k = done * N; k < this.T * N; k++) {
        a[k * 3] = p[k * 3] * kx; a[k * 3 + 1] = p[k * 3 + 2]; a[k * 3 + 2] = -p[k * 3 + 1] * ky;
      }
      this._scene = a.subarray(0, this.T * N * 3);
    }
    return this._scene;
  }

  // Local metres east/north of the origin.
  toLocal(lng, lat) {
    return [(lng - this.origin[0]) * this.mPerDegLng, (lat - this.origin[1]) * this.mPerDegLat];
  }

  noFlyZones() {
    // Each zone as a list of rings of [lng, lat]; MultiPolygon parts flattened.
    const out = [];
    for (const f of this.scenario.noFlyZones || []) {
      const g = f.geometry || {};
      const polys = g.type === "MultiPolygon" ? g.coordinates : g.type === "Polygon" ? [g.coordinates] : [];
      for (const rings of polys) out.push({ rings, properties: f.properties || {} });
    }
    return out;
  }

  mannedTracks() {
    return (this.scenario.mannedAviation || []).map((m) => (m.waypoints || []).map((w) => [w.lng, w.lat, w.alt]));
  }

  goals(i) {
    const d = (this.scenario.drones || [])[i];
    return d ? d.waypoints.map((w) => [w.lng, w.lat, w.alt]) : [];
  }

  droneReport(i) {
    return this.report && this.report.drones ? this.report.drones[i] : null;
  }

  // What the details panel shows for drone i at frame f: energy so far under
  // the battery model of aatc.drone.power_w (from the 1 Hz frames), the next goal waypoint (goals
  // are passed in order, within the waypoint radius), the last service event.
  droneDetails(i, f) {
    const { hover_power_w: hoverW, drag_w_per_mps3: dragWPerMps3, mass_kg: massKg, gravity_mps2: g, drive_efficiency: eta } = DRONE_MODEL;
    let energy = 0;
    const radius = ((this.scenario.settings || {}).waypointRadiusM ?? 2.0) + 5.0;
    const goals = this.goals(i).map(([lng, lat, alt]) => [...this.toLocal(lng, lat), alt]);
    let next = 1;
    let lastCmd = null;
    let prev = null;
    for (let k = 0; k <= f; k++) {
      const st = this.status[k * this.N + i];
      const v = this.droneVel(i, k);
      if (st === STATUS_CODE.flying || st === STATUS_CODE.rogue || st === STATUS_CODE.silent || st === STATUS_CODE.hijacked) {
        const dt = k > 0 ? this.times[k] - this.times[k - 1] : 0;
        const speed = Math.hypot(v[0], v[1], v[2]);
        let accelDotV = 0;
        if (prev && dt > 0) accelDotV = ((v[0] - prev[0]) * v[0] + (v[1] - prev[1]) * v[1] + (v[2] - prev[2]) * v[2]) / dt;
        energy += dt * (hoverW + dragWPerMps3 * speed ** 3 + (massKg * g * Math.max(v[2], 0) + massKg * Math.max(accelDotV, 0)) / eta);
      }
      prev = v;
      if (next < goals.length) {
        const p = this.dronePos(i, k);
        const [x, y] = this.toLocal(p[0], p[1]);
        const w = goals[next];
        if (Math.hypot(x - w[0], y - w[1], p[2] - w[2]) <= radius) next++;
      }
    }
    const now = this.times[f];
    for (const e of this.events) {
      if (e.t > now) continue;
      if (e.uid === this.uids[i] && e.source === "service") lastCmd = e;
    }
    return { energyJ: energy, command: this.lastCommand(i, f), nextGoal: next < goals.length ? next : null, goal: goals.length ? this.goals(i)[Math.min(next, goals.length - 1)] : null, lastService: lastCmd };
  }

  _bounds() {
    let w = Infinity, s = Infinity, e = -Infinity, n = -Infinity, top = 0;
    const add = (lng, lat, alt) => {
      if (!Number.isFinite(lng) || !Number.isFinite(lat)) return;
      if (lng < w) w = lng; if (lng > e) e = lng; if (lat < s) s = lat; if (lat > n) n = lat;
      if (alt > top) top = alt;
    };
    for (const d of this.scenario.drones || []) for (const p of d.waypoints || []) add(p.lng, p.lat, p.alt);
    for (const r of this.routes) for (const p of r) add(p[0], p[1], p[2]);
    for (const z of this.noFlyZones()) for (const ring of z.rings) for (const p of ring) add(p[0], p[1], 0);
    // Positions: every 10th frame is plenty for a bounding box.
    for (let f = 0; f < this.T; f += Math.max(1, Math.floor(this.T / 100))) {
      for (let i = 0; i < this.N; i++) { const p = this.dronePos(i, f); add(p[0], p[1], p[2]); }
    }
    if (!Number.isFinite(w)) { w = e = this.origin[0]; s = n = this.origin[1]; }
    return { west: w, south: s, east: e, north: n, top };
  }
}

function guessOrigin(meta) {
  for (const d of (meta.scenario && meta.scenario.drones) || []) {
    if (d.waypoints && d.waypoints.length) return [d.waypoints[0].lng, d.waypoints[0].lat];
  }
  return [0, 0];
}
