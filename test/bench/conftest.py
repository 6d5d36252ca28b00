"""The bench scripts, loaded as modules for their helper tests (they are scripts, not a package)."""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


def load_bench_script(name: str) -> Iterator[ModuleType]:
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is built
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.modules.pop(spec.name, None)


@pytest.fixture(scope="module")
def gl():
    yield from load_bench_script("graph_latency")


@pytest.fixture(scope="module")
def soak():
    yield from load_bench_script("soak")


@pytest.fixture(scope="module")
def rediscovery():
    yield from load_bench_script("rediscovery")


@pytest.fixture(scope="module")
def publication_counts():
    yield from load_bench_script("publication_counts")
