"""Recording sources that ``adapt route ingest`` and ``adapt route localize`` read: video files,
folders of frames, ROS 2 bags in MCAP and ROS 1 bags. ``open_source`` picks the reader. Part
of the routes layer, but the readers need none of it: they import ``adapt.data``,
``adapt.utils`` and ``adapt.errors`` only, and never the config."""

from __future__ import annotations

from pathlib import Path

from adapt.errors import DataError
from adapt.routes.sources.base import CorruptFrame, ImageItem, PoseSamples, Source
from adapt.utils.extras import require

VIDEO_EXTS = (".mp4", ".m4v", ".mkv", ".avi", ".mov", ".webm", ".mpg", ".mpeg", ".ts", ".wmv", ".flv")
BAG_KINDS = ("mcap", "rosbag1")
_NEEDS = {"video": ("av",), "mcap": ("mcap", "mcap_ros2"), "rosbag1": ("rosbags",)}


def source_kind(path: Path) -> str:
    """video | folder | mcap | rosbag1, from the file name (a folder of .mcap files is a
    rosbag2 recording)."""
    path = Path(path)
    if not path.exists():
        raise DataError(f"source not found: {path}")
    if path.is_dir():
        return "mcap" if any(path.glob("*.mcap")) else "folder"
    ext = path.suffix.lower()
    if ext == ".mcap":
        return "mcap"
    if ext == ".bag":
        return "rosbag1"
    if ext in VIDEO_EXTS:
        return "video"
    raise DataError(f"{path}: unknown source type '{ext}'; expected a video ({', '.join(VIDEO_EXTS)}), a folder of frames, .mcap or .bag")


def open_source(path: Path, topic: str | None = None, pose_topic: str | None = None) -> Source:
    """The reader for ``path``; ``topic``/``pose_topic`` choose a bag's image and position
    topics and are ignored by videos and folders, which have neither."""
    kind = source_kind(path)
    # each reader imports its decoding library (the ``ros`` extra) only when that kind of source is opened
    for module in _NEEDS.get(kind, ()):
        require(module, f"reading {path.name} ({kind})", "ros")
    if kind == "video":
        from adapt.routes.sources.video import VideoSource

        return VideoSource(path)
    if kind == "folder":
        from adapt.routes.sources.folder import FolderSource

        return FolderSource(path)
    if kind == "mcap":
        from adapt.routes.sources.mcap import McapSource

        return McapSource(path, topic, pose_topic)
    from adapt.routes.sources.rosbag1 import RosBag1Source

    return RosBag1Source(path, topic, pose_topic)


__all__ = ["BAG_KINDS", "VIDEO_EXTS", "CorruptFrame", "ImageItem", "PoseSamples", "Source", "open_source", "source_kind"]
