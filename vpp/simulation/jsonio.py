"""Strict JSON reading for vpp's file formats.

Every format in DESIGN.md refuses unknown keys, so that a typo never silently takes a default.
These helpers turn a parsed JSON value into checked Python values and raise the caller's exception
family with a message that names the file, the key path, what was expected and what arrived.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from vpp.errors import VppError


def load_json(path: str | Path, error: type[VppError]) -> Any:
    """Read a JSON file; a missing, unreadable or malformed file raises ``error`` naming it."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{path}: cannot read the file ({exc})") from None
    try:
        return json.loads(text, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise error(f"{path}: malformed JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    except _DuplicateKey as exc:
        raise error(f"{path}: the key {exc.args[0]!r} appears twice in one object (JSON keeps only the last: "
                    "say it once)") from None


class _DuplicateKey(ValueError):
    pass


def _unique_keys(pairs: list) -> dict:
    out = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKey(k)
        out[k] = v
    return out


class Reader:
    """Reads typed values out of a JSON object, naming ``source`` and the key path on failure.

    ``Reader(obj, source, error, where="cameras.left")`` checks that ``obj`` is an object; its
    methods take a key, check the value and return it. ``finish()`` refuses keys nobody read.
    """

    def __init__(self, obj: Any, source: str, error: type[VppError], where: str = ""):
        self.source, self.error, self.where = str(source), error, where
        if not isinstance(obj, dict):
            self.fail("", f"expected a JSON object, got {_kind(obj)}")
        self.obj = obj
        self.seen: set[str] = set()

    def path(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where and key else (self.where or key)

    def fail(self, key: str, what: str):
        where = self.path(key)
        raise self.error(f"{self.source}: {'key ' + repr(where) + ': ' if where else ''}{what}")

    def has(self, key: str) -> bool:
        return key in self.obj

    def raw(self, key: str, default: Any = ..., required: bool = True) -> Any:
        self.seen.add(key)
        if key not in self.obj:
            if default is ...:
                import difflib

                # a misspelt key is the likeliest cause: name the key that is there instead
                near = difflib.get_close_matches(key, [k for k in self.obj if isinstance(k, str)], n=1, cutoff=0.6)
                self.fail(key, "missing (required)" + (f"; the file has {near[0]!r}: a misspelling of it?"
                                                       if near else ""))
            return default
        return self.obj[key]

    def sub(self, key: str) -> "Reader":
        return Reader(self.raw(key), self.source, self.error, self.path(key))

    def number(self, key: str, default: Any = ..., *, lo: float | None = None, hi: float | None = None,
               lo_open: bool = False, integer: bool = False) -> float:
        value = self.raw(key, default)
        if value is default and default is not ...:
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            self.fail(key, f"expected a finite number, got {_kind(value)}")
        if integer and int(value) != value:
            self.fail(key, f"expected an integer, got {value!r}")
        if lo is not None and (value < lo or (lo_open and value == lo)):
            self.fail(key, f"expected a value {'>' if lo_open else '>='} {lo}, got {value!r}")
        if hi is not None and value > hi:
            self.fail(key, f"expected a value <= {hi}, got {value!r}")
        return int(value) if integer else float(value)

    def string(self, key: str, default: Any = ..., choices: Iterable[str] | None = None) -> str:
        value = self.raw(key, default)
        if value is default and default is not ...:
            return value
        if not isinstance(value, str):
            self.fail(key, f"expected a string, got {_kind(value)}")
        if choices is not None and value not in choices:
            self.fail(key, f"expected one of {sorted(choices)}, got {value!r}")
        return value

    def array(self, key: str, shape: tuple[int, ...], default: Any = ...) -> np.ndarray:
        value = self.raw(key, default)
        if value is default and default is not ...:
            return np.array(value, dtype=float)
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            self.fail(key, f"expected numbers of shape {_shape(shape)}, got {_kind(value)}")
        if arr.shape != shape or isinstance(value, (str, bytes)):
            self.fail(key, f"expected numbers of shape {_shape(shape)}, got shape {_shape(arr.shape)}")
        if not np.all(np.isfinite(arr)):
            self.fail(key, "expected finite numbers, got NaN or infinity")
        return arr

    def finish(self) -> None:
        unknown = sorted(set(self.obj) - self.seen)
        if unknown:
            self.fail(unknown[0], "unknown key (not in the format; check its spelling)")


def rigid(matrix: np.ndarray, fail, tol: float = 1e-5) -> np.ndarray:
    """Check that a 4x4 matrix is a rigid transform and return it with R re-orthonormalised.

    ``fail(message)`` is called (and must raise) when the last row is not (0, 0, 0, 1), the rotation
    is not orthonormal within ``tol`` (JSON files round their numbers), or it is a reflection.
    """
    m = np.asarray(matrix, dtype=float)
    if m.shape != (4, 4):
        fail(f"expected a 4x4 matrix, got shape {_shape(m.shape)}")
    if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-9):
        fail(f"not a rigid transform: last row is {m[3].tolist()}, expected [0, 0, 0, 1]")
    r = m[:3, :3]
    err = float(np.abs(r.T @ r - np.eye(3)).max())
    if err > tol:
        fail(f"not a rigid transform: the rotation part is not orthonormal (|RᵀR − I| = {err:.3g})")
    if np.linalg.det(r) < 0:
        fail("not a rigid transform: the rotation part is a reflection (det < 0)")
    u, _, vt = np.linalg.svd(r)
    out = m.copy()
    out[:3, :3] = u @ vt
    return out


def _shape(shape) -> str:
    return "x".join(str(s) for s in shape) if len(shape) else "scalar"


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return f"a boolean ({value})"
    if value is None:
        return "null"
    if isinstance(value, (int, float)):
        return f"the number {value!r}"
    if isinstance(value, str):
        return f"the string {value[:40]!r}"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "an object"
    return type(value).__name__


def readonly(arr: np.ndarray) -> np.ndarray:
    """Mark an array read-only (derived geometry is shared, never mutated)."""
    arr.setflags(write=False)
    return arr
