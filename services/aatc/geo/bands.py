"""Altitude bands of no-fly zones: which zones apply to a drone at which altitude.

A zone's band is ``[lower_m, upper_m]`` in metres (the scenario's altitude
datum); a zone without limits is ``[-inf, +inf]``, floor to sky, as in the
2017 system.  A zone applies at altitude ``z`` when its band, widened by a
vertical margin on both sides, contains ``z``:

* the bench counts an intrusion when the drone's body touches the zone, so it
  widens by the body radius (1 m);
* the service (route planner, reactive layer, stray check) widens by
  :data:`VERTICAL_MARGIN_M`, so that a drone the reactive layer nudges up or
  down a little is still kept out of a zone it flies just above or below.

Everything here is vectorised: bands are arrays ``(Z,)``, altitudes ``(N,)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["VERTICAL_MARGIN_M", "bands_meet", "zone_bands"]

#: The service keeps this far above/below a zone's band (on top of the bench's 1 m body).
VERTICAL_MARGIN_M = 10.0


def zone_bands(bands: object, count: int) -> tuple[np.ndarray, np.ndarray]:
    """``(lower_m, upper_m)`` arrays of ``count`` zones from a sequence of (lower, upper) pairs.

    ``None`` (no sequence, or a ``None`` limit) means unlimited: -inf / +inf.
    """
    lo = np.full(count, -np.inf)
    hi = np.full(count, np.inf)
    if bands is None:
        return lo, hi
    pairs = list(bands)  # type: ignore[call-overload]
    if len(pairs) != count:
        raise ValueError(f"{len(pairs)} altitude bands for {count} zones")
    for i, (a, b) in enumerate(pairs):
        if a is not None:
            lo[i] = float(a)
        if b is not None:
            hi[i] = float(b)
    return lo, hi


def bands_meet(
    lower_m: np.ndarray,
    upper_m: np.ndarray,
    alt_lo_m: np.ndarray | float,
    alt_hi_m: np.ndarray | float | None = None,
    margin_m: float = VERTICAL_MARGIN_M,
) -> np.ndarray:
    """Whether each zone applies to each altitude range: shape ``(N, Z)`` (or ``(Z,)``).

    ``alt_lo_m``/``alt_hi_m`` are the altitude ranges (a leg climbing from
    ``a`` to ``b`` covers ``[min, max]``); ``alt_hi_m`` defaults to
    ``alt_lo_m`` (a point).  Inputs of shape ``(N,)`` give ``(N, Z)``; scalars
    give ``(Z,)``.
    """
    lo = np.asarray(alt_lo_m, dtype=np.float64)
    hi = lo if alt_hi_m is None else np.asarray(alt_hi_m, dtype=np.float64)
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    zl = np.asarray(lower_m, dtype=np.float64) - margin_m
    zh = np.asarray(upper_m, dtype=np.float64) + margin_m
    return (lo[..., None] <= zh) & (hi[..., None] >= zl)
