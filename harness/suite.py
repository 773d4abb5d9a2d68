"""Suite files: TOML -> validated Suite of Cases and Gates.

A suite file::

    name = "patch"                  # optional, default: the file's stem
    kind = "patch"                  # a key of harness.cases.KINDS
    description = "..."

    [defaults]                      # optional: values for every [[cases]] block
    kernel = "cubic"

    [[cases]]                       # each block: the cartesian product of its
    model = ["VISC-01", "VISC-03"]  # lists; scalars are one-element lists
    n = [20, 40]

    [[gates]]
    name = "..."
    type = "order_min"              # see harness.gates.GATE_TYPES
    why = "where the threshold comes from"
    ...

Every mistake raises :class:`SuiteError` with one line naming the file, the
key and the value.
"""
from __future__ import annotations

import dataclasses
import itertools
import sys
import typing
from dataclasses import dataclass
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from .cases import KINDS, CaseError, case_id, field_names
from .gates import GATE_TYPES, GateError, check_gate_spec

TOP_KEYS = {"name", "kind", "description", "defaults", "cases", "gates"}


class SuiteError(ValueError):
    """A malformed suite file; the message is one line naming file and key."""


@dataclass(frozen=True)
class Gate:
    name: str
    type: str
    why: str
    params: dict


@dataclass(frozen=True)
class Suite:
    name: str
    kind: str
    description: str
    path: str
    cases: tuple
    gates: tuple

    def ids(self) -> list[str]:
        return [case_id(c) for c in self.cases]


def _type_ok(value, typ) -> bool:
    if typ is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if typ is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, typ)


def load_suite(path) -> Suite:
    """Parse and validate a suite file."""
    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise SuiteError(f"{where}: no such suite file")
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise SuiteError(f"{where}: invalid TOML: {exc}") from None
    unknown = set(data) - TOP_KEYS
    if unknown:
        raise SuiteError(f"{where}: unknown top-level key {sorted(unknown)[0]!r} "
                         f"(allowed: {', '.join(sorted(TOP_KEYS))})")
    kind = data.get("kind")
    if kind not in KINDS:
        raise SuiteError(f"{where}: kind = {kind!r}: expected one of {', '.join(KINDS)}")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name or "/" in name:
        raise SuiteError(f"{where}: name = {name!r}: expected a non-empty string without '/'")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise SuiteError(f"{where}: description must be a string")
    cases = _expand_cases(where, KINDS[kind], data.get("defaults", {}), data.get("cases"))
    gates = _gates(where, data.get("gates", []), field_names(kind), kind)
    return Suite(name, kind, description, str(path), tuple(cases), tuple(gates))


def _expand_cases(where, cls, defaults, blocks):
    hints = typing.get_type_hints(cls)
    fields = {f.name: hints[f.name] for f in dataclasses.fields(cls)}
    required = {f.name for f in dataclasses.fields(cls)
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING}
    if not isinstance(defaults, dict):
        raise SuiteError(f"{where}: [defaults] must be a table")
    if not isinstance(blocks, list) or not blocks or not all(isinstance(b, dict) for b in blocks):
        raise SuiteError(f"{where}: needs at least one [[cases]] table")
    cases, seen = [], set()
    for k, block in enumerate(blocks):
        label = f"cases[{k}]"
        merged = {**defaults, **block}
        axes = {}
        for key, value in merged.items():
            if key not in fields:
                raise SuiteError(f"{where}: {label}.{key}: unknown parameter "
                                 f"(known: {', '.join(fields)})")
            values = value if isinstance(value, list) else [value]
            if not values:
                raise SuiteError(f"{where}: {label}.{key} = []: give at least one value")
            for v in values:
                if not _type_ok(v, fields[key]):
                    raise SuiteError(f"{where}: {label}.{key} = {v!r}: expected "
                                     f"{fields[key].__name__}")
            axes[key] = values
        missing = required - set(axes)
        if missing:
            raise SuiteError(f"{where}: {label}: missing required parameter "
                             f"{sorted(missing)[0]!r}")
        keys = list(axes)
        for combo in itertools.product(*(axes[key] for key in keys)):
            params = dict(zip(keys, combo))
            try:
                case = cls(**{key: (float(v) if fields[key] is float else v)
                              for key, v in params.items()})
            except CaseError as exc:
                raise SuiteError(f"{where}: {label}: {exc}") from None
            cid = case_id(case)
            if cid not in seen:
                seen.add(cid)
                cases.append(case)
    return cases


def _gates(where, specs, fields, kind):
    """The suite's [[gates]]; ``fields`` are its kind's case fields, the only
    fields a ``median_over`` can take the median over."""
    if not isinstance(specs, list):
        raise SuiteError(f"{where}: gates must be an array of tables ([[gates]])")
    gates, names = [], set()
    for k, spec in enumerate(specs):
        label = f"gates[{k}]"
        if not isinstance(spec, dict):
            raise SuiteError(f"{where}: {label} must be a table")
        for key in ("name", "type", "why"):
            if not isinstance(spec.get(key), str) or not spec[key].strip():
                raise SuiteError(f"{where}: {label}.{key}: required string missing")
        if spec["name"] in names:
            raise SuiteError(f"{where}: {label}.name = {spec['name']!r}: duplicate gate name")
        names.add(spec["name"])
        if spec["type"] not in GATE_TYPES:
            raise SuiteError(f"{where}: {label}.type = {spec['type']!r}: expected one of "
                             f"{', '.join(GATE_TYPES)}")
        params = {k2: v for k2, v in spec.items() if k2 not in ("name", "type", "why")}
        try:
            check_gate_spec(spec["type"], params)
        except GateError as exc:
            raise SuiteError(f"{where}: {label} ({spec['name']}): {exc}") from None
        unknown = [f for f in params.get("median_over", []) if f not in fields]
        if unknown:
            raise SuiteError(f"{where}: {label} ({spec['name']}): median_over: "
                             f"{unknown[0]!r} is not a case field of kind {kind!r} "
                             f"(fields: {', '.join(fields)})")
        gates.append(Gate(spec["name"], spec["type"], spec["why"], params))
    return gates
