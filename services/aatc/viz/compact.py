"""The compact event log: ``events.json`` as typed columns, for fast loading.

A log of 1,000 drones over 1,000 ticks is about 60 MB of JSON; parsing that
and walking a million little arrays costs a browser seconds.  The compact
companion (``events.aatcviz``, written beside ``events.json``) holds the same
content: the per-scenario metadata (scenario, routes, events, report) stays
JSON, and the frames become little-endian typed arrays that the browser maps
with ``Float32Array``/``Int16Array`` views without a parse step.

Layout (every offset in bytes; documented in ``docs/visualiser.md``)::

    0   8  magic b"AATCVIZ\\0"
    8   4  uint32 format version (COMPACT_VERSION)
    12  4  uint32 header length H
    16  H  header: UTF-8 JSON
    ..     zero padding to a multiple of 8: the data section starts here
    ..     blocks, each at an 8-aligned offset from the data section start

Per scenario the header carries every ``events.json`` key except ``frames``,
plus ``ticks`` (T), ``origin`` ([lng0, lat0]) and ``blocks``: for each of
``t`` (float64 [T]), ``pos`` (float32 [T, N, 3]: lng - lng0, lat - lat0 in
degrees, alt in metres), ``vel`` (int16 [T, N, 3], cm/s), ``state`` (uint8
[T, N]) and ``manned`` (float32 [T, M, 3], same offsets as ``pos``, NaN
while not airborne) an ``{"offset", "dtype", "shape"}`` entry; when the
frames carry the command each drone heard (``cmd_kind``, ``cmd_vel``), also
``cmd_kind`` (int8 [T, N], codes into ``command_kinds``, -1 for none) and
``cmd_vel`` (int16 [T, N, 3], cm/s).  Readers treat those two as optional:
logs written before they existed have neither.  Offsets from
the origin keep float32 at millimetres (an area is under half a degree
across); velocities are logged to 0.01 m/s, so centimetres per second are
exact.
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "COMPACT_SUFFIX",
    "COMPACT_VERSION",
    "MAGIC",
    "CompactError",
    "companion_path",
    "decode_compact",
    "encode_compact",
    "write_compact",
]

MAGIC = b"AATCVIZ\0"
COMPACT_VERSION = 1
#: The compact log sits beside the JSON one: ``events.json`` -> ``events.aatcviz``.
COMPACT_SUFFIX = ".aatcviz"
#: ``events.json`` versions this encoder understands.
LOG_VERSIONS = (1,)


class CompactError(ValueError):
    """The JSON log cannot be encoded (not an AATC event log, or inconsistent)."""


def companion_path(log_path: str | os.PathLike[str]) -> Path:
    """Where the compact companion of ``log_path`` lives."""
    return Path(log_path).with_suffix(COMPACT_SUFFIX)


def encode_compact(logs: Iterable[dict[str, Any]], log_version: int = 1) -> bytes:
    """The compact encoding of the scenario log entries ``logs`` (``events.json``'s
    ``scenarios``)."""
    if log_version not in LOG_VERSIONS:
        raise CompactError(f"event log version {log_version} is not supported")
    blocks: list[bytes] = []
    size = 0
    metas = []

    def add(arr: np.ndarray, dtype: str) -> dict[str, Any]:
        nonlocal size
        data = np.ascontiguousarray(arr).astype(np.dtype(dtype).newbyteorder("<")).tobytes()
        entry = {"offset": size, "dtype": _DTYPE_NAMES[dtype], "shape": list(arr.shape)}
        pad = (-len(data)) % 8
        blocks.append(data + b"\0" * pad)
        size += len(data) + pad
        return entry

    for k, sc in enumerate(logs):
        frames = sc.get("frames")
        if not isinstance(frames, list):
            raise CompactError(f"scenarios[{k}].frames: missing")
        n = len(sc.get("drones", []))
        m = len(sc.get("manned", []))
        T = len(frames)
        t = np.array([f["t"] for f in frames], np.float64)
        rows = np.zeros((T, n, 6))
        state = np.zeros((T, n), np.uint8)
        manned = np.full((T, m, 3), np.nan)
        # The command each drone heard per tick: in every frame, or in none.
        has_cmd = T > 0 and n > 0 and all("cmd_kind" in f and "cmd_vel" in f for f in frames)
        cmd_kind = np.full((T, n), -1, np.int8)
        cmd_vel = np.zeros((T, n, 3))
        for i, f in enumerate(frames):
            if n:
                r = np.asarray(f["drones"], np.float64)
                if r.shape != (n, 6) or len(f["state"]) != n:
                    raise CompactError(
                        f"scenarios[{k}].frames[{i}]: expected {n} drone rows of 6 numbers"
                    )
                rows[i] = r
                state[i] = f["state"]
                if has_cmd:
                    ck, cv = np.asarray(f["cmd_kind"]), np.asarray(f["cmd_vel"], np.float64)
                    if ck.shape != (n,) or cv.shape != (n, 3):
                        raise CompactError(
                            f"scenarios[{k}].frames[{i}]: cmd_kind / cmd_vel need {n} entries"
                        )
                    cmd_kind[i] = ck
                    cmd_vel[i] = cv
            for j, p in enumerate(f.get("manned") or []):
                if p is not None:
                    manned[i, j] = p
        origin = _origin(sc, rows)
        pos = rows[:, :, :3].copy()
        pos[:, :, 0] -= origin[0]
        pos[:, :, 1] -= origin[1]
        manned[:, :, 0] -= origin[0]
        manned[:, :, 1] -= origin[1]
        meta = {key: v for key, v in sc.items() if key != "frames"}
        meta["ticks"] = T
        meta["origin"] = origin
        meta["blocks"] = {
            "t": add(t, "f8"),
            "pos": add(pos, "f4"),
            "vel": add(np.round(rows[:, :, 3:] * 100.0), "i2"),
            "state": add(state, "u1"),
            "manned": add(manned, "f4"),
        }
        if has_cmd:
            meta["blocks"]["cmd_kind"] = add(cmd_kind, "i1")
            meta["blocks"]["cmd_vel"] = add(np.round(cmd_vel * 100.0), "i2")
        metas.append(meta)
    header = json.dumps(
        {"format": "aatc-viz-compact", "version": COMPACT_VERSION, "log_version": log_version,
         "scenarios": metas},
        allow_nan=False, separators=(",", ":"),
    ).encode()  # fmt: skip
    head = MAGIC + struct.pack("<II", COMPACT_VERSION, len(header)) + header
    head += b"\0" * ((-len(head)) % 8)
    return head + b"".join(blocks)


def write_compact(
    path: str | os.PathLike[str], logs: Iterable[dict[str, Any]], log_version: int = 1
) -> Path:
    """Write the compact log atomically (beside, then rename)."""
    out = Path(path)
    data = encode_compact(logs, log_version)
    tmp = out.with_suffix(out.suffix + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, out)
    return out


def decode_compact(data: bytes) -> list[dict[str, Any]]:
    """The scenarios of a compact log: each its header entry plus numpy arrays
    ``t``, ``pos`` (absolute lng/lat/alt, float64), ``vel`` (m/s), ``state``
    and ``manned_pos`` (and, when logged, ``cmd_kind`` and ``cmd_vel`` in m/s)
    -- the reader the documentation's layout describes."""
    if len(data) < 16 or data[:8] != MAGIC:
        raise CompactError("not a compact AATC log (bad magic)")
    version, hlen = struct.unpack_from("<II", data, 8)
    if version != COMPACT_VERSION:
        raise CompactError(f"compact log format {version} is not supported")
    if 16 + hlen > len(data):
        raise CompactError("truncated compact log: header cut short")
    header = json.loads(data[16 : 16 + hlen])
    base = 16 + hlen + ((-(16 + hlen)) % 8)
    out = []
    for sc in header["scenarios"]:
        arrays = {}
        for name, b in sc["blocks"].items():
            dt = np.dtype(b["dtype"]).newbyteorder("<")
            count = int(np.prod(b["shape"]))
            start = base + b["offset"]
            if start + count * dt.itemsize > len(data):
                raise CompactError(f"truncated compact log: block {name!r} cut short")
            arrays[name] = np.frombuffer(data, dt, count, start).reshape(b["shape"])
        lng0, lat0 = sc["origin"]
        pos = arrays["pos"].astype(np.float64)
        pos[..., 0] += lng0
        pos[..., 1] += lat0
        manned = arrays["manned"].astype(np.float64)
        manned[..., 0] += lng0
        manned[..., 1] += lat0
        entry = {k: v for k, v in sc.items() if k != "blocks"}
        entry.update(t=arrays["t"], pos=pos, vel=arrays["vel"] / 100.0,
                     state=arrays["state"], manned_pos=manned)  # fmt: skip
        if "cmd_kind" in arrays and "cmd_vel" in arrays:
            entry.update(cmd_kind=arrays["cmd_kind"], cmd_vel=arrays["cmd_vel"] / 100.0)
        out.append(entry)
    return out


_DTYPE_NAMES = {"f8": "float64", "f4": "float32", "i2": "int16", "i1": "int8", "u1": "uint8"}


def _origin(sc: dict[str, Any], rows: np.ndarray) -> list[float]:
    # The first drone's first waypoint, else the first logged position: any
    # point of the area keeps the float32 offsets small.
    for d in sc.get("scenario", {}).get("drones", []):
        wps = d.get("waypoints") or []
        if wps:
            return [float(wps[0]["lng"]), float(wps[0]["lat"])]
    if rows.size:
        return [float(rows[0, 0, 0]), float(rows[0, 0, 1])]
    return [0.0, 0.0]
