"""Recordings built from procedural-world frames: an mp4 (PyAV), a ROS 2 MCAP bag with
CompressedImage + NavSatFix, and a ROS 1 bag with raw Image + NavSatFix + Odometry."""

from __future__ import annotations

import math
from pathlib import Path

import av
import numpy as np
import pandas as pd
import pytest
from PIL import Image

from adapt.synth import render_route
from tests.training.conftest import TINY_TRAIN

FRAMES = 40
SIZE = (32, 32)
RATE = 2.0  # Hz: the derived positive window is then +-2 frames
T0 = 1_700_000_000.0  # a Unix time, as a robot's clock would give
LAT0, LON0 = 48.137, 11.575

# TINY_TRAIN minus the positive window, which the route derives from the frame rate
TINY_ROUTE = [o for o in TINY_TRAIN if not o.startswith("infonce.pos_window")]


def frames_of(folder: Path) -> list[np.ndarray]:
    return [np.asarray(Image.open(f).convert("RGB")) for f in sorted((folder / "frames").glob("*.jpg"))]


def latlon(folder: Path) -> np.ndarray:
    """The traversal's local x/y metres as WGS84 degrees around (LAT0, LON0)."""
    p = pd.read_csv(folder / "poses.csv")
    lat = LAT0 + p["y"].to_numpy() / 111_320.0
    lon = LON0 + p["x"].to_numpy() / (111_320.0 * math.cos(math.radians(LAT0)))
    return np.stack([lat, lon], axis=1)


def write_video(path: Path, frames: list[np.ndarray], rate: float = RATE, codec: str = "mpeg4") -> Path:
    with av.open(str(path), "w") as c:
        s = c.add_stream(codec, rate=int(rate))
        s.width, s.height, s.pix_fmt = frames[0].shape[1], frames[0].shape[0], "yuv420p"
        for a in frames:
            for packet in s.encode(av.VideoFrame.from_ndarray(a, format="rgb24")):
                c.mux(packet)
        for packet in s.encode():
            c.mux(packet)
    return path


def _stamp(t: float) -> dict:
    return {"sec": int(t), "nanosec": int(round((t - int(t)) * 1e9))}


def write_mcap(
    path: Path,
    images: list[bytes] | None,
    fixes: np.ndarray | None,
    rate: float = RATE,
    extra_topic: bool = True,
    camera_info: tuple[str, int, float] | None = None,
) -> Path:
    """CompressedImage on /camera/image/compressed, NavSatFix on /gps (a quarter period after
    each image, so positions are interpolated), a std_msgs/String on /status; ``camera_info``
    (topic, width, fx) adds one CameraInfo at the start."""
    from mcap_ros2.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    with open(path, "wb") as f:
        w = Writer(f)
        image_schema = w.register_msgdef("sensor_msgs/msg/CompressedImage", ts.generate_msgdef("sensor_msgs/msg/CompressedImage", ros_version=2)[0])
        gps_schema = w.register_msgdef("sensor_msgs/msg/NavSatFix", ts.generate_msgdef("sensor_msgs/msg/NavSatFix", ros_version=2)[0])
        text_schema = w.register_msgdef("std_msgs/msg/String", "string data")
        if camera_info is not None:
            info_topic, width, fx = camera_info
            info_schema = w.register_msgdef("sensor_msgs/msg/CameraInfo", ts.generate_msgdef("sensor_msgs/msg/CameraInfo", ros_version=2)[0])
            info = {
                "header": {"stamp": _stamp(T0), "frame_id": "camera"},
                "height": width,
                "width": width,
                "distortion_model": "plumb_bob",
                "d": [0.0] * 5,
                "k": [fx, 0.0, width / 2, 0.0, fx, width / 2, 0.0, 0.0, 1.0],
                "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                "p": [fx, 0.0, width / 2, 0.0, 0.0, fx, width / 2, 0.0, 0.0, 0.0, 1.0, 0.0],
                "binning_x": 0,
                "binning_y": 0,
                "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
            }
            w.write_message(info_topic, info_schema, info, log_time=int(T0 * 1e9))
        n = len(images) if images is not None else len(fixes)
        for i in range(n):
            t = T0 + i / rate
            if images is not None:
                msg = {"header": {"stamp": _stamp(t), "frame_id": "camera"}, "format": "jpeg", "data": images[i]}
                w.write_message("/camera/image/compressed", image_schema, msg, log_time=int(t * 1e9))
            if fixes is not None:
                tg = t + 0.25 / rate
                fix = {
                    "header": {"stamp": _stamp(tg), "frame_id": "gps"},
                    "status": {"status": 0, "service": 1},
                    "latitude": float(fixes[i, 0]),
                    "longitude": float(fixes[i, 1]),
                    "altitude": 500.0,
                    "position_covariance": [0.0] * 9,
                    "position_covariance_type": 0,
                }
                w.write_message("/gps", gps_schema, fix, log_time=int(tg * 1e9))
            if extra_topic:
                w.write_message("/status", text_schema, {"data": "ok"}, log_time=int(t * 1e9))
        w.finish()
    return path


def write_ros1_bag(
    path: Path, frames: list[np.ndarray] | None, fixes: np.ndarray | None, rate: float = RATE, camera_info: tuple[str, int, float] | None = None
) -> Path:
    """Raw rgb8 Image on /camera/image_raw, NavSatFix on /fix and Odometry on /odom;
    ``camera_info`` (topic, width, fx) adds one CameraInfo at the start."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    with Writer(path) as w:
        cams = w.add_connection("/camera/image_raw", "sensor_msgs/msg/Image", typestore=ts) if frames is not None else None
        fix_c = w.add_connection("/fix", "sensor_msgs/msg/NavSatFix", typestore=ts) if fixes is not None else None
        odom_c = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        if camera_info is not None:
            info_topic, width, fx = camera_info
            info_c = w.add_connection(info_topic, "sensor_msgs/msg/CameraInfo", typestore=ts)
            info = T["sensor_msgs/msg/CameraInfo"](
                header=Header(seq=0, stamp=Time(**_stamp(T0)), frame_id="camera"),
                height=width,
                width=width,
                distortion_model="plumb_bob",
                D=np.zeros(5),
                K=np.array([fx, 0.0, width / 2, 0.0, fx, width / 2, 0.0, 0.0, 1.0]),
                R=np.eye(3).reshape(-1),
                P=np.array([fx, 0.0, width / 2, 0.0, 0.0, fx, width / 2, 0.0, 0.0, 0.0, 1.0, 0.0]),
                binning_x=0,
                binning_y=0,
                roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
            )
            w.write(info_c, int(T0 * 1e9), ts.serialize_ros1(info, "sensor_msgs/msg/CameraInfo"))
        n = len(frames) if frames is not None else len(fixes)
        for i in range(n):
            t = T0 + i / rate
            header = Header(seq=i, stamp=Time(**_stamp(t)), frame_id="camera")
            if frames is not None:
                a = frames[i]
                msg = T["sensor_msgs/msg/Image"](
                    header=header, height=a.shape[0], width=a.shape[1], encoding="rgb8", is_bigendian=0, step=a.shape[1] * 3, data=a.reshape(-1).copy()
                )
                w.write(cams, int(t * 1e9), ts.serialize_ros1(msg, "sensor_msgs/msg/Image"))
            if fixes is not None:
                fix = T["sensor_msgs/msg/NavSatFix"](
                    header=header,
                    status=T["sensor_msgs/msg/NavSatStatus"](status=0, service=1),
                    latitude=float(fixes[i, 0]),
                    longitude=float(fixes[i, 1]),
                    altitude=500.0,
                    position_covariance=np.zeros(9),
                    position_covariance_type=0,
                )
                w.write(fix_c, int(t * 1e9), ts.serialize_ros1(fix, "sensor_msgs/msg/NavSatFix"))
            pose = T["geometry_msgs/msg/PoseWithCovariance"](
                pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=float(i), y=0.0, z=0.0), orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
                ),
                covariance=np.zeros(36),
            )
            twist = T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](
                    linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0), angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
                ),
                covariance=np.zeros(36),
            )
            odom_header = Header(seq=i, stamp=Time(**_stamp(t)), frame_id="odom")
            odom = T["nav_msgs/msg/Odometry"](header=odom_header, child_frame_id="base_link", pose=pose, twist=twist)
            w.write(odom_c, int(t * 1e9), ts.serialize_ros1(odom, "nav_msgs/msg/Odometry"))
    return path


@pytest.fixture(scope="session")
def world(tmp_path_factory) -> Path:
    """Three traversals of one procedural street plus a held-out dusk pass for queries."""
    out = tmp_path_factory.mktemp("world")
    render_route(out, seed=3, frames=FRAMES, traversals=("day", "day_offset", "night", "dusk"), image_size=SIZE, progress=False)
    return out


@pytest.fixture(scope="session")
def recordings(world, tmp_path_factory) -> dict[str, Path]:
    """day -> drive.mp4, day_offset -> drive_ros2.mcap, night -> drive_ros1.bag."""
    out = tmp_path_factory.mktemp("recordings")
    jpegs = [f.read_bytes() for f in sorted((world / "day_offset" / "frames").glob("*.jpg"))]
    return {
        "video": write_video(out / "drive.mp4", frames_of(world / "day")),
        "mcap": write_mcap(out / "drive_ros2.mcap", jpegs, latlon(world / "day_offset")),
        "ros1": write_ros1_bag(out / "drive_ros1.bag", frames_of(world / "night"), latlon(world / "night")),
    }
