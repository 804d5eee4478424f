"""The grid of a stress sweep: `--param NAME=SPEC` parsed, resolved and multiplied out.

A SPEC is `a:b:n` (n >= 2 evenly spaced values from a to b inclusive, a != b) or a
list `x,y,z` (numbers or true/false, or names for a field that holds a name such as
`local_controller=rpp,mppi`; no duplicates). A NAME is a field of the sensor
preset's config (`SensorConfig` for the parametric presets, `ActiveStereoConfig` for
the physically based ones) or a navigation key (`planners.config.nav_config`:
`section.field` or a field name only one section has); `sensor.NAME` / `nav.NAME`
say which when a bare name could be either. Everything is checked here, before any
trial runs or any file is written.
"""

from __future__ import annotations

import difflib
import itertools
import math
from dataclasses import fields
from typing import Literal, NamedTuple

from planners.config import nav_config
from sim.sensors import any_sensor_config

Value = float | bool | str
Target = Literal["sensor", "nav"]
NOT_SWEPT = ("preset",)  # the preset's own name
MAX_CELLS = 10_000


class SweepParam(NamedTuple):
    """One swept parameter: its name as given, where it goes, its key there, its values."""

    name: str
    target: Target
    key: str
    values: tuple[Value, ...]


def sensor_fields(preset: str) -> tuple[str, ...]:
    """The fields of `preset`'s config class but its name (ValueError for an unknown preset)."""
    return tuple(f for f in any_sensor_config(preset).field_names() if f not in NOT_SWEPT)


def nav_keys(profile: str) -> tuple[str, ...]:
    """Every key `nav_config(profile, ...)` accepts: `section.field`, then the bare names
    that only one section has, then the top-level fields."""
    cfg = nav_config(profile)
    dotted, bare, top = [], [], []
    for f in fields(cfg):
        value = getattr(cfg, f.name)
        if hasattr(value, "__dataclass_fields__"):
            dotted += [f"{f.name}.{g.name}" for g in fields(value)]
        else:
            top.append(f.name)
    names = [k.rpartition(".")[2] for k in dotted]
    bare = sorted(n for n in set(names) if names.count(n) == 1)
    return tuple(dotted + bare + top)


def resolve_name(name: str, preset: str, profile: str) -> tuple[Target, str]:
    """(target, key) of a parameter name; ValueError naming the valid ones otherwise."""
    sensor, nav = sensor_fields(preset), nav_keys(profile)
    prefix, dot, rest = name.partition(".")
    if dot and prefix == "sensor":
        if rest in sensor:
            return "sensor", rest
    elif dot and prefix == "nav":
        if rest in nav:
            return "nav", rest
    else:
        hits = [t for t, keys in (("sensor", sensor), ("nav", nav)) if name in keys]
        if len(hits) == 1:
            return hits[0], name
        if hits:
            raise ValueError(f"--param {name!r} is both a sensor field and a navigation key; "
                             f"write sensor.{name} or nav.{name}")
    close = difflib.get_close_matches(name.rpartition(".")[2], sensor + nav, n=3)
    hint = f" (did you mean {' or '.join(close)}?)" if close else ""
    raise ValueError(f"--param {name!r} is not a parameter of sensor preset {preset!r} or navigation profile "
                     f"{profile!r}{hint}; sensor fields: {', '.join(sensor)}; navigation keys: "
                     f"{', '.join(k for k in nav if '.' in k)} (or a field name only one section has)")


def canonical(value: float) -> float:
    """A float rounded to 12 significant digits, so 0.6000000000000001 is 0.6 (and -0.0 is 0.0)."""
    return float(f"{value:.12g}") + 0.0


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{what}: {text!r} is not a finite number")
    return canonical(value)


def parse_values(spec: str, what: str) -> tuple[Value, ...]:
    """`a:b:n` or `x,y,z` -> the values; ValueError naming `what` and the problem."""
    if not spec.strip():
        raise ValueError(f"{what}: empty value list; expected a:b:n or x,y,z")
    if ":" in spec:
        parts = spec.split(":")
        if len(parts) != 3:
            raise ValueError(f"{what}: range {spec!r} is not a:b:n (start:stop:count)")
        a, b = _number(parts[0], what), _number(parts[1], what)
        try:
            n = int(parts[2])
        except ValueError:
            raise ValueError(f"{what}: range {spec!r}: count {parts[2]!r} is not an integer") from None
        if n < 2:
            raise ValueError(f"{what}: range {spec!r}: count {n} must be at least 2 (for one value write it alone)")
        if a == b:
            raise ValueError(f"{what}: range {spec!r}: start and stop are equal")
        values: list[Value] = [canonical(a + (b - a) * i / (n - 1)) for i in range(n)]
    else:
        values = []
        for item in spec.split(","):
            item = item.strip()
            if not item:
                raise ValueError(f"{what}: list {spec!r} has an empty item")
            values.append(item.lower() == "true" if item.lower() in ("true", "false") else _number(item, what))
    seen = [(type(v), v) for v in values]
    if len(set(seen)) != len(seen):
        raise ValueError(f"{what}: {spec!r} lists a value twice")
    return tuple(values)


def current_value(target: Target, key: str, preset: str, profile: str):
    """The value the preset or profile gives the field (its type says how to read a SPEC)."""
    if target == "sensor":
        return getattr(any_sensor_config(preset), key)
    cfg = nav_config(profile)
    section, _, name = key.rpartition(".")
    if not section:
        owners = [f.name for f in fields(cfg) if name in getattr(getattr(cfg, f.name), "__dataclass_fields__", {})]
        section = owners[0] if owners else ""
    return getattr(getattr(cfg, section) if section else cfg, name)


def parse_names(spec: str, what: str) -> tuple[str, ...]:
    """`a,b` -> ('a', 'b') for a field that holds a name; ValueError for an empty item or a repeat."""
    items = [s.strip() for s in spec.split(",")]
    if not spec.strip() or not all(items):
        raise ValueError(f"{what}: expected a list of names x,y,z without empty items, got {spec!r}")
    if len(set(items)) != len(items):
        raise ValueError(f"{what}: {spec!r} lists a value twice")
    return tuple(items)


def parse_param(text: str, preset: str, profile: str) -> SweepParam:
    """`NAME=SPEC` -> SweepParam; ValueError naming the flag, the item and the problem."""
    name, sep, spec = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ValueError(f"--param {text!r} is not NAME=a:b:n or NAME=x,y,z")
    target, key = resolve_name(name, preset, profile)
    what = f"--param {name}"
    named = isinstance(current_value(target, key, preset, profile), str)
    return SweepParam(name, target, key, parse_names(spec, what) if named else parse_values(spec, what))


def parse_params(items: list[str], preset: str, profile: str) -> tuple[SweepParam, ...]:
    """Every --param, each parameter at most once (ValueError otherwise)."""
    if not items:
        raise ValueError("--param: give at least one parameter to sweep, e.g. --param glass_leak_prob=0:1:5")
    params = tuple(parse_param(item, preset, profile) for item in items)
    keys = [(p.target, p.key) for p in params]
    for i, k in enumerate(keys):
        if k in keys[:i]:
            raise ValueError(f"--param {params[i].name!r} is given twice")
    n = math.prod(len(p.values) for p in params)
    if n > MAX_CELLS:
        raise ValueError(f"--param: the grid has {n} cells, more than {MAX_CELLS}")
    return params


def format_value(value: Value) -> str:
    """How a value is written in cell names and sweep.csv: true/false, a name, or the shortest float repr."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return value
    return repr(canonical(value))


def cells(params: tuple[SweepParam, ...]) -> list[tuple[Value, ...]]:
    """The product of every parameter's values, the first parameter varying slowest."""
    return list(itertools.product(*(p.values for p in params)))


def cell_name(params: tuple[SweepParam, ...], values: tuple[Value, ...]) -> str:
    """Folder name of a cell, e.g. `glass_leak_prob=0.25,costmap.inflation_radius=0.5`."""
    return ",".join(f"{p.name}={format_value(v)}" for p, v in zip(params, values))
