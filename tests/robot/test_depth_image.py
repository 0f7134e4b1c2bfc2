"""Depth images from bags: CompressedImage `compressedDepth` (PNG) against raw Image frames."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from frtools.errors import BagError
from frtools.logs import read_log, topics
from frtools.logs.reader import decode_depth_images, decode_scans
from frtools.robot.depth_image import decode_depth
from frtools.robot.importer import ImportConfig, import_bags


def _ranges_and_depth(tmp_path: Path, synth: Any, encoding: str, fmt: str) -> tuple[Any, Any]:
    run = synth.WallRun(duration_s=0.5, encoding=encoding)
    where = tmp_path / f"{len(encoding)}-{fmt}"
    where.mkdir()
    bag = synth.wall_depth_bag(where / "wall", fmt, run)
    m = synth.write_map(tmp_path / "map.toml", synth.DEPTH_MAP.format(twist="child"))
    out = where / "runs"
    [entry] = import_bags(ImportConfig(bags=(bag,), map_path=m, out_dir=out)).logs
    assert entry["frames"] == 11
    log = read_log(out / entry["log"], topics_wanted=[topics.RANGES, topics.DEPTH])
    return (decode_scans(log.messages[topics.RANGES])[1],
            decode_depth_images(log.messages[topics.DEPTH])[1])


@pytest.mark.parametrize(("encoding", "fmt"), [("16UC1; compressedDepth", "ros1"),
                                               ("16UC1; compressedDepth png", "mcap")])
def test_compressed_16bit_depth_imports_exactly_like_the_raw_image(tmp_path: Path, synth: Any,
                                                                   encoding: str,
                                                                   fmt: str) -> None:
    raw_ranges, raw_depth = _ranges_and_depth(tmp_path, synth, "16UC1", "sqlite3")
    ranges, depth = _ranges_and_depth(tmp_path, synth, encoding, fmt)
    np.testing.assert_array_equal(ranges, raw_ranges)
    np.testing.assert_array_equal(depth, raw_depth)
    assert abs(float(ranges[0, 44]) - 4.0) < 0.01


def test_compressed_32bit_depth_reads_back_the_quantised_inverse_depth(synth: Any) -> None:
    depth = np.linspace(0.3, 9.9, 48, dtype=np.float32).reshape(6, 8)
    depth[0, 0] = 0.0  # no return
    depth[5, 7] = 12.0  # beyond the publisher's depth_max (10 m): sent as no return
    msg = synth.compressed_depth_msg(depth, synth.T0_NS, fmt="32FC1; compressedDepth")
    out = decode_depth(msg, where="bag: /depth")
    assert out.shape == (6, 8)
    assert out.dtype == np.float32
    assert out[0, 0] == 0.0  # no return stays no return
    assert out[5, 7] == 0.0
    # One quantisation step of q = A / d + B is d^2 / A metres (A = 100 * 101).
    keep = depth[(depth > 0) & (depth < 10)]
    got = out[(depth > 0) & (depth < 10)]
    assert np.all(got >= keep - 1e-4)
    assert np.all(got <= keep + keep ** 2 / 10100 + 1e-4)
    assert np.abs(got - keep).max() > 1e-3  # it is quantised: not the 16-bit mm path


def test_rvl_and_truncated_compressed_depth_are_one_line_errors(synth: Any) -> None:
    depth = np.full((4, 4), 2.0, np.float32)
    rvl = synth.compressed_depth_msg(depth, synth.T0_NS, fmt="16UC1; compressedDepth rvl")
    with pytest.raises(BagError, match=r"^bag: /depth: CompressedImage format '16UC1; "
                                       r"compressedDepth rvl' is not depth"):
        decode_depth(rvl, where="bag: /depth")
    cut = synth.compressed_depth_msg(depth, synth.T0_NS, fmt="16UC1; compressedDepth")
    cut.data = cut.data[:40]
    with pytest.raises(BagError, match=r"^bag: /depth: compressedDepth payload is not a "
                                       r"readable PNG"):
        decode_depth(cut, where="bag: /depth")
