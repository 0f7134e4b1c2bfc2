"""Causal Cartesian Kalman rollout of observed ray end points (the paper's analytic comparator).

What it does, per batch element, using only the five observed fields and odometry:
1. Ray end points of each history frame (rays that read R_MAX are no-returns, not points) are
   put into the current body frame with the odometry pose of their frame (ego-motion
   compensation). Without poses, the frames are placed by the current body velocity from the
   context features (constant velocity, zero yaw rate over the 0.2 s window).
2. Tracking (frames t-0.20 ... t): every end point carries a constant-velocity Kalman filter in
   Cartesian x, y (state position and velocity; x and y share one covariance because noise is
   isotropic). Association is nearest neighbour with a fixed gate: each new end point takes the
   predicted track nearest to it within `gate_m` (a track may feed several points, as a surface
   seen by more rays when it comes closer) and is updated with its own position; a point with no
   track in the gate starts a track at rest with a wide velocity prior. The filter restarts every
   tick from the five-frame window, so it is a pure function of (history, poses) and gives the
   same forecast online and offline.
3. Rollout: the tracked points move at their filtered velocities for k * DT, k = 1..K. With
   `ego=True` (the labels' frame: each later field seen from the robot's later pose) the robot
   moves at its current body velocity and yaw rate and the points are taken into the predicted
   body frame of each step; with `ego=False` they stay in the current body frame, the frame the
   planner reads every step in (its corridors and rollouts start at the current pose).
4. Velocity along a surface is dropped except at its silhouette ends (surface_velocity: an end
   point slides along a surface as the robot moves, which association reads as motion); the
   velocities of one surface are averaged over neighbouring rays and the slow ones zeroed
   (settle: per-point velocity noise is a few tenths of a m/s).
5. Cast back: neighbouring end points of the current frame (range step below `segment_gap_m`)
   form surface segments, an isolated point a short patch one bearing wide; each of the 90 rays
   takes the nearest segment it crosses, R_MAX if none.
Noise and gate values are in pipelines/planner.toml [kalman] with their reasons. It sits on the
lowest floor (frtools.core) because both the planner's baseline and the predictor's "kalman" skip
base (frtools/models/predictor.py) run it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C


@dataclass(frozen=True)
class KalmanConfig:
    """Noise and association of the Cartesian Kalman rollout (pipelines/planner.toml [kalman])."""

    meas_sigma_m: float
    meas_sigma_rel: float
    accel_sigma_mps2: float
    init_vel_sigma_mps: float
    gate_m: float
    max_speed_mps: float
    static_speed_mps: float
    segment_gap_m: float
    smooth_rays: float
    """Half-width (rays) of the velocity average along a surface, before the deadband."""

_COS = np.cos(C.BEARINGS_RAD)
_SIN = np.sin(C.BEARINGS_RAD)
_STEP_RAD = np.deg2rad(C.BEARING_STEP_DEG)
_HALF_STEP = _STEP_RAD / 2
_NO_RETURN = C.R_MAX - 1e-3
_MIN_RANGE = 0.05
"""Cast ranges are kept in (0, R_MAX]: a point the rollout puts on the robot reads 5 cm."""


def _wrap(angle: NDArray[np.float64]) -> NDArray[np.float64]:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def relative_poses(poses: NDArray[np.float64]) -> NDArray[np.float64]:
    """World poses (B, H, 3) x, y, yaw -> the same poses in the body frame of the last one."""
    p = np.asarray(poses, dtype=np.float64)
    last = p[:, -1:, :]
    c, s = np.cos(last[..., 2]), np.sin(last[..., 2])
    dx, dy = p[..., 0] - last[..., 0], p[..., 1] - last[..., 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, _wrap(p[..., 2] - last[..., 2])], axis=-1)


def poses_from_context(context: NDArray[np.float32]) -> NDArray[np.float64]:
    """History poses (B, HISTORY, 3) in the current body frame from a_t's body velocity alone."""
    ctx = np.asarray(context, dtype=np.float64)
    offsets = C.HISTORY_STEPS * C.DT  # -0.2 ... 0 s
    x = ctx[:, None, 0] * offsets[None, :]
    y = ctx[:, None, 1] * offsets[None, :]
    return np.stack([x, y, np.zeros_like(x)], axis=-1)


def _end_points(ranges: NDArray[np.float64], pose: NDArray[np.float64]) -> NDArray[np.float64]:
    """(B, J) ranges seen from (B, 3) poses -> (B, J, 2) points in the current body frame."""
    bx, by = ranges * _COS, ranges * _SIN
    c, s = np.cos(pose[:, 2:3]), np.sin(pose[:, 2:3])
    return np.stack([pose[:, 0:1] + c * bx - s * by, pose[:, 1:2] + s * bx + c * by], axis=-1)


def track(history: NDArray[np.float64], rel_poses: NDArray[np.float64], *,
          config: KalmanConfig) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                         NDArray[np.bool_]]:
    """Run the filters over the window. Returns positions (B, J, 2) m, velocities (B, J, 2) m/s
    of the current frame's end points in the current body frame, and their validity (B, J)."""
    h = np.asarray(history, dtype=np.float64)
    # measurement variance per end point: a floor plus a range-proportional part (depth noise)
    r2_all = (config.meas_sigma_m + config.meas_sigma_rel * np.minimum(h, C.R_MAX))**2
    r2 = r2_all[:, 0]
    q = config.accel_sigma_mps2**2
    dt = C.DT
    valid = h[:, 0] < _NO_RETURN
    pos = _end_points(h[:, 0], rel_poses[:, 0])
    vel = np.zeros_like(pos)
    ppp = np.full(valid.shape, r2)
    ppv = np.zeros(valid.shape)
    pvv = np.full(valid.shape, config.init_vel_sigma_mps**2)
    batch = np.arange(h.shape[0])[:, None]
    for i in range(1, h.shape[1]):  # over the five frames, not over bearings
        # predict
        pos = pos + vel * dt
        ppp = ppp + 2 * dt * ppv + dt * dt * pvv + q * dt**4 / 4
        ppv = ppv + dt * pvv + q * dt**3 / 2
        pvv = pvv + q * dt * dt
        # associate: nearest predicted track within the gate, per new end point
        z = _end_points(h[:, i], rel_poses[:, i])
        r2 = r2_all[:, i]
        zvalid = h[:, i] < _NO_RETURN
        dx = z[:, :, None, 0] - pos[:, None, :, 0]
        dy = z[:, :, None, 1] - pos[:, None, :, 1]
        dist2 = np.where(valid[:, None, :], dx * dx + dy * dy, np.inf)  # (B, new, track)
        nearest = dist2.argmin(axis=-1)
        matched = (np.take_along_axis(dist2, nearest[..., None], axis=-1)[..., 0]
                   <= config.gate_m**2) & zvalid
        p_pos, p_vel = pos[batch, nearest], vel[batch, nearest]
        p_ppp, p_ppv, p_pvv = ppp[batch, nearest], ppv[batch, nearest], pvv[batch, nearest]
        # update matched points; start new tracks elsewhere
        s = p_ppp + r2
        kp, kv = p_ppp / s, p_ppv / s
        innov = z - p_pos
        m = matched[..., None]
        pos = np.where(m, p_pos + kp[..., None] * innov, z)
        vel = np.where(m, p_vel + kv[..., None] * innov, 0.0)
        ppp = np.where(matched, (1 - kp) * p_ppp, r2)
        ppv = np.where(matched, (1 - kp) * p_ppv, 0.0)
        pvv = np.where(matched, p_pvv - kv * p_ppv, config.init_vel_sigma_mps**2)
        valid = zvalid
    speed = np.linalg.norm(vel, axis=-1, keepdims=True)
    vel = vel * np.minimum(1.0, config.max_speed_mps / np.maximum(speed, 1e-12))
    return pos, np.where(valid[..., None], vel, 0.0), valid


def settle(vel: NDArray[np.float64], link: NDArray[np.bool_], *,
           config: KalmanConfig) -> NDArray[np.float64]:
    """Average the velocities along each surface (the deadband comes after surface_velocity).

    Five frames of range noise give each end point of a static surface an independent velocity
    of a few tenths of a m/s (about 0.3 m/s at 3 m) that changes every tick; rolled out over
    0.5 s it bent the far steps of the field by tens of centimetres and made the planner's
    clearance trend flicker. The points of one surface move together, so each velocity is
    averaged with those of its neighbours on the same surface (linked end points) within
    config.smooth_rays, which divides that noise by the square root of their number.
    vel: (B, J, 2); link: (B, J - 1)."""
    w = int(config.smooth_rays)
    b, j = link.shape[0], link.shape[1] + 1
    surface = np.concatenate([np.zeros((b, 1), dtype=np.int64),
                              np.cumsum(~link, axis=1)], axis=1)  # (B, J) surface id per ray
    total = vel.copy()
    count = np.ones((b, j, 1))
    for off in range(1, w + 1):
        pairs = ((slice(off, None), slice(None, -off)), (slice(None, -off), slice(off, None)))
        for lo, hi in pairs:
            same = (surface[:, lo] == surface[:, hi])[..., None]
            total[:, lo] += np.where(same, vel[:, hi], 0.0)
            count[:, lo] += same
    mean: NDArray[np.float64] = total / count
    return mean


def _ego_rollout(twist: NDArray[np.float64]) -> NDArray[np.float64]:
    """(B, 3) body vx, vy, wz -> (B, K, 3) predicted poses in the current body frame."""
    b = twist.shape[0]
    steps = np.r_[0, C.FUTURE_STEPS] * C.DT  # the anchor, then each forecast step
    yaw = twist[:, None, 2] * steps[None, :]  # (B, K + 1), yaw at the start of each step
    c, s = np.cos(yaw[:, :-1]), np.sin(yaw[:, :-1])
    dx = (c * twist[:, None, 0] - s * twist[:, None, 1]) * C.DT
    dy = (s * twist[:, None, 0] + c * twist[:, None, 1]) * C.DT
    out = np.empty((b, C.K, 3))
    out[..., 0] = np.cumsum(dx, axis=1)
    out[..., 1] = np.cumsum(dy, axis=1)
    out[..., 2] = yaw[:, 1:]
    return out


def cast_segments(a: NDArray[np.float64], b: NDArray[np.float64],
                  ok: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Ranges along the 90 bearings from the origin to segments a -> b.

    a, b: (..., S, 2) segment ends in the frame of the rays; ok: (..., S) which segments exist.
    Returns (..., J) the nearest crossing, R_MAX where a ray crosses nothing.

    A segment can only be crossed by the rays inside the angle it subtends at the origin, a
    bearing or two for the short segments of a field, so each is tested against those rays
    (widened by a bearing each side) instead of all 90: the crossing test itself is the same
    arithmetic on the same numbers, so the ranges are the ones a test of every pair gives.
    Segments whose angle is ill-defined (an end at the origin, ends nearly in line with it, a
    non-finite end) are tested against every ray.
    """
    lead, s = ok.shape[:-1], ok.shape[-1]
    n = int(np.prod(lead, dtype=np.int64))
    a2 = np.broadcast_to(a, (*lead, s, 2)).reshape(n, s, 2)
    b2 = np.broadcast_to(b, (*lead, s, 2)).reshape(n, s, 2)
    rows, segs = np.nonzero(ok.reshape(n, s))
    ax, ay = a2[rows, segs, 0], a2[rows, segs, 1]
    ex, ey = b2[rows, segs, 0] - ax, b2[rows, segs, 1] - ay
    lo, count = _candidate_rays(ax, ay, b2[rows, segs, 0], b2[rows, segs, 1])
    first = np.cumsum(count) - count
    pair = np.repeat(np.arange(len(count)), count)  # segment of each (segment, ray) pair
    ray = lo[pair] + np.arange(len(pair)) - first[pair]
    cj, sj, pax, pay, pex, pey = _COS[ray], _SIN[ray], ax[pair], ay[pair], ex[pair], ey[pair]
    denom = cj * pey - sj * pex
    safe = np.where(np.abs(denom) > 1e-12, denom, np.inf)
    t = (pax * pey - pay * pex) / safe
    u = (pax * sj - pay * cj) / safe
    hit = (t > 0.0) & (u >= 0.0) & (u <= 1.0)
    out = np.full(n * C.J, C.R_MAX)
    np.minimum.at(out, rows[pair[hit]] * C.J + ray[hit], t[hit])
    clipped: NDArray[np.float64] = np.clip(out.reshape(*lead, C.J), _MIN_RANGE, C.R_MAX)
    return clipped


def _candidate_rays(ax: NDArray[np.float64], ay: NDArray[np.float64], bx: NDArray[np.float64],
                    by: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(first ray, number of rays) that may cross each segment a -> b (N,): the bearings inside
    the angle it subtends, one bearing wider on each side; every ray for an ill-defined angle."""
    cross = ax * by - ay * bx
    dot = ax * bx + ay * by
    size = np.hypot(ax, ay) + np.hypot(bx, by)
    with np.errstate(invalid="ignore"):
        defined = np.abs(cross) > 1e-8 * size * size  # False for NaN too
    # the sector from `start`, counter-clockwise over `width` (< pi), widened by one bearing
    start = np.where(cross > 0.0, np.arctan2(ay, ax), np.arctan2(by, bx)) - _STEP_RAD
    width = np.arctan2(np.abs(cross), dot) + 2.0 * _STEP_RAD
    low, high = C.BEARINGS_RAD[0], C.BEARINGS_RAD[-1]
    start = low - np.mod(np.where(defined, low - start, 0.0), 2.0 * np.pi)  # in (low - 2pi, low]
    wraps = start + width < low  # the sector may meet the field only one turn later
    start = np.where(wraps, start + 2.0 * np.pi, start)
    lo = np.ceil((np.maximum(start, low) - low) / _STEP_RAD)
    hi = np.floor((np.minimum(start + width, high) - low) / _STEP_RAD)
    lo = np.where(defined, lo, 0.0).astype(np.int64)
    hi = np.where(defined, hi, C.J - 1.0).astype(np.int64)
    return lo, np.maximum(hi - lo + 1, 0)


def surface_velocity(pos: NDArray[np.float64], vel: NDArray[np.float64],
                     cur: NDArray[np.float64], link: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Drop the velocity along a surface where it is not observable (the aperture problem).

    A ray's end point is where the ray meets a surface, not a point of the surface: as the robot
    approaches a wall, the end points of fixed bearings slide along it toward the axis (up to
    ~1 m/s at the field's edges at 1 m/s), and nearest-neighbour association reads that slide
    as motion. Rolled out, the wall's points slid inward off the edge rays, which then read
    R_MAX: openings at the field's edges that were not there, later in the horizon, moving with
    every tick. Motion along a surface shows only at its material ends, so the component along
    the local surface (from the neighbouring end points) is kept only at a segment's end that
    is a silhouette (its unlinked neighbour farther away or no return, not the field's edge and
    not an occluding nearer surface) and at isolated points; the component across the surface
    is kept everywhere. pos, vel: (B, J, 2); cur: (B, J) current ranges; link: (B, J - 1)."""
    b, j = cur.shape
    left = np.zeros((b, j), dtype=bool)  # linked to the neighbour at j - 1
    right = np.zeros((b, j), dtype=bool)  # linked to j + 1
    left[:, 1:] = link
    right[:, :-1] = link
    prev_p = np.concatenate([pos[:, :1], pos[:, :-1]], axis=1)
    next_p = np.concatenate([pos[:, 1:], pos[:, -1:]], axis=1)
    tangent = np.where(right[..., None], next_p, pos) - np.where(left[..., None], prev_p, pos)
    norm = np.linalg.norm(tangent, axis=-1, keepdims=True)
    has_surface = (left | right)[..., None] & (norm > 1e-9)
    unit = np.where(has_surface, tangent / np.maximum(norm, 1e-9), 0.0)
    along = (vel * unit).sum(axis=-1, keepdims=True)
    # a silhouette end: exactly one link, not at the field's edge, the other neighbour farther
    far_prev = np.ones((b, j), dtype=bool)
    far_next = np.ones((b, j), dtype=bool)
    far_prev[:, 1:] = cur[:, :-1] > cur[:, 1:]
    far_next[:, :-1] = cur[:, 1:] > cur[:, :-1]
    edge = np.zeros(j, dtype=bool)
    edge[[0, -1]] = True
    silhouette = ((right & ~left & far_prev) | (left & ~right & far_next)) & ~edge[None, :]
    keep = ~has_surface[..., 0] | silhouette
    out: NDArray[np.float64] = np.where(keep[..., None], vel, vel - along * unit)
    return out


class _Tracked(NamedTuple):
    """The rollout's frame-free part: the current frame's end points and their settled
    velocities (steps 1, 2 and 4 of the module docstring) and the surfaces step 5 casts."""

    pos: NDArray[np.float64]
    """(B, J, 2) end points in the current body frame."""
    vel: NDArray[np.float64]
    """(B, J, 2) their velocities after settle, surface_velocity and the deadband."""
    link: NDArray[np.bool_]
    """(B, J - 1) neighbouring end points on one surface."""
    isolated: NDArray[np.bool_]
    """(B, J) end points linked to neither neighbour (a patch one bearing wide)."""
    tangent: NDArray[np.float64]
    """(B, J, 2) half a patch, across the ray."""


def _tracked(history: NDArray[np.float32], rel_poses: NDArray[np.float64],
             config: KalmanConfig) -> _Tracked:
    h = np.asarray(history, dtype=np.float64)
    pos, vel, valid = track(h, rel_poses, config=config)
    cur = h[:, -1]
    # surfaces of the current frame: neighbour links and patches for isolated points
    link = valid[:, :-1] & valid[:, 1:] & (np.abs(np.diff(cur, axis=1)) <= config.segment_gap_m)
    linked = np.zeros_like(valid)
    linked[:, :-1] |= link
    linked[:, 1:] |= link
    isolated = valid & ~linked
    vel = surface_velocity(pos, settle(vel, link, config=config), cur, link)
    # a deadband: what is left below static_speed_mps is noise on a static surface
    speed = np.linalg.norm(vel, axis=-1, keepdims=True)
    vel = np.where(speed >= config.static_speed_mps, vel, 0.0)
    tangent = np.stack([-_SIN, _COS], axis=-1) * (cur * np.tan(_HALF_STEP))[..., None]
    return _Tracked(pos=pos, vel=vel, link=link, isolated=isolated, tangent=tangent)


def _cast_from(tracked: _Tracked, at: NDArray[np.float64]) -> NDArray[np.float32]:
    """The tracked points moved on k DT and cast from the poses `at` (B, K, 3) -> (B, K, J)."""
    steps = C.FUTURE_STEPS[None, :, None, None] * C.DT
    moved = tracked.pos[:, None] + tracked.vel[:, None] * steps  # (B, K, J, 2)
    c, s = np.cos(at[..., 2])[..., None], np.sin(at[..., 2])[..., None]
    rx, ry = moved[..., 0] - at[..., 0:1], moved[..., 1] - at[..., 1:2]
    local = np.stack([c * rx + s * ry, -s * rx + c * ry], axis=-1)  # (B, K, J, 2)
    # rotate the patch tangents into each step's frame too
    tx, ty = tracked.tangent[:, None, :, 0], tracked.tangent[:, None, :, 1]
    tloc = np.stack([c * tx + s * ty, -s * tx + c * ty], axis=-1)
    seg_a = np.concatenate([local[:, :, :-1], local - tloc], axis=2)
    seg_b = np.concatenate([local[:, :, 1:], local + tloc], axis=2)
    ok = np.concatenate([tracked.link, tracked.isolated], axis=1)
    keep = np.flatnonzero(ok.any(axis=0))  # segments that exist in some batch element
    ok = np.broadcast_to(ok[:, None, keep], (*seg_a.shape[:2], keep.size))
    return cast_segments(seg_a[:, :, keep], seg_b[:, :, keep], ok).astype(np.float32)


def kalman_forecast(history: NDArray[np.float32], *, rel_poses: NDArray[np.float64],
                    twist: NDArray[np.float64], config: KalmanConfig,
                    ego: bool = True) -> NDArray[np.float32]:
    """The Kalman rollout: (B, HISTORY, J) observed fields -> (B, K, J) forecast ranges (m).

    rel_poses: (B, HISTORY, 3) pose of each history frame in the current body frame;
    twist: (B, 3) current body vx, vy (m/s), wz (rad/s) for the robot's own predicted motion;
    ego: cast each step from the robot's predicted pose (True, the labels' frame) or from the
    current pose (False, the planner's frame; twist is then unused).
    """
    tw = np.asarray(twist, dtype=np.float64)
    return _cast_from(_tracked(history, rel_poses, config),
                      _ego_rollout(tw if ego else np.zeros_like(tw)))


def kalman_frames(history: NDArray[np.float32], *, rel_poses: NDArray[np.float64],
                  twist: NDArray[np.float64], config: KalmanConfig
                  ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """kalman_forecast with ego=True and with ego=False, tracking the window once (the same
    fields as the two calls give)."""
    tracked = _tracked(history, rel_poses, config)
    tw = np.asarray(twist, dtype=np.float64)
    return (_cast_from(tracked, _ego_rollout(tw)),
            _cast_from(tracked, _ego_rollout(np.zeros_like(tw))))
