"""One log's anchors: history, context, labels and pose, and the perception frames.

Every /frtools/ranges message is a candidate anchor at its log time t. Its history is the five
observed fields at t-0.20 .. t. Its context a_t comes from that history and /odom at t
(interpolated between the two messages around t when both are within the tolerance: 50 Hz
odometry puts every other 20 Hz frame 10 ms from either neighbour). Its labels are the 90-ray
fields at t + k*DT, k = 1..10: from /frtools/ranges_gt when the log has it (geometry measured from
the later pose, bearings relative to the later yaw, which is the paper's "later logged poses";
no re-projection), else from the later observed fields (robot logs). A candidate that fails any
of these is skipped and counted as "<topic>:<reason>", and so is every candidate whose windows
overlap the time range of a damaged chunk (counted as "log:damaged_chunk": a message it needs may
have been in that chunk);
`candidates == len(rows) + sum(skipped)` always holds.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.dataset import anchors as A
from frtools.features import context_features, encounter_label, trigger_label
from frtools.logs import topics
from frtools.logs.reader import LogContents, decode_depth_images, decode_odometry, decode_scans
from frtools.seeding import rng


@dataclass
class Samples:
    """The rows of one log for the SAMPLES table (N anchors, sorted by t_ns)."""

    t_ns: NDArray[np.int64]
    """(N,) log time of the anchor frame."""
    history: NDArray[np.float32]
    """(N, 5, 90) observed fields, oldest first, metres."""
    context: NDArray[np.float32]
    """(N, 6) a_t."""
    future: NDArray[np.float32]
    """(N, 10, 90) label fields, step 1 first, metres."""
    encounter: NDArray[np.bool_]
    trigger: NDArray[np.bool_]
    pose: NDArray[np.float32]
    """(N, 3) x, y (m), yaw (rad) of the anchor, world frame."""
    label_source: str
    candidates: int = 0
    valid: int = 0
    skipped: dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t_ns)

    def take(self, rows: NDArray[np.int64]) -> Samples:
        """These samples restricted to `rows` (counts unchanged; no copy when rows are all)."""
        if len(rows) == len(self) and (rows == np.arange(len(self))).all():
            return self
        return Samples(t_ns=self.t_ns[rows], history=self.history[rows],
                       context=self.context[rows], future=self.future[rows],
                       encounter=self.encounter[rows], trigger=self.trigger[rows],
                       pose=self.pose[rows], label_source=self.label_source,
                       candidates=self.candidates, valid=self.valid, skipped=self.skipped)


@dataclass
class PerceptionFrames:
    """The rows of one log for the PERCEPTION table (N depth frames, sorted by t_ns)."""

    t_ns: NDArray[np.int64]
    depth: NDArray[np.float32]
    """(N, 90, 160) z-depth, metres, 0 = no return."""
    ranges11: NDArray[np.float32]
    """(N, 11) geometric targets, metres."""
    ranges90: NDArray[np.float32]
    """(N, 90) geometric targets, metres."""
    candidates: int = 0
    valid: int = 0
    skipped: dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t_ns)

    def take(self, rows: NDArray[np.int64]) -> PerceptionFrames:
        """These frames restricted to `rows` (counts unchanged; no copy when rows are all)."""
        if len(rows) == len(self) and (rows == np.arange(len(self))).all():
            return self
        return PerceptionFrames(t_ns=self.t_ns[rows], depth=self.depth[rows],
                                ranges11=self.ranges11[rows], ranges90=self.ranges90[rows],
                                candidates=self.candidates, valid=self.valid,
                                skipped=self.skipped)


def _count(stream_of_reason: list[tuple[str, NDArray[np.int8]]], n: int
           ) -> tuple[NDArray[np.bool_], dict[str, int]]:
    """Combine per-role reasons (in precedence order) into (valid (n,), skip counts)."""
    valid = np.ones(n, dtype=bool)
    counts: Counter[str] = Counter()
    for topic, reason in stream_of_reason:
        hit = valid & (reason != A.OK)
        codes, freq = np.unique(reason[hit], return_counts=True)
        for code, k in zip(codes.tolist(), freq.tolist(), strict=True):
            counts[f"{topic}:{A.REASONS[code]}"] += k
        valid &= ~hit
    return valid, dict(sorted(counts.items()))


def scan_stream(contents: LogContents, topic: str, *, bearings: int = C.J) -> A.Stream:
    """A range topic of a log (read with sort_messages=False) as a Stream."""
    t, ranges = decode_scans(contents.messages.get(topic, []), bearings=bearings,
                             where=f"{contents.path}: {topic}")
    return A.make_stream(topic, t, ranges, A.range_faults(ranges))


def odom_stream(contents: LogContents) -> A.Stream:
    """/odom as a Stream of (x, y, yaw, vx, vy, wz) rows."""
    t, state = decode_odometry(contents.messages.get(topics.ODOM, []))
    return A.make_stream(topics.ODOM, t, state, A.finite_faults(state))


DAMAGE_ROLE = "log"
"""The prefix of the skip reason of candidates left out for a damaged chunk."""


def extract_samples(*, observed: A.Stream, labels: A.Stream, odom: A.Stream, label_source: str,
                    tolerance_ns: int, damaged_ns: NDArray[np.int64] | None = None) -> Samples:
    """All valid anchors of one log. `labels` is the geometry stream, or `observed` itself.
    damaged_ns: (D, 2) start, end log times of the log's damaged chunks."""
    anchor_t = observed.t_ns
    n = len(anchor_t)
    damage = A.damage_faults(
        anchor_t + A.offsets_ns(C.HISTORY_STEPS)[0] - tolerance_ns,
        anchor_t + A.offsets_ns(C.FUTURE_STEPS)[-1] + tolerance_ns, damaged_ns)
    hist_idx, hist_reason = A.match(observed, anchor_t[:, None] + A.offsets_ns(C.HISTORY_STEPS),
                                    tolerance_ns=tolerance_ns)
    odom_state, odom_reason = A.interpolate(odom, anchor_t, tolerance_ns=tolerance_ns,
                                            angle_columns=(2,))
    fut_idx, fut_reason = A.match(labels, anchor_t[:, None] + A.offsets_ns(C.FUTURE_STEPS),
                                  tolerance_ns=tolerance_ns)
    valid, skipped = _count([(DAMAGE_ROLE, damage),
                             (observed.topic, A.first_reason(hist_reason)),
                             (odom.topic, odom_reason.astype(np.int8)),
                             (labels.topic, A.first_reason(fut_reason))], n)
    rows = np.flatnonzero(valid)
    history = observed.values[hist_idx[rows]].astype(np.float32, copy=False)
    future = labels.values[fut_idx[rows]].astype(np.float32, copy=False)
    state = odom_state[rows]
    context = context_features(history, vx=state[:, 3], vy=state[:, 4], yaw=state[:, 2])
    return Samples(
        t_ns=anchor_t[rows], history=np.ascontiguousarray(history),
        context=context, future=np.ascontiguousarray(future),
        # Labels from the float32 fields as stored, so they agree with the table's `future`.
        encounter=np.asarray(encounter_label(future), dtype=bool),
        trigger=np.asarray(trigger_label(future), dtype=bool),
        pose=state[:, :3].astype(np.float32), label_source=label_source, candidates=n,
        valid=len(rows), skipped=skipped,
    )


def extract_perception(contents: LogContents, *, ranges90: A.Stream, tolerance_ns: int,
                       damaged_ns: NDArray[np.int64] | None = None) -> PerceptionFrames:
    """Every depth frame with the 11-ray and 90-ray geometry nearest to it in time (none near a
    damaged chunk's time range, damaged_ns (D, 2) start, end ns)."""
    t_file, depth = decode_depth_images(contents.messages.get(topics.DEPTH, []),
                                        where=f"{contents.path}: {topics.DEPTH}")
    with np.errstate(invalid="ignore"):
        depth_fault = np.where((depth < 0).reshape(len(depth), -1).any(axis=1), A.NEGATIVE,
                               A.OK).astype(np.int8)
    frames = A.make_stream(topics.DEPTH, t_file, depth, depth_fault)
    r11 = scan_stream(contents, topics.RANGES11_GT, bearings=C.J11)
    n = len(frames)
    idx11, reason11 = A.match(r11, frames.t_ns, tolerance_ns=tolerance_ns)
    idx90, reason90 = A.match(ranges90, frames.t_ns, tolerance_ns=tolerance_ns)
    damage = A.damage_faults(frames.t_ns - tolerance_ns, frames.t_ns + tolerance_ns, damaged_ns)
    valid, skipped = _count([(DAMAGE_ROLE, damage), (topics.DEPTH, frames.fault),
                             (r11.topic, reason11), (ranges90.topic, reason90)], n)
    rows = np.flatnonzero(valid)
    kept = frames.values if len(rows) == n else frames.values[rows]  # ~70 MB a log: no copy
    return PerceptionFrames(
        t_ns=frames.t_ns[rows], depth=np.ascontiguousarray(kept, np.float32),
        ranges11=np.ascontiguousarray(r11.values[idx11[rows]], np.float32),
        ranges90=np.ascontiguousarray(ranges90.values[idx90[rows]], np.float32),
        candidates=n, valid=len(rows), skipped=skipped,
    )


def draw(n_valid: int, per_log: int | None, *, seed: int, log: str, table: str
         ) -> NDArray[np.int64]:
    """Row indices of `per_log` rows drawn without replacement (all if None or too few),
    sorted so that rows keep time order. Seeded by (seed, table, log): stable per log, and
    independent of worker count and of which other logs are in the build."""
    if per_log is None or per_log >= n_valid:
        return np.arange(n_valid, dtype=np.int64)
    pick = rng("build-dataset", seed, table, log).choice(n_valid, size=per_log, replace=False)
    return np.sort(pick).astype(np.int64)
