"""ROS 2 bags in MCAP (a ``.mcap`` file, or a rosbag2 folder of them), read with the mcap
libraries and their ROS 2 CDR decoder: no ROS installation needed, since every MCAP file
carries its message definitions."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from adapt.errors import DataError
from adapt.routes.sources import ros

# what a damaged or non-MCAP file raises inside the readers
_READ_ERRORS = (McapError, EOFError, ValueError, KeyError, OSError, AssertionError)


def mcap_files(path: Path) -> list[Path]:
    return sorted(path.glob("*.mcap")) if path.is_dir() else [path]


class McapSource(ros.BagSource):
    def __init__(self, path: Path, topic: str | None = None, pose_topic: str | None = None):
        super().__init__(Path(path), "mcap")
        self.files = mcap_files(self.path)
        topics, counts = {}, {}
        for f in self.files:
            for t, ty, n in self._channels(f):
                topics[t] = ty
                counts[t] = counts.get(t, 0) + n
        self.topic, self.pose_topic = ros.pick_topics(self.path, topics, topic, pose_topic)
        self.types = topics
        self.image_count = counts.get(self.topic) or None

    def _channels(self, f: Path) -> list[tuple[str, str, int]]:
        """(topic, type, message count) from the summary; a file without one (an interrupted
        recording) is scanned."""
        try:
            with open(f, "rb") as fh:
                reader = make_reader(fh)
                summary = reader.get_summary()
                if summary is not None and summary.channels:
                    stats = summary.statistics.channel_message_counts if summary.statistics else {}
                    return [(c.topic, summary.schemas[c.schema_id].name, stats.get(c.id, 0)) for c in summary.channels.values()]
                seen: dict[str, list] = {}
                for schema, channel, _ in reader.iter_messages():
                    seen.setdefault(channel.topic, [schema.name if schema else "", 0])[1] += 1
                return [(t, ty, n) for t, (ty, n) in seen.items()]
        except _READ_ERRORS as e:
            raise DataError(f"cannot read MCAP file {f}: {e or type(e).__name__}") from None

    def _messages(self, topic: str) -> Iterator[tuple[int, object]]:
        for f in self.files:
            try:
                with open(f, "rb") as fh:
                    reader = make_reader(fh, decoder_factories=[DecoderFactory()])
                    for _, _, message, msg in reader.iter_decoded_messages(topics=[topic], log_time_order=True):
                        yield message.log_time, msg
            except _READ_ERRORS as e:
                raise DataError(f"cannot read MCAP file {f} (topic {topic}): {e or type(e).__name__}") from None
