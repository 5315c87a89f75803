"""Checking URDF text before Pinocchio parses it, so a bad file is reported with its line.

Pinocchio's parser (urdfdom) prints its diagnosis on the C-level stderr and raises a bare
"does not contain a valid URDF model"; for some mistakes (a mass of "abc", an inertia entry
that is not a number) it prints an error and loads the model anyway, with that value dropped.
:func:`check_urdf` reads the XML with the standard library's expat, records the line of every
element and checks what urdfdom reads: names, joint types, parent and child links that exist,
one tree with one root, and the numbers (finite, the right count, masses >= 0). Every failure
is a :class:`~taskspace_fsmc.errors.UrdfError` that names the file, the line, the element,
the bad value and what is allowed. It refuses only what Pinocchio refuses (or loads with a
part dropped) and what gives wrong physics: a link inertia that no body can have (not
positive semi-definite, or principal moments that break the triangle inequality
I1 + I2 >= I3) is a :class:`~taskspace_fsmc.errors.NonPhysicalInertiaError` unless the
caller opts in (``allow_nonphysical_inertia``). An empty material name (``<material
name="">``) is accepted, as urdfdom accepts it; a missing one is not.

:func:`capture_native_stderr` collects what native code writes on file descriptor 2 during a
call, so the parser's own words can go into the error message instead of onto the terminal.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
import threading
import xml.parsers.expat
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from taskspace_fsmc.errors import InputTooLargeError, NonPhysicalInertiaError, UrdfError

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
#: joint types whose <limit> urdfdom requires (with effort and velocity)
LIMITED_TYPES = ("revolute", "prismatic")
#: fd 2 is one per process: two threads redirecting it at once would restore it wrongly
_STDERR_LOCK = threading.Lock()
#: XML nested deeper than this is refused (a URDF nests 5 levels: robot, link, visual,
#: geometry, mesh); the limit keeps every walk of the tree far from Python's recursion limit
MAX_DEPTH = 64
#: the heaviest link accepted (kg): beyond it the dynamics overflow long before anything
#: physical is modelled (a mass of 1e300 turns the inertia matrix into infinities)
MAX_LINK_MASS_KG = 1e9
_INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
#: relative slack of the inertia checks (of the trace): rounding in a file is not an error
INERTIA_RTOL = 1e-6
_SHAPES = {"box": (("size", 3),), "cylinder": (("radius", 1), ("length", 1)),
           "sphere": (("radius", 1),), "capsule": (("radius", 1), ("length", 1)), "mesh": ()}


@dataclass
class Element:
    """One XML element with the line it starts on."""

    tag: str
    attrib: dict[str, str]
    line: int
    children: list[Element] = field(default_factory=list)

    def find(self, tag: str) -> Element | None:
        return next((c for c in self.children if c.tag == tag), None)

    def findall(self, tag: str) -> list[Element]:
        return [c for c in self.children if c.tag == tag]


def parse_xml(data: bytes, source: str) -> Element:
    """The element tree of ``data``; :class:`UrdfError` with line and column if not XML."""
    parser = xml.parsers.expat.ParserCreate()
    root: list[Element] = []
    stack: list[Element] = []

    def start(tag, attrib):
        if len(stack) >= MAX_DEPTH:
            raise InputTooLargeError(
                f"cannot parse URDF {source}: line {parser.CurrentLineNumber}: elements nest "
                f"deeper than {MAX_DEPTH} levels; a URDF nests about 5")
        el = Element(tag, dict(attrib), parser.CurrentLineNumber)
        (stack[-1].children if stack else root).append(el)
        stack.append(el)

    def end(_tag):
        stack.pop()

    def doctype(name, *_args):
        raise UrdfError(f"cannot parse URDF {source}: line {parser.CurrentLineNumber}: a "
                        f"<!DOCTYPE {name}> declaration is not allowed in a URDF (entities "
                        "are not expanded); remove it")

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.StartDoctypeDeclHandler = doctype
    try:
        parser.Parse(data, True)
    except (UrdfError, InputTooLargeError):
        raise
    except xml.parsers.expat.ExpatError as exc:
        raise UrdfError(
            f"cannot parse URDF {source}: line {exc.lineno}, column {exc.offset + 1}: "
            f"{xml.parsers.expat.ErrorString(exc.code)}; a URDF must be well-formed XML "
            "with one <robot> element") from None
    except (ValueError, UnicodeError) as exc:  # e.g. an encoding expat does not know
        raise UrdfError(f"cannot parse URDF {source}: {exc}; a URDF must be UTF-8 XML") from None
    if not root:
        raise UrdfError(f"cannot parse URDF {source}: the file holds no XML element; a URDF "
                        "has one <robot> element")
    return root[0]


@dataclass(frozen=True)
class Mimic:
    """A <mimic> joint: ``joint`` = multiplier * ``follows`` + offset (rad or m)."""

    joint: str
    follows: str
    multiplier: float
    offset: float


class _Checker:
    def __init__(self, source: str, allow_nonphysical_inertia: bool = False):
        self.source = source
        self.allow_nonphysical_inertia = allow_nonphysical_inertia

    def fail(self, el: Element, what: str) -> UrdfError:
        return UrdfError(f"invalid URDF {self.source}: line {el.line}: {what}")

    def name(self, el: Element, owner: str = "") -> str:
        name = el.attrib.get("name", "").strip()
        if not name:
            raise self.fail(el, f"<{el.tag}>{owner} has no name attribute; every <{el.tag}> "
                                "needs a non-empty, unique name")
        return name

    def required_number(self, el: Element, key: str, where: str) -> float:
        """The one number of attribute ``key`` (raises the located error when missing)."""
        found = self.numbers(el, key, 1, where, required=True)
        assert found is not None  # required=True raises instead of returning None
        return found[0]

    def numbers(self, el: Element, key: str, count: int | None, where: str,
                required: bool = False, minimum: float | None = None) -> list[float] | None:
        if key not in el.attrib:
            if required:
                raise self.fail(el, f"{where} <{el.tag}> has no {key} attribute; it is required"
                                    f" ({'a number' if count == 1 else f'{count} numbers'})")
            return None
        text = el.attrib[key]
        parts = text.split()
        try:
            values = [float(p) for p in parts]
        except ValueError:
            values = None
        allowed = ("one finite number" if count == 1 else
                   f"{count} finite numbers separated by spaces" if count else
                   "finite numbers separated by spaces")
        if values is None or (count is not None and len(values) != count) or not values:
            raise self.fail(el, f"{where} <{el.tag} {key}={text!r}> is not allowed: "
                                f"expected {allowed}")
        if not all(math.isfinite(v) for v in values):
            raise self.fail(el, f"{where} <{el.tag} {key}={text!r}> is not finite; "
                                f"expected {allowed}")
        if minimum is not None and min(values) < minimum:
            raise self.fail(el, f"{where} <{el.tag} {key}={text!r}> is negative; it must be "
                                f">= {minimum:g}")
        return values

    def origin(self, parent: Element, where: str) -> None:
        el = parent.find("origin")
        if el is not None:
            self.numbers(el, "xyz", 3, where)
            self.numbers(el, "rpy", 3, where)

    def geometry(self, parent: Element, where: str) -> None:
        geo = parent.find("geometry")
        if geo is None:
            raise self.fail(parent, f"{where} has no <geometry>; give it one of "
                                    f"{', '.join(_SHAPES)}")
        if not geo.children or geo.children[0].tag not in _SHAPES:
            found = f"<{geo.children[0].tag}>" if geo.children else "nothing"
            raise self.fail(geo, f"{where} <geometry> holds {found}; allowed shapes: "
                                 f"{', '.join(_SHAPES)}")
        material = parent.find("material")
        if material is not None and "name" not in material.attrib:
            raise self.fail(material, f"{where} <material> has no name attribute; a material "
                                      'needs one (name="" is accepted)')
        for child in geo.children[:1]:
            for key, count in _SHAPES[child.tag]:
                self.numbers(child, key, count, where, required=True, minimum=0.0)
            if child.tag == "mesh":
                self.numbers(child, "scale", 3, where)
                if not child.attrib.get("filename", "").strip():
                    raise self.fail(child, f"{where} <mesh> has no filename; it needs one "
                                           "(a path or package:// URI)")

    def link(self, el: Element) -> str:
        name = self.name(el)
        where = f"link {name!r}"
        inertial = el.find("inertial")
        if inertial is not None:
            self.origin(inertial, where)
            mass = inertial.find("mass")
            if mass is None:
                raise self.fail(inertial, f"{where} <inertial> has no <mass value=...>; an "
                                          "inertial needs a mass (kg, >= 0)")
            value = self.numbers(mass, "value", 1, where, required=True, minimum=0.0)
            assert value is not None  # required=True raises instead
            if value[0] > MAX_LINK_MASS_KG:
                raise self.fail(mass, f"{where} <mass value={mass.attrib['value']!r}> is above "
                                      f"the limit of {MAX_LINK_MASS_KG:g} kg per link")
            inertia = inertial.find("inertia")
            if inertia is None:
                raise self.fail(inertial, f"{where} <inertial> has no <inertia ixx=... izz=...>;"
                                          " an inertial needs both <mass> and <inertia>")
            values = [self.required_number(inertia, key, where) for key in _INERTIA_KEYS]
            if not self.allow_nonphysical_inertia:
                self.inertia(inertia, where, values)
        for kind in ("visual", "collision"):
            for item in el.findall(kind):
                self.origin(item, f"{where} <{kind}>")
                self.geometry(item, f"{where} <{kind}>")
        return name

    def inertia(self, el: Element, where: str, values: list[float]) -> None:
        """Refuse an inertia no rigid body has (the principal moments, about the centre)."""
        ixx, ixy, ixz, iyy, iyz, izz = values
        moments = np.linalg.eigvalsh(np.array([[ixx, ixy, ixz], [ixy, iyy, iyz],
                                               [ixz, iyz, izz]]))
        # the largest moment, not their sum: a sum of moments near 1e308 overflows
        slack = INERTIA_RTOL * max(float(np.max(np.abs(moments))), 1e-300)
        problem = None
        if moments[0] < -slack:
            problem = "is not positive semi-definite"
        elif moments[0] + moments[1] < moments[2] - slack:
            problem = ("breaks the triangle inequality I1 + I2 >= I3 of the principal "
                       "moments")
        if problem is not None:
            shown = ", ".join(f"{m:.4g}" for m in moments)
            raise NonPhysicalInertiaError(
                f"invalid URDF {self.source}: line {el.line}: {where} <inertia> {problem} "
                f"(principal moments {shown} kg m^2): no rigid body has this inertia, so the "
                "dynamics would be wrong; fix the link's inertia, or opt in with "
                "allow_nonphysical_inertia=True (command line: --allow-nonphysical-inertia)")

    def joint(self, el: Element, links: set[str]) -> tuple[str, str, str]:
        name = self.name(el)
        where = f"joint {name!r}"
        kind = el.attrib.get("type", "")
        if kind not in JOINT_TYPES:
            raise self.fail(el, f"{where} has type {kind!r}; allowed: {', '.join(JOINT_TYPES)}")
        ends = []
        for role in ("parent", "child"):
            item = el.find(role)
            link = item.attrib.get("link", "").strip() if item is not None else ""
            if not link:
                raise self.fail(item or el, f"{where} has no <{role} link=...>; a joint needs "
                                            "a parent and a child link")
            if link not in links:
                assert item is not None  # a link name came from it
                raise self.fail(item, f"{where}: {role} link {link!r} is not defined; links "
                                      f"that exist: {', '.join(sorted(links))}")
            ends.append(link)
        self.origin(el, where)
        axis = el.find("axis")
        if axis is not None:
            xyz = self.numbers(axis, "xyz", 3, where)
            if xyz is not None and kind not in ("fixed", "floating") and math.hypot(*xyz) == 0:
                raise self.fail(axis, f"{where} <axis xyz={axis.attrib['xyz']!r}> is zero; the "
                                      "axis must be a non-zero vector")
        limit = el.find("limit")
        if limit is None and kind in LIMITED_TYPES:
            raise self.fail(el, f"{where} is {kind} but has no <limit>; {kind} joints need "
                                "<limit effort=... velocity=...> (lower and upper optional)")
        if limit is not None:
            needed = kind in LIMITED_TYPES
            for key in ("effort", "velocity"):
                self.numbers(limit, key, 1, where, required=needed)
            lower, upper = (self.numbers(limit, key, 1, where) for key in ("lower", "upper"))
            if lower is not None and upper is not None and lower[0] > upper[0]:
                raise self.fail(limit, f"{where} <limit lower={lower[0]:g} upper={upper[0]:g}>: "
                                       "lower must not exceed upper")
        mimic = el.find("mimic")
        if mimic is not None and not mimic.attrib.get("joint", "").strip():
            raise self.fail(mimic, f"{where} <mimic> has no joint attribute; name the joint it "
                                   "follows")
        for tag, keys in (("dynamics", ("damping", "friction")),
                          ("calibration", ("rising", "falling")),
                          ("mimic", ("multiplier", "offset")),
                          ("safety_controller", ("soft_lower_limit", "soft_upper_limit",
                                                 "k_position", "k_velocity"))):
            item = el.find(tag)
            if item is None:
                continue
            for key in keys:
                self.numbers(item, key, 1, where)
        return name, ends[0], ends[1]


def check_urdf(data: bytes, source: str, allow_nonphysical_inertia: bool = False) -> Element:
    """Parse and check URDF text; return its <robot> element or raise :class:`UrdfError`.

    ``allow_nonphysical_inertia`` lets inertias through that no rigid body has (see the
    module text); everything else is checked as always.
    """
    root = parse_xml(data, source)
    check = _Checker(source, allow_nonphysical_inertia)
    if root.tag != "robot":
        raise check.fail(root, f"the root element is <{root.tag}>; a URDF's root must be "
                               "<robot name=...>")
    if not root.attrib.get("name", "").strip():
        raise check.fail(root, "<robot> has no name attribute; give the robot a name")
    macro = _first_xacro(root)
    if macro is not None:
        raise check.fail(macro, f"<{macro.tag}> is a xacro macro; expand the file to plain URDF "
                                "first (xacro model.urdf.xacro > model.urdf)")
    links: dict[str, Element] = {}
    for el in root.findall("link"):
        name = check.link(el)
        if name in links:
            raise check.fail(el, f"link {name!r} is defined twice (first on line "
                                 f"{links[name].line}); link names must be unique")
        links[name] = el
    if not links:
        raise check.fail(root, "<robot> has no <link>; a URDF needs at least one link")
    for el in root.findall("material"):
        if "name" not in el.attrib:
            raise check.fail(el, '<material> has no name attribute; a material needs one '
                                 '(name="" is accepted)')
        color = el.find("color")
        if color is not None:
            check.numbers(color, "rgba", 4, f"material {el.attrib.get('name', '')!r}")
    from taskspace_fsmc.resources import MAX_JOINTS

    moving = [el for el in root.findall("joint") if el.attrib.get("type") != "fixed"]
    if len(moving) > MAX_JOINTS:
        raise InputTooLargeError(
            f"URDF {source} has {len(moving)} moving joints (the {MAX_JOINTS + 1}th on line "
            f"{moving[MAX_JOINTS].line}), more than the limit of {MAX_JOINTS}; the model's "
            f"memory grows with the cube of its joint count")
    parent_of: dict[str, str] = {}
    children: dict[str, list[str]] = {}
    joints: dict[str, Element] = {}
    for el in root.findall("joint"):
        name, parent, child = check.joint(el, set(links))
        if name in joints:
            raise check.fail(el, f"joint {name!r} is defined twice (first on line "
                                 f"{joints[name].line}); joint names must be unique")
        joints[name] = el
        if child in parent_of:
            raise check.fail(el, f"joint {name!r}: link {child!r} already has the parent joint "
                                 f"{parent_of[child]!r}; each link may have one parent joint")
        parent_of[child] = name
        children.setdefault(parent, []).append(child)
    roots = [n for n in links if n not in parent_of]
    if len(roots) != 1:
        where = root if not roots else links[roots[1]]
        raise check.fail(where, f"the links form {len(roots) or 'no'} root(s) "
                                f"({', '.join(roots) or 'every link has a parent: a cycle'}); "
                                "a URDF must be one tree with exactly one root link")
    reached, todo = set(), [roots[0]]
    while todo:
        n = todo.pop()
        reached.add(n)
        todo.extend(c for c in children.get(n, []) if c not in reached)
    cut = [n for n in links if n not in reached]
    if cut:
        raise check.fail(links[cut[0]], f"links {', '.join(cut)} form a cycle not connected "
                                        f"to the root link {roots[0]!r}; a URDF must be a tree")
    return root


def mimic_joints(root: Element) -> dict[str, Mimic]:
    """The <mimic> joints of a checked URDF, by name."""
    out = {}
    for el in root.findall("joint"):
        mimic = el.find("mimic")
        if mimic is None or el.attrib.get("type") == "fixed":
            continue
        name = el.attrib["name"].strip()
        out[name] = Mimic(name, mimic.attrib["joint"].strip(),
                          float(mimic.attrib.get("multiplier", 1.0)),
                          float(mimic.attrib.get("offset", 0.0)))
    return out


def locate(root: Element, message: str) -> str:
    """"line N: " for the last link or joint a parser message names ("Link [tip]"), else ""."""
    import re

    named = re.findall(r"\b(link|joint)\s*\[\s*([^\]]*?)\s*\]", message, flags=re.IGNORECASE)
    for kind, name in reversed(named):
        for el in root.findall(kind.lower()):
            if el.attrib.get("name", "").strip() == name:
                return f"line {el.line}: "
    return ""


def _first_xacro(el: Element) -> Element | None:
    if el.tag.startswith("xacro:"):
        return el
    return next((x for c in el.children if (x := _first_xacro(c)) is not None), None)


@contextlib.contextmanager
def capture_native_stderr() -> Iterator[list[str]]:
    """Collect what is written on file descriptor 2 inside the block (native code included).

    Yields a list that holds the captured text once the block ends. Falls back to capturing
    nothing when fd 2 cannot be duplicated (e.g. no stderr at all).
    """
    out: list[str] = []
    with _STDERR_LOCK:
        try:
            sys.stderr.flush()
            saved = os.dup(2)
        except (OSError, ValueError, AttributeError):
            yield out
            return
        yield from _redirected(saved, out)


def _redirected(saved: int, out: list[str]) -> Iterator[list[str]]:
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield out
        finally:
            with contextlib.suppress(OSError, ValueError, AttributeError):
                sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            out.append(tmp.read().decode("utf-8", "replace"))
