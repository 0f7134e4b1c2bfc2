"""Matching messages to anchor-relative times, and why a message or an anchor is unusable.

A topic becomes a `Stream`: its messages sorted by log time, each with a fault code (0 = usable).
Faults come from the values (NaN, inf, negative, out of range) and from the timestamps in file
order (duplicated, or earlier than a message written before it). `match` then looks up target
times, e.g. the five history times t-0.20 .. t of every anchor at once: a target is matched to
the nearest message within the tolerance, and fails with the first fault of any message inside
its window, or as a gap when no message is there. Everything is vectorised over anchors and
offsets; nothing loops over messages in Python.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C

# --- Reasons ------------------------------------------------------------------------------------
# Ordered by precedence: when several apply to one anchor, the lowest code is reported.
OK = 0
NONFINITE = 1
NEGATIVE = 2
OUT_OF_RANGE = 3
DUPLICATE = 4
NONMONOTONIC = 5
TIME_GAP = 6
BEFORE_START = 7
AFTER_END = 8
DAMAGED_CHUNK = 9

REASONS: dict[int, str] = {
    NONFINITE: "nonfinite_value",
    NEGATIVE: "negative_value",
    OUT_OF_RANGE: "out_of_range_value",
    DUPLICATE: "duplicate_timestamp",
    NONMONOTONIC: "nonmonotonic_timestamp",
    TIME_GAP: "time_gap",
    BEFORE_START: "before_log_start",
    AFTER_END: "after_log_end",
    DAMAGED_CHUNK: "damaged_chunk",
}
"""Code -> the name counted in the manifest (prefixed there by the topic it concerns)."""

RANGE_SLACK = 1e-6
"""Relative slack above R_MAX before a range counts as out of range (float32 rounding)."""


def range_faults(ranges: NDArray[np.floating]) -> NDArray[np.int8]:
    """Per-field fault code of range fields (N, J) metres: a usable range lies in (0, R_MAX]."""
    r = np.asarray(ranges)
    finite = np.isfinite(r).all(axis=-1)
    with np.errstate(invalid="ignore"):
        negative = (r < 0).any(axis=-1)
        out = ((r == 0) | (r > C.R_MAX * (1 + RANGE_SLACK))).any(axis=-1)
    code = np.where(out, OUT_OF_RANGE, OK)
    code = np.where(negative, NEGATIVE, code)
    return np.where(~finite, NONFINITE, code).astype(np.int8)


def damage_faults(lo_ns: NDArray[np.int64], hi_ns: NDArray[np.int64],
                  damaged_ns: NDArray[np.int64] | None) -> NDArray[np.int8]:
    """(N,) DAMAGED_CHUNK where the window [lo_ns, hi_ns] (N,) overlaps a damaged chunk's time
    range (D, 2) start, end ns, else OK: a message the window needs may have been in it."""
    lo, hi = np.asarray(lo_ns, np.int64), np.asarray(hi_ns, np.int64)
    if damaged_ns is None or len(damaged_ns) == 0:
        return np.zeros(lo.shape, dtype=np.int8)
    d = np.asarray(damaged_ns, dtype=np.int64).reshape(-1, 2)
    hit = ((lo[:, None] <= d[None, :, 1]) & (hi[:, None] >= d[None, :, 0])).any(axis=1)
    return np.where(hit, DAMAGED_CHUNK, OK).astype(np.int8)


def finite_faults(values: NDArray[np.floating]) -> NDArray[np.int8]:
    """Per-row fault code of (N, ...) values that only need to be finite (odometry)."""
    v = np.asarray(values).reshape(len(values), -1)
    code = np.where(np.isfinite(v).all(axis=1), OK, NONFINITE)
    return code.astype(np.int8)


@dataclass(frozen=True)
class Stream:
    """One topic's messages sorted by log time."""

    topic: str
    t_ns: NDArray[np.int64]
    """(M,) sorted log times."""
    values: NDArray[np.generic]
    """(M, ...) decoded values in the same order."""
    fault: NDArray[np.int8]
    """(M,) fault code, 0 = usable."""

    def __len__(self) -> int:
        return len(self.t_ns)


def make_stream(topic: str, t_file_ns: NDArray[np.int64], values: NDArray[np.generic],
                value_fault: NDArray[np.int8]) -> Stream:
    """A Stream from messages in file order, adding the timestamp faults.

    A message whose time is earlier than one written before it is `nonmonotonic`; messages that
    share a time are all `duplicate` (neither can be trusted to be the frame of that time).
    """
    t = np.asarray(t_file_ns, dtype=np.int64)
    fault = np.asarray(value_fault, dtype=np.int8).copy()
    if len(t):
        running_max = np.maximum.accumulate(t)
        late = np.zeros(len(t), dtype=bool)
        late[1:] = t[1:] < running_max[:-1]
        fault = np.where((fault == OK) & late, NONMONOTONIC, fault).astype(np.int8)
    if len(t) > 1 and (np.diff(t) < 0).any():
        order = np.argsort(t, kind="stable")
        t, fault, values = t[order], fault[order], values[order]
    if len(t) > 1:
        same = t[1:] == t[:-1]
        dup = np.zeros(len(t), dtype=bool)
        dup[1:] |= same
        dup[:-1] |= same
        fault = np.where(dup & ((fault == OK) | (fault > DUPLICATE)), DUPLICATE,
                         fault).astype(np.int8)
    return Stream(topic=topic, t_ns=t, values=values, fault=fault)


def match(stream: Stream, targets_ns: NDArray[np.int64], *, tolerance_ns: int
          ) -> tuple[NDArray[np.int64], NDArray[np.int8]]:
    """Nearest message to each target time, within +-tolerance_ns.

    targets_ns: (...) int64. Returns (index (...) into the stream, reason (...) int8). Where
    reason != OK the index is meaningless: the window held a faulty message (its code), or no
    message (TIME_GAP, or BEFORE_START / AFTER_END outside the topic's span).
    """
    targets = np.asarray(targets_ns, dtype=np.int64)
    flat = targets.reshape(-1)
    t = stream.t_ns
    if len(t) == 0:
        reason = np.full(flat.shape, TIME_GAP, dtype=np.int8)
        return np.zeros(targets.shape, np.int64), reason.reshape(targets.shape)
    lo = np.searchsorted(t, flat - tolerance_ns, side="left")
    hi = np.searchsorted(t, flat + tolerance_ns, side="right")
    # The first faulty message at or after each position, to find faults inside a window.
    bad = np.append(np.flatnonzero(stream.fault != OK), len(t))  # len(t): none after
    next_bad = bad[np.searchsorted(bad, lo, side="left")]
    reason = np.full(flat.shape, OK, dtype=np.int8)
    empty = hi <= lo
    reason[empty] = TIME_GAP
    reason[empty & (flat < t[0])] = BEFORE_START
    reason[empty & (flat > t[-1])] = AFTER_END
    faulty = ~empty & (next_bad < hi)
    reason[faulty] = stream.fault[next_bad[faulty]]
    # Nearest of the two neighbours around each target (ties go to the earlier message).
    right = np.clip(np.searchsorted(t, flat, side="left"), 0, len(t) - 1)
    left = np.clip(right - 1, 0, len(t) - 1)
    take_left = np.abs(flat - t[left]) <= np.abs(t[right] - flat)
    index = np.where(take_left, left, right)
    return index.reshape(targets.shape), reason.reshape(targets.shape)


def interpolate(stream: Stream, targets_ns: NDArray[np.int64], *, tolerance_ns: int,
                angle_columns: tuple[int, ...] = ()
                ) -> tuple[NDArray[np.float64], NDArray[np.int8]]:
    """Values of a (M, D) stream at target times (N,): linear between the two messages around a
    target when both are within the tolerance, else the nearest one. Columns in
    `angle_columns` are interpolated along the shorter arc. Returns ((N, D), reason (N,)) with
    the reasons of `match`."""
    targets = np.asarray(targets_ns, dtype=np.int64)
    index, reason = match(stream, targets, tolerance_ns=tolerance_ns)
    values = np.asarray(stream.values, dtype=np.float64)
    if len(stream) == 0:
        return np.zeros((len(targets), *values.shape[1:])), reason
    out = values[index].copy()
    t = stream.t_ns
    right = np.searchsorted(t, targets, side="left")
    left = right - 1
    inside = (left >= 0) & (right < len(t))
    r = np.minimum(right, len(t) - 1)
    l_ = np.maximum(left, 0)
    both = (inside & (t[r] != targets) & (targets - t[l_] <= tolerance_ns)
            & (t[r] - targets <= tolerance_ns))
    if both.any():
        w = ((targets[both] - t[l_][both]) / (t[r][both] - t[l_][both]))[:, None]
        lo, hi = values[l_[both]], values[r[both]]
        step = hi - lo
        for col in angle_columns:
            step[:, col] = np.angle(np.exp(1j * step[:, col]))
        mixed = lo + w * step
        for col in angle_columns:
            mixed[:, col] = np.angle(np.exp(1j * mixed[:, col]))
        out[both] = mixed
    return out, reason


def first_reason(reasons: NDArray[np.int8]) -> NDArray[np.int8]:
    """(N, M) per-target reasons -> (N,) the highest-precedence (lowest non-zero) code, or OK."""
    r = np.where(reasons == OK, np.iinfo(np.int8).max, reasons)
    worst = r.min(axis=-1) if r.shape[-1] else np.full(r.shape[:-1], np.iinfo(np.int8).max)
    code = np.where(worst == np.iinfo(np.int8).max, OK, worst)
    return code.astype(np.int8)


def offsets_ns(steps: NDArray[np.integer]) -> NDArray[np.int64]:
    """Frame offsets (in DT steps) as nanoseconds."""
    return np.asarray(steps, dtype=np.int64) * C.DT_NS
