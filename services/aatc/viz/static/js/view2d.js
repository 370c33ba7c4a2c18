// The 2D view: a Leaflet map (Debian's libjs-leaflet) with one canvas overlay
// that draws the whole moment -- NFZs, routes, trails, events, drones,
// manned aircraft, labels.  One canvas instead of thousands of Leaflet
// layers keeps a 1,000-drone log smooth; Leaflet gives pan/zoom, the scale
// bar and, as an option, OpenStreetMap tiles.

import * as L from "/lib/leaflet/leaflet.esm.js";
import { STATUS, STATUS_CODE, STATUS_COLOR, EVENT_COLOR, MAJOR_EVENTS } from "./model.js";

const TRAIL_POINT_BUDGET = 40000;
const LABEL_LIMIT = 120;
const merc = (lat) => Math.log(Math.tan(Math.PI / 4 + (lat * Math.PI) / 360));

export class View2D {
  constructor(el, app) {
    this.el = el;
    this.app = app;
    this.sim = null;
    this.ft = 0;
    this.map = L.map(el, { zoomAnimation: false, doubleClickZoom: false, minZoom: 3, maxZoom: 22, zoomSnap: 0.25, attributionControl: true });
    this.map.setView([51.5, -0.12], 13);
    L.control.scale({ metric: true, imperial: false, maxWidth: 160 }).addTo(this.map);
    this.map.attributionControl.setPrefix("Leaflet");
    this.tiles = L.tileLayer("https://{s}.tile.openstreetmap.org/{z}/{x}/{y}.png", {
      attribution: "© OpenStreetMap contributors", maxZoom: 19, subdomains: "abc",
    });
    this.canvas = document.createElement("canvas");
    Object.assign(this.canvas.style, { position: "absolute", left: "0", top: "0", zIndex: "450", pointerEvents: "none" });
    el.appendChild(this.canvas);
    this.map.on("move zoom resize viewreset", () => { if (!this._following) this.render(this.ft); });
    this.map.on("click", (e) => this._pick(e.containerPoint, false));
    this.map.on("dblclick", (e) => this._pick(e.containerPoint, true));
    this.resize();
  }

  setTiles(on) {
    if (on) this.tiles.addTo(this.map);
    else this.tiles.remove();
  }

  resize() {
    this.map.invalidateSize(false);
    const r = this.el.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    this.canvas.width = Math.max(1, Math.round(r.width * dpr));
    this.canvas.height = Math.max(1, Math.round(r.height * dpr));
    this.canvas.style.width = `${r.width}px`;
    this.canvas.style.height = `${r.height}px`;
    this.dpr = dpr;
    // Setting a canvas's size clears it: draw the moment again.
    this.render(this.ft);
  }

  setSim(sim) {
    this.sim = sim;
    const N = sim.N;
    this.drawnPos = new Float64Array(N * 3);
    this.screen = new Float32Array(N * 2);
    this.mannedScreen = new Float32Array(sim.M * 2).fill(NaN);
    this.eventScreen = [];
    this.resize();
    const b = sim.bounds;
    this.map.fitBounds([[b.south, b.west], [b.north, b.east]], { padding: [24, 24], animate: false });
  }

  // Container-pixel transform: x is linear in lng, y linear in mercator(lat).
  _transform() {
    const m = this.map, c = m.getCenter();
    const p0 = m.latLngToContainerPoint([c.lat, c.lng]);
    const p1 = m.latLngToContainerPoint([c.lat, c.lng + 0.01]);
    const q1 = m.latLngToContainerPoint([c.lat + 0.01, c.lng]);
    const ax = (p1.x - p0.x) / 0.01, ay = (q1.y - p0.y) / (merc(c.lat + 0.01) - merc(c.lat));
    const bx = p0.x - ax * c.lng, by = p0.y - ay * merc(c.lat);
    return { ax, bx, ay, by, x: (lng) => ax * lng + bx, y: (lat) => ay * merc(lat) + by, mPerPx: 1 / ((ax * 180) / (Math.PI * 6371008.8 * Math.cos((c.lat * Math.PI) / 180))) };
  }

  render(ft) {
    this.ft = ft;
    const sim = this.sim;
    if (!sim) return;
    const g = this.canvas.getContext("2d");
    const dpr = this.dpr;
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    const W = this.canvas.width / dpr, H = this.canvas.height / dpr;
    g.clearRect(0, 0, W, H);
    const f = Math.round(ft), fl = Math.floor(ft);
    const sel = this.app.selected, fol = this.app.follow;
    if (fol) this._follow(fol, ft);
    const tr = this._transform();
    if (!this.tiles._map) this._grid(g, tr, W, H);
    this._nfz(g, tr);
    this._routes(g, tr, sel, f);
    this._mannedTracks(g, tr, fl);
    this._trails(g, tr, fl, ft, sel);
    this._events(g, tr, f);
    this._drones(g, tr, ft, fl, sel, fol, W, H);
    this._manned(g, tr, fl, sel);
  }

  _follow(fol, ft) {
    const sim = this.sim;
    let p = null;
    if (fol.kind === "drone") p = sim.dronePosAt(fol.index, ft, [0, 0, 0]);
    else if (fol.kind === "manned") p = sim.mannedAt(fol.index, Math.floor(ft));
    else if (fol.kind === "event") p = sim.events[fol.index].where;
    // panTo fires "move", which would re-enter render: draw once, here.
    if (p) {
      this._following = true;
      this.map.panTo([p[1], p[0]], { animate: false, noMoveStart: true });
      this._following = false;
    }
  }

  _grid(g, tr, W, H) {
    // A metric grid around the scenario origin: the offline background.
    const sim = this.sim;
    const nice = [10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000, 20000, 50000];
    const step = nice.find((s) => s / tr.mPerPx >= 90) || 50000;
    const dlng = step / sim.mPerDegLng, dlat = step / sim.mPerDegLat;
    const b = this.map.getBounds();
    const [lng0, lat0] = sim.origin;
    g.strokeStyle = "#e0e4de";
    g.lineWidth = 1;
    g.beginPath();
    for (let k = Math.floor((b.getWest() - lng0) / dlng); lng0 + k * dlng <= b.getEast(); k++) {
      const x = Math.round(tr.x(lng0 + k * dlng)) + 0.5;
      g.moveTo(x, 0); g.lineTo(x, H);
    }
    for (let k = Math.floor((b.getSouth() - lat0) / dlat); lat0 + k * dlat <= b.getNorth(); k++) {
      const y = Math.round(tr.y(lat0 + k * dlat)) + 0.5;
      g.moveTo(0, y); g.lineTo(W, y);
    }
    g.stroke();
    g.fillStyle = "#9aa39a";
    g.font = "11px system-ui, sans-serif";
    g.fillText(`grid ${step >= 1000 ? `${step / 1000} km` : `${step} m`}`, 8, H - 34);
  }

  _nfz(g, tr) {
    for (const z of this.sim.noFlyZones()) {
      g.beginPath();
      for (const ring of z.rings) {
        ring.forEach((p, k) => (k ? g.lineTo(tr.x(p[0]), tr.y(p[1])) : g.moveTo(tr.x(p[0]), tr.y(p[1]))));
        g.closePath();
      }
      g.fillStyle = "rgba(214, 39, 40, 0.22)";
      g.fill("evenodd");
      g.strokeStyle = "#d62728";
      g.lineWidth = 1.5;
      g.stroke();
      if (z.properties.name) {
        const p = z.rings[0][0];
        g.fillStyle = "#a31515";
        g.font = "11px system-ui, sans-serif";
        g.fillText(z.properties.name, tr.x(p[0]) + 3, tr.y(p[1]) - 3);
      }
    }
  }

  _routes(g, tr, sel, f) {
    const sim = this.sim;
    g.setLineDash([5, 4]);
    g.strokeStyle = "rgba(60, 64, 67, 0.45)";
    g.lineWidth = 1;
    g.beginPath();
    // Each drone's route as it stands at this moment (replans included).
    for (let i = 0; i < sim.N; i++) sim.routeAt(i, f).forEach((p, k) => (k ? g.lineTo(tr.x(p[0]), tr.y(p[1])) : g.moveTo(tr.x(p[0]), tr.y(p[1]))));
    g.stroke();
    if (sel && sel.kind === "drone") {
      const r = sim.routeAt(sel.index, f);
      g.strokeStyle = "#1a73e8";
      g.lineWidth = 2;
      g.beginPath();
      r.forEach((p, k) => (k ? g.lineTo(tr.x(p[0]), tr.y(p[1])) : g.moveTo(tr.x(p[0]), tr.y(p[1]))));
      g.stroke();
      // Goal waypoints of the selected drone.
      g.setLineDash([]);
      for (const w of sim.goals(sel.index)) {
        g.beginPath();
        g.arc(tr.x(w[0]), tr.y(w[1]), 4, 0, 2 * Math.PI);
        g.stroke();
      }
    }
    g.setLineDash([]);
  }

  _mannedTracks(g, tr, fl) {
    const sim = this.sim;
    g.setLineDash([8, 5]);
    g.strokeStyle = "rgba(200, 140, 0, 0.6)";
    g.lineWidth = 1.5;
    for (const track of sim.mannedTracks()) {
      g.beginPath();
      track.forEach((p, k) => (k ? g.lineTo(tr.x(p[0]), tr.y(p[1])) : g.moveTo(tr.x(p[0]), tr.y(p[1]))));
      g.stroke();
    }
    g.setLineDash([]);
    g.strokeStyle = "#c88c00";
    g.lineWidth = 2.5;
    for (let j = 0; j < sim.M; j++) {
      g.beginPath();
      let pen = false;
      for (let f = 0; f <= fl; f++) {
        const p = sim.mannedAt(j, f);
        if (!p) { pen = false; continue; }
        pen ? g.lineTo(tr.x(p[0]), tr.y(p[1])) : g.moveTo(tr.x(p[0]), tr.y(p[1]));
        pen = true;
      }
      g.stroke();
    }
  }

  _trails(g, tr, fl, ft, sel) {
    const sim = this.sim, N = sim.N;
    const len = Math.max(2, Math.floor(TRAIL_POINT_BUDGET / Math.max(1, N)));
    const from = Math.max(0, fl - len);
    const byStatus = new Map();
    const pending = STATUS_CODE.pending, unrouted = STATUS_CODE.unrouted;
    const tmp = [0, 0, 0];
    for (let i = 0; i < N; i++) {
      const st = sim.status[fl * N + i];
      if (st === pending || st === unrouted) continue;
      if (!byStatus.has(st)) byStatus.set(st, []);
      byStatus.get(st).push(i);
    }
    // Straight from the columns: x linear in lng, y linear in mercator(lat).
    const mY = sim.mercY(), pos = sim.pos, status = sim.status;
    const ax = tr.ax, bx = tr.bx + tr.ax * sim.origin[0], ay = tr.ay, by = tr.by;
    const path = (i, f0, f1) => {
      let pen = false;
      for (let f = f0; f <= f1; f++) {
        const k = f * N + i;
        if (status[k] === pending) { pen = false; continue; }
        const x = ax * pos[k * 3] + bx, y = ay * mY[k] + by;
        if (pen) g.lineTo(x, y); else g.moveTo(x, y);
        pen = true;
      }
      return pen;
    };
    g.lineWidth = 1.6;
    g.globalAlpha = 0.75;
    for (const [st, rows] of byStatus) {
      g.strokeStyle = STATUS_COLOR[STATUS[st]];
      g.beginPath();
      for (const i of rows) {
        if (path(i, from, fl) && ft > fl) { sim.dronePosAt(i, ft, tmp); g.lineTo(tr.x(tmp[0]), tr.y(tmp[1])); }
      }
      g.stroke();
    }
    g.globalAlpha = 1;
    if (sel && sel.kind === "drone" && from > 0) {
      // The selected drone's whole path, however long.
      g.strokeStyle = STATUS_COLOR[sim.statusOf(sel.index, fl)];
      g.lineWidth = 2.2;
      g.beginPath();
      path(sel.index, 0, fl);
      g.stroke();
    }
  }

  _events(g, tr, f) {
    const sim = this.sim;
    const sel = this.app.selected;
    this.eventScreen = [];
    for (const e of sim.events) {
      if (e.frame > f || !e.where) continue;
      const x = tr.x(e.where[0]), y = tr.y(e.where[1]);
      const major = MAJOR_EVENTS.has(e.type);
      const color = EVENT_COLOR[e.type] || "#9aa0a6";
      if (major) this.eventScreen.push([x, y, e.index]);
      const recent = f - e.frame < 10;
      g.strokeStyle = color;
      g.fillStyle = color;
      if (e.type === "dead") {
        const s = recent ? 9 : 7;
        g.lineWidth = 3;
        g.beginPath(); g.moveTo(x - s, y - s); g.lineTo(x + s, y + s); g.moveTo(x + s, y - s); g.lineTo(x - s, y + s); g.stroke();
      } else if (e.type === "landed") {
        // A ring around where the drone sits once landed.
        g.lineWidth = 1.5;
        g.beginPath(); g.arc(x, y, 8, 0, 2 * Math.PI); g.stroke();
      } else if (e.type === "replan") {
        g.lineWidth = 1.5;
        g.strokeRect(x - 3, y - 3, 6, 6);
      } else if (major) {
        const s = recent ? 7 : 5;
        g.lineWidth = 2;
        g.beginPath(); g.moveTo(x, y - s); g.lineTo(x + s, y + s * 0.8); g.lineTo(x - s, y + s * 0.8); g.closePath(); g.stroke();
      } else {
        g.fillRect(x - 1, y - 1, 2, 2);
      }
      if (sel && sel.kind === "event" && sel.index === e.index) {
        g.strokeStyle = "#1a73e8"; g.lineWidth = 2;
        g.beginPath(); g.arc(x, y, 12, 0, 2 * Math.PI); g.stroke();
      }
    }
  }

  _drones(g, tr, ft, fl, sel, fol, W, H) {
    const sim = this.sim, N = sim.N;
    const pos = this.drawnPos, scr = this.screen;
    const tmp = [0, 0, 0];
    const labels = N <= LABEL_LIMIT;
    const pending = STATUS_CODE.pending, unrouted = STATUS_CODE.unrouted;
    this.drawnFt = ft;
    const byStatus = new Map();
    for (let i = 0; i < N; i++) {
      sim.dronePosAt(i, ft, tmp);
      pos[i * 3] = tmp[0]; pos[i * 3 + 1] = tmp[1]; pos[i * 3 + 2] = tmp[2];
      const x = tr.x(tmp[0]), y = tr.y(tmp[1]);
      scr[i * 2] = x; scr[i * 2 + 1] = y;
      const st = sim.status[fl * N + i];
      if (!byStatus.has(st)) byStatus.set(st, []);
      byStatus.get(st).push(i);
    }
    const r = N > 300 ? 3.5 : 5;
    for (const [st, rows] of byStatus) {
      // Not yet departed (or never): hollow, so the start points still show.
      const hollow = st === pending || st === unrouted;
      if (N > 300) {
        // Crowds: squares, an order of magnitude cheaper to rasterise than discs.
        g.fillStyle = STATUS_COLOR[STATUS[st]];
        g.strokeStyle = STATUS_COLOR[STATUS[st]];
        g.lineWidth = 1;
        for (const i of rows) {
          const x = scr[i * 2], y = scr[i * 2 + 1];
          if (x < -10 || y < -10 || x > W + 10 || y > H + 10) continue;
          if (hollow) g.strokeRect(x - 2.5, y - 2.5, 5, 5);
          else g.fillRect(x - 3, y - 3, 6, 6);
        }
        continue;
      }
      g.beginPath();
      for (const i of rows) {
        const x = scr[i * 2], y = scr[i * 2 + 1];
        if (x < -10 || y < -10 || x > W + 10 || y > H + 10) continue;
        g.moveTo(x + r, y);
        g.arc(x, y, r, 0, 2 * Math.PI);
      }
      if (hollow) { g.strokeStyle = STATUS_COLOR[STATUS[st]]; g.lineWidth = 1.5; g.stroke(); }
      else { g.fillStyle = STATUS_COLOR[STATUS[st]]; g.fill(); g.strokeStyle = "#fff"; g.lineWidth = 1; g.stroke(); }
    }
    g.font = "11px system-ui, sans-serif";
    g.lineWidth = 3;
    g.strokeStyle = "rgba(255,255,255,0.9)";
    g.fillStyle = "#111";
    // Live mode: who holds which drone ("yours" for this browser's).
    const live = this.app.live, holders = live ? live.holders : null;
    for (let i = 0; i < N; i++) {
      const isSel = sel && sel.kind === "drone" && sel.index === i;
      const isFol = fol && fol.kind === "drone" && fol.index === i;
      const holder = holders ? holders[sim.uids[i]] : undefined;
      if (!labels && !isSel && !isFol && !holder) continue;
      const x = scr[i * 2], y = scr[i * 2 + 1];
      if (x < -10 || y < -10 || x > W + 10 || y > H + 10) continue;
      const text = holder ? `${sim.uids[i]} · ${holder === live.me ? "yours" : holder}` : sim.uids[i];
      // Clear of the holder's ring when there is one.
      const lx = holder ? x + r + 11 : x + 7, ly = holder ? y - r - 4 : y - 6;
      g.strokeText(text, lx, ly);
      g.fillText(text, lx, ly);
      if (holder) {
        g.save();
        g.strokeStyle = STATUS_COLOR.hijacked; g.lineWidth = holder === live.me ? 3 : 1.5;
        g.setLineDash(holder === live.me ? [] : [3, 3]);
        g.beginPath(); g.arc(x, y, r + 9, 0, 2 * Math.PI); g.stroke();
        g.restore();
      }
      if (isSel || isFol) {
        g.save();
        g.strokeStyle = isFol ? "#e8710a" : "#1a73e8"; g.lineWidth = 2;
        g.beginPath(); g.arc(x, y, r + 5, 0, 2 * Math.PI); g.stroke();
        g.restore();
      }
    }
  }

  _manned(g, tr, fl, sel) {
    const sim = this.sim;
    for (let j = 0; j < sim.M; j++) {
      const p = sim.mannedAt(j, fl);
      if (!p) { this.mannedScreen[j * 2] = NaN; continue; }
      const x = tr.x(p[0]), y = tr.y(p[1]);
      this.mannedScreen[j * 2] = x; this.mannedScreen[j * 2 + 1] = y;
      g.fillStyle = "#f2b600"; g.strokeStyle = "#5c4300"; g.lineWidth = 1.5;
      g.beginPath(); g.moveTo(x, y - 9); g.lineTo(x + 8, y); g.lineTo(x, y + 9); g.lineTo(x - 8, y); g.closePath(); g.fill(); g.stroke();
      g.fillStyle = "#111"; g.font = "bold 11px system-ui, sans-serif";
      g.fillText(`${sim.mannedUids[j]} ${Math.round(p[2])} m`, x + 10, y + 4);
      if (sel && sel.kind === "manned" && sel.index === j) {
        g.strokeStyle = "#1a73e8"; g.lineWidth = 2;
        g.beginPath(); g.arc(x, y, 14, 0, 2 * Math.PI); g.stroke();
      }
    }
  }

  _pick(pt, dbl) {
    const sim = this.sim;
    if (!sim) return;
    let best = null, bestD = 9;
    for (let i = 0; i < sim.N; i++) {
      const d = Math.hypot(this.screen[i * 2] - pt.x, this.screen[i * 2 + 1] - pt.y);
      if (d < bestD) { bestD = d; best = { kind: "drone", index: i }; }
    }
    for (let j = 0; j < sim.M; j++) {
      const d = Math.hypot(this.mannedScreen[j * 2] - pt.x, this.mannedScreen[j * 2 + 1] - pt.y);
      if (d < Math.max(bestD, 11)) { bestD = d; best = { kind: "manned", index: j }; }
    }
    if (!best) {
      for (const [x, y, k] of this.eventScreen) {
        const d = Math.hypot(x - pt.x, y - pt.y);
        if (d < bestD) { bestD = d; best = { kind: "event", index: k }; }
      }
    }
    if (dbl) {
      if (best) this.app.followEntity(best);
      else { this.app.followEntity(null); this.map.setZoomAround(pt, this.map.getZoom() + 1, { animate: false }); }
    } else {
      this.app.select(best);
    }
  }

  // What this view drew last: one row per drone (the tests read it).
  snapshot() {
    const sim = this.sim;
    if (!sim) return null;
    const fl = Math.floor(this.drawnFt);
    return {
      ft: this.drawnFt,
      t: sim.times[fl],
      drones: sim.uids.map((uid, i) => ({
        uid, lng: this.drawnPos[i * 3], lat: this.drawnPos[i * 3 + 1], alt: this.drawnPos[i * 3 + 2],
        status: sim.statusOf(i, fl), x: this.screen[i * 2], y: this.screen[i * 2 + 1],
      })),
    };
  }
}
