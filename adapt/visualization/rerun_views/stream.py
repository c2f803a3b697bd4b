"""A recording's life: opened on its blueprint, its time cursors, closed; and the viewer that
serves a written one."""

from __future__ import annotations

import os
import socket
from pathlib import Path
from urllib.parse import quote

import rerun as rr
import rerun.blueprint as rrb
import rerun_cli


def open_recording(name: str, blueprint: rrb.Blueprint, out: Path) -> rr.RecordingStream:
    rec = rr.RecordingStream("adapt_inspect", recording_id=name)
    rec.save(out, default_blueprint=blueprint)
    # rerun keeps the time cursor per thread, not per stream: a recording made earlier in this
    # process would otherwise lend its timelines (a localisation clock) to this one
    rec.reset_time()
    # the wall clock of writing is no time to scrub: a viewer that opened on it would show only
    # the entities logged first, and it counts the recording's age as latency
    rec.set_log_time_enabled(False)
    return rec


def close(rec: rr.RecordingStream) -> None:
    rec.flush()
    rec.disconnect()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def viewer_command(rrd: Path, web_port: int, grpc_port: int, blueprint: Path | None = None) -> tuple[list[str], str]:
    """The rerun CLI line that serves ``rrd`` (and a blueprint file to show it with) with the
    web viewer bundled in rerun-sdk, on localhost only (rr.serve_web_viewer cannot choose its
    bind address), and the page's URL."""
    # the binary itself, not the `rerun` Python wrapper, so that killing the process stops the server
    exe = Path(rerun_cli.__file__).with_name("rerun")
    cmd = [
        str(exe),
        "--serve-web",
        str(rrd),
        *([str(blueprint)] if blueprint else []),
        "--bind",
        "127.0.0.1",
        "--web-viewer-port",
        str(web_port),
        "--port",
        str(grpc_port),
    ]
    uri = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
    return cmd, f"http://127.0.0.1:{web_port}/?url={quote(uri, safe='')}"


def serve(rrd: Path, web_port: int) -> None:
    """Serve a written recording until Ctrl-C. The rerun server replaces this process, so
    every signal reaches it and no orphan server can outlive the command."""
    cmd, url = viewer_command(rrd, web_port, free_port())
    print(f"viewer at {url} (Ctrl-C stops)", flush=True)
    os.execv(cmd[0], cmd)


def entity_part(name: str) -> str:
    """A run name as one entity path part (run names may hold '-' or '.')."""
    return rr.escape_entity_path_part(name)


def set_query(rec: rr.RecordingStream, position: int, frame_id: int) -> None:
    rec.set_time("query", sequence=int(position))
    rec.set_time("frame", sequence=int(frame_id))


def set_clock(rec: rr.RecordingStream, seconds: float) -> None:
    rec.set_time("time", duration=float(seconds))
