"""JSON-schema validation of YAML documents with one-line errors that name the key.

Shared by ``experiment.yaml`` (:mod:`ehd_pipeline.workflow.experiment`) and
the FECO sidecar (:mod:`ehd_pipeline.feco.images`): every error found is
described by the key path and the rule it breaks (unknown keys with the
allowed ones, missing required keys, a schema's ``x-message`` for
alternatives, the schema's ``description``), the most specific first, in one
:class:`~ehd_pipeline.errors.ConfigError` naming the source.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from .errors import ConfigError

__all__ = ["describe_error", "validate_document"]


def _key_path(error) -> str:
    parts = [str(p) for p in error.absolute_path]
    return ".".join(parts) if parts else "(top level)"


def describe_error(
    error, *, quoted_number: str, special: Callable[[Any, str], str | None] | None = None
) -> str:
    """One line naming the key and the rule it breaks.

    Parameters
    ----------
    error : jsonschema.ValidationError
    quoted_number : str
        Appended to a type error whose value is text that reads as a number;
        ``{value}`` is replaced by that text (how the document's YAML reader
        came to read a number as text differs between documents).
    special : callable(error, key_path) -> str or None, optional
        A document's own wording for some errors (None: the general one).
    """
    where = _key_path(error)
    prefix = f"{where}." if where != "(top level)" else ""
    schema = error.schema if isinstance(error.schema, dict) else {}
    if error.validator == "additionalProperties":
        allowed = sorted(schema.get("properties", {}))
        extra = (
            sorted(set(error.instance) - set(allowed)) if isinstance(error.instance, dict) else []
        )
        keys = ", ".join(f"{prefix}{k}" for k in extra)
        if not allowed:
            return f"{where}: unknown key(s) {keys}"
        return f"unknown key {keys}; allowed here: {', '.join(allowed)}"
    if error.validator == "required":
        missing = [k for k in error.validator_value if k not in (error.instance or {})]
        return "missing required key " + ", ".join(f"{prefix}{k}" for k in missing)
    if special is not None:
        text = special(error, where)
        if text is not None:
            return text
    if error.validator in ("oneOf", "anyOf") and "x-message" in schema:
        given = sorted(error.instance) if isinstance(error.instance, dict) else []
        return f"{where}: {schema['x-message']} (given: {', '.join(given) or 'none'})"
    desc = schema.get("description")
    text = error.message  # jsonschema quotes the value: never more than a line of it
    msg = f"{where}: {text if len(text) <= 200 else text[:200] + '...'}"
    if error.validator == "type" and isinstance(error.instance, str):
        try:
            float(error.instance)
        except ValueError:
            pass
        else:
            msg += quoted_number.format(value=error.instance)
    return f"{msg} ({desc})" if desc else msg


def validate_document(doc: Any, schema: dict, source, **describe) -> None:
    """Raise one ConfigError naming ``source`` and every rule ``doc`` breaks.

    ``describe``: the keyword arguments of :func:`describe_error`.
    """
    import jsonschema

    validator = jsonschema.Draft202012Validator(schema)
    errors = sorted(
        validator.iter_errors(doc), key=lambda e: (list(map(str, e.absolute_path)), e.validator)
    )
    if errors:
        lines = [describe_error(e, **describe) for e in errors]
        more = f" (and {len(lines) - 1} more: {'; '.join(lines[1:])})" if len(lines) > 1 else ""
        raise ConfigError(f"{source}: {lines[0]}{more}")
