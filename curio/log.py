"""Crash-safe, chunked, append-only logs of the robot loop, and their reader.

A log is a directory:

- `meta.json`: what the run was (model, dt, GVF names, the config's TOML text ...), written
  once, atomically, before the first record.
- `chunk_000000000000.bin`, `chunk_000000000001.bin`, ...: each a run of consecutive records,
  named by a 12-digit index (10¹² chunks: 950 years of one-record chunks at 30 ms; the reader
  also reads the 6-digit names of older logs, and orders chunks by their index, not by name).
  A writer thread collects `chunk_records` records, writes them to `.chunk_….tmp`, fsyncs the
  file, renames it to its final name and fsyncs the directory. A chunk is never opened again
  once renamed, so nothing that happens later (a power cut, SIGKILL, a full disk) can touch it.

Each chunk's header carries the run's id (`meta.json`'s `run_id`, new for every Writer) and the
index of its first record (the cycle, in the robot's logs). `read` checks both against what the
chunks before it say: a chunk of another run (copied in) is foreign, a chunk that starts before
the next expected record is a duplicate, a chunk that starts after it leaves a gap. Each is
reported by record range in `Log.report`, never merged, and never aborts the read of the rest.
`check(DIR)` gives that report without loading the records; `repair(DIR)` moves bad chunks
aside into `DIR/quarantine/`.

Each chunk file is

    b"CURIOLOG" | version u32 | header length u32 | header (JSON) | payload | CRC32 u32

all little-endian; the header names every field with its dtype and per-record shape, the number
of records and the payload's length; the payload holds each field's [n, *shape] array in C order,
one after the other; the CRC32 covers everything before it. `read` checks the magic, the header,
the length and the CRC, and skips (and reports) any chunk that fails, and any `.tmp` file left by
a writer that died mid-chunk. Since chunks only ever appear whole under their final name, a power
cut loses at most the records not yet in a renamed chunk: with the default of 32 records a chunk
at 30 ms a cycle, under one second of cycles (plus whatever the kernel had not yet written of the
last fsync'd chunk on a device that lies about flushing, which the CRC then catches).
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import queue
import re
import struct
import sys
import threading
import zlib
from typing import Any

import numpy as np

__all__ = ["DEFAULT_CHUNK_RECORDS", "Log", "LogReport", "Writer", "check", "read", "repair"]

MAGIC = b"CURIOLOG"
VERSION = 2  # 2: the header names the run (`run`); version 1 chunks are read too
_VERSIONS = (1, 2)
DEFAULT_CHUNK_RECORDS = 32  # 0.96 s of 30 ms cycles: at most about a second lost to a power cut
_CHUNK = re.compile(r"^chunk_(\d{6,})\.bin$")
_DIGITS = 12
_PREFIX = struct.Struct("<8sII")  # magic, version, header length
_CRC = struct.Struct("<I")


def _fsync_dir(path: pathlib.Path) -> None:
    """Make a rename in `path` durable (POSIX: the directory entry is data of the directory)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms that cannot open a directory
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - file systems that refuse fsync on a directory
        pass
    finally:
        os.close(fd)


def _write_atomic(path: pathlib.Path, data: bytes) -> None:
    """Write `data` to `path` whole or not at all: a temporary file, fsync, rename, fsync dir."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def write_json(directory: str | pathlib.Path, name: str, obj: Any) -> None:
    """Write `obj` as `<directory>/<name>` atomically (temporary file, fsync, rename).

    For small side files of a log, e.g. `initial.json`: the agent's first features, which the
    first cycle's transition starts from and `curio replay` needs to rerun it exactly.
    """
    try:
        text = json.dumps(obj, indent=2)
    except TypeError as err:
        raise ValueError(f"{name}: must be JSON-serialisable: {err}") from err
    _write_atomic(pathlib.Path(directory) / name, text.encode())


def encode_chunk(columns: dict[str, np.ndarray], first: int, run: str | None = None) -> bytes:
    """The bytes of one chunk file holding `columns` (each [n, ...], the same n).

    Args:
      columns: field name -> array whose first axis is the record.
      first: the index (over the whole log) of the chunk's first record.
      run: the run's id (`meta.json`'s `run_id`), checked by the reader.

    Returns:
      The file's bytes, CRC32 last.
    """
    lengths = {len(v) for v in columns.values()}
    if len(lengths) != 1:
        raise ValueError(f"every column needs the same number of records, got {sorted(lengths)}")
    (n,) = lengths
    fields, parts = [], []
    for name, value in columns.items():
        value = np.ascontiguousarray(value)
        fields.append([name, value.dtype.str, list(value.shape[1:])])
        parts.append(value.tobytes())
    payload = b"".join(parts)
    head = {"records": n, "first": first, "fields": fields, "payload": len(payload)}
    if run is not None:
        head["run"] = run
    header = json.dumps(head).encode()
    body = _PREFIX.pack(MAGIC, VERSION, len(header)) + header + payload
    return body + _CRC.pack(zlib.crc32(body))


def decode_chunk(data: bytes, *, with_run: bool = False):
    """The columns and the first record index of a chunk file's bytes (and the run's id, None
    in a version 1 chunk, with `with_run`).

    Raises:
      ValueError: saying what is wrong (magic, version, header, length, CRC).
    """
    if len(data) < _PREFIX.size + _CRC.size:
        raise ValueError(f"{len(data)} bytes is too short for a chunk")
    magic, version, header_len = _PREFIX.unpack_from(data)
    if magic != MAGIC:
        raise ValueError(f"not a curio log chunk (magic {magic!r})")
    if version not in _VERSIONS:
        raise ValueError(f"chunk version {version}; this reader knows {list(_VERSIONS)}")
    (crc,) = _CRC.unpack_from(data, len(data) - _CRC.size)
    if zlib.crc32(data[: -_CRC.size]) != crc:
        raise ValueError("CRC32 mismatch (a truncated or corrupted chunk)")
    start = _PREFIX.size
    try:
        header = json.loads(data[start : start + header_len])
        n, first, fields = int(header["records"]), int(header["first"]), header["fields"]
        run = header.get("run")
        payload = data[start + header_len : -_CRC.size]
        if len(payload) != header["payload"]:
            raise ValueError(
                f"payload is {len(payload)} bytes, the header says {header['payload']}"
            )
        columns, offset = {}, 0
        for name, dtype, shape in fields:
            dtype = np.dtype(dtype)
            count = n * int(np.prod(shape, dtype=np.int64))
            size = count * dtype.itemsize
            if offset + size > len(payload):
                raise ValueError(f"field {name!r} runs past the payload")
            columns[name] = np.frombuffer(payload, dtype, count, offset).reshape(n, *shape)
            offset += size
        if offset != len(payload):
            raise ValueError(f"{len(payload) - offset} payload bytes belong to no field")
    except (KeyError, TypeError, json.JSONDecodeError) as err:
        raise ValueError(f"unreadable chunk header: {err}") from err
    return (columns, first, run) if with_run else (columns, first)


@dataclasses.dataclass(frozen=True)
class LogReport:
    """What a log lost or holds that is not its own, by record range (records are cycles in the
    robot's logs; ranges are [first, end), end excluded).

    Attributes:
      gaps: (first missing, next present) of every range of records no chunk holds: lost to a
        chunk that failed its checks, was deleted, or that the disk refused.
      duplicates: (file name, first, end) of chunks whose records an earlier chunk already
        gave (a copy); skipped, never merged.
      foreign: (file name, reason) of chunks of another run, or with other fields; skipped.
      damaged: (file name, reason) of chunks that failed their checks (magic, version, header,
        length, CRC) and temporary files a writer left when it died mid-chunk.
      records: records read.
    """

    gaps: list[tuple[int, int]]
    duplicates: list[tuple[str, int, int]]
    foreign: list[tuple[str, str]]
    damaged: list[tuple[str, str]]
    records: int

    @property
    def ok(self) -> bool:
        return not (self.gaps or self.duplicates or self.foreign or self.damaged)

    def lines(self) -> list[str]:
        """The report as lines a person reads."""
        out = [f"{self.records} records"]
        out += [f"gap: records {a}..{b - 1} ({b - a}) are missing" for a, b in self.gaps]
        out += [f"duplicate: {n} holds records {a}..{b - 1} again" for n, a, b in self.duplicates]
        out += [f"foreign: {n}: {why}" for n, why in self.foreign]
        out += [f"damaged: {n}: {why}" for n, why in self.damaged]
        return out


@dataclasses.dataclass(frozen=True)
class Log:
    """A log read back.

    Attributes:
      meta: the run's `meta.json`.
      records: field name -> NumPy array stacked over every complete record, first axis the
        record (one per cycle), in the order written.
      skipped_chunks: (file name, reason) of every chunk not read: damaged, duplicate or
        foreign, and every temporary file a writer left when it died mid-chunk.
      chunks: how many chunks were read.
      report: what was lost or skipped, by record range (`LogReport`).
    """

    meta: dict[str, Any]
    records: dict[str, np.ndarray]
    skipped_chunks: list[tuple[str, str]]
    chunks: int
    report: LogReport | None = None

    def __len__(self) -> int:
        return len(next(iter(self.records.values()))) if self.records else 0


def _chunk_names(directory: pathlib.Path) -> list[str]:
    """The chunk files, in the order of their index (not of their names' characters)."""
    names = [p.name for p in directory.iterdir() if _CHUNK.match(p.name)]
    return sorted(names, key=lambda n: int(_CHUNK.match(n).group(1)))


def _scan(directory: pathlib.Path, load: bool):
    directory = pathlib.Path(directory)
    try:
        meta = json.loads((directory / "meta.json").read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"{directory}: not a curio robot log (meta.json: {err})") from err
    run_id = meta.get("run_id")
    damaged = [
        (p.name, "left half-written by a writer that died")
        for p in sorted(directory.iterdir())
        if p.name.startswith(".chunk_")
    ]
    foreign: list[tuple[str, str]] = []
    duplicates: list[tuple[str, int, int]] = []
    gaps: list[tuple[int, int]] = []
    parts: list[dict[str, np.ndarray]] = []
    fields = None
    expected = None  # the next record index
    for name in _chunk_names(directory):
        try:
            columns, first, run = decode_chunk((directory / name).read_bytes(), with_run=True)
        except (OSError, ValueError) as err:
            damaged.append((name, str(err)))
            continue
        n = len(next(iter(columns.values()))) if columns else 0
        if run_id is not None and run is not None and run != run_id:
            foreign.append((name, f"a chunk of run {run}, not of this log's run {run_id}"))
            continue
        if run_id is not None and run is None:
            foreign.append((name, "a chunk without a run id, in a log that has one"))
            continue
        layout = {k: (v.dtype.str, v.shape[1:]) for k, v in columns.items()}
        if fields is not None and layout != fields:
            foreign.append((name, "its fields differ from the first chunk's"))
            continue
        if expected is not None and first < expected:
            duplicates.append((name, first, first + n))
            continue
        start = 0 if expected is None else expected
        if first > start:
            gaps.append((start, first))
        fields = layout if fields is None else fields
        expected = first + n
        if load:
            parts.append(columns)
    records = 0 if expected is None else expected - sum(b - a for a, b in gaps)
    report = LogReport(
        gaps=gaps, duplicates=duplicates, foreign=foreign, damaged=damaged, records=records
    )
    return meta, parts, report


def read(directory: str | pathlib.Path) -> Log:
    """Load a log directory: validate every chunk, skip the bad ones, stack the rest.

    Args:
      directory: a directory a `Writer` wrote (possibly killed mid-run).

    Returns:
      Log. A gap (records no chunk holds) is reported in `report.gaps` by record range, and
      `records` then jumps there, as its `cycle` field shows; duplicate and foreign chunks are
      reported and skipped; nothing makes the read of the other chunks fail.

    Raises:
      ValueError: no `meta.json` there (not a log).
    """
    meta, parts, report = _scan(pathlib.Path(directory), load=True)
    records = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]} if parts else {}
    skipped = (
        report.damaged
        + report.foreign
        + [(n, f"duplicate of records {a}..{b - 1}") for n, a, b in report.duplicates]
    )
    return Log(meta=meta, records=records, skipped_chunks=skipped, chunks=len(parts), report=report)


def check(directory: str | pathlib.Path) -> LogReport:
    """What `read` would report of a log directory (gaps, duplicates, foreign, damaged)."""
    return _scan(pathlib.Path(directory), load=False)[2]


def repair(directory: str | pathlib.Path) -> list[str]:
    """Move the chunks `read` skips (damaged, duplicate, foreign, left-over temporary files)
    into `DIR/quarantine/`, so the log reads clean; nothing is deleted. Gaps stay gaps.

    Returns:
      The names moved.
    """
    directory = pathlib.Path(directory)
    report = check(directory)
    names = [n for n, _ in report.damaged + report.foreign] + [n for n, _, _ in report.duplicates]
    if names:
        quarantine = directory / "quarantine"
        quarantine.mkdir(exist_ok=True)
        for name in names:
            target = quarantine / name.lstrip(".")
            k = 1
            while target.exists():
                target = quarantine / f"{name.lstrip('.')}.{k}"
                k += 1
            os.replace(directory / name, target)
        _fsync_dir(directory)
    return names


_STOP = object()
_FLUSH = "flush"


class Writer:
    """Appends records to a log directory from a writer thread, one chunk file at a time.

    `append` only puts the record on a queue, so the loop never waits for a disk. The first
    record fixes the fields (names, dtypes, shapes); a later record with other keys is an error
    at `append`, one with another dtype or shape is reported by the next `flush` or `close`.

    Example:
      >>> import tempfile
      >>> with tempfile.TemporaryDirectory() as d:
      ...     with Writer(d, {"model": "create2"}, chunk_records=2) as w:
      ...         for i in range(5):
      ...             w.append({"cycle": np.int64(i), "z": np.zeros(2, np.float32)})
      ...     log = read(d)
      ...     print(log.records["cycle"], log.records["z"].shape, log.chunks)
      [0 1 2 3 4] (5, 2) 3

    Args:
      directory: created if missing; it must not already hold a log (`meta.json`), so nothing
        saved is overwritten.
      meta: JSON-serialisable description of the run, written once as `meta.json`.
      chunk_records: records per chunk, at most this many lost to a power cut.
    """

    def __init__(
        self,
        directory: str | pathlib.Path,
        meta: dict[str, Any],
        *,
        chunk_records: int = DEFAULT_CHUNK_RECORDS,
    ):
        if (
            isinstance(chunk_records, bool)
            or not isinstance(chunk_records, int)
            or chunk_records < 1
        ):
            raise ValueError(f"chunk_records must be a positive int, got {chunk_records!r}")
        self.directory = pathlib.Path(directory)
        if (self.directory / "meta.json").exists():
            raise ValueError(f"{self.directory} already holds a log; choose another directory")
        self.directory.mkdir(parents=True, exist_ok=True)
        import uuid

        self.run_id = meta.get("run_id") or uuid.uuid4().hex
        meta = {**meta, "run_id": self.run_id}
        try:
            text = json.dumps(meta, indent=2)
        except TypeError as err:
            raise ValueError(f"meta must be JSON-serialisable: {err}") from err
        _write_atomic(self.directory / "meta.json", text.encode())
        self.chunk_records = chunk_records
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._keys: tuple[str, ...] | None = None
        self._error: BaseException | None = None
        self._failed = 0
        self._appended = 0
        self._written = 0
        self._next = 0  # the next chunk's first record: it moves past a chunk the disk refused
        self._chunks = 0
        self._failing = False
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="curio-log-writer", daemon=True)
        self._thread.start()

    @property
    def appended(self) -> int:
        """Records handed to `append`."""
        return self._appended

    @property
    def failed_chunks(self) -> int:
        """Chunks the writer thread could not write (a full disk ...); their records are lost."""
        return self._failed

    @property
    def failing(self) -> bool:
        """Whether the last chunk could not be written (a full disk ...): the loop holds the
        wheels while it is, since nothing it does would be recorded."""
        return self._failing

    @property
    def written(self) -> int:
        """Records in renamed (durable) chunks."""
        return self._written

    def append(self, record: dict[str, Any]) -> None:
        """Queue one record (field -> NumPy array or number); never blocks on the disk.

        The arrays are kept as they are until written: do not change them after appending.
        """
        if self._closed:
            raise ValueError("append to a closed log writer")
        keys = tuple(record)
        if self._keys is None:
            self._keys = keys
        elif keys != self._keys:
            missing = sorted(set(self._keys) - set(keys))
            extra = sorted(set(keys) - set(self._keys))
            raise ValueError(
                f"record fields differ from the first record's: missing {missing}, extra {extra}"
            )
        self._appended += 1
        self._queue.put(record)

    def flush(self, timeout: float | None = 10.0) -> None:
        """Write every record appended so far into chunks (a short last chunk) and wait.

        Raises:
          TimeoutError: the writer did not finish within `timeout` s.
          OSError or ValueError: what the writer thread met (a full disk, a record that does
            not match the first one).
        """
        done = threading.Event()
        self._queue.put((_FLUSH, done))
        if not done.wait(timeout):
            raise TimeoutError(f"the log writer did not flush within {timeout} s")
        self._raise()

    def close(self, timeout: float | None = 10.0) -> None:
        """Flush, then stop the writer thread. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(_STOP)
        self._thread.join(timeout)
        if self._thread.is_alive():
            raise TimeoutError(f"the log writer did not finish within {timeout} s")
        self._raise()

    def __enter__(self) -> Writer:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def _raise(self) -> None:
        if self._error is not None:
            err, self._error = self._error, None
            raise err

    def _run(self) -> None:
        pending: list[dict[str, Any]] = []
        while True:
            item = self._queue.get()
            stop = item is _STOP
            flush = isinstance(item, tuple) and item[0] == _FLUSH
            if not stop and not flush:
                pending.append(item)
            if pending and (stop or flush or len(pending) >= self.chunk_records):
                try:
                    self._write(pending)
                    self._failing = False
                except (OSError, ValueError, TypeError) as err:
                    self._error = err
                    self._failed += 1
                    self._failing = True
                    # the records are lost: the next chunk says where it starts, so that the
                    # reader reports the gap instead of shifting every later record onto it
                    self._next += len(pending)
                    self._chunks += 1
                    print(f"curio robot: log chunk not written: {err}", file=sys.stderr)
                pending = []
            if flush:
                item[1].set()
            if stop:
                return

    def _write(self, records: list[dict[str, Any]]) -> None:
        columns = {}
        for key in records[0]:
            values = [np.asarray(r[key]) for r in records]
            shapes = {(v.dtype, v.shape) for v in values}
            if len(shapes) != 1:
                raise ValueError(f"field {key!r} changes dtype or shape between records: {shapes}")
            columns[key] = np.stack(values)
        data = encode_chunk(columns, self._next, self.run_id)
        name = f"chunk_{self._chunks:0{_DIGITS}d}.bin"
        tmp = self.directory / f".{name}.tmp"
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.rename(tmp, self.directory / name)
        _fsync_dir(self.directory)
        self._chunks += 1
        self._next += len(records)
        self._written += len(records)
