"""Recording readers, ROS image decoding and frame sampling, without a model."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from adapt.errors import ConfigError, DataError
from adapt.routes.sampling import Sampler, Sampling, Track
from adapt.routes.sources import open_source, source_kind
from adapt.routes.sources.base import CorruptFrame, PoseSamples
from adapt.routes.sources.folder import name_timestamp
from adapt.routes.sources.ros import decode_image
from tests.routes.conftest import FRAMES, LAT0, T0


def test_source_kinds(tmp_path, recordings):
    assert [source_kind(recordings[k]) for k in ("video", "mcap", "ros1")] == ["video", "mcap", "rosbag1"]
    (tmp_path / "frames").mkdir()
    assert source_kind(tmp_path / "frames") == "folder"
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(DataError, match="unknown source type"):
        source_kind(tmp_path / "notes.txt")
    with pytest.raises(DataError, match="not found"):
        source_kind(tmp_path / "missing.mp4")


def test_folder_orders_by_name_timestamp_else_naturally(tmp_path):
    assert name_timestamp(Path("cam_1700000000123.jpg")) == pytest.approx(1700000000.123)
    assert name_timestamp(Path("t_12.250.png")) == 12.25
    assert name_timestamp(Path("frame_000012.jpg")) is None
    timed = tmp_path / "timed"
    timed.mkdir()
    for ms in (2500, 500, 1500):  # natural order of the names differs from time order
        Image.new("RGB", (8, 8), (ms // 10, 0, 0)).save(timed / f"img_{1700000000000 + ms}.png")
    s = open_source(timed)
    assert s.clock and [round(i.t - 1700000000, 3) for i in s.images()] == [0.5, 1.5, 2.5]
    plain = tmp_path / "plain"
    plain.mkdir()
    for i in (10, 2, 1):
        Image.new("RGB", (8, 8)).save(plain / f"f{i}.png")
    s = open_source(plain)
    assert not s.clock and [f.name for f in s.files] == ["f1.png", "f2.png", "f10.png"]


def test_video_timestamps(recordings):
    s = open_source(recordings["video"])
    items = list(s.images())
    assert len(items) == s.image_count == FRAMES
    assert [i.t for i in items[:3]] == [0.0, 0.5, 1.0]
    assert items[0].decode().shape == (32, 32, 3)


def test_mcap_images_and_gps(recordings):
    s = open_source(recordings["mcap"])
    assert (s.topic, s.pose_topic, s.image_count) == ("/camera/image/compressed", "/gps", FRAMES)
    first = next(iter(s.images()))
    assert first.t == pytest.approx(T0) and first.decode().shape == (32, 32, 3)
    p = s.poses()
    assert p.kind == "gps" and len(p.t) == FRAMES and abs(p.values[0, 0] - LAT0) < 1e-3


def test_ros1_prefers_gps_and_takes_a_pose_topic(recordings):
    s = open_source(recordings["ros1"])
    assert (s.topic, s.pose_topic) == ("/camera/image_raw", "/fix")
    odom = open_source(recordings["ros1"], pose_topic="/odom").poses()
    assert odom.kind == "odometry" and odom.frame == "odom" and odom.values[3].tolist() == [3.0, 0.0]
    with pytest.raises(ConfigError, match="--pose-topic /camera/image_raw is sensor_msgs/Image"):
        open_source(recordings["ros1"], pose_topic="/camera/image_raw")


def _msg(encoding, data, h, w, step, big=0):
    return SimpleNamespace(encoding=encoding, data=data, height=h, width=w, step=step, is_bigendian=big)


def test_ros_image_encodings():
    bgr = np.array([[[1, 2, 3], [4, 5, 6]]], dtype=np.uint8)
    padded = np.concatenate([bgr.reshape(1, -1), np.zeros((1, 2), np.uint8)], axis=1)  # 2 bytes of row padding
    assert decode_image(_msg("bgr8", padded.tobytes(), 1, 2, 8), "sensor_msgs/msg/Image").tolist() == [[[3, 2, 1], [6, 5, 4]]]
    mono16 = np.array([[0x1234, 0xFF00]], dtype=">u2")
    out = decode_image(_msg("mono16", mono16.tobytes(), 1, 2, 4, big=1), "sensor_msgs/Image")
    assert out[0, :, 0].tolist() == [0x12, 0xFF] and out.shape == (1, 2, 3)
    with pytest.raises(CorruptFrame):
        decode_image(_msg("rgb8", b"\x00" * 5, 1, 2, 6), "sensor_msgs/Image")
    with pytest.raises(DataError, match="encoding 'bayer_rggb8' is not supported"):
        decode_image(_msg("bayer_rggb8", b"\x00" * 4, 2, 2, 2), "sensor_msgs/Image")
    with pytest.raises(CorruptFrame):
        decode_image(SimpleNamespace(format="jpeg", data=b"not a jpeg"), "sensor_msgs/CompressedImage")


def _kept(sampler: Sampler, times) -> list[float]:
    out = []
    for t in times:
        if sampler.due(t):
            sampler.take(t)
            out.append(round(t, 3))
    return out


def test_sampling_by_time_and_distance():
    times = np.arange(0, 3.01, 0.1) + np.random.default_rng(0).normal(0, 0.003, 31)  # 10 Hz with jitter
    assert len(_kept(Sampler(Sampling(fps=2.0), None), times)) == 7  # 0, 0.5, ..., 3.0
    assert len(_kept(Sampler(Sampling(), None), times)) == 31
    track = Track.from_samples(PoseSamples("odometry", "/odom", np.array([0.0, 10.0]), np.array([[0.0, 0.0], [10.0, 0.0]]), "odom"), Path("x"))
    kept = _kept(Sampler(Sampling(every_metres=2.5), track), np.arange(0, 10.01, 0.5))
    assert kept == [0.0, 2.5, 5.0, 7.5, 10.0]
    stopped = Track("odometry", "/odom", "f", np.array([0.0, 5.0]), np.zeros((2, 2)))
    assert _kept(Sampler(Sampling(every_metres=1.0), stopped), [0, 1, 2, 3]) == [0]  # a parked robot adds nothing
    with pytest.raises(ConfigError, match="alternatives"):
        Sampling(fps=1.0, every_metres=1.0)
    with pytest.raises(ConfigError, match="must be > 0"):
        Sampling(fps=0.0)


def _deg(x: float) -> float:
    return x * 180.0 / np.pi


def test_folder_field_of_view_from_the_first_frames_exif(tmp_path):
    folder = tmp_path / "zoom"
    folder.mkdir()
    exif = Image.Exif()
    exif.get_ifd(0x8769)[0xA405] = 50  # FocalLengthIn35mmFilm
    Image.new("RGB", (8, 8)).save(folder / "f0.jpg", exif=exif)
    Image.new("RGB", (8, 8)).save(folder / "f1.jpg")
    assert open_source(folder).field_of_view() == pytest.approx(_deg(2 * np.arctan(36 / 100)))
    for name, exif_bytes in {"none": None, "zero": 0, "garbled": b"Exif\x00\x00MM\x00*\xff\xff"}.items():
        other = tmp_path / name
        other.mkdir()
        if isinstance(exif_bytes, int):
            e = Image.Exif()
            e.get_ifd(0x8769)[0xA405] = exif_bytes
            Image.new("RGB", (8, 8)).save(other / "f0.jpg", exif=e)
        elif exif_bytes is not None:
            Image.new("RGB", (8, 8)).save(other / "f0.jpg", exif=exif_bytes)
        else:
            Image.new("RGB", (8, 8)).save(other / "f0.png")
        assert open_source(other).field_of_view() is None, name


def test_bag_field_of_view_from_camera_info(tmp_path, world, recordings):
    from tests.routes.conftest import frames_of, write_mcap, write_ros1_bag

    assert open_source(recordings["mcap"]).field_of_view() is None  # no camera_info topic
    assert open_source(recordings["ros1"]).field_of_view() is None
    jpegs = [f.read_bytes() for f in sorted((world / "day" / "frames").glob("*.jpg"))[:3]]
    # /camera/image/compressed: its CameraInfo is on the parent namespace's /camera/camera_info
    bag = write_mcap(tmp_path / "cal.mcap", jpegs, None, camera_info=("/camera/camera_info", 640, 400.0))
    assert open_source(bag).field_of_view() == pytest.approx(_deg(2 * np.arctan(640 / 800)))
    beside = write_mcap(tmp_path / "beside.mcap", jpegs, None, camera_info=("/camera/image/camera_info", 32, 16.0))
    assert open_source(beside).field_of_view() == pytest.approx(90.0)
    elsewhere = write_mcap(tmp_path / "elsewhere.mcap", jpegs, None, camera_info=("/other/camera_info", 32, 16.0))
    assert open_source(elsewhere).field_of_view() is None
    uncalibrated = write_mcap(tmp_path / "zero.mcap", jpegs, None, camera_info=("/camera/camera_info", 32, 0.0))
    assert open_source(uncalibrated).field_of_view() is None
    ros1 = write_ros1_bag(tmp_path / "cal.bag", frames_of(world / "day")[:3], None, camera_info=("/camera/camera_info", 1280, 500.0))
    assert open_source(ros1).field_of_view() == pytest.approx(_deg(2 * np.arctan(1280 / 1000)))
