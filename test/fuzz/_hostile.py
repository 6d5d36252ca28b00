"""Hostile-input strategies shared by the fuzz tests (tree and byte mutations), and a count of the inputs tried.

Every fuzz test runs derandomized (the same examples on every run and every machine) with a
bounded example count, and adds the inputs it tried to ``COUNTS``; test/fuzz/conftest.py prints
the counts at the end of the session (they are quoted in docs/reliability.md).
"""

from __future__ import annotations

import copy
import math
import os
from collections import Counter
from collections.abc import Iterator

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

COUNTS: Counter[str] = Counter()


# VIRDAS_FUZZ_SCALE=20 multiplies every example count, for a longer hunt outside CI.
SCALE = float(os.environ.get("VIRDAS_FUZZ_SCALE", "1"))


def fuzz_settings(max_examples: int) -> settings:
    """Reproducible and bounded: derandomized, no example database, no deadline (CI machines vary)."""
    return settings(
        max_examples=max(1, int(max_examples * SCALE)), derandomize=True, database=None, deadline=None, print_blob=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                               HealthCheck.filter_too_much, HealthCheck.data_too_large],
    )


# Values that break naive validation: non-finite and huge numbers (10**400 overflows float()),
# wrong types, empty containers, strings that look like numbers.
HOSTILE_SCALARS = [
    math.nan, math.inf, -math.inf, 0, 0.0, -0.0, -1, 1e-320, 1e308, -1e308, 10**400, -(10**400), 2**63, 2**64,
    "", "x", "nan", "1e3", "mm", None, True, False, [], {}, [None], [math.nan, 0, 0], [0, 0, 0], [0, 0, 0, 0],
    [1e308, 1e308, 1e308], ["a", "b", "c"], [[0, 0, 0]], {"x": 1}, "world", "meshes/../../etc/passwd.stl",
    "meshes/missing.obj", "\x00", "\u202e", "a" * 300,
]

scalars = st.one_of(
    st.sampled_from(HOSTILE_SCALARS).map(copy.deepcopy),  # a fresh copy: mutations must not touch the list
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.text(max_size=12),
    st.booleans(),
    st.none(),
)


def yaml_values(keys: tuple[str, ...] = ()) -> st.SearchStrategy:
    """Nested YAML-representable values; mapping keys drawn mostly from ``keys`` (the schema's names)."""
    key = st.one_of(st.sampled_from(keys), st.text(max_size=8)) if keys else st.text(max_size=8)
    return st.recursive(
        scalars,
        lambda children: st.one_of(
            st.lists(children, max_size=5),
            st.dictionaries(key, children, max_size=6),
        ),
        max_leaves=25,
    )


def tree_paths(tree, prefix: tuple = ()) -> Iterator[tuple]:
    """Every path (tuple of keys and indices) into a nested dict/list, the root () included."""
    yield prefix
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from tree_paths(v, prefix + (k,))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield from tree_paths(v, prefix + (i,))


def _get(tree, path: tuple):
    for step in path:
        tree = tree[step]
    return tree


@st.composite
def mutated_tree(draw, tree, keys: tuple[str, ...] = (), max_mutations: int = 3):
    """A deep copy of ``tree`` with 1..max_mutations edits: replace, delete, add a key, duplicate, wrap."""
    tree = copy.deepcopy(tree)
    for _ in range(draw(st.integers(1, max_mutations))):
        paths = list(tree_paths(tree))
        path = draw(st.sampled_from(paths))
        operation = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add_key", "duplicate", "wrap"]))
        if operation == "replace" or not path:
            value = draw(yaml_values(keys))
            if not path:
                tree = value
                continue
            _get(tree, path[:-1])[path[-1]] = value
            continue
        parent, last = _get(tree, path[:-1]), path[-1]
        if operation == "delete":
            del parent[last]
        elif operation == "add_key":
            target = parent[last]
            if isinstance(target, dict):
                target[draw(st.one_of(st.sampled_from(keys or ("x",)), st.text(max_size=6)))] = draw(yaml_values(keys))
            elif isinstance(target, list):
                target.insert(draw(st.integers(0, len(target))), draw(yaml_values(keys)))
            else:
                parent[last] = draw(yaml_values(keys))
        elif operation == "duplicate":
            if isinstance(parent, list):
                parent.insert(last, copy.deepcopy(parent[last]))
            else:
                parent[draw(st.text(max_size=6))] = copy.deepcopy(parent[last])
        else:  # wrap: the right value inside a list or a mapping
            parent[last] = draw(st.sampled_from([[parent[last]], {"value": parent[last]}]))
    return tree


@st.composite
def mutated_bytes(draw, data: bytes, aim: tuple[int, ...] = (), max_edits: int = 4) -> bytes:
    """``data`` with 1..max_edits byte edits (flip, overwrite, insert garbage, delete) and maybe truncated.

    ``aim``: offsets worth hitting (record boundaries), chosen half of the time instead of a
    uniform position, so that length fields, opcodes and ids get damaged and not only payloads.
    """
    buffer = bytearray(data)

    def position(allow_end: bool = False) -> int:
        upper = len(buffer) if allow_end else max(len(buffer) - 1, 0)
        if aim and draw(st.booleans()):
            return min(draw(st.sampled_from(aim)) + draw(st.integers(0, 24)), upper)
        return draw(st.integers(0, upper))

    for _ in range(draw(st.integers(1, max_edits))):
        if not buffer:
            break
        operation = draw(st.sampled_from(["flip", "flip", "overwrite", "insert", "delete", "truncate"]))
        at = position()
        if operation == "flip":
            buffer[at] ^= 1 << draw(st.integers(0, 7))
        elif operation == "overwrite":
            garbage = draw(st.binary(min_size=1, max_size=16))
            buffer[at:at + len(garbage)] = garbage
        elif operation == "insert":
            buffer[at:at] = draw(st.binary(min_size=1, max_size=64))
        elif operation == "delete":
            del buffer[at:at + draw(st.integers(1, 64))]
        else:
            del buffer[position(allow_end=True):]
    return bytes(buffer)
