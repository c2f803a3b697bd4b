import os
from pathlib import Path

import numpy as np
import pytest

from adapt.errors import DataError
from adapt.utils.io import atomic_path, atomic_write_text, load_object_npy, output_files, read_json_object, read_json_object_or_empty


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.txt"
    atomic_write_text(target, "old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("crash mid-write")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_loads_vprbench_object_array(tmp_path):
    gt = np.empty((2, 2), dtype=object)
    gt[0] = [0, [0, 1]]
    gt[1] = [1, np.array([1, 2])]
    np.save(tmp_path / "gt.npy", gt, allow_pickle=True)
    loaded = load_object_npy(tmp_path / "gt.npy")
    assert loaded[0][1] == [0, 1] and list(loaded[1][1]) == [1, 2]


def test_plain_numeric_npy(tmp_path):
    np.save(tmp_path / "a.npy", np.arange(4))
    assert load_object_npy(tmp_path / "a.npy").tolist() == [0, 1, 2, 3]


class _Evil:
    def __reduce__(self):
        return (print, ("pwned",))


def test_rejects_code_in_pickle(tmp_path, capsys):
    arr = np.empty(1, dtype=object)
    arr[0] = _Evil()
    np.save(tmp_path / "evil.npy", arr, allow_pickle=True)
    with pytest.raises(DataError, match="evil.npy: not a safe ground-truth .npy.*builtins.print"):
        load_object_npy(tmp_path / "evil.npy")
    assert "pwned" not in capsys.readouterr().out


def test_rejects_strings_and_floats(tmp_path):
    arr = np.empty(1, dtype=object)
    arr[0] = ["a string"]
    np.save(tmp_path / "s.npy", arr, allow_pickle=True)
    with pytest.raises(DataError, match="unexpected str"):
        load_object_npy(tmp_path / "s.npy")


def test_truncated_file(tmp_path):
    arr = np.empty(1, dtype=object)
    arr[0] = [1, 2, 3]
    np.save(tmp_path / "t.npy", arr, allow_pickle=True)
    data = (tmp_path / "t.npy").read_bytes()
    (tmp_path / "t.npy").write_bytes(data[:-5])
    with pytest.raises(DataError, match="t.npy"):
        load_object_npy(tmp_path / "t.npy")


@pytest.mark.parametrize(
    "content, why",
    [(None, "file not found"), (b"\xff{}", "not UTF-8"), (b'{"a": ', "invalid JSON"), (b"[1]", "expected a JSON object")],
)
def test_read_json_object_names_the_file_in_one_line(tmp_path, content, why):
    path = tmp_path / "meta.json"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(DataError, match=why) as e:
        read_json_object(path)
    assert str(path) in str(e.value) and "\n" not in str(e.value)
    assert read_json_object_or_empty(path) == {}


def test_read_json_object_or_empty_reads_an_object(tmp_path):
    (tmp_path / "m.json").write_text('{"queries": {"night": 3}}')
    assert read_json_object_or_empty(tmp_path / "m.json") == read_json_object(tmp_path / "m.json") == {"queries": {"night": 3}}


@pytest.mark.parametrize("umask, mode", [(0o022, 0o755), (0o027, 0o750), (0o077, 0o700)])
def test_temp_dirs_and_staged_route_folders_follow_the_umask(tmp_path, umask, mode):
    from adapt.routes.store import RouteStore
    from adapt.utils.io import temp_dir

    old = os.umask(umask)
    try:
        assert temp_dir(tmp_path).stat().st_mode & 0o777 == mode
        # what route ingest and route map publish by renaming
        assert RouteStore(tmp_path, "campus").staging().stat().st_mode & 0o777 == mode
    finally:
        os.umask(old)


@pytest.mark.parametrize(
    "typed,files",
    [
        ("table", ("table.md", "table.csv")),
        ("table.md", ("table.md", "table.csv")),
        ("table.csv", ("table.md", "table.csv")),
        ("table.v2", ("table.v2.md", "table.v2.csv")),
        ("table.v2.md", ("table.v2.md", "table.v2.csv")),
        ("table.tex", ("table.tex.md", "table.tex.csv")),
        ("out/run.2024.01", ("out/run.2024.01.md", "out/run.2024.01.csv")),
    ],
)
def test_output_files_keep_every_suffix_the_user_typed_but_their_own(typed, files):
    assert output_files(typed, ".md", ".csv") == tuple(map(Path, files))
