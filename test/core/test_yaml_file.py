"""YAML files read with errors that name the file and say what it is."""

import pytest

from virdas_ros.core.errors import SceneError
from virdas_ros.core.yaml_file import read_yaml_file


def test_a_mapping_is_read(tmp_path):
    path = tmp_path / "a.yaml"
    path.write_text("parts: [peg, block]\n", encoding="utf-8")
    assert read_yaml_file(path) == {"parts": ["peg", "block"]}


def test_a_missing_file_is_named_with_what_it_is(tmp_path):
    with pytest.raises(SceneError, match=r"absent\.yaml: no such scene file$"):
        read_yaml_file(tmp_path / "absent.yaml", "scene file")


def test_malformed_yaml_gives_line_and_column(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("a: [1, 2\nb: 3\n", encoding="utf-8")
    with pytest.raises(SceneError, match=r"bad\.yaml: malformed YAML at line \d+, column \d+: "):
        read_yaml_file(path)


def test_a_file_that_is_not_text_is_refused(tmp_path):
    path = tmp_path / "binary.yaml"
    path.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(SceneError, match=r"binary\.yaml: cannot read the file: "):
        read_yaml_file(path)
