"""ROS 1 ``.bag`` files, read with rosbags (pure Python; the bag's connection records carry
the message definitions, so no ROS installation is needed)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError
from rosbags.serde import SerdeError

from adapt.errors import DataError
from adapt.routes.sources import ros

_READ_ERRORS = (AnyReaderError, ReaderError, SerdeError, OSError, ValueError, KeyError)


class RosBag1Source(ros.BagSource):
    def __init__(self, path: Path, topic: str | None = None, pose_topic: str | None = None):
        super().__init__(Path(path), "rosbag1")
        topics, counts = {}, {}
        with self._reader() as reader:
            for c in reader.connections:
                topics[c.topic] = c.msgtype
                counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        self.topic, self.pose_topic = ros.pick_topics(self.path, topics, topic, pose_topic)
        self.types = topics
        self.image_count = counts.get(self.topic) or None

    @contextmanager
    def _reader(self) -> Iterator[AnyReader]:
        try:
            reader = AnyReader([self.path])
            reader.open()
        except _READ_ERRORS as e:
            raise DataError(f"cannot read ROS 1 bag {self.path}: {e or type(e).__name__}") from None
        try:
            yield reader
        finally:
            reader.close()

    def _messages(self, topic: str) -> Iterator[tuple[int, object]]:
        with self._reader() as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            try:
                for conn, log_time, raw in reader.messages(connections=conns):
                    yield log_time, reader.deserialize(raw, conn.msgtype)
            except _READ_ERRORS as e:
                raise DataError(f"cannot read ROS 1 bag {self.path} (topic {topic}): {e or type(e).__name__}") from None
