"""Typed configs: frozen dataclasses whose fields declare their accepted values once.

    @dataclasses.dataclass(frozen=True)
    class MyConfig:
        horizon: int = hp(100, ge=1)  # steps per window
        learning_rate: float = hp(1e-3, gt=0)  # Adam's step size
        hidden: tuple[int, ...] = hp((32, 32), ge=1, nonempty=True)  # MLP widths

A float field is data: a leaf of the config as a pytree (`register_pytree`, which
`register_agent` calls), so the config itself is the compiled programs' argument and a run
that changes only such values compiles nothing new. Every other field (integers, booleans,
strings, tuples) is static: part of the tree's structure, it shapes the program, and a
change builds a new one. A float field that the code must read in Python (to choose what to
build) is declared `hp(..., static=True)`; `data_fields(MyConfig)` lists the data fields.

`from_dict(MyConfig, values, where="agent")` casts each value to its field's type and
checks it against the field's declaration, raising ValueError that names `where.key`, the
value and what is accepted. A config may add a `validate(where)` method for checks that
involve several fields. The dataclass is the one home of every default: the command line's
config groups are built from it (agents.training.cli).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any

import jax

_META = "rlcart.accepts"
_STATIC = "rlcart.static"


@dataclasses.dataclass(frozen=True)
class Accepts:
    """The values a field accepts: bounds (ge, gt, le, lt), a finite set (`choices`), and for
    a tuple field, whether it may be empty; bounds and choices apply to each element."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: Sequence[Any] | None = None
    nonempty: bool = False

    def holds(self, value) -> bool:
        if value is None:  # an optional field's null (only such a field casts to None)
            return True
        if isinstance(value, tuple):
            return (bool(value) or not self.nonempty) and all(self.holds(v) for v in value)
        if self.choices is not None and value not in self.choices:
            return False
        return (
            (self.ge is None or value >= self.ge)
            and (self.gt is None or value > self.gt)
            and (self.le is None or value <= self.le)
            and (self.lt is None or value < self.lt)
        )

    def describe(self, hint) -> str:
        """What is accepted, in words: 'an integer >= 1', 'in (0, 1]', 'one of a, b'."""
        element = typing.get_args(hint)[0] if typing.get_origin(hint) is tuple else hint
        if self.choices is not None:
            words = f"one of {', '.join(str(c) for c in self.choices)}"
        else:
            words = self._bounds(element is int)
        if typing.get_origin(hint) is tuple:
            return f"a {'non-empty ' if self.nonempty else ''}list, each value {words}"
        return words

    def _bounds(self, integer: bool) -> str:
        num = lambda v: f"{v:,}" if isinstance(v, int) else f"{v:g}"  # 16,777,216; 0.001
        low = f"[{num(self.ge)}" if self.ge is not None else None
        low = f"({num(self.gt)}" if self.gt is not None else low
        high = f"{num(self.le)}]" if self.le is not None else None
        high = f"{num(self.lt)})" if self.lt is not None else high
        if low and high:
            return f"{'an integer ' if integer else ''}in {low}, {high}"
        if low:
            words = f"{'>=' if low[0] == '[' else '>'} {low[1:]}"
            return f"an integer {words}" if integer else words
        if high:
            return f"{'<=' if high[-1] == ']' else '<'} {high[:-1]}"
        return "any value"


def hp(default, *, static: bool = False, **accepts) -> Any:
    """A dataclass field with default `default` that accepts what `Accepts(**accepts)`
    describes (no keywords: any value of the field's type). `static=True` makes a float
    field static (see the module's docstring); other types are static whatever it says."""
    metadata = {_META: Accepts(**accepts), _STATIC: static}
    return dataclasses.field(default=default, metadata=metadata)


def data_fields(cls: type) -> tuple[str, ...]:
    """The names of the dataclass config's data fields: its float fields, but those declared
    `hp(..., static=True)`. The trainer passes their values into the compiled programs."""
    hints = typing.get_type_hints(cls)
    return tuple(
        f.name
        for f in dataclasses.fields(cls)
        if hints[f.name] is float and not f.metadata.get(_STATIC, False)
    )


_PYTREES: set[type] = set()


def register_pytree(cls: type) -> type:
    """Declare the dataclass config `cls` a pytree whose leaves are its data fields
    (`data_fields`) and whose structure holds the static ones, so that a config can be passed
    to jitted code as it is, vmapped over (stacked configs, one per sweep member) and
    compared by its static part (`jax.tree.structure`). Once per class; returns `cls`."""
    if cls not in _PYTREES:
        data = data_fields(cls)
        static = [f.name for f in dataclasses.fields(cls) if f.name not in data]
        try:
            jax.tree_util.register_dataclass(cls, data_fields=list(data), meta_fields=static)
        except ValueError as err:
            raise ValueError(
                f"{cls.__qualname__} is already a pytree: an agent's config must be a plain "
                f"frozen dataclass, whose data and static fields rlcart declares ({err})"
            ) from None
        _PYTREES.add(cls)
    return cls


def is_data(cls: type, name: str) -> bool:
    """Whether field `name` of the dataclass config `cls` is data (`data_fields`)."""
    return name in data_fields(cls)


def require(condition: bool, key: str, value, accepted: str) -> None:
    """Raise ValueError('key=value is invalid; expected accepted') unless `condition`."""
    if not condition:
        raise ValueError(f"{key}={value!r} is invalid; expected {accepted}")


def check(config, where: str) -> None:
    """Check every declared field of the dataclass `config`, then its `validate(where)`."""
    hints = typing.get_type_hints(type(config))
    for field in dataclasses.fields(config):
        accepts = field.metadata.get(_META)
        if accepts is not None:
            value = getattr(config, field.name)
            key = f"{where}.{field.name}" if where else field.name
            shown = list(value) if isinstance(value, tuple) else value
            if not accepts.holds(value):
                require(False, key, shown, accepts.describe(hints[field.name]))
    if hasattr(config, "validate"):
        config.validate(where)


def defaults(cls: type) -> dict[str, Any]:
    """The dataclass's defaults as plain values (tuples as lists); '???' where a field has
    none (OmegaConf's marker of a value the user must give)."""
    out = {}
    for field in dataclasses.fields(cls):
        value = field.default
        if value is dataclasses.MISSING:
            value = "???"
        out[field.name] = list(value) if isinstance(value, tuple) else value
    return out


def from_dict(cls: type, values: Mapping[str, Any], where: str):
    """`cls(**values)` for a dataclass config, with the values cast to the field types and
    checked (`check`); ValueError naming `where.key`, the value and what is accepted."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ValueError(
            f"unknown key {where}.{unknown[0]}; valid keys are: {', '.join(sorted(fields))}"
        )
    missing = sorted(
        name
        for name, f in fields.items()
        if name not in values and f.default is dataclasses.MISSING
    )
    if missing:
        raise ValueError(f"{where}.{missing[0]} is required")
    hints = typing.get_type_hints(cls)
    config = cls(**{k: _cast(hints[k], v, f"{where}.{k}") for k, v in values.items()})
    check(config, where)
    return config


def _cast(hint, value, key):
    origin = typing.get_origin(hint)
    if origin in (types.UnionType, typing.Union):  # X | None
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None and len(options) < len(typing.get_args(hint)):
            return None
        if len(options) == 1:
            try:
                return _cast(options[0], value, key)
            except ValueError:
                name = options[0].__name__
                raise ValueError(f"{key}={value!r} is invalid; expected a {name} or null") from None
        return value
    try:
        if hint is bool:
            if not isinstance(value, bool):
                raise TypeError
            return value
        if hint is int:
            if isinstance(value, bool) or float(value) != int(value):
                raise TypeError
            return int(value)
        if hint is float:
            value = float(value)
            if not math.isfinite(value):
                raise TypeError
            return value
        if origin is tuple:
            args = typing.get_args(hint)
            if isinstance(value, str | bytes):
                raise TypeError
            value = tuple(value)
            if len(args) == 2 and args[1] is Ellipsis:  # tuple[X, ...]
                return tuple(_cast(args[0], v, key) for v in value)
            if len(args) != len(value):
                raise TypeError
            return tuple(_cast(a, v, key) for a, v in zip(args, value, strict=True))
        if hint is str:
            if not isinstance(value, str):
                raise TypeError
        return value
    except (TypeError, ValueError):
        name = getattr(hint, "__name__", str(hint))
        kind = f"a finite {name}" if hint in (int, float) else f"a {name}"
        raise ValueError(f"{key}={value!r} is invalid; expected {kind}") from None


def field_docs(cls: type) -> dict[str, str]:
    """Each field's one-line description: the comment after it in the class's source, or
    the comment lines just above it."""
    import inspect
    import re

    docs, above = {}, []
    for line in inspect.getsource(cls).splitlines():
        stripped = line.strip()
        if stripped.startswith("#"):
            above.append(stripped.lstrip("# "))
            continue
        field = re.match(r"(\w+): [^=]+=.*?(?:#\s*(.*))?$", stripped)
        if field and field[1] in {f.name for f in dataclasses.fields(cls)}:
            docs[field[1]] = field[2] or " ".join(above)
        above = []
    return docs


def key_table(cls: type, prefix: str = "", kind=None, keys=None, shown=None) -> str:
    """A markdown table of the dataclass config's fields: key (`prefix` + name, or
    `keys[name]`), default (or `shown[name]`), what it accepts, whether it is data or
    static (`kind(name)` when given), and its description (`field_docs`)."""
    hints, docs = typing.get_type_hints(cls), field_docs(cls)
    kind = kind or (lambda name: "data" if is_data(cls, name) else "static")
    keys, shown = keys or {}, shown or {}
    rows = ["| key | default | accepts | kind | what it is |", "|---|---|---|---|---|"]
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        accepts = f.metadata.get(_META)
        words = accepts.describe(hints[f.name]) if accepts else _type_name(hints[f.name])
        key = keys.get(f.name, prefix + f.name)
        value = shown.get(f.name, f"`{default!r}`")
        cells = (f"`{key}`", value, words, kind(f.name), docs.get(f.name, ""))
        rows.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(rows) + "\n"


def _type_name(hint) -> str:
    return getattr(hint, "__name__", None) or str(hint).replace("typing.", "")
