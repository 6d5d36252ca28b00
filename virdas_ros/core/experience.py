"""Experience stiffness table by discrete mass class, with the paper's running-mean update and a JSON file."""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

from virdas_ros.core.errors import InputError, StiffnessError

TABLE_FORMAT = "virdas-experience-table"
TABLE_VERSION = 1


def default_table_path() -> Path:
    """Suggested location of the experience table: ``$XDG_DATA_HOME/virdas_ros/experience_table.json``.

    Falls back to ``~/.local/share`` when ``XDG_DATA_HOME`` is unset, so experience
    outlives a session and a workspace.
    """
    data_home = os.environ.get("XDG_DATA_HOME") or os.path.join(os.path.expanduser("~"), ".local", "share")
    return Path(data_home) / "virdas_ros" / "experience_table.json"


def _check_mass_kg(mass_kg: float) -> float:
    try:
        mass = float(mass_kg)
    except (TypeError, ValueError) as exc:
        raise InputError(f"mass_kg must be a number, got {mass_kg!r}") from exc
    if not math.isfinite(mass) or mass <= 0.0:
        raise InputError(f"mass_kg must be finite and > 0, got {mass!r}")
    return mass


@dataclass(frozen=True)
class MassClassScheme:
    """How a mass maps to a discrete mass class and which stiffnesses a new class starts with.

    Classes are logarithmic in mass: ``class_index = floor(classes_per_decade * log10(m / 1 kg))``,
    so with the default 4 classes per decade class 0 holds [1, 1.78) kg, class -8 holds
    [10, 17.8) g. A class is represented by the geometric centre of its interval,
    ``m_i = 10 ** ((i + 0.5) / classes_per_decade)`` kg.

    Default stiffnesses of class i (used while a column has never been updated):

    - free space, force: ``C1 = m_i * (2 pi f_free)^2`` (a free part of the class mass then
      follows the hand like a spring-mass system of natural frequency ``f_free``, 3 Hz);
    - constrained space, force: ``C2 = m_i * (2 pi f_constrained)^2`` (6 Hz: four times C1,
      because joints, friction and contacts resist);
    - torsion, free and constrained: ``Cs = I_i * (2 pi f)^2`` with the same frequencies and
      ``I_i = 0.4 m_i R_i^2`` the inertia of a solid sphere of the class mass and
      ``reference_density_kg_per_m3`` (aluminium, 2700 kg/m^3).
    """

    classes_per_decade: int = 4
    free_natural_frequency_hz: float = 3.0
    constrained_natural_frequency_hz: float = 6.0
    reference_density_kg_per_m3: float = 2700.0

    def __post_init__(self) -> None:
        if not isinstance(self.classes_per_decade, int) or self.classes_per_decade < 1:
            raise InputError(f"classes_per_decade must be an int >= 1, got {self.classes_per_decade!r}")
        for name in ("free_natural_frequency_hz", "constrained_natural_frequency_hz", "reference_density_kg_per_m3"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0.0:
                raise InputError(f"{name} must be finite and > 0, got {value!r}")

    def class_index(self, mass_kg: float) -> int:
        """Index of the mass class holding ``mass_kg`` (kg, > 0)."""
        mass = _check_mass_kg(mass_kg)
        # The small epsilon keeps exact class edges (1 kg, 10 g) in the class they start.
        return math.floor(self.classes_per_decade * math.log10(mass) + 1e-9)

    def class_mass_kg(self, class_index: int) -> float:
        """Representative mass (kg) of a class: the geometric centre of its interval."""
        return 10.0 ** ((class_index + 0.5) / self.classes_per_decade)

    def class_inertia_kg_m2(self, class_index: int) -> float:
        """Representative moment of inertia (kg m^2): a solid sphere of the class mass and reference density."""
        mass = self.class_mass_kg(class_index)
        radius_m = (3.0 * mass / (4.0 * math.pi * self.reference_density_kg_per_m3)) ** (1.0 / 3.0)
        return 0.4 * mass * radius_m**2

    def default_row(self, class_index: int) -> ExperienceRow:
        """The row a class starts with: documented default stiffnesses, all counts 0."""
        mass = self.class_mass_kg(class_index)
        inertia = self.class_inertia_kg_m2(class_index)
        omega_free_sq = (2.0 * math.pi * self.free_natural_frequency_hz) ** 2
        omega_constrained_sq = (2.0 * math.pi * self.constrained_natural_frequency_hz) ** 2
        return ExperienceRow(
            class_index=class_index,
            mass_kg=mass,
            c1_n_per_m=mass * omega_free_sq,
            c2_n_per_m=mass * omega_constrained_sq,
            n1=0,
            n2=0,
            cs1_nm_per_rad=inertia * omega_free_sq,
            cs2_nm_per_rad=inertia * omega_constrained_sq,
            ns1=0,
            ns2=0,
        )


@dataclass(frozen=True)
class ExperienceRow:
    """One record of the experience table: the paper's (m, C1_m, C2_m, n1, n2) plus the torsion pair.

    ``c1``/``c2`` are the mean translational stiffnesses (N/m) in free/constrained space,
    ``n1``/``n2`` their update counts; ``cs1``/``cs2`` (N m/rad) and ``ns1``/``ns2`` are the
    same for the torsion spring, kept as separate columns because parts of one mass
    differ widely in inertia and the torsion spring is tuned on its own.
    """

    class_index: int
    mass_kg: float
    c1_n_per_m: float
    c2_n_per_m: float
    n1: int
    n2: int
    cs1_nm_per_rad: float
    cs2_nm_per_rad: float
    ns1: int
    ns2: int


def _running_mean(mean: float, count: int, sample: float) -> tuple[float, int]:
    """The paper's rule ``C <- (n*C + C_used)/(n+1), n <- n+1``."""
    return (count * mean + sample) / (count + 1), count + 1


def _check_sample(name: str, value: float) -> float:
    try:
        sample = float(value)
    except (TypeError, ValueError) as exc:
        raise StiffnessError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(sample) or sample < 0.0:
        raise StiffnessError(f"{name} must be finite and >= 0 (0 = none), got {sample!r}")
    return sample


class TableLoad(NamedTuple):
    """Result of :meth:`ExperienceTable.load`: the table and the warnings a node should log."""

    table: ExperienceTable
    warnings: tuple[str, ...]


@dataclass
class ExperienceTable:
    """Mean stiffness per mass class, updated by the paper's running mean, kept in a JSON file.

    Rows exist only for classes that were updated or loaded; any other class reads as
    its :meth:`MassClassScheme.default_row`.
    """

    scheme: MassClassScheme = field(default_factory=MassClassScheme)
    rows: dict[int, ExperienceRow] = field(default_factory=dict)

    def row(self, mass_kg: float) -> ExperienceRow:
        """The record of the class of ``mass_kg`` (stored, or the class default)."""
        index = self.scheme.class_index(mass_kg)
        stored = self.rows.get(index)
        return stored if stored is not None else self.scheme.default_row(index)

    def force_stiffness_n_per_m(self, mass_kg: float, constrained: bool) -> float:
        """Table stiffness C1_m (free) or C2_m (constrained) of the class of ``mass_kg``, N/m."""
        row = self.row(mass_kg)
        return row.c2_n_per_m if constrained else row.c1_n_per_m

    def torque_stiffness_nm_per_rad(self, mass_kg: float, constrained: bool) -> float:
        """Table torsion stiffness Cs1_m (free) or Cs2_m (constrained) of the class of ``mass_kg``, N m/rad."""
        row = self.row(mass_kg)
        return row.cs2_nm_per_rad if constrained else row.cs1_nm_per_rad

    def record_force(self, mass_kg: float, c1_n_per_m: float, c2_n_per_m: float) -> ExperienceRow:
        """Update the class record with the part's current pair (C1_r, C2_r), as the paper does.

        The paper updates the whole record at once:
        ``(m, (n1*C1 + C1_r)/(n1+1), (n2*C2 + C2_r)/(n2+1), n1+1, n2+1)``. A part that never
        had a stiffness in one space has 0 there (the paper's "none"); that column and its
        count are left unchanged, because averaging in a stiffness nobody used would drag
        the mean toward zero and the count would claim a sample that does not exist.
        Returns the new row.
        """
        return self._record(mass_kg, (("c1_n_per_m", "n1", c1_n_per_m), ("c2_n_per_m", "n2", c2_n_per_m)))

    def record_torque(self, mass_kg: float, cs1_nm_per_rad: float, cs2_nm_per_rad: float) -> ExperienceRow:
        """Same as :meth:`record_force` for the torsion columns (Cs1_r, Cs2_r); 0 = none, column skipped."""
        return self._record(mass_kg, (("cs1_nm_per_rad", "ns1", cs1_nm_per_rad), ("cs2_nm_per_rad", "ns2", cs2_nm_per_rad)))

    def _record(self, mass_kg: float, samples: tuple[tuple[str, str, float], ...]) -> ExperienceRow:
        """The running mean of each (mean column, count column, sample) of the class record; 0 = none, skipped."""
        checked = [(column, count, _check_sample(column, value)) for column, count, value in samples]
        row = self.row(mass_kg)
        changes: dict[str, Any] = {}  # mean columns float, count columns int
        for column, count, sample in checked:
            if sample > 0.0:
                changes[column], changes[count] = _running_mean(getattr(row, column), getattr(row, count), sample)
        new_row = replace(row, **changes)
        self.rows[row.class_index] = new_row
        return new_row

    # -- persistence -------------------------------------------------------------------

    def to_dict(self) -> dict:
        """The JSON document: format tag, version, class scheme and rows sorted by class."""
        return {
            "format": TABLE_FORMAT,
            "version": TABLE_VERSION,
            "scheme": asdict(self.scheme),
            "rows": [asdict(self.rows[index]) for index in sorted(self.rows)],
        }

    @classmethod
    def from_dict(cls, document: object) -> ExperienceTable:
        """Parse a document written by :meth:`to_dict`; raises StiffnessError saying what is wrong."""
        if not isinstance(document, dict):
            raise StiffnessError(f"experience table must be a JSON object, got {type(document).__name__}")
        if document.get("format") != TABLE_FORMAT:
            raise StiffnessError(f"experience table format must be {TABLE_FORMAT!r}, got {document.get('format')!r}")
        if document.get("version") != TABLE_VERSION:
            raise StiffnessError(f"experience table version must be {TABLE_VERSION}, got {document.get('version')!r}")
        scheme_doc = document.get("scheme")
        if not isinstance(scheme_doc, dict):
            raise StiffnessError(f"experience table 'scheme' must be an object, got {scheme_doc!r}")
        try:
            scheme = MassClassScheme(**scheme_doc)
        except (TypeError, InputError) as exc:
            raise StiffnessError(f"experience table 'scheme' is invalid: {exc}") from exc
        rows_doc = document.get("rows")
        if not isinstance(rows_doc, list):
            raise StiffnessError(f"experience table 'rows' must be a list, got {type(rows_doc).__name__}")
        rows: dict[int, ExperienceRow] = {}
        for position, row_doc in enumerate(rows_doc):
            row = _parse_row(row_doc, position)
            if row.class_index in rows:
                raise StiffnessError(f"experience table row {position}: class {row.class_index} appears twice")
            rows[row.class_index] = row
        return cls(scheme=scheme, rows=rows)

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the table atomically: a temporary file in the same directory, then ``os.replace``."""
        target = Path(path)
        target.parent.mkdir(parents=True, exist_ok=True)
        text = json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"
        fd, tmp_name = tempfile.mkstemp(prefix=target.name + ".", suffix=".tmp", dir=target.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as stream:
                stream.write(text)
                stream.flush()
                os.fsync(stream.fileno())
            os.replace(tmp_name, target)
        except BaseException:
            if os.path.exists(tmp_name):
                os.unlink(tmp_name)
            raise

    @classmethod
    def load(cls, path: str | os.PathLike[str], default_scheme: MassClassScheme | None = None) -> TableLoad:
        """Read a table; a missing, unreadable or corrupt file gives the defaults and a warning, never a crash.

        The defaults are an empty table on ``default_scheme`` (every class reads as its
        documented default row). The file is not modified; the next :meth:`save`
        replaces a corrupt file.
        """
        scheme = default_scheme if default_scheme is not None else MassClassScheme()
        target = Path(path)
        try:
            text = target.read_text(encoding="utf-8")
        except FileNotFoundError:
            return TableLoad(cls(scheme=scheme), (f"experience table {target} not found; starting from the default stiffnesses",))
        except (OSError, UnicodeDecodeError) as exc:
            return TableLoad(cls(scheme=scheme),
                             (f"experience table {target} unreadable ({exc}); using the default stiffnesses",))
        try:
            document = json.loads(text)
            table = cls.from_dict(document)
        except (json.JSONDecodeError, StiffnessError) as exc:
            return TableLoad(cls(scheme=scheme),
                             (f"experience table {target} is corrupt ({exc}); using the default stiffnesses",))
        return TableLoad(table, ())


_ROW_FLOATS = ("mass_kg", "c1_n_per_m", "c2_n_per_m", "cs1_nm_per_rad", "cs2_nm_per_rad")
_ROW_COUNTS = ("n1", "n2", "ns1", "ns2")


def _parse_row(row_doc: object, position: int) -> ExperienceRow:
    if not isinstance(row_doc, dict):
        raise StiffnessError(f"experience table row {position} must be an object, got {row_doc!r}")
    expected = {"class_index", *_ROW_FLOATS, *_ROW_COUNTS}
    if set(row_doc) != expected:
        raise StiffnessError(f"experience table row {position} must have keys {sorted(expected)}, got {sorted(row_doc)}")
    values: dict[str, object] = {}
    index = row_doc["class_index"]
    if not isinstance(index, int) or isinstance(index, bool):
        raise StiffnessError(f"experience table row {position}: class_index must be an int, got {index!r}")
    values["class_index"] = index
    for name in _ROW_FLOATS:
        value = row_doc[name]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0.0:
            raise StiffnessError(f"experience table row {position}: {name} must be a finite number > 0, got {value!r}")
        values[name] = float(value)
    for name in _ROW_COUNTS:
        value = row_doc[name]
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise StiffnessError(f"experience table row {position}: {name} must be an int >= 0, got {value!r}")
        values[name] = value
    return ExperienceRow(**values)  # type: ignore[arg-type]
