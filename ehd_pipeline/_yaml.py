"""The project's one YAML reader (private).

Every YAML document the package reads -- ``experiment.yaml``, ``ehd fit
--config``, solver scenes, FECO sidecars and calibration files -- goes
through :func:`read_yaml`, a :class:`yaml.SafeLoader` (no Python tags) that
in addition

* **refuses aliases** (``*name``): a "billion laughs" document of a few
  hundred bytes would otherwise expand to gigabytes (and a schema error
  would print the expansion); anchors without aliases are harmless;
* refuses **duplicate keys** in a mapping (YAML says they are an error;
  PyYAML keeps the last one silently: ``radius: 5e-6`` then ``radius: 1.0``
  used 1 m), naming both lines;
* bounds the **nesting depth** (:data:`MAX_DEPTH`; 5000 nested brackets
  gave a RecursionError traceback) and the **size** (:data:`MAX_BYTES`);
* decodes the bytes as UTF-8 with an error naming the byte, its line and
  column and the fix (a Latin-1 ``é`` is byte 0xe9);
* reads ``1e-6`` and ``1.0e6`` as floats (YAML 1.2; PyYAML follows YAML 1.1,
  where they are text);
* with ``finite=True``, refuses ``.nan`` and ``.inf`` where they are
  written (line and column): JSON schemas let NaN through every bound,
  since NaN compares false.

Errors are the caller's class of the project's hierarchy (``error=``,
default :class:`~ehd_pipeline.errors.ConfigError`), start with the source
and never quote more than a line of the document.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

from .errors import ConfigError

__all__ = ["MAX_BYTES", "MAX_DEPTH", "read_yaml"]

#: Deepest nesting of mappings and sequences accepted.
MAX_DEPTH = 64
#: Largest document accepted [bytes].
MAX_BYTES = 16 * 2**20

_FLOAT = re.compile(
    r"^[-+]?(?:[0-9][0-9_]*\.[0-9_]*|\.[0-9_]+|[0-9][0-9_]*)"
    r"(?:[eE][-+]?[0-9]+)?$"
)


class _Refused(Exception):
    """Raised inside the loader; turned into the caller's error class."""

    def __init__(self, message: str, mark=None):
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        super().__init__(where + message)


def _loader_class(finite: bool):
    import yaml
    from yaml.nodes import MappingNode

    class Loader(yaml.SafeLoader):
        _depth = 0

        def compose_node(self, parent, index):
            if self.check_event(yaml.AliasEvent):
                event = self.peek_event()
                raise _Refused(
                    f"the alias *{event.anchor} is not allowed (aliases are refused: "
                    "write the value out)",
                    event.start_mark,
                )
            self._depth += 1
            try:
                if self._depth > MAX_DEPTH:
                    raise _Refused(
                        f"nested deeper than {MAX_DEPTH} levels", self.peek_event().start_mark
                    )
                return super().compose_node(parent, index)
            finally:
                self._depth -= 1

        def construct_mapping(self, node, deep=False):
            if isinstance(node, MappingNode):
                seen = {}
                for key_node, _ in node.value:
                    try:
                        key = self.construct_object(key_node, deep=True)
                        hash(key)
                    except TypeError:
                        continue  # PyYAML reports unhashable keys itself
                    if key in seen:
                        raise _Refused(
                            f"duplicate key {_short(key)!s} (first on line {seen[key] + 1}); "
                            "a key may appear once in a mapping: delete one",
                            key_node.start_mark,
                        )
                    seen[key] = key_node.start_mark.line
            return super().construct_mapping(node, deep=deep)

        def construct_yaml_float(self, node):
            value = super().construct_yaml_float(node)
            if finite and not math.isfinite(value):
                raise _Refused(
                    f"{node.value} is not a finite number (NaN and infinity are "
                    "refused: write a number)",
                    node.start_mark,
                )
            return value

    Loader.yaml_implicit_resolvers = {
        k: list(v) for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()
    }
    Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))
    Loader.add_constructor("tag:yaml.org,2002:float", Loader.construct_yaml_float)
    return Loader


_LOADERS: dict[bool, type] = {}


def _short(value, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def _decode(data: bytes, source: str, error) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        column = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        byte = data[exc.start]
        hint = f" (Latin-1 {bytes([byte]).decode('latin-1')!r})" if 0xA0 <= byte <= 0xFF else ""
        raise error(
            f"{source}: byte 0x{byte:02x}{hint} at line {line}, column {column} is not "
            "UTF-8; save the file as UTF-8 text"
        ) from None


def read_yaml(
    source, *, error: type = ConfigError, finite: bool = False, name: str | None = None
) -> Any:
    """Parse one YAML document safely (see the module docstring).

    Parameters
    ----------
    source : str, bytes or Path
        A path (``Path``) to read, or the document's text or bytes.
    error : type
        The project's exception class to raise (``ConfigError``,
        ``SceneError``, ``FormatError``); it is called with one message.
    finite : bool
        Refuse ``.nan`` and ``.inf``.
    name : str or None
        How to name the source in messages (default: the path, or
        "<text>").

    Returns
    -------
    object
        The document (``None`` for an empty one).

    Raises
    ------
    error
        Unreadable file, too large, not UTF-8, invalid YAML, an alias, a
        duplicate key, too deep, or (``finite``) NaN/inf.
    """
    import yaml

    if isinstance(source, Path):
        label = name or str(source)
        try:
            size = source.stat().st_size
            if size > MAX_BYTES:
                raise error(
                    f"{label}: {size} bytes, more than the {MAX_BYTES} a YAML document may have"
                )
            data = source.read_bytes()
        except OSError as exc:
            raise error(f"{label}: cannot read the file ({exc.strerror or exc})") from None
    else:
        label = name or "<text>"
        data = source
    if isinstance(data, bytes):
        if len(data) > MAX_BYTES:
            raise error(
                f"{label}: {len(data)} bytes, more than the {MAX_BYTES} a YAML document may have"
            )
        text = _decode(data, label, error)
    else:
        text = str(data)
        if len(text) > MAX_BYTES:
            raise error(f"{label}: longer than the {MAX_BYTES} characters a YAML document may have")
    _check_flow_depth(text, label, error)
    if finite not in _LOADERS:
        _LOADERS[finite] = _loader_class(finite)
    try:
        return yaml.load(text, Loader=_LOADERS[finite])
    except _Refused as exc:
        raise error(f"{label}: {exc}") from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        what = " ".join(str(x) for x in (exc.context, exc.problem) if x)
        raise error(f"{label}: not valid YAML: {where}{_clip(what)}") from None
    except yaml.YAMLError as exc:
        raise error(f"{label}: not valid YAML ({_clip(str(exc))})") from None
    except RecursionError:
        raise error(f"{label}: nested too deeply") from None


def _check_flow_depth(text: str, label: str, error) -> None:
    """Refuse deeply nested brackets before parsing (PyYAML's scanner is quadratic in them)."""
    depth = 0
    for m in re.finditer(r"[\[\]{}\n]|#[^\n]*|'[^'\n]*'|\"(?:[^\"\\\n]|\\.)*\"", text):
        c = m.group()
        if c in "[{":
            depth += 1
            if depth > MAX_DEPTH:
                line = text.count("\n", 0, m.start()) + 1
                raise error(f"{label}: line {line}: brackets nested deeper than {MAX_DEPTH} levels")
        elif c in "]}":
            depth = max(depth - 1, 0)


def _clip(text: str, limit: int = 200) -> str:
    text = " ".join(text.split())
    return text if len(text) <= limit else text[:limit] + "..."
