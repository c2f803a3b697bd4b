"""ROS message handling shared by the MCAP (ROS 2) and ROS 1 bag readers: topic choice,
sensor_msgs/Image and CompressedImage decoding, NavSatFix and Odometry samples, and the field
of view of the image topic's CameraInfo.

Both readers hand over decoded message objects with the same field names (rosbags and
mcap_ros2 follow the message definitions), so one decoder serves both.
"""

from __future__ import annotations

import io
from abc import abstractmethod
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from adapt.data.decode import to_rgb
from adapt.errors import ConfigError, DataError
from adapt.routes.sources.base import CorruptFrame, ImageItem, PoseSamples, Source, horizontal_fov, sorted_samples

IMAGE = "sensor_msgs/Image"
COMPRESSED = "sensor_msgs/CompressedImage"
GPS = "sensor_msgs/NavSatFix"
ODOMETRY = "nav_msgs/Odometry"
CAMERA_INFO = "sensor_msgs/CameraInfo"

# encoding -> (channels, numpy dtype, channel order); 16-bit images keep their top 8 bits
_ENCODINGS = {
    "rgb8": (3, "u1", "rgb"),
    "bgr8": (3, "u1", "bgr"),
    "rgba8": (4, "u1", "rgb"),
    "bgra8": (4, "u1", "bgr"),
    "mono8": (1, "u1", "mono"),
    "8uc1": (1, "u1", "mono"),
    "8uc3": (3, "u1", "bgr"),
    "8uc4": (4, "u1", "bgr"),
    "rgb16": (3, "u2", "rgb"),
    "bgr16": (3, "u2", "bgr"),
    "mono16": (1, "u2", "mono"),
    "16uc1": (1, "u2", "mono"),
}


def msg_type(name: str) -> str:
    """ROS 1 and ROS 2 spellings of one type agree: sensor_msgs/msg/Image -> sensor_msgs/Image."""
    return name.replace("/msg/", "/")


def _listing(topics: dict[str, str]) -> str:
    return ", ".join(f"{t} ({msg_type(ty)})" for t, ty in sorted(topics.items())) or "none"


def pick_topics(path: Path, topics: dict[str, str], topic: str | None, pose_topic: str | None) -> tuple[str, str | None]:
    """The image topic (``topic``, or the only image topic) and the position topic
    (``pose_topic``, or the only NavSatFix topic, else the only Odometry topic)."""
    types = {t: msg_type(ty) for t, ty in topics.items()}
    if topic is not None:
        if topic not in types:
            raise ConfigError(f"--topic {topic}: {path} has no such topic; topics: {_listing(topics)}")
        if types[topic] not in (IMAGE, COMPRESSED):
            raise ConfigError(f"--topic {topic}: {types[topic]} is not an image topic ({IMAGE} or {COMPRESSED})")
    else:
        images = sorted(t for t, ty in types.items() if ty in (IMAGE, COMPRESSED))
        if not images:
            raise DataError(f"{path} has no image topic ({IMAGE} or {COMPRESSED}); topics: {_listing(topics)}")
        if len(images) > 1:
            raise ConfigError(f"{path} has several image topics ({', '.join(images)}); choose one with --topic")
        topic = images[0]
    if pose_topic is not None:
        if types.get(pose_topic) not in (GPS, ODOMETRY):
            what = f"is {types[pose_topic]}" if pose_topic in types else "does not exist"
            raise ConfigError(f"--pose-topic {pose_topic} {what}; it must be {GPS} or {ODOMETRY}; topics: {_listing(topics)}")
        return topic, pose_topic
    for kind in (GPS, ODOMETRY):
        found = sorted(t for t, ty in types.items() if ty == kind)
        if len(found) > 1:
            raise ConfigError(f"{path} has several {kind} topics ({', '.join(found)}); choose one with --pose-topic")
        if found:
            return topic, found[0]
    return topic, None


def stamp(msg, log_time_ns: int) -> float:
    """The header stamp in seconds; the recorder's time when the publisher left it at zero."""
    s = msg.header.stamp
    return s.sec + s.nanosec * 1e-9 if (s.sec or s.nanosec) else log_time_ns * 1e-9


def _bytes(data) -> np.ndarray:
    return data if isinstance(data, np.ndarray) else np.frombuffer(bytes(data), dtype=np.uint8)


def decode_image(msg, type_name: str) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an Image or CompressedImage message."""
    if msg_type(type_name) == COMPRESSED:
        try:
            with Image.open(io.BytesIO(_bytes(msg.data).tobytes())) as im:
                return np.asarray(to_rgb(im))
        except (OSError, UnidentifiedImageError, SyntaxError, ValueError, Image.DecompressionBombError) as e:
            raise CorruptFrame(f"undecodable {msg.format or 'compressed'} image: {e}") from None
    enc = msg.encoding.lower()
    if enc not in _ENCODINGS:
        raise DataError(f"sensor_msgs/Image encoding '{msg.encoding}' is not supported; supported: {', '.join(_ENCODINGS)}")
    ch, kind, order = _ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    item = np.dtype(kind).itemsize
    buf = _bytes(msg.data)
    if h * w == 0 or step < w * ch * item or buf.size < h * step:
        raise CorruptFrame(f"{msg.encoding} image of {w}x{h} with step {step} holds {buf.size} bytes")
    rows = buf[: h * step].reshape(h, step)[:, : w * ch * item]
    px = np.ascontiguousarray(rows).view(np.dtype(kind).newbyteorder(">" if msg.is_bigendian else "<")).reshape(h, w, ch)
    if item == 2:
        px = (px >> 8).astype(np.uint8)
    if order == "mono":
        return np.repeat(px, 3, axis=2)
    px = px[..., :3]
    return np.ascontiguousarray(px[..., ::-1] if order == "bgr" else px)


def pose_value(msg, type_name: str) -> tuple[float, float] | None:
    """(lat, lon) of a NavSatFix with a fix, (x, y) of an Odometry pose; None when unusable."""
    if msg_type(type_name) == GPS:
        if msg.status.status < 0 or not (np.isfinite(msg.latitude) and np.isfinite(msg.longitude)):
            return None  # STATUS_NO_FIX, or a receiver that reports NaN before its first fix
        return float(msg.latitude), float(msg.longitude)
    p = msg.pose.pose.position
    return float(p.x), float(p.y)


def camera_info_topics(topic: str, type_name: str) -> list[str]:
    """Where an image topic's CameraInfo is published: ``camera_info`` beside it
    (/cam/image_raw -> /cam/camera_info); for a compressed one (/cam/image_raw/compressed) also
    beside its parent (/cam/camera_info)."""
    ns = topic.rstrip("/").rpartition("/")[0]
    found = [f"{ns}/camera_info"]
    if msg_type(type_name) == COMPRESSED and ns:
        found.append(f"{ns.rpartition('/')[0]}/camera_info")
    return found


def camera_info_fov(msg) -> float | None:
    """2·atan(width / 2·fx) in degrees of a CameraInfo (ROS 2 spells the matrix ``k``, ROS 1
    ``K``); None for an uncalibrated one (K all zero)."""
    k = getattr(msg, "k", None)
    k = getattr(msg, "K", None) if k is None else k
    try:
        fx = k[0]
    except (TypeError, IndexError):
        return None
    return horizontal_fov(getattr(msg, "width", 0), fx)


def pose_kind(type_name: str) -> str:
    return "gps" if msg_type(type_name) == GPS else "odometry"


class BagSource(Source):
    """Images and positions of a bag whose reader yields (log time ns, decoded message) per
    topic; the subclasses set ``topic``, ``pose_topic`` and ``types`` (topic -> type)."""

    types: dict[str, str]

    @abstractmethod
    def _messages(self, topic: str) -> Iterator[tuple[int, object]]: ...

    def images(self) -> Iterator[ImageItem]:
        kind = self.types[self.topic]
        for n, (log_time, msg) in enumerate(self._messages(self.topic)):
            yield ImageItem(stamp(msg, log_time), f"{self.path.name}#{n}", lambda m=msg: decode_image(m, kind))

    def poses(self) -> PoseSamples | None:
        if self.pose_topic is None:
            return None
        kind, t, values, frame = self.types[self.pose_topic], [], [], ""
        for log_time, msg in self._messages(self.pose_topic):
            v = pose_value(msg, kind)
            if v is not None:
                t.append(stamp(msg, log_time))
                values.append(v)
                frame = frame or msg.header.frame_id
        return sorted_samples(pose_kind(kind), self.pose_topic, t, values, frame)

    def field_of_view(self) -> float | None:
        """From the first CameraInfo on the image topic's ``camera_info`` topic, if it has one;
        a damaged one reads as unknown (the images themselves are what ingest must read)."""
        for info in camera_info_topics(self.topic, self.types[self.topic]):
            if msg_type(self.types.get(info, "")) != CAMERA_INFO:
                continue
            messages = self._messages(info)
            try:
                first = next(messages, None)
            except DataError:
                first = None
            finally:
                messages.close()
            if first is not None:
                return camera_info_fov(first[1])
        return None
