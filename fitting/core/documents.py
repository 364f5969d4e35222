"""JSON documents read from files (capture.json, a model file's metadata): parsed safely, then
checked once against a declared JSON Schema (jsonschema), with errors naming the file, the field and
what was expected."""

from __future__ import annotations

import json
import math
import reprlib

from cbm.fitting.core.errors import CbmError


def _finite(value) -> bool:
    """The ``"format": "finite"`` of the schemas: a number that is not NaN, infinite, or an integer
    too large for a float (10^400)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return True
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _format_checker():
    import jsonschema

    checker = jsonschema.FormatChecker(formats=())
    checker.checks("finite")(_finite)
    return checker


def parse_json(data: str | bytes, source, error: type[CbmError] = CbmError, what: str = "file") -> object:
    """``data`` as JSON, or ``error`` naming ``source``: not UTF-8, not JSON, nested too deep
    (Python's recursion limit), an integer of more digits than Python converts (4300)."""
    try:
        text = data.decode("utf-8") if isinstance(data, bytes) else data
    except UnicodeDecodeError as exc:
        raise error(f"{source}: not UTF-8 text (byte {exc.start}); save the {what} as UTF-8") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{source}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    except RecursionError:
        raise error(f"{source}: not valid JSON for cbm: nested too deep") from None
    except ValueError as exc:  # Python's limit on the digits of an integer
        raise error(f"{source}: not valid JSON for cbm ({exc})") from None


def _shown(value) -> str:
    """``value`` for a message: JSON for a scalar, short either way."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**15:
        return f"an integer of {len(str(abs(value)))} digits"
    try:
        text = json.dumps(value)
    except (ValueError, TypeError, RecursionError):
        r = reprlib.Repr()
        r.maxlevel, r.maxstring, r.maxother, r.maxlist, r.maxdict = 2, 40, 40, 4, 4
        text = r.repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def field_path(parts) -> str:
    """``["lights", 2, "direction"]`` -> ``lights[2].direction``."""
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "the document"


def check_schema(doc: object, schema: dict, source, error: type[CbmError] = CbmError) -> None:
    """Raise ``error`` ``<source>: <field>: expected <what>, got <value>`` for the first place
    where ``doc`` breaks ``schema`` (a JSON Schema, draft 2020-12; ``"x-expected"`` of a field's
    schema says in words what it must be)."""
    import jsonschema

    validator = jsonschema.Draft202012Validator(schema, format_checker=_format_checker())
    try:
        errors = list(validator.iter_errors(doc))
        # the first fault in the document's order (items by index), then jsonschema's pick inside it
        key = lambda e: [(0, p, "") if isinstance(p, int) else (1, 0, str(p)) for p in e.absolute_path]  # noqa: E731
        err = jsonschema.exceptions.best_match([min(errors, key=key)]) if errors else None
    except RecursionError:
        raise error(f"{source}: nested too deep to be a cbm file") from None
    if err is None:
        return
    where = field_path(err.absolute_path)
    if err.validator == "required":
        missing = next((k for k in err.validator_value if k not in err.instance), err.validator_value[0])
        raise error(f"{source}: {where}: {missing!r} is missing; it is required")
    expected = err.schema.get("x-expected") if isinstance(err.schema, dict) else None
    raise error(f"{source}: {where}: expected {expected or err.message}, got {_shown(err.instance)}")


def finite_number(expected: str = "a finite number", **bounds) -> dict:
    """The schema of a finite number (``bounds``: JSON Schema's minimum, exclusiveMaximum, ...)."""
    return {"type": "number", "format": "finite", "x-expected": expected, **bounds}


def number_list(n: int, expected: str) -> dict:
    """The schema of a list of ``n`` finite numbers."""
    return {
        "type": "array",
        "minItems": n,
        "maxItems": n,
        "items": finite_number(),
        "x-expected": expected,
    }
