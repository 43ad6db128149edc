"""Crash-safe robot logs: round trip, damaged chunks skipped, a writer killed with SIGKILL."""

from __future__ import annotations

import json
import os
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


def test_round_trip_keeps_every_record_dtype_and_shape(tmp_path):
    meta = {"model": "create2", "dt": 0.03, "gvf_names": ["rotation", "forward"]}
    with log.Writer(tmp_path / "log", meta, chunk_records=4) as w:
        for i in range(10):
            w.append(_record(i))
    got = log.read(tmp_path / "log")
    assert got.meta == meta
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
    path = tmp_path / "chunk_000001.bin"
    data = bytearray(path.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    elif damage == "flip":
        data[len(data) // 2] ^= 0x40
    else:
        data = bytearray(b"\x00" * 7)
    path.write_bytes(bytes(data))
    got = log.read(tmp_path)
    assert [name for name, _ in got.skipped_chunks] == ["chunk_000001.bin"]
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
    assert log.read(tmp_path).meta == {"run": 1}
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
    assert json.loads((directory / "meta.json").read_text()) == got.meta == {"model": "create2"}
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
    assert w.failed_chunks == 1
    assert "log chunk not written" in capsys.readouterr().err
    monkeypatch.setattr(log.os, "rename", real)
    for i in range(4, 6):
        w.append(_record(i))
    w.close()
    got = log.read(tmp_path)
    np.testing.assert_array_equal(got.records["cycle"], [0, 1, 4, 5])
