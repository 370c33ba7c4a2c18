// Reading event logs: events.json (version 1) or its compact companion
// (.aatcviz), from the server or a file the user picked.  Every problem is a
// LogError whose message says what is wrong in words a user can act on.

import { Simulation } from "./model.js";

export const LOG_VERSION = 1;
export const COMPACT_VERSION = 1;
const MAGIC = "AATCVIZ\0";

export class LogError extends Error {}

// bytes: ArrayBuffer of the whole file; name: for messages.
export function parseLog(bytes, name = "log") {
  if (bytes.byteLength === 0) throw new LogError(`${name} is empty.`);
  const head = new TextDecoder().decode(new Uint8Array(bytes, 0, Math.min(8, bytes.byteLength)));
  if (head === MAGIC) return parseCompact(bytes, name);
  if (head.startsWith("AATCVIZ")) throw new LogError(`${name} is a truncated compact log (its header is cut short).`);
  let doc;
  const text = new TextDecoder().decode(bytes);
  try {
    doc = JSON.parse(text);
  } catch (err) {
    const trimmed = text.trimEnd();
    // A cut-off file fails at (or just before) its last character.
    const at = /position (\d+)/.exec(err.message);
    const truncated = /end of (JSON )?input|Unterminated/.test(err.message) || (at !== null && Number(at[1]) >= trimmed.length - 1);
    if (truncated) throw new LogError(`${name} is truncated: its JSON stops after ${bytes.byteLength} bytes, in the middle of the data. Re-run the scenario or copy the file again.`);
    throw new LogError(`${name} is not valid JSON (${err.message}), so it is not an AATC event log.`);
  }
  return parseJsonLog(doc, name);
}

function parseJsonLog(doc, name) {
  if (doc === null || typeof doc !== "object" || Array.isArray(doc)) {
    throw new LogError(`${name} is not an AATC event log: expected a JSON object with "version" and "scenarios", found ${Array.isArray(doc) ? "an array" : typeof doc}.`);
  }
  if (!("scenarios" in doc) || !("version" in doc)) {
    const keys = Object.keys(doc).slice(0, 8).map((k) => `"${k}"`).join(", ") || "none";
    throw new LogError(`${name} is not an AATC event log (an events.json written by "aatc run"): it has no "version" and "scenarios" keys (its keys: ${keys}).`);
  }
  checkVersion(doc.version, name);
  if (!Array.isArray(doc.scenarios)) throw new LogError(`${name}: "scenarios" must be a list.`);
  return doc.scenarios.map((sc, k) => {
    const where = `${name}: scenarios[${k}]`;
    checkMeta(sc, where);
    if (!Array.isArray(sc.frames)) throw new LogError(`${where}.frames: missing or not a list.`);
    const N = sc.drones.length, M = (sc.manned || []).length;
    const sim = new Simulation(sc, N, M, Math.max(1, sc.frames.length));
    sc.frames.forEach((fr, i) => {
      const d = fr && fr.drones;
      if (!fr || typeof fr.t !== "number" || !Array.isArray(d) || d.length !== N || !Array.isArray(fr.state) || fr.state.length !== N) {
        throw new LogError(`${where}.frames[${i}]: expected "t", and "drones" and "state" with one entry per drone (${N}).`);
      }
      for (let j = 0; j < N; j++) {
        const r = d[j];
        if (!Array.isArray(r) || r.length < 6 || typeof r[0] !== "number" || typeof r[1] !== "number") {
          throw new LogError(`${where}.frames[${i}].drones[${j}]: expected [lng, lat, alt, ve, vn, vu].`);
        }
      }
      sim.appendFrame(fr.t, d, fr.state, fr.manned, fr.cmd_kind, fr.cmd_vel);
    });
    return sim.finish();
  });
}

function parseCompact(bytes, name) {
  if (bytes.byteLength < 16) throw new LogError(`${name} is a truncated compact log (its header is cut short).`);
  const dv = new DataView(bytes);
  const version = dv.getUint32(8, true);
  if (version !== COMPACT_VERSION) {
    throw new LogError(`${name} is a compact log of format version ${version}; this visualiser reads version ${COMPACT_VERSION}. Re-run "aatc run" with this version of aatc to rewrite it.`);
  }
  const hlen = dv.getUint32(12, true);
  if (16 + hlen > bytes.byteLength) throw new LogError(`${name} is a truncated compact log: its header needs ${16 + hlen} bytes, the file has ${bytes.byteLength}.`);
  let header;
  try {
    header = JSON.parse(new TextDecoder().decode(new Uint8Array(bytes, 16, hlen)));
  } catch (err) {
    throw new LogError(`${name}: the compact log's header is damaged (${err.message}).`);
  }
  if (!header || header.format !== "aatc-viz-compact" || !Array.isArray(header.scenarios)) {
    throw new LogError(`${name}: the compact log's header is not an AATC compact log header.`);
  }
  checkVersion(header.log_version, name);
  const data = Math.ceil((16 + hlen) / 8) * 8;
  const kinds = { float64: Float64Array, float32: Float32Array, int16: Int16Array, int8: Int8Array, uint8: Uint8Array };
  const view = (b, what) => {
    const Kind = kinds[b && b.dtype];
    if (!Kind) throw new LogError(`${name}: block ${what} has an unknown type.`);
    const len = b.shape.reduce((a, x) => a * x, 1);
    const start = data + b.offset, end = start + len * Kind.BYTES_PER_ELEMENT;
    if (end > bytes.byteLength) throw new LogError(`${name} is a truncated compact log: block "${what}" needs bytes up to ${end}, the file has ${bytes.byteLength}. Re-run the scenario or copy the file again.`);
    return new Kind(bytes, start, len);
  };
  return header.scenarios.map((sc, k) => {
    const where = `${name}: scenarios[${k}]`;
    checkMeta(sc, where);
    const N = sc.drones.length, M = (sc.manned || []).length;
    const sim = new Simulation(sc, N, M, 1);
    const b = sc.blocks || {};
    const T = sc.ticks;
    const want = { t: [T], pos: [T, N, 3], vel: [T, N, 3], state: [T, N], manned: [T, M, 3] };
    for (const [key, shape] of Object.entries(want)) {
      if (!b[key] || !Array.isArray(b[key].shape) || b[key].shape.join() !== shape.join()) {
        throw new LogError(`${where}: block "${key}" is missing or has the wrong shape (expected ${shape.join(" x ")}).`);
      }
    }
    const vel16 = view(b.vel, "vel");
    // Centimetres per second on disk; m/s in the model.
    const vel = new Float32Array(vel16.length);
    for (let i = 0; i < vel16.length; i++) vel[i] = vel16[i] / 100;
    // The command each drone heard per tick: optional blocks (older logs lack them).
    let cmdKind = null, cmdVel = null;
    if (b.cmd_kind && b.cmd_vel) {
      if (b.cmd_kind.shape.join() !== [T, N].join() || b.cmd_vel.shape.join() !== [T, N, 3].join()) {
        throw new LogError(`${where}: blocks "cmd_kind" / "cmd_vel" have the wrong shape (expected ${T} x ${N} and ${T} x ${N} x 3).`);
      }
      cmdKind = view(b.cmd_kind, "cmd_kind");
      const cv = view(b.cmd_vel, "cmd_vel");
      cmdVel = new Float32Array(cv.length);
      for (let i = 0; i < cv.length; i++) cmdVel[i] = cv[i] / 100;
    }
    sim.setColumns(view(b.t, "t"), view(b.pos, "pos"), vel, view(b.state, "state"), view(b.manned, "manned"), cmdKind, cmdVel);
    return sim.finish();
  });
}

function checkVersion(v, name) {
  if (v !== LOG_VERSION) {
    throw new LogError(`${name} is an event log of version ${JSON.stringify(v)}; this visualiser reads version ${LOG_VERSION}. Open it with the aatc that wrote it, or re-run the scenarios.`);
  }
}

function checkMeta(sc, where) {
  if (!sc || typeof sc !== "object") throw new LogError(`${where}: not an object.`);
  for (const key of ["name", "drones", "state_names"]) {
    if (!(key in sc)) throw new LogError(`${where}: missing "${key}".`);
  }
  if (!Array.isArray(sc.drones) || sc.drones.some((d) => !d || typeof d.uid !== "string")) {
    throw new LogError(`${where}.drones: expected a list of {"uid", "route", ...}.`);
  }
}
