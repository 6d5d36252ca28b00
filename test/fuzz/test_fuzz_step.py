"""Hostile STEP files: byte mutations of an OCP-made assembly give parts or a one-line CadError, nothing else."""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from _hostile import COUNTS, fuzz_settings, mutated_bytes
from virdas_ros.cad import shapes
from virdas_ros.cad.importer import ImportSettings, analyze_step
from virdas_ros.cad.occ import write_step
from virdas_ros.core.errors import CadError

SCRATCH = Path(tempfile.mkdtemp(prefix="virdas-step-fuzz-"))
_peg2world = np.eye(4)
_peg2world[:3, 3] = (50.0, 0.0, 15.0)
SEED = write_step(SCRATCH / "seed.step", [
    ("block", shapes.block_with_hole((60.0, 60.0, 20.0), 5.2, 10.0), np.eye(4), None),
    ("peg", shapes.cylinder(5.0, 30.0, (0.0, 0.0, -15.0)), _peg2world, 7850.0)]).read_bytes()
# Entity starts (#n = ...) and numbers: where a damaged byte breaks references and geometry.
AIM = tuple(m.start() for m in re.finditer(rb"#\d+ =|[-\d.]+E?[-+]?\d*[,)]", SEED))[::7]
TEXT_EDITS = st.sampled_from([
    (rb"CARTESIAN_POINT\('',\(([^,]+),", rb"CARTESIAN_POINT('',(1.E400,"),
    (rb"DIRECTION\('',\(", rb"DIRECTION('',(0.,0.,"),
    (rb"ADVANCED_FACE", rb"FACE_SURFACE"),
    (rb"CLOSED_SHELL", rb"OPEN_SHELL"),
    (rb"MANIFOLD_SOLID_BREP", rb"BREP_WITH_VOIDS"),
    (rb"#(\d+)\)", rb"#99999)"),
    (rb"\.T\.", rb".F."),
])


def import_or_cad_error(data: bytes) -> None:
    """The contract: parts, or a CadError whose one-line message starts with the file's name."""
    with tempfile.NamedTemporaryFile(suffix=".step", dir=SCRATCH, delete=False) as handle:
        handle.write(data)
    path = Path(handle.name)
    try:
        parts = analyze_step(path, ImportSettings(sectors=4))
        assert parts and all(p.mass_kg > 0 for p in parts)
    except CadError as error:
        text = str(error)
        assert text.startswith(f"{path}: ") and "\n" not in text, text
    finally:
        path.unlink()


@fuzz_settings(30)
@given(mutated_bytes(SEED, AIM))
def test_byte_mutations_of_a_step_assembly_give_parts_or_a_cad_error(data) -> None:
    COUNTS["step: byte mutations of an assembly"] += 1
    import_or_cad_error(data)


@fuzz_settings(20)
@given(TEXT_EDITS, st.integers(1, 6))
def test_entity_edits_of_a_step_assembly_give_parts_or_a_cad_error(edit, count) -> None:
    COUNTS["step: entity edits of an assembly"] += 1
    pattern, replacement = edit
    import_or_cad_error(re.sub(pattern, replacement, SEED, count=count))
