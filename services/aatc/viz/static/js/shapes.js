// The globe view's 3-D models, built here as binary glTF (.glb) from boxes:
// the page needs no model files, so it stays offline and free of assets.
// Model axes are glTF's: x across, y up, z forward (the way it flies); one
// metre is one unit.  The colour is a plain white-grey material that the
// globe tints by state (Cesium's model colour blending).

// A box centred at (cx, cy, cz) with half-extents (hx, hy, hz): 24 vertices
// (flat normals per face) and 12 triangles, counter-clockwise from outside.
function box(mesh, [cx, cy, cz], [hx, hy, hz]) {
  const c = [cx, cy, cz], h = [hx, hy, hz];
  // Each face: its normal axis and sign, and two axes u, v with u × v = normal.
  const faces = [[0, 1, 1, 2], [0, -1, 2, 1], [1, 1, 2, 0], [1, -1, 0, 2], [2, 1, 0, 1], [2, -1, 1, 0]];
  for (const [n, s, u, v] of faces) {
    const base = mesh.pos.length / 3;
    for (const [a, b] of [[-1, -1], [1, -1], [1, 1], [-1, 1]]) {
      const p = [...c];
      p[n] += s * h[n]; p[u] += a * h[u]; p[v] += b * h[v];
      const nv = [0, 0, 0];
      nv[n] = s;
      mesh.pos.push(...p);
      mesh.nrm.push(...nv);
    }
    mesh.idx.push(base, base + 1, base + 2, base, base + 2, base + 3);
  }
  return mesh;
}

// The mesh as a .glb: one node, one primitive, positions, normals, indices.
function glb(mesh, rgba) {
  const pos = new Float32Array(mesh.pos), nrm = new Float32Array(mesh.nrm), idx = new Uint16Array(mesh.idx);
  const min = [Infinity, Infinity, Infinity], max = [-Infinity, -Infinity, -Infinity];
  for (let k = 0; k < pos.length; k++) { min[k % 3] = Math.min(min[k % 3], pos[k]); max[k % 3] = Math.max(max[k % 3], pos[k]); }
  const idxBytes = Math.ceil(idx.byteLength / 4) * 4;
  const bin = new Uint8Array(pos.byteLength + nrm.byteLength + idxBytes);
  bin.set(new Uint8Array(pos.buffer), 0);
  bin.set(new Uint8Array(nrm.buffer), pos.byteLength);
  bin.set(new Uint8Array(idx.buffer), pos.byteLength + nrm.byteLength);
  const count = pos.length / 3;
  const doc = {
    asset: { version: "2.0", generator: "aatc visualiser" },
    scene: 0, scenes: [{ nodes: [0] }], nodes: [{ mesh: 0 }],
    meshes: [{ primitives: [{ attributes: { POSITION: 0, NORMAL: 1 }, indices: 2, material: 0 }] }],
    materials: [{ doubleSided: true, pbrMetallicRoughness: { baseColorFactor: rgba, metallicFactor: 0.1, roughnessFactor: 0.8 } }],
    buffers: [{ byteLength: bin.byteLength }],
    bufferViews: [
      { buffer: 0, byteOffset: 0, byteLength: pos.byteLength, target: 34962 },
      { buffer: 0, byteOffset: pos.byteLength, byteLength: nrm.byteLength, target: 34962 },
      { buffer: 0, byteOffset: pos.byteLength + nrm.byteLength, byteLength: idx.byteLength, target: 34963 },
    ],
    accessors: [
      { bufferView: 0, componentType: 5126, count, type: "VEC3", min, max },
      { bufferView: 1, componentType: 5126, count, type: "VEC3" },
      { bufferView: 2, componentType: 5123, count: idx.length, type: "SCALAR" },
    ],
  };
  const json = new TextEncoder().encode(JSON.stringify(doc));
  const jsonPad = Math.ceil(json.length / 4) * 4;
  const total = 12 + 8 + jsonPad + 8 + bin.byteLength;
  const out = new Uint8Array(total);
  const dv = new DataView(out.buffer);
  dv.setUint32(0, 0x46546c67, true); // "glTF"
  dv.setUint32(4, 2, true);
  dv.setUint32(8, total, true);
  dv.setUint32(12, jsonPad, true);
  dv.setUint32(16, 0x4e4f534a, true); // "JSON"
  out.fill(0x20, 20, 20 + jsonPad); // JSON chunks are padded with spaces
  out.set(json, 20);
  dv.setUint32(20 + jsonPad, bin.byteLength, true);
  dv.setUint32(24 + jsonPad, 0x004e4942, true); // "BIN\0"
  out.set(bin, 28 + jsonPad);
  return out;
}

const url = (bytes) => URL.createObjectURL(new Blob([bytes], { type: "model/gltf-binary" }));

// A quadcopter about 1.2 m across: body, two crossed arms, four rotor discs.
export function droneModelUrl() {
  const m = { pos: [], nrm: [], idx: [] };
  box(m, [0, 0, 0], [0.16, 0.07, 0.22]);
  box(m, [0, 0.02, 0], [0.6, 0.025, 0.035]);
  box(m, [0, 0.02, 0], [0.035, 0.025, 0.6]);
  for (const [x, z] of [[0.6, 0], [-0.6, 0], [0, 0.6], [0, -0.6]]) box(m, [x, 0.07, z], [0.17, 0.012, 0.17]);
  // A nose block shows which way it flies.
  box(m, [0, 0.02, 0.28], [0.06, 0.05, 0.06]);
  return url(glb(m, [0.92, 0.92, 0.92, 1]));
}

// A light aircraft about 12 m long: fuselage, wings, tailplane and fin.
export function aircraftModelUrl() {
  const m = { pos: [], nrm: [], idx: [] };
  box(m, [0, 0, 0], [0.75, 0.8, 6]);
  box(m, [0, 0.3, 1], [7, 0.12, 0.9]);
  box(m, [0, 0.2, -5.3], [2.4, 0.08, 0.6]);
  box(m, [0, 1.5, -5.4], [0.08, 1.2, 0.6]);
  return url(glb(m, [1, 1, 1, 1]));
}
