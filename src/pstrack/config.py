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

    Every value is checked against the field's type annotation (pydantic, lax: ``3`` is a
    float, ``[256, 320]`` a tuple, ``"lots"`` is not a number), at every depth the class
    declares in ``_nested_fields`` (a mapping field name -> dataclass or callable, or a
    function ``(values) -> that``). Unknown keys, wrong types and values the config's own
    checks reject (out of range) raise :class:`PstrackError` on one line naming the key,
    the value and the file."""
    values: dict[str, Any] = {}
    names = {f.name for f in dataclasses.fields(cls)}
    path = None if yaml_path is None else Path(yaml_path)
    if path is not None:
        values.update(check_fields(cls, load_yaml_mapping(path), path))
    flags = {k: v for k, v in (overrides or {}).items() if v is not None and k in names}
    values.update(check_fields(cls, flags, path, flags=True))
    return build_config(cls, values, path)


def build_config(cls: type[T], values: dict[str, Any], source: str | Path | None = None,
                 prefix: str = "") -> T:
    """``cls(**values)``; a value the class's own checks reject (``ValueError``,
    ``TypeError`` or :class:`PstrackError` from ``__post_init__``) becomes a
    :class:`PstrackError` naming ``source``."""
    try:
        return cls(**values)
    except (ValueError, TypeError) as exc:            # a value the config's own checks reject
        raise PstrackError(f"bad config value{' under ' + prefix.rstrip('.') if prefix else ''}: {exc}",
                           source) from None
    except PstrackError as exc:
        if exc.path is not None:
            raise
        under = f"{prefix.rstrip('.')}: " if prefix else ""
        raise PstrackError(f"{under}{exc.message}", source) from None


_ADAPTERS: dict[Any, Any] = {}


def _adapter(hint):
    from pydantic import TypeAdapter

    key = repr(hint)
    if key not in _ADAPTERS:
        _ADAPTERS[key] = TypeAdapter(hint)
    return _ADAPTERS[key]


def _hints(target) -> tuple[dict[str, Any], set[str]]:
    """Type hints and accepted names of a dataclass or a callable's keyword parameters."""
    import inspect
    import typing

    if dataclasses.is_dataclass(target):
        hints = typing.get_type_hints(target)
        return hints, {f.name for f in dataclasses.fields(target) if f.init}
    fn = target.__init__ if isinstance(target, type) else target
    hints = typing.get_type_hints(fn)
    params = [p for p in inspect.signature(fn).parameters.values()
              if p.name != "self" and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    return hints, {p.name for p in params}


def check_fields(target, mapping: dict[str, Any], source: str | Path | None = None,
                 prefix: str = "", flags: bool = False) -> dict[str, Any]:
    """Check ``mapping`` against ``target`` (a dataclass, or a callable's keyword
    parameters): every key known, every value of its annotated type (converted where lax
    parsing allows, e.g. a list to a tuple). Nested mappings are checked against what
    ``target._nested_fields`` names. Returns the converted mapping; the first fault raises
    :class:`PstrackError` naming the key (``prefix`` + key), the value and ``source``.
    ``flags``: the values come from the command line (named so in the message)."""
    from pydantic import ValidationError

    if not isinstance(mapping, dict):
        raise PstrackError(f"{prefix.rstrip('.') or 'config'}: expected a mapping of keys to values, "
                           f"got {mapping!r}", source)
    hints, names = _hints(target)
    unknown = sorted(str(k) for k in mapping if k not in names)
    if unknown:
        raise PstrackError(f"unknown config key {prefix}{unknown[0]} (value {mapping[unknown[0]]!r}); "
                           f"known keys{' under ' + prefix.rstrip('.') if prefix else ''}: "
                           f"{', '.join(sorted(names))}", source)
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        hint = hints.get(key, Any)
        if isinstance(value, Path):
            value = str(value)
        sub = _dataclass_in(hint)
        if sub is not None and isinstance(value, dict):     # a nested config: key by key, strictly
            out[key] = check_fields(sub, value, source, f"{prefix}{key}.", flags)
            continue
        try:
            out[key] = value if hint is Any else _adapter(hint).validate_python(value)
        except ValidationError as exc:
            err = exc.errors()[0]
            where = "".join(f"[{x}]" if isinstance(x, int) else "" for x in err.get("loc", ()))
            origin = "flag for " if flags else ""
            raise PstrackError(f"bad config value: {origin}{prefix}{key}{where} = {value!r}: "
                               f"{err['msg']} (expected {_type_name(hint)})", source) from None
    nested = getattr(target, "_nested_fields", None)
    if callable(nested):
        nested = nested(out)
    for key, sub in (nested or {}).items():
        if key in out and out[key] is not None and sub is not None:
            out[key] = check_fields(sub, out[key], source, f"{prefix}{key}.", flags)
            if dataclasses.is_dataclass(sub):          # its own range checks, now, not later
                build_config(sub, out[key], source, f"{prefix}{key}.")
    return out


def _dataclass_in(hint):
    """The dataclass a type hint names (``C`` or ``C | None``), else ``None``."""
    import typing

    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        return hint
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if len(args) == 1 and dataclasses.is_dataclass(args[0]) and isinstance(args[0], type):
        return args[0]
    return None


def _type_name(hint) -> str:
    text = getattr(hint, "__name__", None) if isinstance(hint, type) else None
    return text or str(hint).replace("typing.", "")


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
