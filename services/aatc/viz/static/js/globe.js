// The globe view: CesiumJS, the build the `cesiumkit` Python package installs
// (the server serves it at /lib/cesium), on its bundled NaturalEarthII
// imagery, so it works offline; OpenStreetMap tiles are an optional layer
// when the browser is online.  Drones and manned aircraft are 3-D models
// (shapes.js), tinted by state; NFZs are volumes over their altitude bands;
// trails and routes are polylines.  Like the other views it only draws the
// moment the player is at (render(ft)): Cesium's own clock and timeline are
// not used, and it renders on request, not continuously.  A double-click
// follows an entity: the camera closes in on it and tracks it.

import { STATUS, STATUS_CODE, STATUS_COLOR, EVENT_COLOR, MAJOR_EVENTS } from "./model.js";
import { droneModelUrl, aircraftModelUrl } from "./shapes.js";
import { isSoftwareGL } from "./webgl.js";

const BASE = "/lib/cesium/";
// Trail points per frame over all drones (see view3d.js).
const TRAIL_POINT_BUDGET = { gpu: 60000, software: 12000 };
// Above this many drones, points instead of models: each model is a draw call.
const MODEL_LIMIT = 100;
const LABEL_LIMIT = 60;
const MANNED_COLOR = "#f2b600";
// Where the tracking camera sits, in metres east, north, up of the entity:
// close, and looking down steeply enough (about 50 degrees) to keep the
// horizon out of view, whose thousands of globe tiles would keep a software
// renderer busy for minutes.
const VIEW_FROM = { drone: [-8, -18, 26], manned: [-40, -90, 130], event: [-15, -30, 45] };

let loading = null;

// Cesium.js is a classic script (it defines window.Cesium) that finds its
// workers, assets and styles from CESIUM_BASE_URL; loaded once, on demand:
// 6 MB that a page showing only the 2D map never needs.
export function loadCesium() {
  if (window.Cesium) return Promise.resolve(window.Cesium);
  if (!loading) {
    loading = new Promise((resolve, reject) => {
      window.CESIUM_BASE_URL = BASE;
      const css = document.createElement("link");
      css.rel = "stylesheet";
      css.href = `${BASE}Widgets/widgets.css`;
      document.head.appendChild(css);
      const s = document.createElement("script");
      s.src = `${BASE}Cesium.js`;
      s.onload = () => resolve(window.Cesium);
      s.onerror = () => { loading = null; reject(new Error(`cannot load ${BASE}Cesium.js`)); };
      document.head.appendChild(s);
    });
  }
  return loading;
}

export class GlobeView {
  constructor(el, app, Cesium) {
    const C = (this.C = Cesium);
    this.el = el;
    this.app = app;
    this.software = isSoftwareGL();
    this.errors = [];
    // Cesium's widgets that need the network (imagery picker, geocoder) or
    // duplicate the app's (timeline, animation, info box) are left out.
    this.viewer = new C.Viewer(el, {
      animation: false, timeline: false, baseLayerPicker: false, geocoder: false, homeButton: false,
      sceneModePicker: false, navigationHelpButton: false, fullscreenButton: false, infoBox: false,
      selectionIndicator: false, shouldAnimate: false,
      baseLayer: C.ImageryLayer.fromProviderAsync(
        C.TileMapServiceImageryProvider.fromUrl(C.buildModuleUrl("Assets/Textures/NaturalEarthII")),
      ),
      // Draw when something changed, not 60 times a second: with software
      // WebGL a continuous loop would take the CPU from everything else.
      requestRenderMode: true, maximumRenderTimeChange: Infinity,
      msaaSamples: this.software ? 1 : 4,
    });
    const scene = this.viewer.scene;
    scene.renderError.addEventListener((_, err) => this.errors.push(String(err && err.message ? err.message : err)));
    if (this.software) {
      // Every frame is the CPU's: no anti-aliasing, atmosphere or fog, and
      // coarser globe tiles (the offline imagery has no finer detail anyway).
      scene.postProcessStages.fxaa.enabled = false;
      scene.skyAtmosphere.show = false;
      scene.globe.showGroundAtmosphere = false;
      scene.fog.enabled = false;
      scene.globe.maximumScreenSpaceError = 4;
    }
    this.viewer.cesiumWidget.creditContainer.classList.add("globe-credits");
    const h = this.viewer.screenSpaceEventHandler;
    // The app's click and double-click (select, follow), not Cesium's own.
    h.setInputAction((e) => this._pick(e.position, false), C.ScreenSpaceEventType.LEFT_CLICK);
    h.setInputAction((e) => this._pick(e.position, true), C.ScreenSpaceEventType.LEFT_DOUBLE_CLICK);
    this.note = document.createElement("div");
    this.note.className = "overlay-note globe-note";
    this.note.textContent = "drag to rotate, right-drag or wheel to zoom, ctrl-drag to tilt; double-click a drone to follow it";
    el.appendChild(this.note);
    this.statusColor = STATUS.map((s) => C.Color.fromCssColorString(STATUS_COLOR[s]));
    this.statusMat = STATUS.map((s) => C.Material.fromType("Color", { color: C.Color.fromCssColorString(STATUS_COLOR[s]) }));
    this.droneUri = droneModelUrl();
    this.aircraftUri = aircraftModelUrl();
    this.osm = null;
    this.prims = null;
    this.sim = null;
    this.ft = 0;
  }

  resize() {
    if (!this.viewer) return;
    this.viewer.resize();
    this.viewer.scene.requestRender();
  }

  // OpenStreetMap over the offline imagery (needs the internet).
  setTiles(on) {
    const layers = this.viewer.imageryLayers;
    if (on && !this.osm) {
      this.osm = layers.addImageryProvider(new this.C.OpenStreetMapImageryProvider({ url: "https://tile.openstreetmap.org/" }));
    } else if (!on && this.osm) {
      layers.remove(this.osm, true);
      this.osm = null;
    }
    this.viewer.scene.requestRender();
  }

  setSim(sim) {
    const C = this.C, v = this.viewer;
    this.droneEnts = null; // nothing draws until everything below exists
    this.trackedEnt = null;
    v.camera.lookAtTransform(C.Matrix4.IDENTITY);
    v.entities.removeAll();
    if (this.prims) v.scene.primitives.remove(this.prims);
    this.prims = v.scene.primitives.add(new C.PrimitiveCollection());
    this.sim = sim;
    const N = sim.N, M = sim.M, b = sim.bounds;
    const top = Math.max(b.top, 50);
    const span = Math.max((b.east - b.west) * sim.mPerDegLng, (b.north - b.south) * sim.mPerDegLat, 200);
    this.span = span;
    v.entities.suspendEvents();
    // NFZs: volumes over the zone's altitude band (lowerM/upperM), as in the
    // 3D view: from the ground, and up above every drone where none is given.
    const ceiling = top * 1.25;
    const fill = C.Color.fromCssColorString("#d62728").withAlpha(0.3);
    const edge = C.Color.fromCssColorString("#a31515");
    const ring = (r) => C.Cartesian3.fromDegreesArray(r.flatMap((p) => [p[0], p[1]]));
    this.nfzEnts = sim.noFlyZones().map((z, k) => {
      const props = z.properties || {};
      const lo = Number(props.lowerM ?? 0) || 0;
      const hi = Number(props.upperM ?? Math.max(ceiling, lo + 1)) || ceiling;
      const hierarchy = new C.PolygonHierarchy(ring(z.rings[0]), z.rings.slice(1).map((h) => new C.PolygonHierarchy(ring(h))));
      return v.entities.add({
        id: `nfz:${k}`, name: props.name || "no-fly zone",
        polygon: { hierarchy, height: lo, extrudedHeight: hi, material: fill, outline: true, outlineColor: edge },
      });
    });
    // Manned aircraft's planned tracks, dashed.
    const amber = C.Color.fromCssColorString(MANNED_COLOR);
    for (const t of sim.mannedTracks()) {
      if (t.length < 2) continue;
      v.entities.add({ polyline: { positions: C.Cartesian3.fromDegreesArrayHeights(t.flat()), width: 2, material: new C.PolylineDashMaterialProperty({ color: amber, dashLength: 24 }) } });
    }
    const models = N <= MODEL_LIMIT;
    const label = (text) => ({
      text, font: "12px sans-serif", fillColor: C.Color.WHITE, outlineColor: C.Color.BLACK, outlineWidth: 3,
      style: C.LabelStyle.FILL_AND_OUTLINE, pixelOffset: new C.Cartesian2(14, -14),
      distanceDisplayCondition: new C.DistanceDisplayCondition(0, span * 3),
    });
    const from = (kind) => new C.Cartesian3(...VIEW_FROM[kind]);
    this.droneStatus = new Int16Array(N).fill(-1);
    this.drawnPos = new Float64Array(N * 3);
    this.droneEnts = sim.uids.map((uid, i) => v.entities.add({
      id: `drone:${i}`, name: uid,
      position: new C.ConstantPositionProperty(C.Cartesian3.fromDegrees(...sim.dronePos(i, 0))),
      orientation: new C.ConstantProperty(C.Quaternion.IDENTITY),
      model: models ? { uri: this.droneUri, minimumPixelSize: 34, maximumScale: 5000, colorBlendMode: C.ColorBlendMode.MIX, colorBlendAmount: 0.7, silhouetteSize: 0 } : undefined,
      point: models ? undefined : { pixelSize: N > 300 ? 6 : 9, outlineColor: C.Color.WHITE, outlineWidth: 1 },
      label: N <= LABEL_LIMIT ? label(uid) : undefined,
      viewFrom: from("drone"),
    }));
    this.mannedEnts = sim.mannedUids.map((uid, j) => v.entities.add({
      id: `manned:${j}`, name: uid, show: false,
      position: new C.ConstantPositionProperty(C.Cartesian3.fromDegrees(...sim.origin, 0)),
      orientation: new C.ConstantProperty(C.Quaternion.IDENTITY),
      model: { uri: this.aircraftUri, minimumPixelSize: 56, maximumScale: 1500, color: amber, colorBlendMode: C.ColorBlendMode.MIX, colorBlendAmount: 0.85, silhouetteSize: 0 },
      label: label(uid),
      viewFrom: from("manned"),
    }));
    this.eventEnts = new Map();
    this._evCount = -1;
    this._buildEvents();
    v.entities.resumeEvents();
    this.routes = this.prims.add(new C.PolylineCollection());
    this.routeMat = C.Material.fromType("Color", { color: C.Color.fromCssColorString("#eceff1").withAlpha(0.55) });
    this._routeVer = null;
    this._buildRoutes(0);
    this.trails = this.prims.add(new C.PolylineCollection());
    this.trailLines = sim.uids.map(() => this.trails.add({ positions: [], width: 2, material: this.statusMat[STATUS_CODE.flying], show: false }));
    this.trailLen = Math.max(2, Math.floor(TRAIL_POINT_BUDGET[this.software ? "software" : "gpu"] / Math.max(1, N)));
    this.ecef = new Float64Array(0);
    this.marked = null;
    this.markedEnt = null;
    // Camera: from the south, above, looking down at the whole area.
    const corners = [[b.west, b.south, 0], [b.east, b.south, 0], [b.west, b.north, 0], [b.east, b.north, top]];
    const sphere = C.BoundingSphere.fromPoints(corners.map((p) => C.Cartesian3.fromDegrees(...p)));
    v.camera.viewBoundingSphere(sphere, new C.HeadingPitchRange(0, C.Math.toRadians(-38), Math.max(sphere.radius * 2.4, 500)));
    v.camera.lookAtTransform(C.Matrix4.IDENTITY);
    this.render(this.ft = 0);
  }

  // Earth-fixed coordinates of drone i at whole frame f, cached: trails
  // reuse every position for as many frames as they are drawn.
  _ecef(i, f) {
    const sim = this.sim, N = sim.N, C = this.C;
    if (this.ecef.length < sim.T * N * 3) {
      const a = new Float64Array(Math.max(sim.T, 16) * 2 * N * 3).fill(NaN);
      a.set(this.ecef);
      this.ecef = a;
    }
    const k = (f * N + i) * 3, e = this.ecef;
    if (Number.isNaN(e[k])) {
      const p = sim.dronePos(i, f);
      const c = C.Cartesian3.fromDegrees(p[0], p[1], p[2]);
      e[k] = c.x; e[k + 1] = c.y; e[k + 2] = c.z;
    }
    return new C.Cartesian3(e[k], e[k + 1], e[k + 2]);
  }

  // The routes as they stand at frame f (replans included).
  _buildRoutes(f) {
    const C = this.C, sim = this.sim;
    this.routes.removeAll();
    for (let i = 0; i < sim.N; i++) {
      const r = sim.routeAt(i, f);
      if (r.length < 2) continue;
      this.routes.add({ positions: C.Cartesian3.fromDegreesArrayHeights(r.flatMap((p) => [p[0], p[1], p[2]])), width: 1.5, material: this.routeMat });
    }
    this._routeVer = sim.routeVersion(f);
  }

  // Event markers (rebuilt when live mode adds events); shown from their frame on.
  _buildEvents() {
    const C = this.C, sim = this.sim, ents = this.viewer.entities;
    for (const e of this.eventEnts.values()) ents.remove(e);
    this.eventEnts = new Map();
    this.majorEvents = sim.events.filter((e) => e.where && MAJOR_EVENTS.has(e.type));
    for (const e of this.majorEvents) {
      this.eventEnts.set(e.index, ents.add({
        id: `event:${e.index}`, name: e.type, show: false,
        position: C.Cartesian3.fromDegrees(e.where[0], e.where[1], e.where[2] || 0),
        point: { pixelSize: 8, color: C.Color.fromCssColorString(EVENT_COLOR[e.type] || "#9aa0a6"), outlineColor: C.Color.BLACK, outlineWidth: 1 },
        viewFrom: new C.Cartesian3(...VIEW_FROM.event),
      }));
    }
    this._evCount = sim.events.length;
  }

  // A model's orientation: facing its horizontal velocity (east, north m/s).
  _facing(at, ve, vn) {
    const C = this.C;
    const heading = Math.atan2(ve, vn); // clockwise from north
    // Cesium turns a model's forward axis to the east at heading 0.
    return C.Transforms.headingPitchRollQuaternion(at, new C.HeadingPitchRoll(heading - Math.PI / 2, 0, 0));
  }

  render(ft) {
    this.ft = ft;
    const sim = this.sim;
    // Hidden (another view chosen): nothing to draw; showing it renders again.
    if (!sim || !this.droneEnts || !this.el.offsetWidth) return;
    const C = this.C, N = sim.N, fl = Math.floor(ft);
    if (sim.routeVersion(fl) !== this._routeVer) this._buildRoutes(fl);
    if (sim.events.length !== this._evCount) this._buildEvents();
    const p = [0, 0, 0], status = sim.status, pending = STATUS_CODE.pending;
    for (let i = 0; i < N; i++) {
      const ent = this.droneEnts[i];
      sim.dronePosAt(i, ft, p);
      this.drawnPos.set(p, i * 3);
      const at = C.Cartesian3.fromDegrees(p[0], p[1], p[2]);
      ent.position.setValue(at);
      const st = status[fl * N + i];
      if (st !== this.droneStatus[i]) {
        this.droneStatus[i] = st;
        if (ent.model) ent.model.color = this.statusColor[st];
        else ent.point.color = this.statusColor[st];
        this.trailLines[i].material = this.statusMat[st];
      }
      const vel = sim.droneVel(i, fl);
      if (Math.hypot(vel[0], vel[1]) > 0.3) ent.orientation.setValue(this._facing(at, vel[0], vel[1]));
      // Trail: the last trailLen ticks up to now, while the drone was in the air.
      let f0 = fl;
      while (f0 > 0 && fl - f0 < this.trailLen && status[(f0 - 1) * N + i] !== pending) f0--;
      const line = this.trailLines[i];
      if (st === pending || f0 === fl && ft === fl) { line.show = false; continue; }
      const pts = [];
      for (let f = f0; f <= fl; f++) pts.push(this._ecef(i, f));
      if (ft > fl) pts.push(at);
      line.positions = pts;
      line.show = pts.length > 1;
    }
    for (let j = 0; j < sim.M; j++) {
      const ent = this.mannedEnts[j];
      const q = sim.mannedAt(j, fl);
      ent.show = !!q;
      if (!q) continue;
      const at = C.Cartesian3.fromDegrees(q[0], q[1], q[2]);
      ent.position.setValue(at);
      // Its heading from where it goes next (or came from, at its last tick).
      const nxt = fl + 1 < sim.T ? sim.mannedAt(j, fl + 1) : null;
      const prv = fl > 0 ? sim.mannedAt(j, fl - 1) : null;
      const [a, c] = nxt ? [q, nxt] : prv ? [prv, q] : [null, null];
      if (a) {
        const [x0, y0] = sim.toLocal(a[0], a[1]), [x1, y1] = sim.toLocal(c[0], c[1]);
        if (Math.hypot(x1 - x0, y1 - y0) > 0.1) ent.orientation.setValue(this._facing(at, x1 - x0, y1 - y0));
      }
    }
    for (const e of this.majorEvents) this.eventEnts.get(e.index).show = e.frame <= fl;
    this._mark();
    this._follow();
    this.viewer.scene.requestRender();
  }

  _entity(sel) {
    if (!sel) return null;
    if (sel.kind === "drone") return this.droneEnts[sel.index] || null;
    if (sel.kind === "manned") return this.mannedEnts[sel.index] || null;
    if (sel.kind === "event") return this.eventEnts.get(sel.index) || null;
    return null;
  }

  // The selected entity outlined in blue, the followed one in orange.
  _mark() {
    const C = this.C;
    const fol = this._entity(this.app.follow), sel = this._entity(this.app.selected);
    const want = fol || sel;
    const key = want ? `${want.id}:${fol ? "f" : "s"}` : null;
    if (key === this.marked) return;
    const set = (ent, on, color) => {
      if (ent && ent.model) { ent.model.silhouetteSize = on ? 3 : 0; ent.model.silhouetteColor = color; }
      else if (ent && ent.point) { ent.point.outlineColor = on ? color : C.Color.WHITE; ent.point.outlineWidth = on ? 3 : 1; }
    };
    if (this.markedEnt) set(this.markedEnt, false, C.Color.WHITE);
    set(want, true, C.Color.fromCssColorString(fol ? "#e8710a" : "#1a73e8"));
    this.marked = key;
    this.markedEnt = want;
  }

  // Follow: the camera closes in on the followed entity (to its viewFrom,
  // metres east, north, up of it, looking at it), then moves with it at
  // each render, keeping whatever offset the user orbits or zooms to.  Not
  // Cesium's trackedEntity, nor a look-at transform: both move the camera
  // at every animation frame, so the globe would render continuously.
  _follow() {
    const C = this.C, cam = this.viewer.camera;
    const ent = this._entity(this.app.follow);
    if (!ent) {
      this.trackedEnt = null;
      return;
    }
    const at = ent.position.getValue(this.viewer.clock.currentTime);
    if (!at) return;
    if (ent !== this.trackedEnt) {
      cam.lookAt(at, ent.viewFrom.getValue(this.viewer.clock.currentTime));
      cam.lookAtTransform(C.Matrix4.IDENTITY); // stays put, free again
    } else {
      const moved = C.Cartesian3.subtract(at, this.trackedAt, new C.Cartesian3());
      cam.setView({
        destination: C.Cartesian3.add(cam.positionWC, moved, new C.Cartesian3()),
        orientation: { direction: C.Cartesian3.clone(cam.directionWC), up: C.Cartesian3.clone(cam.upWC) },
      });
    }
    this.trackedEnt = ent;
    this.trackedAt = C.Cartesian3.clone(at);
  }

  _pick(pos, dbl) {
    if (!this.sim) return;
    const hit = this.viewer.scene.pick(pos);
    const id = hit && hit.id && typeof hit.id.id === "string" ? hit.id.id : "";
    const [kind, k] = id.split(":");
    const sel = ["drone", "manned", "event"].includes(kind) ? { kind, index: Number(k) } : null;
    if (dbl) this.app.followEntity(sel);
    else this.app.select(sel);
  }

  // Where an entity is drawn (lng, lat, alt), read back from Cesium.
  _where(ent) {
    const C = this.C;
    const at = ent && ent.position && ent.position.getValue(this.viewer.clock.currentTime);
    if (!at) return null;
    const c = C.Cartographic.fromCartesian(at);
    return { lng: C.Math.toDegrees(c.longitude), lat: C.Math.toDegrees(c.latitude), alt: c.height, at };
  }

  // What this view drew last (the tests read it): every drone's position as
  // Cesium has it, and the tracked entity with the camera's distance to it.
  snapshot() {
    const sim = this.sim;
    if (!sim || !this.droneEnts) return null;
    const strip = (w) => w && { lng: w.lng, lat: w.lat, alt: w.alt };
    const ent = this.trackedEnt;
    let tracked = null;
    if (ent) {
      const w = this._where(ent);
      const [kind, k] = ent.id.split(":");
      tracked = { kind, index: Number(k), ...strip(w), cameraM: w ? this.C.Cartesian3.distance(this.viewer.camera.positionWC, w.at) : null };
    }
    return {
      ft: this.ft,
      t: sim.times[Math.floor(this.ft)],
      drones: sim.uids.map((uid, i) => ({ uid, ...strip(this._where(this.droneEnts[i])) })),
      manned: sim.mannedUids.map((uid, j) => ({ uid, shown: this.mannedEnts[j].show, ...strip(this._where(this.mannedEnts[j])) })),
      tracked,
      errors: this.errors.slice(),
    };
  }
}
