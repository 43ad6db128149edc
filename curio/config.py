"""Typed TOML tables: the one check every config file's sections go through.

A section is a frozen dataclass; each key of its table must be one of the dataclass's fields,
of the type of that field's default (bool, int, float, or a tuple of strings given as a list),
and, for numbers, finite and within the section's (low, high) bounds. Errors name the file, the
key and what is allowed.

The shipped config files live in `curio/configs/` (inside the package, so they travel in the
wheel; the repository's `configs/` is a link to them); `find_config` finds one by name.
`read_toml` and `parse_toml` are the one place a config file is read, so every reader refuses
an unreadable file or bad TOML with the same message.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import tomllib
from typing import Any

__all__ = [
    "SHIPPED",
    "check_table",
    "check_value",
    "find_config",
    "parse_toml",
    "read_text",
    "read_toml",
    "shipped_configs",
]

SHIPPED = pathlib.Path(__file__).resolve().parent / "configs"


def shipped_configs() -> list[str]:
    """The names of the config files shipped with curio (`surprise_pen`, ...), sorted."""
    return sorted(p.stem for p in SHIPPED.glob("*.toml"))


def parse_toml(text: str, path: str | pathlib.Path = "<config>") -> dict[str, Any]:
    """The tables of a TOML text (a config file's, or a log's `config_text`).

    Raises:
      ValueError: "PATH: cannot read the config: ..." with the parser's line and column.
    """
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: cannot read the config: {err}") from err


def read_toml(path: str | pathlib.Path) -> dict[str, Any]:
    """The tables of the TOML file at `path` (`parse_toml` on its text).

    Raises:
      ValueError: "PATH: cannot read the config: ..." for a file that cannot be read (missing,
        a directory, not UTF-8) or is not TOML.
    """
    return parse_toml(read_text(path), path)


def read_text(path: str | pathlib.Path) -> str:
    """The text of the config file at `path`, read once: a caller that records the file beside
    a run (`curio robot` writes it to config.toml and the log) parses this same text with
    `parse_toml`, so the record is what was run even if the file changes meanwhile.

    Raises:
      ValueError: "PATH: cannot read the config: ..." for a file that cannot be read (missing,
        a directory, not UTF-8).
    """
    try:
        return pathlib.Path(path).read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: cannot read the config: {err}") from err


def find_config(name_or_path: str | pathlib.Path) -> pathlib.Path:
    """The config file that `name_or_path` means.

    In this order: an existing file at that path; a shipped config of that name, with or
    without `.toml` (`surprise_pen`); `configs/NAME.toml`, the spelling the docs use for the
    shipped files (the repository's `configs/` is a link to them), from any directory.

    Raises:
      ValueError: no such file and no shipped config of that name; it lists the shipped ones.
    """
    path = pathlib.Path(name_or_path)
    if path.is_file():
        return path
    shipped = SHIPPED / f"{path.stem}.toml"
    by_name = path.parent == pathlib.Path(".") and path.suffix in ("", ".toml")
    as_documented = path.parent == pathlib.Path("configs") and path.suffix == ".toml"
    if (by_name or as_documented) and shipped.is_file():
        return shipped
    raise ValueError(
        f"cannot read the config {str(name_or_path)!r}: no such file, and no shipped config of "
        f"that name; shipped: {', '.join(shipped_configs())} (or give a path to a TOML file)"
    )


def check_value(where: str, value: Any, default: Any, bounds: tuple | None) -> Any:
    """`value` checked against the type of `default` and `bounds` = (low, high, ...) or None.

    Returns:
      the value, a float where the default is one, a tuple where the default is one.

    Raises:
      ValueError: starting with `where`, saying what was wrong and what is allowed.
    """
    kind = type(default)
    if kind is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{where} must be true or false, got {value!r}")
        return value
    if kind is tuple:
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ValueError(f"{where} must be a list of strings, got {value!r}")
        return tuple(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where} must be an integer, got {value!r}")
    elif isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{where} must be a number, got {value!r}")
    low, high = (bounds or (None, None))[:2]
    if (
        not math.isfinite(value)
        or (low is not None and value < low)
        or (high is not None and value > high)
    ):
        raise ValueError(f"{where} = {value} is out of range [{low}, {high}]")
    return float(value) if kind is float else value


def check_table(path, name: str, cls, table: Any, ranges: dict) -> dict[str, Any]:
    """The checked values of section `[name]` of file `path`, for `cls(**values)`.

    Args:
      path: the file, for the errors.
      name: the section.
      cls: its dataclass; every field has a default.
      table: what the TOML holds there.
      ranges: key -> (low, high, ...) bounds of the numbers; keys without one are unbounded.
    """
    if not isinstance(table, dict):
        raise ValueError(f"{path}: [{name}] must be a table")
    fields = {f.name for f in dataclasses.fields(cls)}
    defaults = cls()
    values = {}
    for key, value in table.items():
        where = f"{path}: {name}.{key}"
        if key not in fields:
            raise ValueError(f"{where} is not a known key; allowed: {sorted(fields)}")
        values[key] = check_value(where, value, getattr(defaults, key), ranges.get(key))
    return values
