"""Labels and context on logs with hand-chosen motion (paper section 4; docs/format.md,
sections 2-3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from frtools import constants as C
from frtools.dataset.io import read_split
from frtools.dataset.schema import as_numpy

Kit = type  # the `kit` fixture (tests/dataset/conftest.py)


def _rows(out: Path) -> dict[str, np.ndarray]:
    table = read_split(out, "train")
    rows = {name: as_numpy(table, name) for name in ("history", "context", "future", "pose")}
    for name in ("t_ns", "encounter", "trigger", "label_source", "log"):
        rows[name] = table.column(name).to_numpy(zero_copy_only=False)
    return rows


def test_wall_approaching_at_1_mps(kit: Kit, logs_dir: Path, tmp_path: Path) -> None:
    # A stationary robot; the wall closes in at 1 m/s on every bearing: R(t) = 4 m - 1 m/s * t.
    n = 60
    field = (4.0 - 1.0 * kit.frame_times(n) / 1e9)[:, None].repeat(C.J, axis=1)
    kit.write_log(logs_dir / "wall__scripted.mcap", obs=field, gt=field)
    kit.build(tmp_path / "ds", logs_dir)
    rows = _rows(tmp_path / "ds")
    assert len(rows["t_ns"]) == n - (C.HISTORY - 1) - C.K
    r_now = 4.0 - rows["t_ns"] / 1e9
    future = rows["future"]
    # Future ranges fall 0.05 m per step from the anchor's range.
    expected = r_now[:, None, None] - 0.05 * np.arange(1, C.K + 1)[None, :, None]
    np.testing.assert_allclose(future, np.broadcast_to(expected, future.shape), atol=2e-6)
    np.testing.assert_allclose(np.diff(future, axis=1), -0.05, atol=2e-6)
    assert (rows["label_source"] == "geometry").all()
    ctx = rows["context"]
    np.testing.assert_allclose(ctx[:, 5], 1.0, atol=5e-5)  # rdot_max: closing at 1 m/s
    np.testing.assert_allclose(ctx[:, 4] * C.TAU_CLIP, r_now / 1.0, atol=5e-5)  # tau = R / 1 m/s
    np.testing.assert_array_equal(ctx[:, :4], np.tile([0.0, 0.0, 0.0, 1.0], (len(ctx), 1)))
    np.testing.assert_allclose(rows["history"][:, -1, 0], r_now, atol=2e-6)
    np.testing.assert_allclose(rows["history"][:, 0, 0], r_now + 0.20, atol=2e-6)


def test_flat_wall_time_to_contact_is_distance_over_speed(kit: Kit, logs_dir: Path,
                                                        tmp_path: Path) -> None:
    # A flat wall normal to the heading at d(t) = 3 m - 1 m/s * t reads d / cos(phi) on every
    # bearing; each ray's range over its closing rate is d / 1 m/s.
    n = 40
    d = 3.0 - kit.frame_times(n) / 1e9
    field = d[:, None] / np.cos(C.BEARINGS_RAD)[None, :]
    kit.write_log(logs_dir / "flat__scripted.mcap", obs=field, gt=field)
    kit.build(tmp_path / "ds", logs_dir)
    rows = _rows(tmp_path / "ds")
    d_now = 3.0 - rows["t_ns"] / 1e9
    np.testing.assert_allclose(rows["context"][:, 4] * C.TAU_CLIP, d_now, atol=1e-4)
    np.testing.assert_allclose(rows["context"][:, 5], 1.0 / np.cos(C.BEARINGS_RAD[0]), atol=1e-4)
    center = rows["future"][:, :, 45]
    np.testing.assert_allclose(np.diff(center, axis=1), -0.05 / np.cos(C.BEARINGS_RAD[45]),
                               atol=2e-6)


def test_turning_in_place_shifts_future_by_the_yaw_change(kit: Kit, logs_dir: Path,
                                                        tmp_path: Path) -> None:
    # The robot turns at 1 deg per frame (20 deg/s) in a world whose range depends on direction:
    # the later fields are the current one shifted by k bearings (bearings follow the later yaw).
    n = 60
    rate = np.deg2rad(C.BEARING_STEP_DEG) / C.DT

    def world(theta: np.ndarray) -> np.ndarray:
        return 3.0 + 2.0 * np.sin(2.0 * theta) + 0.5 * np.cos(5.0 * theta)

    yaw = rate * kit.frame_times(n) / 1e9
    field = world(yaw[:, None] + C.BEARINGS_RAD[None, :])
    kit.write_log(logs_dir / "turn__scripted.mcap", obs=field, gt=field,
              odom=lambda t: np.stack([0 * t, 0 * t, rate * t, 0 * t, 0 * t, 0 * t + rate], 1))
    kit.build(tmp_path / "ds", logs_dir)
    rows = _rows(tmp_path / "ds")
    current = rows["history"][:, -1]
    for k in range(1, C.K + 1):
        np.testing.assert_allclose(rows["future"][:, k - 1, : C.J - k], current[:, k:],
                                   atol=1e-5)
    assert not np.allclose(rows["future"][:, 0], current, atol=1e-3)
    yaw_now = rate * rows["t_ns"] / 1e9
    np.testing.assert_allclose(rows["context"][:, 2], np.sin(yaw_now), atol=1e-6)
    np.testing.assert_allclose(rows["context"][:, 3], np.cos(yaw_now), atol=1e-6)
    np.testing.assert_allclose(rows["pose"][:, 2], yaw_now, atol=1e-6)


F32 = np.float32
CASES = [
    # (range, bearing, encounter, trigger)
    (F32(C.ENCOUNTER_RANGE), 0, False, False),
    (np.nextafter(F32(C.ENCOUNTER_RANGE), F32(0)), 0, True, False),
    (F32(C.TRIGGER_CENTER), 45, True, False),
    (np.nextafter(F32(C.TRIGGER_CENTER), F32(0)), 45, True, True),
    (F32(0.79), C.CENTER.start - 1, True, False),  # just outside the center bearings
    (F32(0.79), C.CENTER.start, True, True),
    (F32(0.79), C.CENTER.stop - 1, True, True),
    (F32(0.79), C.CENTER.stop, True, False),
    (F32(C.TRIGGER_OVERALL), 0, True, True),
    (np.nextafter(F32(C.TRIGGER_OVERALL), F32(1)), 0, True, False),
]


def test_encounter_and_trigger_flip_exactly_at_their_thresholds(kit: Kit, logs_dir: Path,
                                                                tmp_path: Path) -> None:
    spacing = 20  # frames between dips, more than the horizon
    n = spacing * (len(CASES) + 1)
    obs = kit.uniform(n, 3.0)
    gt = obs.copy()
    for i, (value, bearing, _, _) in enumerate(CASES):
        gt[spacing * (i + 1), bearing] = value
    kit.write_log(logs_dir / "dips__scripted.mcap", obs=obs, gt=gt)
    kit.build(tmp_path / "ds", logs_dir)
    rows = _rows(tmp_path / "ds")
    frame = rows["t_ns"] // C.DT_NS
    for i, (value, bearing, encounter, trigger) in enumerate(CASES):
        dip = spacing * (i + 1)
        sees = (frame >= dip - C.K) & (frame < dip)
        assert sees.sum() == C.K
        assert (rows["encounter"][sees] == encounter).all(), (value, bearing)
        assert (rows["trigger"][sees] == trigger).all(), (value, bearing)
        before = frame == dip - C.K - 1
        assert not rows["encounter"][before].any()
        assert not rows["trigger"][before].any()
        np.testing.assert_array_equal(rows["future"][sees].min(axis=(1, 2)), value)


def test_robot_log_labels_come_from_later_observed_fields(kit: Kit, logs_dir: Path,
                                                         tmp_path: Path) -> None:
    n = 40
    rng = np.random.default_rng(3)
    obs = rng.uniform(0.5, 6.0, size=(n, C.J)).astype(np.float32)
    kit.write_log(logs_dir / "bag__robot.mcap", obs=obs, meta={"stratum": "robot"})
    kit.build(tmp_path / "ds", logs_dir)
    rows = _rows(tmp_path / "ds")
    frame = rows["t_ns"] // C.DT_NS
    assert (rows["label_source"] == "observed").all()
    np.testing.assert_array_equal(rows["future"], obs[frame[:, None] + np.arange(1, C.K + 1)])
    np.testing.assert_array_equal(rows["history"], obs[frame[:, None] + np.arange(-4, 1)])
    assert len(frame) == n - 4 - C.K


def test_samples_per_log_draws_without_replacement_seeded(kit: Kit, logs_dir: Path,
                                                          tmp_path: Path) -> None:
    n = 80
    kit.write_log(logs_dir / "a__x.mcap", obs=kit.uniform(n, 3.0), gt=kit.uniform(n, 3.0))
    all_t = None
    draws = []
    for name, seed in (("all", None), ("s0", 0), ("s0b", 0), ("s1", 1)):
        opts = {} if seed is None else {"samples_per_log": 20, "seed": seed}
        manifest = kit.build(tmp_path / name, logs_dir, **opts)
        t = read_split(tmp_path / name, "train").column("t_ns").to_numpy()
        if seed is None:
            all_t = t
            continue
        assert len(t) == 20
        assert len(np.unique(t)) == 20
        assert (np.diff(t) > 0).all()
        assert np.isin(t, all_t).all()
        record = manifest.logs[0].samples
        assert (record.candidates, record.valid, record.written) == (n, n - 14, 20)
        draws.append(t)
    np.testing.assert_array_equal(draws[0], draws[1])
    assert not np.array_equal(draws[0], draws[2])


def test_pose_and_velocity_come_from_odometry_at_the_anchor_time(kit: Kit, logs_dir: Path,
                                                                 tmp_path: Path) -> None:
    # 50 Hz odometry of a robot driving at 1.5 m/s while turning: every other 20 Hz frame falls
    # 10 ms between two odometry messages and is interpolated (yaw across the +-pi seam).
    n = 40
    wz = 2.0

    def odom(t: np.ndarray) -> np.ndarray:
        yaw = np.angle(np.exp(1j * (np.pi - 0.5 + wz * t)))
        return np.stack([1.5 * t, 0.2 + 0 * t, yaw, 1.5 + 0 * t, 0.1 * t, wz + 0 * t], axis=1)

    kit.write_log(logs_dir / "drive__scripted.mcap", obs=kit.uniform(n, 5.0),
                  gt=kit.uniform(n, 5.0), odom=odom)
    kit.build(tmp_path / "ds", logs_dir)
    rows = _rows(tmp_path / "ds")
    t = rows["t_ns"] / 1e9
    expected = odom(t)
    np.testing.assert_allclose(rows["pose"][:, 0], expected[:, 0], atol=1e-5)
    np.testing.assert_allclose(rows["pose"][:, 1], 0.2, atol=1e-6)
    np.testing.assert_allclose(np.angle(np.exp(1j * (rows["pose"][:, 2] - expected[:, 2]))), 0,
                               atol=1e-5)
    np.testing.assert_allclose(rows["context"][:, 0], 1.5, atol=1e-6)
    np.testing.assert_allclose(rows["context"][:, 1], 0.1 * t, atol=1e-6)
    np.testing.assert_allclose(rows["context"][:, 2], np.sin(expected[:, 2]), atol=1e-5)
    assert (np.abs(expected[:, 2]) > 2.9).any()  # the seam is crossed
