"""Tests of the experience stiffness table: mass classes, defaults, running mean, persistence."""

import json
import math

import pytest

from virdas_ros.core.errors import InputError, StiffnessError
from virdas_ros.core.experience import ExperienceTable, MassClassScheme, default_table_path


def test_class_index_is_logarithmic_with_four_classes_per_decade() -> None:
    scheme = MassClassScheme()
    assert scheme.class_index(1.0) == 0
    assert scheme.class_index(1.7) == 0
    assert scheme.class_index(1.8) == 1
    assert scheme.class_index(10.0) == 4
    assert scheme.class_index(0.01) == -8
    assert scheme.class_index(0.0099) == -9
    assert scheme.class_mass_kg(0) == pytest.approx(10**0.125)


def test_default_free_stiffness_gives_three_hertz_for_the_class_mass() -> None:
    scheme = MassClassScheme()
    for mass_kg in (0.01, 0.1, 1.0, 10.0):
        row = ExperienceTable(scheme).row(mass_kg)
        frequency_hz = math.sqrt(row.c1_n_per_m / row.mass_kg) / (2 * math.pi)
        assert frequency_hz == pytest.approx(3.0)
        assert row.c2_n_per_m == pytest.approx(4.0 * row.c1_n_per_m)
        inertia = scheme.class_inertia_kg_m2(row.class_index)
        assert math.sqrt(row.cs1_nm_per_rad / inertia) / (2 * math.pi) == pytest.approx(3.0)
        assert (row.n1, row.n2, row.ns1, row.ns2) == (0, 0, 0, 0)
        assert row.mass_kg <= mass_kg * 10**0.25 and row.mass_kg >= mass_kg / 10**0.25


def test_record_force_is_the_papers_running_mean_of_both_columns_together() -> None:
    table = ExperienceTable()
    default = table.row(1.0)
    row = table.record_force(1.0, 100.0, 400.0)
    assert row.c1_n_per_m == pytest.approx((0 * default.c1_n_per_m + 100.0) / 1)
    assert row.c2_n_per_m == pytest.approx(400.0)
    assert (row.n1, row.n2) == (1, 1)
    row = table.record_force(1.2, 200.0, 100.0)  # same class
    assert row.c1_n_per_m == pytest.approx((1 * 100.0 + 200.0) / 2)
    assert row.c2_n_per_m == pytest.approx((1 * 400.0 + 100.0) / 2)
    assert (row.n1, row.n2) == (2, 2)
    row = table.record_force(1.0, 30.0, 60.0)
    assert row.c1_n_per_m == pytest.approx((2 * 150.0 + 30.0) / 3)
    assert row.c2_n_per_m == pytest.approx((2 * 250.0 + 60.0) / 3)
    assert (row.n1, row.n2) == (3, 3)
    # torsion columns untouched by a force update
    assert (row.ns1, row.ns2) == (0, 0)
    assert row.cs1_nm_per_rad == default.cs1_nm_per_rad


def test_record_skips_a_column_whose_stiffness_is_none() -> None:
    table = ExperienceTable()
    default = table.row(0.1)
    row = table.record_force(0.1, 5.0, 0.0)
    assert row.c1_n_per_m == pytest.approx(5.0, rel=1e-12) and row.n1 == 1
    assert (row.c2_n_per_m, row.n2) == (default.c2_n_per_m, 0)
    row = table.record_torque(0.1, 0.0, 0.02)
    assert (row.cs1_nm_per_rad, row.ns1) == (default.cs1_nm_per_rad, 0)
    assert row.cs2_nm_per_rad == pytest.approx(0.02, rel=1e-12) and row.ns2 == 1


def test_record_rejects_negative_or_nan_stiffness() -> None:
    table = ExperienceTable()
    with pytest.raises(StiffnessError, match=r"c1_n_per_m must be finite and >= 0.*-1"):
        table.record_force(1.0, -1.0, 0.0)
    with pytest.raises(StiffnessError, match="cs2_nm_per_rad must be finite"):
        table.record_torque(1.0, 0.0, float("nan"))


@pytest.mark.parametrize("mass_kg", [0.0, -1.0, float("nan"), float("inf"), "heavy"])
def test_bad_mass_is_rejected(mass_kg: object) -> None:
    with pytest.raises(InputError, match="mass_kg must be"):
        ExperienceTable().row(mass_kg)  # type: ignore[arg-type]


def test_save_load_round_trip(tmp_path) -> None:
    table = ExperienceTable(MassClassScheme(classes_per_decade=3))
    table.record_force(0.01, 0.5, 2.0)
    table.record_force(10.0, 900.0, 0.0)
    table.record_torque(10.0, 3.0, 4.0)
    path = tmp_path / "deep" / "table.json"
    table.save(path)
    loaded, warnings = ExperienceTable.load(path)
    assert warnings == ()
    assert loaded == table
    assert loaded.scheme.classes_per_decade == 3
    assert sorted(p.name for p in path.parent.iterdir()) == ["table.json"]  # no temp file left
    document = json.loads(path.read_text())
    assert document["format"] == "virdas-experience-table"
    assert [row["class_index"] for row in document["rows"]] == sorted(row["class_index"] for row in document["rows"])


def test_save_replaces_the_file_atomically(tmp_path) -> None:
    path = tmp_path / "table.json"
    path.write_text("old")
    table = ExperienceTable()
    table.record_force(1.0, 1.0, 1.0)
    table.save(path)
    assert ExperienceTable.load(path).table == table


def test_missing_file_gives_defaults_and_a_warning(tmp_path) -> None:
    path = tmp_path / "nope.json"
    table, warnings = ExperienceTable.load(path)
    assert table.rows == {}
    assert len(warnings) == 1 and "not found" in warnings[0] and str(path) in warnings[0]
    assert table.row(1.0) == MassClassScheme().default_row(0)
    assert not path.exists()


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("{not json", "corrupt"),
        ("[]", "must be a JSON object"),
        ('{"format": "other", "version": 1}', "format must be"),
        ('{"format": "virdas-experience-table", "version": 99}', "version must be 1"),
        ('{"format": "virdas-experience-table", "version": 1, "scheme": {"classes_per_decade": 0}, "rows": []}',
         "scheme' is invalid"),
        ('{"format": "virdas-experience-table", "version": 1, "scheme": {}, "rows": {}}', "'rows' must be a list"),
    ],
)
def test_corrupt_file_gives_defaults_and_a_warning(tmp_path, text: str, reason: str) -> None:
    path = tmp_path / "table.json"
    path.write_text(text)
    table, warnings = ExperienceTable.load(path)
    assert table.rows == {}
    assert len(warnings) == 1
    assert "corrupt" in warnings[0] and reason in warnings[0]
    assert path.read_text() == text  # loading never modifies the file


def _valid_document() -> dict:
    table = ExperienceTable()
    table.record_force(1.0, 10.0, 20.0)
    return table.to_dict()


@pytest.mark.parametrize(
    ("key", "value", "reason"),
    [
        ("c1_n_per_m", -5.0, "c1_n_per_m must be a finite number > 0"),
        ("n2", 1.5, "n2 must be an int >= 0"),
        ("n1", -1, "n1 must be an int >= 0"),
        ("class_index", "zero", "class_index must be an int"),
        ("mass_kg", True, "mass_kg must be a finite number"),
    ],
)
def test_corrupt_row_gives_defaults_and_a_warning(tmp_path, key: str, value: object, reason: str) -> None:
    document = _valid_document()
    document["rows"][0][key] = value
    path = tmp_path / "table.json"
    path.write_text(json.dumps(document))
    table, warnings = ExperienceTable.load(path)
    assert table.rows == {}
    assert reason in warnings[0]


def test_nan_in_file_is_corrupt(tmp_path) -> None:
    path = tmp_path / "table.json"
    path.write_text(json.dumps(_valid_document()).replace("10.0", "NaN", 1))
    table, warnings = ExperienceTable.load(path)
    assert table.rows == {} and "finite number" in warnings[0]


def test_duplicate_class_is_corrupt(tmp_path) -> None:
    document = _valid_document()
    document["rows"].append(dict(document["rows"][0]))
    path = tmp_path / "table.json"
    path.write_text(json.dumps(document))
    assert "appears twice" in ExperienceTable.load(path).warnings[0]


def test_default_table_path_follows_xdg(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    assert default_table_path() == tmp_path / "virdas_ros" / "experience_table.json"
    monkeypatch.delenv("XDG_DATA_HOME")
    assert default_table_path().parts[-3:] == ("share", "virdas_ros", "experience_table.json")
