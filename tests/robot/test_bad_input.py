"""Bad bags and bad maps: one-line errors naming the bag (or map) and the cause, nothing written."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from frtools.cli import main
from frtools.errors import BagError, ConfigError, UsageError
from frtools.robot.importer import ImportConfig, import_bags
from frtools.robot.mapping import load_map


def _run(tmp_path: Path, bags: tuple[Path, ...], map_text: str, synth: Any) -> None:
    m = synth.write_map(tmp_path / "map.toml", map_text)
    import_bags(ImportConfig(bags=bags, map_path=m, out_dir=tmp_path / "runs"))


def _assert_nothing_written(tmp_path: Path) -> None:
    assert not (tmp_path / "runs").exists()
    assert not list(tmp_path.glob(".runs.import-*"))


def test_unindexed_ros1_bag_names_the_bag_and_the_reindex_command(tmp_path: Path,
                                                                 synth: Any) -> None:
    bag = synth.wall_scan_bag(tmp_path / "cut", "ros1", synth.ScanRun(duration_s=1.0))
    data = bytearray(bag.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    data[at:at + 8] = bytes(8)  # what a recorder killed before writing its index leaves
    bag.write_bytes(bytes(data))
    with pytest.raises(BagError) as err:
        _run(tmp_path, (bag,), synth.SCAN_MAP, synth)
    text = str(err.value)
    assert str(bag) in text
    assert "not indexed" in text
    assert "rosbag reindex" in text
    assert "rosbags-convert" in text
    assert "\n" not in text
    _assert_nothing_written(tmp_path)


def test_misnamed_topic_lists_the_topics_the_bag_has(tmp_path: Path, synth: Any) -> None:
    bag = synth.wall_scan_bag(tmp_path / "scan", "sqlite3", synth.ScanRun(duration_s=1.0))
    with pytest.raises(BagError) as err:
        _run(tmp_path, (bag,), synth.SCAN_MAP.replace('scan = "/scan"', 'scan = "/laser"'),
             synth)
    text = str(err.value)
    assert text.startswith(f"{bag}: topic /laser (map map.toml: topics.scan) is not in the bag")
    assert "/scan (sensor_msgs/msg/LaserScan)" in text
    assert "/odom (nav_msgs/msg/Odometry)" in text
    _assert_nothing_written(tmp_path)


def test_topic_of_the_wrong_type(tmp_path: Path, synth: Any) -> None:
    bag = synth.wall_scan_bag(tmp_path / "scan", "mcap", synth.ScanRun(duration_s=1.0))
    with pytest.raises(BagError, match=r"topic /scan has type sensor_msgs/msg/LaserScan, "
                                       r"expected nav_msgs/msg/Odometry"):
        _run(tmp_path, (bag,), synth.SCAN_MAP.replace('odometry = "/odom"',
                                                      'odometry = "/scan"'), synth)


def test_unsupported_image_encoding(tmp_path: Path, synth: Any) -> None:
    run = synth.WallRun(duration_s=0.5, encoding="rgb8")
    bag = synth.wall_depth_bag(tmp_path / "color", "ros1", run)
    with pytest.raises(BagError) as err:
        _run(tmp_path, (bag,), synth.DEPTH_MAP.format(twist="child"), synth)
    assert str(err.value) == (f"{bag}: /camera/depth/image_raw: unsupported depth image "
                              "encoding 'rgb8' (16UC1 millimetres or 32FC1 metres)")
    _assert_nothing_written(tmp_path)


def test_clock_jumping_backwards(tmp_path: Path, synth: Any) -> None:
    spec = synth.BagSpec()
    for i in range(40):
        log_ns = synth.T0_NS + i * 100_000_000
        stamp = log_ns - (2_000_000_000 if i >= 20 else 0)  # the robot's clock stepped back 2 s
        spec.add("/odom", synth.odometry_msg(stamp, x=0.1 * i, y=0, yaw=0, vx=1, vy=0, wz=0),
                 log_ns)
        spec.add("/scan", synth.scan_msg([1.0] * 91, stamp, angle_min=-math.pi / 4,
                                         angle_increment=math.radians(1), frame="base_link"),
                 log_ns)
    bag = synth.write_bag(tmp_path / "jump", spec, "sqlite3")
    with pytest.raises(BagError) as err:
        _run(tmp_path, (bag,), synth.SCAN_MAP, synth)
    assert str(err.value).startswith(f"{bag}: clock jumps backwards by 1.900 s on /")
    assert "2.00 s into the bag" in str(err.value)
    _assert_nothing_written(tmp_path)


def test_one_bad_bag_leaves_no_log_of_the_good_one(tmp_path: Path, synth: Any) -> None:
    good = synth.wall_scan_bag(tmp_path / "good", "mcap", synth.ScanRun(duration_s=1.0))
    spec = synth.BagSpec()
    spec.add("/odom", synth.odometry_msg(synth.T0_NS, x=0, y=0, yaw=0, vx=0, vy=0, wz=0),
             synth.T0_NS)
    bad = synth.write_bag(tmp_path / "no_scan", spec, "mcap")
    with pytest.raises(BagError, match="no_scan: topic /scan"):
        _run(tmp_path, (good, bad), synth.SCAN_MAP, synth)
    _assert_nothing_written(tmp_path)


def test_missing_bag_path(tmp_path: Path, synth: Any) -> None:
    with pytest.raises(BagError, match=r"nothing\.bag: no such bag file or folder"):
        _run(tmp_path, (tmp_path / "nothing.bag",), synth.SCAN_MAP, synth)


def test_laser_frame_missing_from_tf(tmp_path: Path, synth: Any) -> None:
    spec = synth.BagSpec()
    for i in range(10):
        t = synth.T0_NS + i * 100_000_000
        spec.add("/odom", synth.odometry_msg(t, x=0, y=0, yaw=0, vx=0, vy=0, wz=0), t)
        spec.add("/scan", synth.scan_msg([1.0] * 10, t, angle_min=0.0, angle_increment=0.1,
                                         frame="laser"), t)
    bag = synth.write_bag(tmp_path / "no_tf", spec, "ros1")
    with pytest.raises(BagError, match=r"the laser frame 'laser' is not connected to "
                                       r"'base_link' .* no scan\.pose"):
        _run(tmp_path, (bag,), synth.SCAN_MAP, synth)
    # With the laser's pose in the map instead, the same bag imports.
    _run(tmp_path, (bag,), synth.SCAN_MAP + "[scan]\npose = [0, 0, 0.2, 0, 0, 0]\n", synth)
    assert [p.name for p in (tmp_path / "runs").iterdir()] == ["no_tf__robot.mcap"]


def test_failed_import_makes_no_out_folder_and_leaves_an_existing_one_as_it_was(
        tmp_path: Path, synth: Any) -> None:
    spec = synth.BagSpec()
    spec.add("/odom", synth.odometry_msg(synth.T0_NS, x=0, y=0, yaw=0, vx=0, vy=0, wz=0),
             synth.T0_NS)
    bad = synth.write_bag(tmp_path / "no_scan", spec, "mcap")
    m = synth.write_map(tmp_path / "map.toml", synth.SCAN_MAP)
    new = tmp_path / "new" / "deeper" / "runs"
    with pytest.raises(BagError, match="no_scan: topic /scan"):
        import_bags(ImportConfig(bags=(bad,), map_path=m, out_dir=new))
    assert not (tmp_path / "new").exists()
    existing = tmp_path / "old_runs"
    existing.mkdir()
    (existing / "a__robot.mcap").write_bytes(b"earlier log")
    with pytest.raises(BagError, match="no_scan: topic /scan"):
        import_bags(ImportConfig(bags=(bad,), map_path=m, out_dir=existing))
    assert [(p.name, p.read_bytes()) for p in existing.iterdir()] == [
        ("a__robot.mcap", b"earlier log")]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.toml", "no_scan", "old_runs"]
    a_file = tmp_path / "runs.txt"
    a_file.write_text("keep")
    for out in (a_file, a_file / "runs"):  # under a file: once mkdir's FileExistsError (exit 70)
        with pytest.raises(UsageError) as err:
            import_bags(ImportConfig(bags=(bad,), map_path=m, out_dir=out))
        assert str(err.value) == f"--out {out}: {a_file} is a file, not a folder"
    assert a_file.read_text() == "keep"


def test_empty_folder_is_not_a_bag(tmp_path: Path, synth: Any,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(BagError) as err:
        _run(tmp_path, (empty,), synth.SCAN_MAP, synth)
    assert str(err.value) == (f"{empty}: not a ROS 1 bag or ROS 2 bag folder (a ROS 2 bag "
                              "folder holds metadata.yaml; it is empty)")
    _assert_nothing_written(tmp_path)
    m = tmp_path / "map.toml"
    code = main(["record", "--from-bag", str(empty), "--map", str(m), "--out",
                 str(tmp_path / "runs")])
    err_text = capsys.readouterr().err.strip()
    assert code == 1
    assert err_text == f"frtools: error: {err.value}"
    text_file = tmp_path / "notes.txt"
    text_file.write_text("not a bag")
    with pytest.raises(BagError, match=r"notes\.txt: cannot open bag \(.*storage format"):
        _run(tmp_path, (text_file,), synth.SCAN_MAP, synth)


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3"])
def test_empty_odometry_child_frame_names_the_topic_and_field(tmp_path: Path, synth: Any,
                                                              fmt: str) -> None:
    spec = synth.BagSpec()
    for i in range(10):
        t = synth.T0_NS + i * 100_000_000
        spec.add("/odom", synth.odometry_msg(t, x=0.1 * i, y=0, yaw=0, vx=1, vy=0, wz=0,
                                             child=""), t)
        spec.add("/scan", synth.scan_msg([1.0] * 10, t, angle_min=0.0, angle_increment=0.1,
                                         frame="base_link"), t)
    bag = synth.write_bag(tmp_path / "no_child", spec, fmt)
    with pytest.raises(BagError) as err:
        _run(tmp_path, (bag,), synth.SCAN_MAP, synth)
    assert str(err.value) == (
        f"{bag}: /odom: child_frame_id is empty in 10 of 10 odometry messages, so the frame "
        "they describe is unknown; set odometry.child_frame in the map (\"base_link\" if they "
        "describe odometry.base_frame)")
    _assert_nothing_written(tmp_path)
    _run(tmp_path, (bag,), synth.SCAN_MAP + '[odometry]\nchild_frame = "base_link"\n', synth)
    assert [p.name for p in (tmp_path / "runs").iterdir()] == ["no_child__robot.mcap"]


def test_colour_compressed_image_names_topic_and_format(tmp_path: Path, synth: Any) -> None:
    run = synth.WallRun(duration_s=0.3, encoding="bgr8; jpeg compressed bgr8")
    bag = synth.wall_depth_bag(tmp_path / "jpeg", "mcap", run)
    with pytest.raises(BagError) as err:
        _run(tmp_path, (bag,), synth.DEPTH_MAP.format(twist="child"), synth)
    assert str(err.value).startswith(
        f"{bag}: /camera/depth/image_raw: CompressedImage format 'bgr8; jpeg compressed bgr8' "
        "is not depth this importer reads")
    _assert_nothing_written(tmp_path)


# --- maps ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(("text", "message"), [
    ("robot = \"x\"\n[topics\nscan = 1", "not valid TOML"),
    ("robot = \"x\"\nranges = \"scan\"\n[topics]\nscan = 5\nodometry = \"/odom\"",
     "topics.scan: must be a string, not 5"),
    ("[topics]\nscan = \"/scan\"\nodometry = \"/odom\"\ndepht = \"/d\"",
     "topics.depht: unknown field"),
    ("stratum = \"indoor\"\n[topics]\nscan = \"/scan\"\nodometry = \"/odom\"",
     "stratum: must be one of static, dynamic, high_dynamic, robot, not 'indoor'"),
    ("[topics]\nscan = \"/scan\"", "topics.odometry: needed with odometry.source"),
    ("[topics]\nodometry = \"/odom\"", "topics.scan: map a depth or a scan topic"),
    ("[topics]\ndepth = \"/d\"\nodometry = \"/odom\"", "camera.intrinsics: needed when"),
    ("[topics]\nscan = \"/s\"\nodometry = \"/o\"\n[camera]\nband_m = [1.0, 0.5]",
     "camera.band_m: needs min < max"),
    ("[topics]\nscan = \"/s\"\nodometry = \"/o\"\n[sync]\ntolerance_s = -1",
     "sync.tolerance_s: must be a number >= 0.0, not -1"),
    ("[topics]\nscan = \"/s\"\nodometry = \"/o\"\n[scan]\npose = [1, 2]",
     "scan.pose: must be a list of 6 numbers"),
])
def test_bad_map_names_the_file_and_field(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_map(path)
    assert str(err.value).startswith(f"{path}: ")
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_shipped_maps_load() -> None:
    root = Path(__file__).resolve().parents[2] / "pipelines" / "import"
    maps = {p.stem: load_map(p) for p in sorted(root.glob("*.toml"))}
    assert {"depth_camera", "laser_scan", "turtlebot4", "neato"} <= set(maps)
    assert maps["depth_camera"].range_source == "depth"
    assert maps["laser_scan"].range_source == "scan"
    assert maps["neato"].controller == "robot"
    assert maps["turtlebot4"].robot == "turtlebot4"


# --- the command line ---------------------------------------------------------------------------
def test_cli_imports_several_bags_and_reports_errors_in_one_line(
        tmp_path: Path, synth: Any, capsys: pytest.CaptureFixture[str]) -> None:
    a = synth.wall_scan_bag(tmp_path / "a", "ros1", synth.ScanRun(duration_s=1.0))
    b = synth.wall_scan_bag(tmp_path / "b", "sqlite3", synth.ScanRun(duration_s=1.0))
    m = synth.write_map(tmp_path / "map.toml", synth.SCAN_MAP)
    out = tmp_path / "runs"
    code = main(["record", "--from-bag", str(a), str(b), "--map", str(m), "--out", str(out)])
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == ["a__robot.mcap", "b__robot.mcap"]
    assert "2 log(s) in" in capsys.readouterr().out
    bad = synth.write_map(tmp_path / "bad.toml", "[topics\n")
    code = main(["record", "--from-bag", str(a), "--map", str(bad), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith("frtools: error: ")
    assert "not valid TOML" in err
    assert "\n" not in err
    code = main(["record", "--map", str(m), "--out", str(out)])
    assert code == 2
    assert "--from-bag" in capsys.readouterr().err


def test_odometry_frame_offset_from_the_base(tmp_path: Path, synth: Any) -> None:
    """Odometry of base_footprint 0.5 m behind base_link, turning: base_link's pose and twist."""
    from frtools.logs import read_log, topics
    from frtools.logs.reader import decode_odometry

    spec = synth.BagSpec()
    spec.add("/tf_static", synth.static_tf(synth.T0_NS, parent="base_footprint",
                                           child="base_link", xyz=(0.5, 0.0, 0.1), yaw=0.0),
             synth.T0_NS)
    wz, vx = 0.5, 0.3
    for i in range(21):
        t_s = i * 0.1
        t = synth.T0_NS + round(t_s * 1e9)
        yaw = wz * t_s
        x, y = vx / wz * math.sin(yaw), vx / wz * (1 - math.cos(yaw))  # circle of footprint
        spec.add("/odom", synth.odometry_msg(t, x=x, y=y, yaw=yaw, vx=vx, vy=0, wz=wz,
                                             child="base_footprint"), t)
        spec.add("/scan", synth.scan_msg([1.0] * 10, t, angle_min=0.0, angle_increment=0.1,
                                         frame="base_link"), t)
    bag = synth.write_bag(tmp_path / "offset", spec, "mcap")
    _run(tmp_path, (bag,), synth.SCAN_MAP, synth)
    log = read_log(tmp_path / "runs" / "offset__robot.mcap", topics_wanted=[topics.ODOM])
    _, state = decode_odometry(log.messages[topics.ODOM])
    # base_link is 0.5 m ahead: it moves at vx and sideways at wz * 0.5.
    assert state[:, 3] == pytest.approx(vx)
    assert state[:, 4] == pytest.approx(wz * 0.5)
    first = state[0]
    assert first[0] == pytest.approx(0.5)
    assert first[1] == pytest.approx(0.0, abs=1e-9)
