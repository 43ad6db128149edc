"""Crash-safe robot logs: round trip, damaged chunks skipped, a writer killed with SIGKILL."""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from curio import log


def _record(i: int) -> dict:
    return {
        "cycle": np.int64(i),
        "t": np.float64(0.03 * i),
        "command": np.array([0.1 * i, -0.1 * i], np.float32),
        "stopped": np.bool_(i % 3 == 0),
        "x/pixels": np.arange(i, i + 100, dtype=np.int32),
        "period_ms": 30.0 + i,  # a Python number becomes a 0-d array
    }


def _own(meta):
    return {k: v for k, v in meta.items() if k != "run_id"}


def test_round_trip_keeps_every_record_dtype_and_shape(tmp_path):
    meta = {"model": "create2", "dt": 0.03, "gvf_names": ["rotation", "forward"]}
    with log.Writer(tmp_path / "log", meta, chunk_records=4) as w:
        for i in range(10):
            w.append(_record(i))
    got = log.read(tmp_path / "log")
    assert _own(got.meta) == meta and len(got.meta["run_id"]) == 32  # the run's id added
    assert got.chunks == 3  # 4 + 4 + the short last chunk of 2, written by close
    assert got.skipped_chunks == []
    assert len(got) == 10
    for key in _record(0):
        want = np.stack([np.asarray(_record(i)[key]) for i in range(10)])
        np.testing.assert_array_equal(got.records[key], want)
        assert got.records[key].dtype == want.dtype, key


def test_flush_writes_a_short_chunk_and_later_records_follow(tmp_path):
    with log.Writer(tmp_path, {}, chunk_records=100) as w:
        w.append(_record(0))
        w.flush()
        assert w.written == 1
        assert len(log.read(tmp_path)) == 1
        w.append(_record(1))
    np.testing.assert_array_equal(log.read(tmp_path).records["cycle"], [0, 1])


@pytest.mark.parametrize("damage", ["truncate", "flip", "garbage"])
def test_a_damaged_chunk_is_skipped_and_reported_and_the_others_are_intact(tmp_path, damage):
    with log.Writer(tmp_path, {"model": "create1"}, chunk_records=3) as w:
        for i in range(9):
            w.append(_record(i))
    path = tmp_path / "chunk_000000000001.bin"
    data = bytearray(path.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    elif damage == "flip":
        data[len(data) // 2] ^= 0x40
    else:
        data = bytearray(b"\x00" * 7)
    path.write_bytes(bytes(data))
    got = log.read(tmp_path)
    assert [name for name, _ in got.skipped_chunks] == ["chunk_000000000001.bin"]
    assert got.report.gaps == [(3, 6)]  # reported by record range, not merged over
    assert got.chunks == 2
    np.testing.assert_array_equal(got.records["cycle"], [0, 1, 2, 6, 7, 8])
    np.testing.assert_array_equal(got.records["x/pixels"][3], np.arange(6, 106))


def test_a_leftover_temporary_chunk_is_reported_not_read(tmp_path):
    with log.Writer(tmp_path, {}, chunk_records=2) as w:
        for i in range(4):
            w.append(_record(i))
    (tmp_path / ".chunk_000002.bin.tmp").write_bytes(b"CURIOLOG half")
    got = log.read(tmp_path)
    assert len(got) == 4
    assert [name for name, _ in got.skipped_chunks] == [".chunk_000002.bin.tmp"]


def test_writer_refuses_a_directory_that_holds_a_log_and_keeps_it(tmp_path):
    with log.Writer(tmp_path, {"run": 1}) as w:
        w.append(_record(0))
    with pytest.raises(ValueError, match="already holds a log"):
        log.Writer(tmp_path, {"run": 2})
    assert _own(log.read(tmp_path).meta) == {"run": 1}
    assert len(log.read(tmp_path)) == 1


def test_bad_records_and_arguments_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="chunk_records"):
        log.Writer(tmp_path / "a", {}, chunk_records=0)
    with pytest.raises(ValueError, match="JSON"):
        log.Writer(tmp_path / "b", {"x": object()})
    w = log.Writer(tmp_path / "c", {})
    w.append({"a": np.int64(1), "b": np.zeros(2)})
    with pytest.raises(ValueError, match=r"missing \['b'\], extra \['c'\]"):
        w.append({"a": np.int64(1), "c": np.zeros(2)})
    w.append({"a": np.int64(2), "b": np.zeros(3)})  # another shape: found by the writer
    with pytest.raises(ValueError, match="'b' changes dtype or shape"):
        w.flush()
    w.close()
    w.close()  # twice is fine
    with pytest.raises(ValueError, match="closed"):
        w.append({"a": np.int64(1), "b": np.zeros(2)})
    with pytest.raises(ValueError, match="not a curio robot log"):
        log.read(tmp_path / "nothing")


def test_decode_rejects_what_encode_did_not_write():
    data = log.encode_chunk({"a": np.arange(3)}, first=0)
    columns, first = log.decode_chunk(data)
    np.testing.assert_array_equal(columns["a"], np.arange(3))
    assert first == 0
    for bad, reason in [
        (b"XX" + data[2:], "magic|CRC"),
        (data[:-1], "CRC"),
        (data[:5], "too short"),
        (data[:-6] + data[-5:], "CRC"),
    ]:
        with pytest.raises(ValueError, match=reason):
            log.decode_chunk(bad)


_CHILD = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from curio import log
    w = log.Writer(sys.argv[1], {"model": "create2"}, chunk_records=5)
    i = 0
    while True:
        w.append({"cycle": np.int64(i), "x": np.full(50, i, np.int32)})
        i += 1
        time.sleep(0.001)
    """
)


def test_a_log_killed_with_sigkill_mid_run_reads_back_complete(tmp_path):
    directory = tmp_path / "log"
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(directory)])
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if len(list(directory.glob("chunk_*.bin"))) >= 8:
                break
            assert child.poll() is None, "the writer died on its own"
            time.sleep(0.02)
        else:
            pytest.fail("the writer wrote no chunks")
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait()
    assert child.returncode == -signal.SIGKILL
    got = log.read(directory)
    assert json.loads((directory / "meta.json").read_text()) == got.meta
    assert _own(got.meta) == {"model": "create2"}
    n = len(got)
    assert n >= 40 and n % 5 == 0  # whole chunks only
    np.testing.assert_array_equal(got.records["cycle"], np.arange(n))  # consecutive
    np.testing.assert_array_equal(got.records["x"], np.repeat(np.arange(n), 50).reshape(n, 50))
    # at most the one chunk being written when the process died is left as a temporary file
    assert all(name.startswith(".chunk_") for name, _ in got.skipped_chunks)
    assert len(got.skipped_chunks) <= 1


def test_a_chunk_the_disk_refuses_is_counted_reported_and_leaves_the_rest(
    tmp_path, monkeypatch, capsys
):
    w = log.Writer(tmp_path, {}, chunk_records=2)
    for i in range(2):
        w.append(_record(i))
    w.flush()
    real = os.rename

    def full(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(log.os, "rename", full)
    for i in range(2, 4):
        w.append(_record(i))
    with pytest.raises(OSError, match="No space left"):
        w.flush()
    assert w.failed_chunks == 1 and w.failing  # the loop holds the wheels while it is
    assert "log chunk not written" in capsys.readouterr().err
    monkeypatch.setattr(log.os, "rename", real)
    for i in range(4, 6):
        w.append(_record(i))
    w.close()
    assert not w.failing
    got = log.read(tmp_path)
    np.testing.assert_array_equal(got.records["cycle"], [0, 1, 4, 5])
    assert got.report.gaps == [(2, 4)]  # the refused chunk's records, reported as lost


def _three_chunks(directory, meta=None):
    with log.Writer(directory, meta or {}, chunk_records=2) as w:
        for i in range(6):
            w.append(_record(i))
    return sorted(p.name for p in pathlib.Path(directory).glob("chunk_*.bin"))


def test_chunk_names_are_wide_and_read_in_index_order_old_names_too(tmp_path):
    names = _three_chunks(tmp_path)
    assert names == [f"chunk_{k:012d}.bin" for k in range(3)]
    # the millionth chunk of a long run sorts after the 999,999th, and 6-digit names still read
    (tmp_path / names[2]).rename(tmp_path / "chunk_1000000.bin")
    (tmp_path / names[1]).rename(tmp_path / "chunk_999999.bin")
    got = log.read(tmp_path)
    np.testing.assert_array_equal(got.records["cycle"], np.arange(6))
    assert got.report.ok


def test_a_deleted_duplicated_or_foreign_chunk_is_reported_by_range_and_never_merged(tmp_path):
    names = _three_chunks(tmp_path / "a")
    _three_chunks(tmp_path / "b")  # another run, the same shapes
    a = tmp_path / "a"
    (a / names[1]).unlink()  # records 2, 3 lost
    shutil.copy(a / names[0], a / "chunk_000000000007.bin")  # records 0, 1 again
    shutil.copy(tmp_path / "b" / names[2], a / "chunk_000000000009.bin")  # another run's 4, 5
    (a / "chunk_000000000011.bin").write_bytes(b"CURIOLOG" + bytes(40))  # damaged
    got = log.read(a)
    np.testing.assert_array_equal(got.records["cycle"], [0, 1, 4, 5])
    r = got.report
    assert r.gaps == [(2, 4)]
    assert r.duplicates == [("chunk_000000000007.bin", 0, 2)]
    assert [n for n, _ in r.foreign] == ["chunk_000000000009.bin"]
    assert "not of this log's run" in r.foreign[0][1]
    assert [n for n, _ in r.damaged] == ["chunk_000000000011.bin"]
    assert log.check(a) == r
    text = "\n".join(r.lines())
    assert "records 2..3 (2) are missing" in text and "holds records 0..1 again" in text
    # repair moves the bad chunks aside (nothing deleted); the gap stays a gap
    moved = log.repair(a)
    assert sorted(moved) == [
        "chunk_000000000007.bin",
        "chunk_000000000009.bin",
        "chunk_000000000011.bin",
    ]
    assert sorted(p.name for p in (a / "quarantine").iterdir()) == sorted(moved)
    after = log.check(a)
    assert after.gaps == [(2, 4)] and not (after.duplicates or after.foreign or after.damaged)


def test_a_chunk_with_other_fields_is_foreign_and_the_rest_is_still_read(tmp_path):
    names = _three_chunks(tmp_path)
    meta = json.loads((tmp_path / "meta.json").read_text())
    odd = log.encode_chunk({"cycle": np.arange(6, 8)}, first=6, run=meta["run_id"])
    (tmp_path / "chunk_000000000003.bin").write_bytes(odd)
    got = log.read(tmp_path)  # used to raise and lose the whole read
    assert len(got) == 6 and names
    assert [n for n, _ in got.report.foreign] == ["chunk_000000000003.bin"]


def test_curio_log_check_and_repair(tmp_path, capsys):
    from curio import cli

    names = _three_chunks(tmp_path)
    assert cli.main(["log", "check", str(tmp_path)]) == 0
    (tmp_path / names[1]).write_bytes(b"garbage")
    assert cli.main(["log", "check", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert "gap: records 2..3 (2) are missing" in out and f"damaged: {names[1]}" in out
    assert cli.main(["log", "repair", str(tmp_path)]) == 0
    assert (tmp_path / "quarantine" / names[1]).exists()
    assert cli.main(["log", "check", str(tmp_path / "nothing")]) == 2
