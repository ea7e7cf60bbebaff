"""One config object per command: a dataclass filled from defaults, then YAML, then flags.

The resolved config is written beside every output (``config.yaml``) so that a run can
be repeated.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, TypeVar

import yaml

from pstrack.errors import PstrackError
from pstrack.fsutil import atomic_write_text

T = TypeVar("T")


def resolve_config(cls: type[T], yaml_path: str | Path | None = None,
                   overrides: dict[str, Any] | None = None) -> T:
    """Build ``cls`` from its defaults, then the keys of ``yaml_path``, then ``overrides``
    (entries whose value is ``None`` are ignored, so unset flags keep the YAML value).
    Unknown keys, and values the config rejects, are errors naming the file."""
    values: dict[str, Any] = {}
    names = {f.name for f in dataclasses.fields(cls)}
    if yaml_path is not None:
        path = Path(yaml_path)
        loaded = load_yaml_mapping(path)
        unknown = sorted(set(loaded) - names)
        if unknown:
            raise PstrackError(f"unknown config keys: {', '.join(unknown)} "
                               f"(known: {', '.join(sorted(names))})", path)
        values.update(loaded)
    for key, val in (overrides or {}).items():
        if val is not None and key in names:
            values[key] = val
    try:
        return cls(**values)
    except (ValueError, TypeError) as exc:           # a value the config's own checks reject
        raise PstrackError(f"bad config value: {exc}", yaml_path) from None


def dataclass_from_mapping(cls: type[T], values: dict[str, Any], source: str | Path | None = None,
                           what: str = "settings") -> T:
    """``cls(**values)``, where a key that is no field of ``cls`` raises :class:`PstrackError`
    naming it, the known fields and ``source`` (``what`` says what the fields are)."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise PstrackError(f"unknown {what}: {', '.join(unknown)} (known: {', '.join(sorted(names))})", source)
    return cls(**values)


def load_yaml_mapping(path: str | Path) -> dict[str, Any]:
    """The mapping a YAML config file holds; a missing file, bad YAML (with its line) or a
    file that is not a mapping raise :class:`PstrackError`."""
    path = Path(path)
    try:
        loaded = yaml.safe_load(path.read_text()) or {}
    except FileNotFoundError:
        raise PstrackError("config file not found", path) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise PstrackError(f"malformed YAML: {getattr(exc, 'problem', exc)}", path,
                           None if mark is None else mark.line + 1) from None
    if not isinstance(loaded, dict):
        raise PstrackError("config file must hold a mapping of keys to values", path)
    return loaded


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """Plain dict of a config dataclass (paths as strings, tuples as lists)."""
    def plain(v):
        if isinstance(v, Path):
            return str(v)
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v
    return {k: plain(v) for k, v in dataclasses.asdict(cfg).items()}


def save_config(cfg: Any, path: str | Path) -> Path:
    """Write the resolved config as YAML (atomically)."""
    return atomic_write_text(path, yaml.safe_dump(config_to_dict(cfg), sort_keys=False))
