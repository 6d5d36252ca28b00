"""Hostile `virdas analyze` input: mutations of examples/analyze/*.yaml exit 0, 1 or 2, never with a traceback."""

from __future__ import annotations

import contextlib
import io
import json
import tempfile
from pathlib import Path

import yaml
from hypothesis import given
from hypothesis import strategies as st

from _hostile import COUNTS, fuzz_settings, mutated_bytes, mutated_tree
from virdas_ros.cli.main import main

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "analyze"
TEXTS = {path.name: path.read_bytes() for path in sorted(EXAMPLES.glob("*.yaml"))}
DATA = {name: yaml.safe_load(text) for name, text in TEXTS.items()}
KEYS = ("parts", "features", "constraints", "position", "orientation", "part", "point", "axis", "plane",
        "direction", "normal", "type", "a", "b", "name", "offset", "weak", "limits", "rotation", "translation",
        "mate", "align", "insert", "coincident", "point_on_plane", "point_on_line", "line_on_plane", "parallel")


def run_analyze(text: bytes, *options: str) -> tuple[int, str, str]:
    """``virdas analyze`` in-process on a file holding ``text``: (exit code, stdout, stderr)."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzz.yaml"
        path.write_bytes(text)
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(["analyze", str(path), *options])
    return code, out.getvalue(), err.getvalue()


def check_contract(code: int, out: str, err: str, as_json: bool) -> None:
    assert code in (0, 1, 2), (code, err)
    assert "Traceback" not in err and "Traceback" not in out
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("virdas analyze: error: "), err
    elif as_json:
        assert isinstance(json.loads(out), list)  # --json prints only JSON


def dump(data) -> bytes:
    return yaml.safe_dump(data, allow_unicode=True).encode()


@fuzz_settings(300)
@given(st.sampled_from(sorted(DATA)).flatmap(lambda name: mutated_tree(DATA[name], KEYS)), st.booleans())
def test_tree_mutations_of_the_examples(data, as_json: bool) -> None:
    COUNTS["analyze: tree mutations of examples/analyze/*.yaml"] += 1
    options = ("--json",) if as_json else ()
    check_contract(*run_analyze(dump(data), *options), as_json)


@fuzz_settings(150)
@given(st.sampled_from(sorted(TEXTS)).flatmap(lambda name: mutated_bytes(TEXTS[name])), st.booleans())
def test_byte_mutations_of_the_examples(text: bytes, as_json: bool) -> None:
    COUNTS["analyze: byte mutations of examples/analyze/*.yaml"] += 1
    options = ("--json",) if as_json else ()
    check_contract(*run_analyze(text, *options), as_json)


def test_the_examples_themselves_analyze() -> None:
    for name, text in TEXTS.items():
        code, out, err = run_analyze(text)
        assert code == 0, (name, err)
