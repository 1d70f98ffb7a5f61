"""The TOML schema reader shared by scene files (``cltex.scene``) and batch files
(``cltex.bake``): a file read into plain values, then into frozen dataclasses field by
field, every error an ``InputError`` that names the file and the key path.

    data = load_toml(path, "scene")                 # dict; file and TOML errors named
    spec = table(str(path), "", Scene, data)         # -> Scene, types and keys checked

Errors read ``<file>: <key path>: <what was expected>``; the key path is written as the
user wrote it, ``objects[1].scale`` (``[[objects]]`` tables numbered from 0,
``materials.red.albedo`` for nested tables). A field's Python type says what a value may
be: ``float``, ``int``, ``bool``, ``str``, ``Tuple[X, Y, Z]`` (exactly those items),
``Tuple[X, ...]`` (any number of X), ``Dict[str, X]``, ``Optional[X]``, a ``Union`` of
such types (``float`` or ``Vec3``), or another dataclass (a table).

On Python 3.10, where the standard library has no ``tomllib``, the ``tomli`` package
(the same parser) is used.
"""

from __future__ import annotations

import os
import typing
from dataclasses import fields
from pathlib import Path

from . import checks
from .errors import InputError

__all__ = ["check_key", "confine", "convert", "error", "key_path", "load_toml", "number",
           "resolve_path", "table", "write_roots"]


def error(source: str, path: str, message: str) -> InputError:
    """The schema's one message format, ``InputError("<source>: <path>: <message>")``
    (``message`` usually ``expected ..., got ...``). Raise what it returns."""
    return InputError(f"{source}: {path}: {message}")


def key_path(path: str, key: str) -> str:
    """The path of ``key`` inside the table at ``path``: ``path.key`` (``key`` at the top)."""
    return f"{path}.{key}" if path else key


def check_key(source: str, path: str, key: str, known) -> None:
    """Raise ``<path>: unknown key; expected one of ...`` unless ``key`` is in ``known``
    (``path`` is the key's own path, from ``key_path``)."""
    if key not in known:
        raise error(source, path, f"unknown key; expected one of {', '.join(sorted(known))}")


def _tomllib():
    """The TOML parser, imported when a file is read (the built-in default scene reads
    none): the standard library's, or on Python 3.10 the same parser packaged (tomli)."""
    try:
        import tomllib
    except ModuleNotFoundError:
        import tomli as tomllib
    return tomllib


def load_toml(path, what: str) -> dict:
    """The contents of the TOML file at ``path`` as a dict. ``what`` names the kind of file
    in the errors: ``<path>: <what> file not found``, ``<path>: not valid TOML (...)``."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: {what} file not found")
    tomllib = _tomllib()
    try:
        return tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None


def number(source: str, path: str, value, integer: bool = False):
    """A TOML number as a finite ``float`` (or, ``integer``, an ``int``: 3 and 3.0 pass,
    2.5 does not). Booleans and strings are not numbers."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(source, path, f"expected {'an integer' if integer else 'a number'}, "
                                  f"got {value!r}")
    name = f"{source}: {path}"
    return checks.integer(name, value) if integer else checks.number(name, value)


def _union(source: str, path: str, args, value):
    if type(None) in args:                                     # Optional[X]
        inner = [a for a in args if a is not type(None)][0]
        return convert(source, path, inner, value)
    for a in args:
        try:
            return convert(source, path, a, value)
        except InputError:
            pass
    raise error(source, path, f"expected a number or 3 numbers, got {value!r}")


def _sequence(source: str, path: str, args, value) -> tuple:
    if not isinstance(value, (list, tuple)):
        raise error(source, path, f"expected an array, got {value!r}")
    if len(args) == 2 and args[1] is Ellipsis:                 # Tuple[X, ...]
        return tuple(convert(source, f"{path}[{i}]", args[0], v) for i, v in enumerate(value))
    if len(value) != len(args):
        raise error(source, path, f"expected {len(args)} values, got {len(value)}")
    return tuple(convert(source, f"{path}[{i}]", a, v)
                 for i, (a, v) in enumerate(zip(args, value)))


def convert(source: str, path: str, tp, value):
    """``value`` (as TOML gave it) checked against the type ``tp`` and converted: numbers
    to float / int, arrays to tuples, tables to dicts or dataclasses (``table``). A value
    of the wrong type is an ``InputError`` at ``path``; a type the schema cannot read is a
    ``TypeError`` (a bug in the dataclass, not in the file)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is float or tp is int:
        return number(source, path, value, integer=tp is int)
    if tp is bool or tp is str:
        if not isinstance(value, tp):
            want = "true or false" if tp is bool else "a string"
            raise error(source, path, f"expected {want}, got {value!r}")
        return value
    if origin is typing.Union:
        return _union(source, path, args, value)
    if origin is tuple:
        return _sequence(source, path, args, value)
    if origin is dict or (isinstance(tp, type) and hasattr(tp, "__dataclass_fields__")):
        if not isinstance(value, dict):
            raise error(source, path, f"expected a table, got {value!r}")
        if origin is dict:
            return {k: convert(source, f"{path}.{k}", args[1], v) for k, v in value.items()}
        return table(source, path, tp, value)
    raise TypeError(tp)


def table(source: str, path: str, cls, data: dict):
    """The dataclass ``cls`` built from the table ``data`` at ``path`` ("" for the file's
    top level): every key must be a field of ``cls`` (``source``, the file name a
    dataclass may record, is not a key), every value is converted to its field's type;
    fields the table does not set keep their defaults."""
    hints = typing.get_type_hints(cls)
    known = {f.name for f in fields(cls) if f.name != "source"}
    kwargs = {}
    for key, value in data.items():
        where = key_path(path, key)
        check_key(source, where, key, known)
        kwargs[key] = convert(source, where, hints[key], value)
    return cls(**kwargs)


def resolve_path(folder, path: str) -> str:
    """A path given in a file, taken relative to the file's ``folder`` unless it is
    absolute or empty ("" stays "")."""
    return str(Path(folder) / path) if path and not Path(path).is_absolute() else path


def write_roots(folder, allow=()) -> tuple:
    """The folders a file in ``folder`` may write in: ``folder`` itself and each of
    ``allow`` (the CLI's ``--allow-path``), symlinks resolved (``os.path.realpath``)."""
    if isinstance(allow, (str, os.PathLike)):
        allow = (allow,)
    roots = []
    for i, p in enumerate((folder, *allow)):
        if not isinstance(p, (str, os.PathLike)) or not os.fspath(p):
            raise checks.fail(f"allow[{i - 1}]" if i else "folder", "a folder path", repr(p))
        roots.append(os.path.realpath(p))
    return tuple(roots)


def confine(source: str, path: str, target, roots) -> None:
    """Raise ``<source>: <path>: writes <target>, outside ...`` unless ``target`` (every
    symlink in it resolved, so a link that leads out counts as out) lies in one of
    ``roots`` (from ``write_roots``) or below. A file someone else wrote (a batch or scene
    file a render farm runs) may then only write where its runner allowed."""
    real = os.path.realpath(target)
    for root in roots:
        if os.path.commonpath([real, root]) == root:
            return
    via = f" (a symlink to {real})" if os.path.normpath(os.path.abspath(target)) != real else ""
    raise error(source, path, f"writes {target}{via}, outside the folders this file may "
                              f"write in ({', '.join(roots)}); allow another one with "
                              f"--allow-path DIR (API: allow=)")
