"""Property: the URDF loaders raise only the package's errors, whatever the file holds.

Random and mutated URDF text (truncated at any point, random bytes, random XML built from
URDF's own tags and attributes, a valid file with an attribute dropped or given a bad value,
an element dropped) goes through :func:`load_robot` (Pinocchio's parser behind the package's
own check) and :func:`write_perturbed_urdf` (yourdfpy). Each call either succeeds or raises a
:class:`TaskspaceFsmcError`; anything else (a bare ValueError, an lxml error, a crash) fails.
Fixed budgets and derandomised search keep the run short and the same on every machine.
"""

from __future__ import annotations

import itertools
import re

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from taskspace_fsmc.errors import TaskspaceFsmcError
from taskspace_fsmc.robots import ROBOTS_DIR, load_robot
from taskspace_fsmc.uncertainty import ModelPerturbation, write_perturbed_urdf

VALID = (ROBOTS_DIR / "two_link" / "two_link.urdf").read_text()
ATTRIBUTES = [m.span(1) for m in re.finditer(r'\w+="([^"]*)"', VALID)]
ELEMENTS = [m.span() for m in re.finditer(r"<(\w+)[^<>]*/>", VALID)]
BUDGET = dict(deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow])
#: examples run per strategy (the test module reports the total it ran)
COUNTS: dict[str, int] = {}
LOADED: dict[str, int] = {}  # of which load_robot succeeded

TAGS = ["robot", "link", "joint", "parent", "child", "origin", "axis", "limit", "inertial",
        "mass", "inertia", "visual", "collision", "geometry", "box", "cylinder", "sphere",
        "mesh", "material", "color", "dynamics", "mimic", "safety_controller"]
KEYS = ["name", "type", "link", "xyz", "rpy", "value", "effort", "velocity", "lower", "upper",
        "ixx", "ixy", "ixz", "iyy", "iyz", "izz", "size", "radius", "length", "filename",
        "rgba", "joint", "k_velocity"]
VALUES = st.one_of(
    st.sampled_from(["a", "b", "c", "revolute", "fixed", "prismatic", "continuous", "nan",
                     "inf", "-1", "0", "1e308", "1 2", "0 0 0", "0 -1 0", "1 0 0 1", "x y z",
                     "", " "]),
    st.text(alphabet=st.characters(blacklist_categories=("Cs",),
                                   blacklist_characters='"<>&\x00'), max_size=12),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)


def xml_element(depth: int = 3):
    attrs = st.dictionaries(st.sampled_from(KEYS), VALUES, max_size=4)
    children = (st.lists(st.deferred(lambda: xml_element(depth - 1)), max_size=4)
                if depth > 0 else st.just([]))
    return st.tuples(st.sampled_from(TAGS), attrs, children).map(_render)


def _render(node) -> str:
    tag, attrs, children = node
    text = " ".join(f'{k}="{v}"' for k, v in attrs.items())
    inner = "".join(children)
    return f"<{tag} {text}>{inner}</{tag}>" if inner else f"<{tag} {text}/>"


RANDOM_ROBOT = st.lists(xml_element(2), max_size=8).map(
    lambda parts: '<robot name="r">' + "".join(parts) + "</robot>")


def _replace_attribute(index: int, value: str) -> str:
    start, end = ATTRIBUTES[index % len(ATTRIBUTES)]
    return VALID[:start] + value + VALID[end:]


def _drop_attribute(index: int) -> str:
    start, end = ATTRIBUTES[index % len(ATTRIBUTES)]
    begin = VALID.rfind(" ", 0, start)  # the space before name="
    return VALID[:begin] + VALID[end + 1:]


def _drop_element(index: int) -> str:
    start, end = ELEMENTS[index % len(ELEMENTS)]
    return VALID[:start] + VALID[end:]


STRATEGIES = {
    "truncated": (st.integers(0, len(VALID)).map(lambda n: VALID[:n].encode()), 150),
    "random bytes": (st.binary(max_size=300), 100),
    "random XML": (xml_element(3).map(str.encode), 100),
    "random robot": (RANDOM_ROBOT.map(str.encode), 150),
    "bad attribute value": (st.builds(_replace_attribute, st.integers(0, 10**6), VALUES)
                            .map(str.encode), 150),
    "attribute dropped": (st.integers(0, 10**6).map(_drop_attribute).map(str.encode), 50),
    "element dropped": (st.integers(0, 10**6).map(_drop_element).map(str.encode), 40),
}


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    yield tmp_path_factory.mktemp("urdf_fuzz")
    total = sum(COUNTS.values())
    print(f"\nURDF property test: {total} examples ({COUNTS}); loaded: {LOADED}")


_names = itertools.count()


def only_package_errors(call) -> bool:
    """True when ``call`` succeeded, False when it raised a TaskspaceFsmcError."""
    try:
        call()
    except TaskspaceFsmcError:
        return False
    return True


@pytest.mark.parametrize("kind", list(STRATEGIES))
def test_loaders_raise_only_package_errors(kind, folder):
    strategy, examples = STRATEGIES[kind]

    @settings(max_examples=examples, **BUDGET)
    @given(data=strategy)
    def check(data: bytes):
        COUNTS[kind] = COUNTS.get(kind, 0) + 1
        path = folder / f"case{next(_names)}.urdf"
        path.write_bytes(data)
        if only_package_errors(lambda: load_robot(path)):
            LOADED[kind] = LOADED.get(kind, 0) + 1
            robot = load_robot(path)
            only_package_errors(robot.task_model)
        only_package_errors(
            lambda: write_perturbed_urdf(path, ModelPerturbation(mass_scale=1.1),
                                         folder / f"{path.stem}_est.urdf"))
        path.unlink()

    check()
    assert COUNTS[kind] >= min(examples, 10)  # the search ran (not filtered away)


def test_the_valid_file_and_each_mutation_site_exist():
    """The mutations above act on real sites of the valid file, which loads."""
    assert len(ATTRIBUTES) > 30 and len(ELEMENTS) > 15
    assert load_robot(ROBOTS_DIR / "two_link" / "two_link.urdf").nq == 2
