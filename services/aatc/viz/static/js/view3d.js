// The 3D view: three.js (Debian's libjs-three, r111) with its OrbitControls
// (shipped by the package as an ES module under examples/jsm).  The scene is
// in local metres: x east, y up (altitude), z south.  Drones are screen-size
// points (a 1 m sphere would vanish at the scale of a city), NFZs extruded
// prisms, trails and routes merged line buffers, labels HTML overlays.

import * as THREE from "/lib/three/build/three.module.js";
import { OrbitControls } from "/lib/three/examples/jsm/controls/OrbitControls.js";
import { STATUS, STATUS_CODE, STATUS_COLOR, EVENT_COLOR, MAJOR_EVENTS } from "./model.js";
import { isSoftwareGL } from "./webgl.js";

// Trail points drawn per frame, over all drones: with a GPU, plenty; with a
// software renderer (isSoftwareGL) fewer, and no multisampling.
const TRAIL_POINT_BUDGET = { gpu: 100000, software: 15000 };
const LABEL_LIMIT = 60;

function ringTexture() {
  const c = document.createElement("canvas");
  c.width = c.height = 64;
  const g = c.getContext("2d");
  g.beginPath(); g.arc(32, 32, 26, 0, 2 * Math.PI);
  g.lineWidth = 7; g.strokeStyle = "#fff"; g.stroke();
  return new THREE.CanvasTexture(c);
}

function discTexture() {
  const c = document.createElement("canvas");
  c.width = c.height = 64;
  const g = c.getContext("2d");
  g.beginPath(); g.arc(32, 32, 28, 0, 2 * Math.PI);
  g.fillStyle = "#fff"; g.fill();
  g.lineWidth = 6; g.strokeStyle = "#333"; g.stroke();
  return new THREE.CanvasTexture(c);
}

export class View3D {
  constructor(el, app) {
    this.el = el;
    this.app = app;
    this.canvas = el.querySelector("canvas");
    this.labels = el.querySelector("#labels3d");
    this.scaleNote = el.querySelector("#scale3d");
    // Throws without WebGL: app.js turns that into a message in this pane.
    this.software = isSoftwareGL();
    this.renderer = new THREE.WebGLRenderer({ canvas: this.canvas, antialias: !this.software });
    this.renderer.setPixelRatio(window.devicePixelRatio || 1);
    this.renderer.setClearColor(0xe9eef2);
    this.scene = new THREE.Scene();
    this.camera = new THREE.PerspectiveCamera(50, 1, 1, 200000);
    this.controls = new OrbitControls(this.camera, this.canvas);
    this.controls.enableDamping = false;
    this.controls.maxPolarAngle = Math.PI / 2 - 0.02;
    this.controls.addEventListener("change", () => this._draw());
    this.scene.add(new THREE.AmbientLight(0xffffff, 0.75));
    const sun = new THREE.DirectionalLight(0xffffff, 0.5);
    sun.position.set(1, 2, 1.5);
    this.scene.add(sun);
    this.disc = discTexture();
    this.statusColors = STATUS.map((s) => new THREE.Color(STATUS_COLOR[s]));
    this.static = new THREE.Group();
    this.scene.add(this.static);
    this.canvas.addEventListener("click", (e) => this._pick(e, false));
    this.canvas.addEventListener("dblclick", (e) => this._pick(e, true));
    this.selLabel = document.createElement("div");
    this.selLabel.className = "label3d";
    this.selLabel.style.fontWeight = "bold";
    this.sim = null;
    this.ft = 0;
    this.resize();
  }

  resize() {
    const r = this.el.getBoundingClientRect();
    if (r.width < 2 || r.height < 2) return;
    this.renderer.setSize(r.width, r.height, false);
    this.camera.aspect = r.width / r.height;
    this.camera.updateProjectionMatrix();
    this.W = r.width; this.H = r.height;
    this._draw();
  }

  setTiles() {}

  // Local scene coordinates of a lng/lat/alt.
  _xyz(lng, lat, alt, out = new THREE.Vector3()) {
    const [e, n] = this.sim.toLocal(lng, lat);
    return out.set(e, alt, -n);
  }

  setSim(sim) {
    this.drones = null; // nothing draws until the buffers below exist
    this.labelEls = [];
    this.scene.remove(this.static);
    this.static.traverse((o) => { if (o.geometry) o.geometry.dispose(); if (o.material) o.material.dispose(); });
    this.static = new THREE.Group();
    this.scene.add(this.static);
    const b = sim.bounds;
    const [w, s] = sim.toLocal(b.west, b.south), [e, n] = sim.toLocal(b.east, b.north);
    this.sim = sim;
    const span = Math.max(e - w, n - s, 200);
    this.span = span;
    const top = Math.max(b.top, 50);
    // Ground: a grid with a round cell size, and its size in a corner note.
    const nice = [10, 20, 50, 100, 200, 500, 1000, 2000, 5000];
    const cell = nice.find((c) => span / c <= 16) || 10000;
    const size = Math.ceil((span * 1.4) / cell) * cell;
    const grid = new THREE.GridHelper(size, size / cell, 0xb0bec5, 0xd5dde2);
    grid.position.set((w + e) / 2, 0, -(s + n) / 2);
    this.static.add(grid);
    this.scaleNote.textContent = `grid ${cell >= 1000 ? `${cell / 1000} km` : `${cell} m`} · drag to orbit, right-drag to pan, wheel to zoom`;
    // NFZs: prisms over the zone's altitude band (the scenario format's lowerM/upperM),
    // from the ground and up above every drone where the zone gives none.
    const ceiling = top * 1.25;
    this.nfzMeshes = [];
    const nfzMat = new THREE.MeshLambertMaterial({ color: 0xd62728, transparent: true, opacity: 0.33, depthWrite: false, side: THREE.DoubleSide });
    const edgeMat = new THREE.LineBasicMaterial({ color: 0xa31515 });
    for (const z of sim.noFlyZones()) {
      const toShape = (ring, P) => { const sh = new P(); ring.forEach((p, k) => { const [x, y] = sim.toLocal(p[0], p[1]); k ? sh.lineTo(x, y) : sh.moveTo(x, y); }); return sh; };
      const shape = toShape(z.rings[0], THREE.Shape);
      for (const hole of z.rings.slice(1)) shape.holes.push(toShape(hole, THREE.Path));
      const props = z.properties || {};
      const lo = Number(props.lowerM ?? 0) || 0;
      const hi = Number(props.upperM ?? Math.max(ceiling, lo + 1)) || ceiling;
      const geo = new THREE.ExtrudeGeometry(shape, { depth: hi - lo, bevelEnabled: false });
      geo.rotateX(-Math.PI / 2); // shape (east, north), depth up -> scene (x, y up, z south)
      geo.translate(0, lo, 0);
      const mesh = new THREE.Mesh(geo, nfzMat);
      this.nfzMeshes.push(mesh);
      this.static.add(mesh);
      this.static.add(new THREE.LineSegments(new THREE.EdgesGeometry(geo), edgeMat));
    }
    // Planned routes: one merged line buffer (rebuilt when a route changes).
    this.routeLines = null;
    this._buildRoutes(0);
    // Manned tracks.
    const mp = [];
    for (const t of sim.mannedTracks()) for (let k = 1; k < t.length; k++) {
      const a = this._xyz(...t[k - 1]), c = this._xyz(...t[k]);
      mp.push(a.x, a.y, a.z, c.x, c.y, c.z);
    }
    this.static.add(this._segments(mp, new THREE.LineDashedMaterial({ color: 0xc88c00, dashSize: span / 80, gapSize: span / 120 }), true));
    // Dynamic buffers, sized once per simulation.
    const N = sim.N;
    this.dronePos = new Float32Array(N * 3);
    this.droneCol = new Float32Array(N * 3);
    const dg = new THREE.BufferGeometry();
    dg.setAttribute("position", new THREE.BufferAttribute(this.dronePos, 3));
    dg.setAttribute("color", new THREE.BufferAttribute(this.droneCol, 3));
    this.drones = new THREE.Points(dg, new THREE.PointsMaterial({ size: N > 300 ? 8 : 12, sizeAttenuation: false, vertexColors: THREE.VertexColors, map: this.disc, alphaTest: 0.5, transparent: true }));
    this.drones.frustumCulled = false;
    this.static.add(this.drones);
    // The selected / followed entity: a ring drawn over everything.
    this.ringPos = new Float32Array(3);
    const sg = new THREE.BufferGeometry();
    sg.setAttribute("position", new THREE.BufferAttribute(this.ringPos, 3));
    this.ring = new THREE.Points(sg, new THREE.PointsMaterial({ size: 26, sizeAttenuation: false, color: 0x1a73e8, map: ringTexture(), transparent: true, depthTest: false }));
    this.ring.frustumCulled = false;
    this.ring.renderOrder = 10;
    this.static.add(this.ring);
    const budget = TRAIL_POINT_BUDGET[this.software ? "software" : "gpu"];
    // Drop lines from each drone to the ground show its height (not in a crowd).
    this.dropPos = N <= 300 ? new Float32Array(N * 6) : null;
    if (this.dropPos) {
      const lg = new THREE.BufferGeometry();
      lg.setAttribute("position", new THREE.BufferAttribute(this.dropPos, 3).setUsage(THREE.DynamicDrawUsage));
      this.drops = new THREE.LineSegments(lg, new THREE.LineBasicMaterial({ color: 0x90a4ae, transparent: true, opacity: 0.6 }));
      this.drops.frustumCulled = false;
      this.static.add(this.drops);
    }
    const len = Math.max(2, Math.floor(budget / Math.max(1, N)));
    this.trailLen = len;
    const maxSeg = N * len + sim.T;
    this.trailPos = new Float32Array(maxSeg * 6);
    this.trailCol = new Float32Array(maxSeg * 6);
    const tg = new THREE.BufferGeometry();
    tg.setAttribute("position", new THREE.BufferAttribute(this.trailPos, 3).setUsage(THREE.DynamicDrawUsage));
    tg.setAttribute("color", new THREE.BufferAttribute(this.trailCol, 3).setUsage(THREE.DynamicDrawUsage));
    this.trails = new THREE.LineSegments(tg, new THREE.LineBasicMaterial({ vertexColors: THREE.VertexColors }));
    this.trails.frustumCulled = false;
    this.static.add(this.trails);
    const M = sim.M;
    this.mannedPts = new Float32Array(Math.max(1, M) * 3);
    const mg = new THREE.BufferGeometry();
    mg.setAttribute("position", new THREE.BufferAttribute(this.mannedPts, 3));
    this.manned = new THREE.Points(mg, new THREE.PointsMaterial({ size: 18, sizeAttenuation: false, color: 0xf2b600, map: this.disc, alphaTest: 0.5, transparent: true }));
    this.manned.frustumCulled = false;
    this.static.add(this.manned);
    this.eventPts = null;
    this._buildEvents();
    // Camera: from the south-west, above, looking at the middle.
    const cx = (w + e) / 2, cz = -(s + n) / 2;
    this.controls.target.set(cx, top / 2, cz);
    this.camera.position.set(cx - span * 0.7, span * 0.85, cz + span * 1.15);
    this.camera.near = Math.max(0.5, span / 5000);
    this.camera.far = span * 20;
    this.camera.updateProjectionMatrix();
    this.controls.update();
    this.labels.innerHTML = "";
    this.labelEls = sim.uids.slice(0, N <= LABEL_LIMIT ? N : 0).map((u) => {
      const d = document.createElement("div");
      d.className = "label3d";
      d.textContent = u;
      this.labels.appendChild(d);
      return d;
    });
    this.labels.appendChild(this.selLabel);
    this.resize();
  }

  // The routes as they stand at frame f (replans included).
  _buildRoutes(f) {
    const sim = this.sim;
    if (this.routeLines) { this.static.remove(this.routeLines); this.routeLines.geometry.dispose(); this.routeLines.material.dispose(); }
    const rp = [];
    for (let i = 0; i < sim.N; i++) {
      const r = sim.routeAt(i, f);
      for (let k = 1; k < r.length; k++) {
        const a = this._xyz(...r[k - 1]), c = this._xyz(...r[k]);
        rp.push(a.x, a.y, a.z, c.x, c.y, c.z);
      }
    }
    this.routeLines = this._segments(rp, new THREE.LineBasicMaterial({ color: 0x5f6368, transparent: true, opacity: 0.45 }));
    this.static.add(this.routeLines);
    this._routeVer = sim.routeVersion(f);
  }

  // Event markers (rebuilt when live mode adds events).
  _buildEvents() {
    const sim = this.sim;
    if (this.eventPts) { this.static.remove(this.eventPts); this.eventPts.geometry.dispose(); this.eventPts.material.dispose(); }
    const evs = sim.events.filter((e) => e.where && MAJOR_EVENTS.has(e.type));
    this.majorEvents = evs;
    this.evPos = new Float32Array(Math.max(1, evs.length) * 3);
    this.evCol = new Float32Array(Math.max(1, evs.length) * 3);
    evs.forEach((e, k) => {
      this._xyz(...e.where).toArray(this.evPos, k * 3);
      new THREE.Color(EVENT_COLOR[e.type] || "#9aa0a6").toArray(this.evCol, k * 3);
    });
    const eg = new THREE.BufferGeometry();
    eg.setAttribute("position", new THREE.BufferAttribute(this.evPos, 3));
    eg.setAttribute("color", new THREE.BufferAttribute(this.evCol, 3));
    this.eventPts = new THREE.Points(eg, new THREE.PointsMaterial({ size: 10, sizeAttenuation: false, vertexColors: THREE.VertexColors }));
    this.eventPts.frustumCulled = false;
    this.static.add(this.eventPts);
    this._evCount = sim.events.length;
  }

  _segments(arr, mat, dashed = false) {
    const g = new THREE.BufferGeometry();
    g.setAttribute("position", new THREE.Float32BufferAttribute(arr, 3));
    const l = new THREE.LineSegments(g, mat);
    if (dashed) l.computeLineDistances();
    return l;
  }

  render(ft) {
    this.ft = ft;
    const sim = this.sim;
    if (!sim || !this.drones) return;
    const N = sim.N, fl = Math.floor(ft);
    const tmp = [0, 0, 0], v = new THREE.Vector3();
    if (sim.routeVersion(fl) !== this._routeVer) this._buildRoutes(fl);
    if (sim.events.length !== this._evCount) this._buildEvents();
    for (let i = 0; i < N; i++) {
      sim.dronePosAt(i, ft, tmp);
      this._xyz(tmp[0], tmp[1], tmp[2], v).toArray(this.dronePos, i * 3);
      this.statusColors[sim.status[fl * N + i]].toArray(this.droneCol, i * 3);
    }
    this.drones.geometry.attributes.position.needsUpdate = true;
    this.drones.geometry.attributes.color.needsUpdate = true;
    if (this.dropPos) {
      const d = this.dropPos, p = this.dronePos;
      for (let i = 0; i < N; i++) {
        d[i * 6] = d[i * 6 + 3] = p[i * 3];
        d[i * 6 + 1] = p[i * 3 + 1]; d[i * 6 + 4] = 0;
        d[i * 6 + 2] = d[i * 6 + 5] = p[i * 3 + 2];
      }
      this.drops.geometry.attributes.position.needsUpdate = true;
    }
    // Trails: the last trailLen ticks of every drone, coloured by its state,
    // copied from the scene-coordinate cache (no per-point objects).
    let k = 0;
    const from = Math.max(0, fl - this.trailLen);
    const pending = STATUS_CODE.pending;
    const xyz = sim.sceneXYZ(), status = sim.status;
    const tp = this.trailPos, tc = this.trailCol;
    for (let i = 0; i < N; i++) {
      const col = this.statusColors[status[fl * N + i]];
      const r = col.r, gr = col.g, b = col.b;
      let prev = -1;
      for (let f = from; f <= fl; f++) {
        const q = f * N + i;
        if (status[q] === pending) { prev = -1; continue; }
        if (prev >= 0) {
          const o = k * 6;
          tp[o] = xyz[prev * 3]; tp[o + 1] = xyz[prev * 3 + 1]; tp[o + 2] = xyz[prev * 3 + 2];
          tp[o + 3] = xyz[q * 3]; tp[o + 4] = xyz[q * 3 + 1]; tp[o + 5] = xyz[q * 3 + 2];
          tc[o] = tc[o + 3] = r; tc[o + 1] = tc[o + 4] = gr; tc[o + 2] = tc[o + 5] = b;
          k++;
        }
        prev = q;
      }
    }
    this.trails.geometry.setDrawRange(0, k * 2);
    // Upload only the part of the buffers drawn this frame.
    for (const name of ["position", "color"]) {
      const attr = this.trails.geometry.attributes[name];
      attr.updateRange.offset = 0;
      attr.updateRange.count = k * 6;
      attr.needsUpdate = true;
    }
    for (let j = 0; j < sim.M; j++) {
      const p = sim.mannedAt(j, fl);
      if (p) this._xyz(...p, v).toArray(this.mannedPts, j * 3);
      else this.mannedPts.fill(NaN, j * 3, j * 3 + 3);
    }
    this.manned.geometry.setDrawRange(0, sim.M);
    this.manned.geometry.attributes.position.needsUpdate = true;
    // Events appear once their time has come (they are in time order).
    let shown = 0;
    while (shown < this.majorEvents.length && this.majorEvents[shown].frame <= fl) shown++;
    this.eventPts.geometry.setDrawRange(0, shown);
    const mark = this.app.follow || this.app.selected;
    let at = null;
    if (mark && mark.kind === "drone") at = [this.dronePos[mark.index * 3], this.dronePos[mark.index * 3 + 1], this.dronePos[mark.index * 3 + 2]];
    else if (mark && mark.kind === "manned") at = [this.mannedPts[mark.index * 3], this.mannedPts[mark.index * 3 + 1], this.mannedPts[mark.index * 3 + 2]];
    else if (mark && mark.kind === "event" && sim.events[mark.index].where) at = this._xyz(...sim.events[mark.index].where).toArray();
    this.ring.visible = !!at && Number.isFinite(at[0]);
    if (this.ring.visible) {
      this.ringPos.set(at);
      this.ring.material.color.set(this.app.follow ? 0xe8710a : 0x1a73e8);
      this.ring.geometry.attributes.position.needsUpdate = true;
    }
    const fol = this.app.follow;
    if (fol) {
      let p = null;
      if (fol.kind === "drone") p = sim.dronePosAt(fol.index, ft, [0, 0, 0]);
      else if (fol.kind === "manned") p = sim.mannedAt(fol.index, fl);
      else if (fol.kind === "event") p = sim.events[fol.index].where;
      if (p) {
        const target = this._xyz(...p);
        const d = target.clone().sub(this.controls.target);
        this.camera.position.add(d);
        this.controls.target.copy(target);
        this.controls.update();
      }
    }
    this._draw();
  }

  _draw() {
    if (!this.sim || !this.drones) {
      // Nothing loaded (yet): the clear colour, not a black canvas.
      this.renderer.clear();
      return;
    }
    this.renderer.render(this.scene, this.camera);
    this._labels();
  }

  _screen(x, y, z, v = new THREE.Vector3()) {
    v.set(x, y, z).project(this.camera);
    return [(v.x + 1) * 0.5 * this.W, (1 - v.y) * 0.5 * this.H, v.z];
  }

  _labels() {
    const p = this.dronePos;
    const show = (el, k, text) => {
      const [x, y, z] = this._screen(p[k * 3], p[k * 3 + 1], p[k * 3 + 2]);
      const vis = z < 1 && x > -20 && y > -20 && x < this.W + 20 && y < this.H + 20;
      el.style.display = vis ? "" : "none";
      if (vis) el.style.left = `${x}px`, el.style.top = `${y}px`;
      if (text !== undefined) el.textContent = text;
    };
    // Live mode: a held drone's label says whose it is.
    const live = this.app.live;
    const label = (i) => {
      const h = live && live.holders[this.sim.uids[i]];
      return h ? `${this.sim.uids[i]} · ${h === live.me ? "yours" : h}` : this.sim.uids[i];
    };
    this.labelEls.forEach((el, i) => show(el, i, live ? label(i) : undefined));
    const sel = this.app.selected;
    if (sel && sel.kind === "drone" && !this.labelEls[sel.index]) show(this.selLabel, sel.index, label(sel.index));
    else this.selLabel.style.display = "none";
  }

  _pick(ev, dbl) {
    const sim = this.sim;
    if (!sim) return;
    const r = this.canvas.getBoundingClientRect();
    const px = ev.clientX - r.left, py = ev.clientY - r.top;
    let best = null, bestD = 10;
    const p = this.dronePos;
    for (let i = 0; i < sim.N; i++) {
      const [x, y, z] = this._screen(p[i * 3], p[i * 3 + 1], p[i * 3 + 2]);
      const d = Math.hypot(x - px, y - py);
      if (z < 1 && d < bestD) { bestD = d; best = { kind: "drone", index: i }; }
    }
    for (let j = 0; j < sim.M; j++) {
      const m = this.mannedPts;
      const [x, y, z] = this._screen(m[j * 3], m[j * 3 + 1], m[j * 3 + 2]);
      const d = Math.hypot(x - px, y - py);
      if (z < 1 && d < Math.max(bestD, 12)) { bestD = d; best = { kind: "manned", index: j }; }
    }
    if (!best) {
      const shown = this.eventPts.geometry.drawRange.count;
      for (let k = 0; k < Math.min(shown, this.majorEvents.length); k++) {
        const e = this.evPos;
        const [x, y, z] = this._screen(e[k * 3], e[k * 3 + 1], e[k * 3 + 2]);
        const d = Math.hypot(x - px, y - py);
        if (z < 1 && d < bestD) { bestD = d; best = { kind: "event", index: this.majorEvents[k].index }; }
      }
    }
    if (dbl) this.app.followEntity(best);
    else this.app.select(best);
  }
}
