"""Arm description: links, hubs, payload and gravity, with validated dict/TOML input and output.

Every invalid value raises :class:`~flexarm_ocp.core.errors.ArmConfigError` with a one-line message
``SOURCE: KEY.PATH = VALUE is not allowed: WHAT IS ALLOWED``.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from ..core.errors import ArmConfigError
from .limits import MAX_ELEMENTS, MAX_LINKS

#: Every numeric value of an arm and every quantity the model derives from a link — ρL, ρL³,
#: ρl³, EI/l³, EI/l, EI/(ρL⁴), EI/(ρl⁴), gρL² and βEI/l³ (l = L/elements) — must lie within
#: 10^±SCALE_DECADES in SI units (zero where a value may be zero), so that the model's
#: floating-point arithmetic neither overflows nor underflows.
SCALE_DECADES = 300

# key -> (kind, unit); kinds: "pos" (> 0), "nonneg" (>= 0), "optpos" (None or > 0), "int" (>= 1)
_LINK_SPEC = {
    "length": ("pos", "m"), "mass_per_length": ("pos", "kg/m"), "EI": ("pos", "N m^2"),
    "elements": ("int", ""), "hub_inertia": ("nonneg", "kg m^2"), "hub_mass": ("nonneg", "kg"),
    "damping": ("nonneg", "s"), "joint_friction": ("nonneg", "N m s/rad"),
    "torque_limit": ("optpos", "N m"),
}
_LINK_KEYS = ("length", "mass_per_length", "EI", "E", "I", "elements", "hub_inertia", "hub_mass",
              "damping", "joint_friction", "torque_limit")
_PAYLOAD_SPEC = {"mass": ("nonneg", "kg"), "inertia": ("nonneg", "kg m^2")}
_ARM_KEYS = ("name", "gravity", "links", "payload")
_EI_RULE = "give either EI, or E and I together"


def _error(message: str) -> ArmConfigError:
    return ArmConfigError(message.replace("\r", " ").replace("\n", " "))


def _fmt(value) -> str:
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        value = int(value)
    elif isinstance(value, numbers.Real) and not isinstance(value, bool):
        value = float(value)
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _where(source: str, path: str, key: str = "") -> str:
    return f"{source}: {'.'.join(p for p in (path, key) if p)}"


def _prefix(source: str, path: str) -> str:
    return f"{source}: {path}:" if path else f"{source}:"


def _bad(source: str, path: str, key: str, value, allowed: str) -> ArmConfigError:
    return _error(f"{_where(source, path, key)} = {_fmt(value)} is not allowed: {allowed}")


def _check(value, kind: str, unit: str, source: str, path: str, key: str):
    """Validate one value of the given kind; return it as ``int``/``float``/``None``."""
    is_int = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if kind == "int":
        if is_int and 1 <= value <= MAX_ELEMENTS:
            return int(value)
        if is_int and value > MAX_ELEMENTS:
            raise _bad(source, path, key, value, f"must be an integer >= 1 and <= {MAX_ELEMENTS} "
                       "(a link's matrices are dense and the model's build time grows like "
                       "elements^2)")
        hint = "" if is_int else f", not a {type(value).__name__}"
        raise _bad(source, path, key, value, f"must be an integer >= 1{hint}")
    if kind == "optpos" and value is None:
        return None
    positive = kind in ("pos", "optpos")
    allowed = f"must be a finite number {'> 0' if positive else '>= 0'} ({unit})"
    if kind == "optpos":
        allowed += " or omitted"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise _bad(source, path, key, value, f"{allowed}, not a {type(value).__name__}")
    try:
        number = float(value)
    except OverflowError:   # an integer beyond the float range
        number = math.inf
    if not math.isfinite(number) or (number <= 0 if positive else number < 0):
        raise _bad(source, path, key, value, allowed)
    if number and abs(math.log10(number)) > SCALE_DECADES:
        raise _bad(source, path, key, value, f"must be {'' if positive else '0 or '}a number "
                   f"between 1e-{SCALE_DECADES} and 1e+{SCALE_DECADES}{f' ({unit})' if unit else ''}")
    return number


#: the derived quantities of a link: name, unit, and exponents of (L, ρ, EI, elements, g, β)
_DERIVED = (
    ("mass ρL", "kg", (1, 1, 0, 0, 0, 0)),
    ("rotary inertia ρL³/3", "kg m^2", (3, 1, 0, 0, 0, 0)),
    ("element inertia ρl³", "kg m^2", (3, 1, 0, -3, 0, 0)),
    ("element stiffness EI/l³", "N/m", (-3, 0, 1, 3, 0, 0)),
    ("element rotary stiffness EI/l", "N m", (-1, 0, 1, 1, 0, 0)),
    ("frequency scale EI/(ρL⁴)", "1/s^2", (-4, -1, 1, 0, 0, 0)),
    ("element frequency scale EI/(ρl⁴)", "1/s^2", (-4, -1, 1, 4, 0, 0)),
    ("gravity moment gρL²", "N m", (2, 1, 0, 0, 1, 0)),
    ("damping βEI/l³", "N s/m", (-3, 0, 1, 3, 0, 1)),
)
_DERIVED_KEYS = ("length", "mass_per_length", "EI", "elements", "gravity", "damping")


def _check_derived(values: Mapping, gravity, source: str, path: str) -> None:
    """Refuse a link whose derived quantities (:data:`SCALE_DECADES`) leave the float range,
    naming the parameter furthest from 1 among those the quantity depends on (``gravity``
    None: the link alone, without its gravity load)."""
    given = dict(values, gravity=gravity)
    logs = {k: math.log10(given[k]) if given.get(k) else None for k in _DERIVED_KEYS}
    for name, unit, powers in _DERIVED:
        used = [k for k, p in zip(_DERIVED_KEYS, powers) if p]
        if any(logs[k] is None for k in used):
            continue   # a zero factor (no gravity, no damping): the quantity is not formed
        exponent = sum(p * logs[k] for k, p in zip(_DERIVED_KEYS, powers) if p)
        if abs(exponent) <= SCALE_DECADES:
            continue
        blame = max((k for k in used if k not in ("elements", "gravity")),
                    key=lambda k: abs(logs[k]))
        others = ", ".join(f"{k} = {_fmt(given[k])}" for k in used if k != blame)
        raise _error(f"{_where(source, path, blame)} = {_fmt(given[blame])} is not allowed: "
                     f"with {others} the link's "
                     f"{name} would be about 1e{exponent:+.0f} {unit}; every quantity the model "
                     f"derives (ρL, ρL³, EI/l³, EI/(ρl⁴), ..., l = L/elements) must lie between "
                     f"1e-{SCALE_DECADES} and 1e+{SCALE_DECADES} in SI units")


def _check_fields(values: Mapping, spec: Mapping, source: str, path: str) -> dict:
    return {k: _check(v, *spec[k], source, path, k) for k, v in values.items() if k in spec}


def _check_keys(values: Mapping, known: Iterable[str], source: str, path: str) -> None:
    known = tuple(known)
    for key in values:
        if key not in known:
            raise _error(f"{_prefix(source, path)} unknown key {key!r}; known keys: {', '.join(known)}")


def _link_from_dict(item, source: str, path: str) -> "Link":
    if not isinstance(item, Mapping):
        raise _error(f"{source}: {path} = {_fmt(item)} is not allowed: must be a table of link keys")
    _check_keys(item, _LINK_KEYS, source, path)
    values = dict(item)
    has_e, has_i = "E" in values, "I" in values
    if "EI" in values and (has_e or has_i):
        given = " and ".join(f"{k} = {_fmt(values[k])}" for k in ("EI", "E", "I") if k in values)
        raise _error(f"{_prefix(source, path)} {given} given together is not allowed: {_EI_RULE}")
    if has_e != has_i:
        lone, other = ("E", "I") if has_e else ("I", "E")
        raise _error(f"{_where(source, path, lone)} = {_fmt(values[lone])} given without {other} "
                     f"is not allowed: {_EI_RULE}")
    for key in ("length", "mass_per_length"):
        if key not in values:
            raise _error(f"{_prefix(source, path)} missing key {key!r}")
    if has_e:
        e_mod = _check(values.pop("E"), "pos", "Pa", source, path, "E")
        i_area = _check(values.pop("I"), "pos", "m^4", source, path, "I")
        values["EI"] = _check(e_mod * i_area, "pos", "N m^2", source, path, "E*I")
    elif "EI" not in values:
        raise _error(f"{_prefix(source, path)} missing key 'EI' ({_EI_RULE})")
    values = _check_fields(values, _LINK_SPEC, source, path)
    _check_derived({"elements": 4, **values}, None, source, path)
    return Link(**values)


@dataclass(frozen=True)
class Link:
    """One flexible link with its joint (hub/motor) and its finite-element discretisation.

    Parameters
    ----------
    length, mass_per_length, EI : float
        Length (m), mass per length (kg/m) and bending stiffness E*I (N m^2); finite, > 0.
    elements : int, optional
        Number of Euler-Bernoulli beam elements, an integer >= 1 (default 4).
    hub_inertia, hub_mass : float, optional
        Rotary inertia (kg m^2, rotating with the link's base) and point mass (kg) of the hub
        at this link's joint; finite, >= 0.
    damping : float, optional
        Stiffness-proportional structural damping beta in s (D = beta K); finite, >= 0.
    joint_friction : float, optional
        Viscous joint friction in N m s/rad; finite, >= 0.
    torque_limit : float or None, optional
        Joint torque bound in N m, finite and > 0; None (default) means unbounded.

    Raises
    ------
    ArmConfigError
        If a value is out of range or of the wrong type. Numeric values are stored as floats,
        ``elements`` as an int.
    """

    length: float
    mass_per_length: float
    EI: float
    elements: int = 4
    hub_inertia: float = 0.0
    hub_mass: float = 0.0
    damping: float = 0.0
    joint_friction: float = 0.0
    torque_limit: float | None = None

    def __post_init__(self):
        for key, value in _check_fields(vars(self), _LINK_SPEC, "Link", "").items():
            object.__setattr__(self, key, value)
        _check_derived(vars(self), None, "Link", "")


@dataclass(frozen=True)
class Payload:
    """Rigid payload at the tip of the last link.

    Parameters
    ----------
    mass, inertia : float, optional
        Mass (kg) and rotary inertia about the tip (kg m^2); finite, >= 0 (default 0).

    Raises
    ------
    ArmConfigError
        If a value is negative, not finite or not a number.
    """

    mass: float = 0.0
    inertia: float = 0.0

    def __post_init__(self):
        for key, value in _check_fields(vars(self), _PAYLOAD_SPEC, "Payload", "").items():
            object.__setattr__(self, key, value)


@dataclass(frozen=True)
class Arm:
    """A planar serial arm of flexible links, base to tip.

    Parameters
    ----------
    links : tuple of Link
        At least one link, base to tip; a list is converted to a tuple.
    payload : Payload, optional
        Tip payload (default: none).
    gravity : float, optional
        Gravitational acceleration in m/s^2 along -Y; finite, >= 0 (default 9.81).
    name : str, optional
        Label for reports and files (default ``"custom"``).

    Raises
    ------
    ArmConfigError
        If a field has the wrong type or value.
    """

    links: tuple[Link, ...]
    payload: Payload = Payload()
    gravity: float = 9.81
    name: str = "custom"

    def __post_init__(self):
        links = self.links
        if not isinstance(links, (list, tuple)) or not links:
            raise _bad("arm", "", "links", links, "must be a non-empty sequence of Link, base to tip")
        for i, link in enumerate(links):
            if not isinstance(link, Link):
                raise _bad("arm", "", f"links[{i}]", link, "must be a Link")
        object.__setattr__(self, "links", tuple(links))
        if not isinstance(self.payload, Payload):
            raise _bad("arm", "", "payload", self.payload, "must be a Payload")
        object.__setattr__(self, "gravity", _check(self.gravity, "nonneg", "m/s^2", "arm", "", "gravity"))
        if len(links) > MAX_LINKS:
            raise _error(f"arm: {len(links)} links are not allowed: at most {MAX_LINKS} (the "
                         "model's build time grows like links^3)")
        for i, link in enumerate(self.links):
            _check_derived(vars(link), self.gravity, "arm", f"links[{i}]")
        if not isinstance(self.name, str):
            raise _bad("arm", "", "name", self.name, "must be a string")

    @property
    def n_links(self) -> int:
        """int: Number of links."""
        return len(self.links)

    @property
    def n_elements(self) -> tuple[int, ...]:
        """tuple of int: Number of finite elements of each link, base to tip."""
        return tuple(link.elements for link in self.links)

    @property
    def torque_limits(self) -> tuple[float | None, ...]:
        """tuple of float or None: Torque bound of each joint in N m (None: unbounded)."""
        return tuple(link.torque_limit for link in self.links)

    def with_elements(self, elements) -> "Arm":
        """Return a validated copy with new element counts.

        Parameters
        ----------
        elements : int or sequence of int
            One count (integer >= 1) for every link, or a sequence of one count per link.
        """
        n = self.n_links
        if isinstance(elements, Iterable) and not isinstance(elements, (str, bytes)):
            counts = list(elements)
            if len(counts) != n:
                raise _bad("arm", "", "elements", counts,
                           f"must be one integer >= 1 for every link, or one per link ({n} values)")
            counts = [_check(c, "int", "", "arm", "", f"elements[{i}]") for i, c in enumerate(counts)]
        else:
            counts = [_check(elements, "int", "", "arm", "", "elements")] * n
        links = tuple(dataclasses.replace(link, elements=c) for link, c in zip(self.links, counts))
        return dataclasses.replace(self, links=links)

    def replace(self, **changes) -> "Arm":
        """Return a validated copy with fields (``links``, ``payload``, ``gravity``, ``name``) changed."""
        _check_keys(changes, [f.name for f in fields(self)], "arm", "replace")
        return dataclasses.replace(self, **changes)

    def with_link(self, index: int, **changes) -> "Arm":
        """Return a validated copy in which fields of one link are changed.

        Parameters
        ----------
        index : int
            Link index, 0 at the base; negative values count from the tip.
        **changes
            New values of :class:`Link` fields, e.g. ``length=0.8``.
        """
        n = self.n_links
        if isinstance(index, bool) or not isinstance(index, numbers.Integral) or not -n <= index < n:
            raise _bad("arm", "", "with_link index", index, f"must be an integer from {-n} to {n - 1}")
        path = f"links[{index % n}]"
        _check_keys(changes, [f.name for f in fields(Link)], "arm", path)
        links = list(self.links)
        values = _check_fields({**vars(links[index]), **changes}, _LINK_SPEC, "arm", path)
        _check_derived(values, None, "arm", path)
        links[index] = Link(**values)
        return dataclasses.replace(self, links=tuple(links))

    @classmethod
    def from_dict(cls, d: Mapping, source: str = "arm") -> "Arm":
        """Build an arm from a dict in the TOML layout, validating every key.

        Parameters
        ----------
        d : Mapping
            Keys ``name``, ``gravity``, ``links`` (list of link tables) and ``payload``.
        source : str, optional
            Prefix of error messages, e.g. the file name.

        Returns
        -------
        Arm

        Raises
        ------
        ArmConfigError
            On the first invalid, missing or unknown key, with a one-line message.
        """
        if not isinstance(d, Mapping):
            raise _error(f"{source}: {_fmt(d)} is not allowed: an arm must be a table with keys "
                         f"{', '.join(_ARM_KEYS)}")
        _check_keys(d, _ARM_KEYS, source, "")
        if "links" not in d:
            raise _error(f"{source}: missing key 'links'")
        raw = d["links"]
        if not isinstance(raw, (list, tuple)) or not raw:
            raise _bad(source, "", "links", raw,
                       "must be a non-empty array of tables ([[links]]), base to tip")
        links = tuple(_link_from_dict(item, source, f"links[{i}]") for i, item in enumerate(raw))
        payload = d.get("payload", {})
        if not isinstance(payload, Mapping):
            raise _bad(source, "", "payload", payload,
                       f"must be a table with keys {', '.join(_PAYLOAD_SPEC)}")
        _check_keys(payload, _PAYLOAD_SPEC, source, "payload")
        payload = Payload(**_check_fields(payload, _PAYLOAD_SPEC, source, "payload"))
        gravity = _check(d.get("gravity", 9.81), "nonneg", "m/s^2", source, "", "gravity")
        if len(links) > MAX_LINKS:
            raise _error(f"{source}: {len(links)} links are not allowed: at most {MAX_LINKS} "
                         "(the model's build time grows like links^3)")
        for i, link in enumerate(links):
            _check_derived(vars(link), gravity, source, f"links[{i}]")
        name = d.get("name", "custom")
        if not isinstance(name, str):
            raise _bad(source, "", "name", name, "must be a string")
        return cls(links=links, payload=payload, gravity=gravity, name=name)

    @classmethod
    def from_toml(cls, path) -> "Arm":
        """Read an arm from a TOML file; error messages start with the path as given.

        Parameters
        ----------
        path : str or os.PathLike
            The file. If it has no ``name`` key, the file's stem is the name.

        Returns
        -------
        Arm

        Raises
        ------
        ArmConfigError
            If the file cannot be read, is not valid TOML, or describes an invalid arm.
        """
        source = os.fspath(path)
        try:
            data = Path(path).read_bytes()
        except FileNotFoundError:
            raise _error(f"{source}: no such file") from None
        except OSError as exc:
            raise _error(f"{source}: cannot read file: {exc.strerror or exc}") from None
        try:
            d = tomllib.loads(data.decode("utf-8"))
        except UnicodeDecodeError:
            raise _error(f"{source}: not valid TOML: file is not UTF-8 text") from None
        except tomllib.TOMLDecodeError as exc:
            raise _error(f"{source}: not valid TOML: {exc}") from None
        d.setdefault("name", Path(path).stem)
        return cls.from_dict(d, source=source)

    def to_dict(self) -> dict:
        """Return the arm as plain Python types in the TOML layout.

        Returns
        -------
        dict
            ``torque_limit`` is omitted when None; ``Arm.from_dict(arm.to_dict()) == arm``.
        """
        links = [{k: v for k, v in vars(link).items() if v is not None} for link in self.links]
        return {"name": self.name, "gravity": self.gravity, "links": links,
                "payload": {"mass": self.payload.mass, "inertia": self.payload.inertia}}

    def to_toml(self) -> str:
        """Return TOML text (with unit comments) that :meth:`from_toml` reads back to an equal arm."""
        units = {k: unit for k, (_, unit) in {**_LINK_SPEC, **_PAYLOAD_SPEC}.items() if unit}
        units["gravity"] = "m/s^2, along -Y"
        d = self.to_dict()

        def line(key, value):
            return f"{key} = {_toml_value(value)}" + (f"  # {units[key]}" if key in units else "")

        out = ["# flexarm_ocp arm description", line("name", d["name"]), line("gravity", d["gravity"])]
        for i, link in enumerate(d["links"]):
            out += ["", f"[[links]]  # link {i + 1}"] + [line(k, v) for k, v in link.items()]
        out += ["", "[payload]"] + [line(k, v) for k, v in d["payload"].items()]
        return "\n".join(out) + "\n"

    def describe(self) -> str:
        """Return a few human-readable lines: name, gravity, links, payload."""
        n = self.n_links
        out = [f"arm {self.name!r}: {n} link{'s' * (n != 1)}, gravity {self.gravity:g} m/s^2 along -Y"]
        for i, k in enumerate(self.links, 1):
            limit = "none" if k.torque_limit is None else f"{k.torque_limit:g} N m"
            out.append(f"  link {i}: L = {k.length:g} m, {k.mass_per_length:g} kg/m, EI = {k.EI:g} N m^2, "
                       f"{k.elements} element{'s' * (k.elements != 1)}, torque limit {limit}")
            out.append(f"          hub {k.hub_inertia:g} kg m^2 and {k.hub_mass:g} kg, "
                       f"damping {k.damping:g} s, joint friction {k.joint_friction:g} N m s/rad")
        out.append(f"  payload: {self.payload.mass:g} kg, {self.payload.inertia:g} kg m^2")
        return "\n".join(out)


def _toml_value(value) -> str:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return repr(value)
    escapes = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}
    return '"' + "".join(escapes.get(c) or (f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F else c)
                         for c in str(value)) + '"'
