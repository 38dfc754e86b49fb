"""Dotted paths to the numbers a sweep or a tuning run varies, and the values they take.

Two kinds of path:
- a field of the robot profile: ``strategy.k_p1`` (or ``robot.strategy.k_p1``),
  ``admittance.damping.0`` (one element of a list field) or ``admittance.damping.0-2``
  (elements 0 to 2, all set to the value), checked
  against the profile's schema (an unknown field or a non-numeric one is named), and the
  profile with the value validated as a file would be (a value out of range is named);
- ``person.`` + a field of the person's parameters (the frozen dataclasses that describe the
  simulated person, nested records included: ``person.grip_stiffness_N_m``,
  ``person.ankle.k_p``), checked by field name and numeric type, whatever the person model's
  fields are.

A value is absolute (``600``) or relative to the value it replaces (``130%``: the profile's,
or each person's own drawn value).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel

from balancebot.core.errors import UsageError
from balancebot.core.profiles import RobotProfile, robot_with

PERSON, ROBOT = "person", "robot"  # path prefixes (robot optional)


@dataclass(frozen=True)
class ParamPath:
    """A checked path: ``target`` robot or person, the ``fields`` walked from the root and the
    ``elements`` of a list field (empty for a number field)."""

    text: str
    target: Literal["robot", "person"]
    fields: tuple[str, ...]
    elements: tuple[int, ...] = ()


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _children(node: object) -> list[str] | None:
    """Field names of a record (pydantic model or dataclass), None for a leaf."""
    if isinstance(node, BaseModel):
        return list(type(node).model_fields)
    if dataclasses.is_dataclass(node) and not isinstance(node, type):
        return [f.name for f in dataclasses.fields(node)]
    return None


def _elements(text: str, spec: str, size: int) -> tuple[int, ...]:
    first, _, last = spec.partition("-")
    try:
        lo, hi = int(first), int(last or first)
    except ValueError:
        raise UsageError(f"{text}: {spec!r} is not an element number (0, or 0-2)") from None
    if not 0 <= lo <= hi < size:
        raise UsageError(f"{text}: elements {spec} out of 0–{size - 1}")
    return tuple(range(lo, hi + 1))


def parse_path(text: str, robot: RobotProfile, person: object | None) -> ParamPath:
    """Check ``text`` against ``robot``'s schema or, for ``person.…``, the fields of
    ``person`` (any person's parameters: the names and types are what is checked)."""
    parts = text.strip().split(".")
    if parts[0] == ROBOT and len(parts) > 1:  # ``robot.strategy.k_p1`` = ``strategy.k_p1``
        parts = parts[1:]
    target: Literal["robot", "person"] = "person" if parts[0] == PERSON else "robot"
    node: object = robot
    if target == "person":
        if person is None:
            raise UsageError(f"{text}: no simulated person here (person parameters)")
        parts, node = parts[1:], person
    where = "the person" if target == "person" else "the robot profile"
    walked: list[str] = []
    for k, name in enumerate(parts):
        names = _children(node)
        if names is None:
            if isinstance(node, tuple) and k == len(parts) - 1 and all(map(_is_number, node)):
                return ParamPath(text, target, tuple(walked), _elements(text, name, len(node)))
            raise UsageError(f"{text}: {'.'.join(walked)} has no field {name!r}")
        if name not in names:
            scope = ".".join(walked) or where
            raise UsageError(
                f"{text}: unknown field {name!r} in {scope}; fields: {', '.join(names)}"
            )
        walked.append(name)
        node = getattr(node, name)
    if _is_number(node):
        return ParamPath(text, target, tuple(walked))
    if isinstance(node, tuple) and all(map(_is_number, node)):
        raise UsageError(
            f"{text} is a list of {len(node)} numbers: name its elements, "
            f"e.g. {text}.0 or {text}.0-{len(node) - 1}"
        )
    raise UsageError(f"{text}: not a number field ({type(node).__name__})")


def current(root: object, path: ParamPath) -> float:
    """The value at ``path`` in ``root`` (the named elements of a list field must agree: a
    per-cent value of elements that differ has no one base)."""
    node: Any = root
    for name in path.fields:
        node = getattr(node, name)
    if not path.elements:
        return float(node)
    named = {float(node[i]) for i in path.elements}
    if len(named) > 1:
        raise UsageError(
            f"{path.text}: the elements differ ({sorted(named)}): give absolute values"
        )
    return named.pop()


def _with_value(node: Any, path: ParamPath, value: float) -> Any:
    if isinstance(node, tuple):
        return tuple(value if i in path.elements else v for i, v in enumerate(node))
    if isinstance(node, int) and not value.is_integer():
        raise UsageError(f"{path.text}: {value:g} is not a whole number")
    return type(node)(value) if isinstance(node, int) else value


def with_robot_values(
    robot: RobotProfile, values: Sequence[tuple[ParamPath, float]]
) -> RobotProfile:
    """``robot`` with each robot path set, validated as a profile file (a value out of range
    raises :class:`ProfileError` naming the field)."""
    overlay: dict[str, Any] = {}
    for path, value in values:
        if path.target != "robot":
            continue
        node: Any = robot
        table = overlay
        for name in path.fields[:-1]:
            node, table = getattr(node, name), table.setdefault(name, {})
        last = path.fields[-1]
        table[last] = _with_value(getattr(node, last), path, value)
    source = ", ".join(f"{p.text}={v:g}" for p, v in values if p.target == "robot")
    return robot_with(robot, overlay, source) if overlay else robot


def _replaced(node: Any, fields: tuple[str, ...], path: ParamPath, value: float) -> Any:
    name = fields[0]
    child = getattr(node, name)
    if len(fields) == 1:
        new = _with_value(child, path, value)
    else:
        new = _replaced(child, fields[1:], path, value)
    return dataclasses.replace(node, **{name: new})


def with_person_values(person: Any, values: Sequence[tuple[ParamPath, float]]) -> Any:
    """``person`` (frozen dataclasses) with each person path set; a value the person model
    rejects (its own checks) raises :class:`UsageError`."""
    for path, value in values:
        if path.target == "person":
            try:
                person = _replaced(person, path.fields, path, value)
            except (TypeError, ValueError) as err:
                raise UsageError(f"{path.text}={value:g}: {err}") from None
    return person


# -- values -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Values:
    """What a path takes: ``numbers``, absolute or, with ``relative``, factors of the value
    they replace (``130%`` = 1.3)."""

    numbers: tuple[float, ...]
    relative: bool = False


def _number(text: str, item: str) -> tuple[float, bool]:
    item = item.strip()
    relative = item.endswith("%")
    try:
        number = float(item.removesuffix("%"))
    except ValueError:
        raise UsageError(f"{text}: {item!r} is not a number") from None
    if not math.isfinite(number):
        raise UsageError(f"{text}: {item!r} is not a finite number")
    return (number / 100.0 if relative else number), relative


def parse_values(text: str, spec: str) -> Values:
    """``300,600,1200`` (a list), ``60:240:4`` (4 values evenly from 60 to 240), either in
    per cent of the value replaced (``70%,100%,130%``, ``70%:130%:3``)."""
    if ":" in spec:
        parts = spec.split(":")
        if len(parts) != 3:
            raise UsageError(f"{text}: a range is FIRST:LAST:COUNT, e.g. 60:240:4")
        (lo, rel_lo), (hi, rel_hi) = _number(text, parts[0]), _number(text, parts[1])
        try:
            count = int(parts[2])
        except ValueError:
            raise UsageError(f"{text}: the count {parts[2]!r} is not a whole number") from None
        if count < 2 or rel_lo != rel_hi:
            raise UsageError(f"{text}: a range needs a count ≥ 2 and ends of one kind")
        return Values(tuple(float(v) for v in np.linspace(lo, hi, count)), rel_lo)
    items = [_number(text, item) for item in spec.split(",") if item.strip()]
    if not items or len({rel for _, rel in items}) > 1:
        raise UsageError(f"{text}: give numbers, all absolute or all in per cent")
    return Values(tuple(v for v, _ in items), items[0][1])


def split_assignment(text: str, option: str) -> tuple[str, str]:
    """``"strategy.k_p1=300,600"`` → ``("strategy.k_p1", "300,600")``."""
    path, sep, spec = text.partition("=")
    if not sep or not path.strip() or not spec.strip():
        raise UsageError(f"{option} {text!r}: write PATH=VALUES, e.g. strategy.k_p1=300,600")
    return path.strip(), spec.strip()
