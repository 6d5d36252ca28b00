"""Open CASCADE access (OCP): quiet output, STEP reading into placed solids, STEP writing.

Geometry stays in Open CASCADE's working unit, the millimetre (its tolerances are tuned for
it); ``MM_TO_M`` converts at the boundary. Every failure becomes a CadError naming the file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from virdas_ros.core.errors import CadError

MM_TO_M = 1e-3

try:
    from OCP.BRep import BRep_Tool
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.gp import gp_Trsf
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.Message import Message
    from OCP.OCP.collections import Sequence_TDF_Label
    from OCP.STEPCAFControl import STEPCAFControl_Reader, STEPCAFControl_Writer
    from OCP.STEPControl import STEPControl_AsIs
    from OCP.TCollection import TCollection_ExtendedString, TCollection_HAsciiString
    from OCP.TDataStd import TDataStd_Name
    from OCP.TDF import TDF_Label
    from OCP.TDocStd import TDocStd_Document
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_SHELL, TopAbs_SOLID, TopAbs_VERTEX, TopAbs_WIRE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS, TopoDS_Shape
    from OCP.XCAFDoc import XCAFDoc_DocumentTool, XCAFDoc_MaterialTool, XCAFDoc_ShapeTool
except ImportError as error:  # pragma: no cover - the wheel is pinned in requirements.txt
    raise CadError(f"STEP import needs the cadquery-ocp-novtk wheel (pinned in requirements.txt): {error}") from None

# A solid smaller than this [mm^3] is a degenerate (zero-volume) solid.
MIN_VOLUME_MM3 = 1e-9


def quiet() -> None:
    """Silence Open CASCADE's console printer: its transfer statistics would mix with command output."""
    messenger = Message.DefaultMessenger_s()
    for printer in list(messenger.Printers()):
        messenger.RemovePrinter(printer)


quiet()


@dataclass
class StepSolid:
    """One solid of a STEP file as a part: ``shape`` in the part frame [mm], ``part2world_mm`` (4, 4) [mm].

    ``name`` is the product (or component) name; ``entity`` names it for error messages;
    ``density_kg_m3`` is the STEP material density, None when the file gives none.
    """

    name: str
    shape: TopoDS_Shape
    part2world_mm: np.ndarray
    entity: str
    density_kg_m3: float | None


def trsf_to_matrix(trsf: gp_Trsf) -> np.ndarray:
    """A gp_Trsf as a 4x4 matrix (its unit: Open CASCADE's, mm)."""
    matrix = np.eye(4)
    for row in range(3):
        for col in range(4):
            matrix[row, col] = trsf.Value(row + 1, col + 1)
    return matrix


def matrix_to_trsf(matrix: np.ndarray) -> gp_Trsf:
    trsf = gp_Trsf()
    m = np.asarray(matrix, dtype=float)
    trsf.SetValues(m[0, 0], m[0, 1], m[0, 2], m[0, 3], m[1, 0], m[1, 1], m[1, 2], m[1, 3],
                   m[2, 0], m[2, 1], m[2, 2], m[2, 3])
    return trsf


def _label_name(label: TDF_Label) -> str | None:
    attribute = TDataStd_Name()
    if label.FindAttribute(TDataStd_Name.GetID_s(), attribute):
        text = attribute.Get().ToExtString().strip()
        return text or None
    return None


def read_step(path: str | Path) -> list[StepSolid]:
    """Every solid of a STEP file with its assembly placement; CadError for anything unusable.

    Unreadable bytes, an empty file, a file with no solid, an open shell and a zero-volume or
    invalid solid each raise a one-line CadError naming the file and the entity.
    """
    path = Path(path)
    if not path.is_file():
        raise CadError(f"{path}: no such STEP file")
    try:
        head = path.read_bytes()[:4096]
    except OSError as error:
        raise CadError(f"{path}: cannot read: {error.strerror or error}") from None
    if not head.strip():
        raise CadError(f"{path}: the file is empty")
    if b"ISO-10303-21" not in head:
        raise CadError(f"{path}: not a STEP file (no ISO-10303-21 header)")
    try:
        return _read_step(path)
    except CadError:
        raise
    except Exception as error:  # Open CASCADE raises Standard_Failure subclasses on malformed data
        raise CadError(f"{path}: Open CASCADE could not read the file: {type(error).__name__}: "
                       f"{str(error).splitlines()[0] if str(error) else 'no message'}") from None


def _read_step(path: Path) -> list[StepSolid]:
    reader = STEPCAFControl_Reader()
    reader.SetNameMode(True)
    reader.SetMatMode(True)
    status = reader.ReadFile(str(path))
    if status != IFSelect_RetDone:
        raise CadError(f"{path}: not a readable STEP file (the reader says {status.name})")
    if reader.NbRootsForTransfer() == 0:
        raise CadError(f"{path}: the file holds no shape")
    document = TDocStd_Document(TCollection_ExtendedString("XmlXCAF"))
    XCAFDoc_DocumentTool.SetLengthUnit_s(document, MM_TO_M)  # geometry in mm, whatever the file's unit
    if not reader.Transfer(document):
        raise CadError(f"{path}: the STEP data could not be converted to shapes")
    shapes = XCAFDoc_DocumentTool.ShapeTool_s(document.Main())
    free = Sequence_TDF_Label()
    shapes.GetFreeShapes(free)
    solids: list[StepSolid] = []
    entities = _EntityNames(reader)
    for index in range(1, free.Length() + 1):
        _collect(free.Value(index), np.eye(4), None, solids, path, entities)
    if not solids:
        raise CadError(f"{path}: the file holds no solid (only {entities.describe_free(shapes, free)})")
    return solids


class _EntityNames:
    """STEP entity numbers (#n) of transferred shapes, for error messages."""

    def __init__(self, reader: STEPCAFControl_Reader) -> None:
        workspace = reader.Reader().WS()
        self._transfer = workspace.TransferReader()
        self._model = workspace.Model()

    def of(self, shape: TopoDS_Shape) -> str:
        """The STEP entity type a shape came from (e.g. MANIFOLD_SOLID_BREP), else its B-rep kind."""
        try:
            entity = self._transfer.EntityFromShapeResult(shape, -1)
        except Exception:  # noqa: BLE001 - the name only decorates a message
            entity = None
        if entity is not None:
            return _step_type_name(entity.DynamicType().Name())
        return shape.ShapeType().name.replace("TopAbs_", "").lower()

    def describe_free(self, shapes: XCAFDoc_ShapeTool, free: Sequence_TDF_Label) -> str:
        """The highest kind of B-rep the free shapes hold (shells, faces, wires, edges or vertices)."""
        for kind, label in ((TopAbs_SHELL, "shells"), (TopAbs_FACE, "faces"), (TopAbs_WIRE, "wires"),
                            (TopAbs_EDGE, "edges"), (TopAbs_VERTEX, "vertices")):
            for index in range(1, free.Length() + 1):
                shape = XCAFDoc_ShapeTool.GetShape_s(free.Value(index))
                if not shape.IsNull() and TopExp_Explorer(shape, kind).More():
                    return label
        return "empty shapes"


def _step_type_name(class_name: str) -> str:
    """StepShape_ManifoldSolidBrep -> MANIFOLD_SOLID_BREP (the entity's name in the STEP file)."""
    bare = class_name.split("_", 1)[-1]
    return "".join(("_" + c if c.isupper() and i else c) for i, c in enumerate(bare)).upper()


def _collect(label: TDF_Label, parent2world: np.ndarray, name: str | None, out: list[StepSolid], path: Path,
             entities: _EntityNames) -> None:
    if XCAFDoc_ShapeTool.IsReference_s(label):
        referred = TDF_Label()
        XCAFDoc_ShapeTool.GetReferredShape_s(label, referred)
        placement = trsf_to_matrix(XCAFDoc_ShapeTool.GetLocation_s(label).Transformation())
        _collect(referred, parent2world @ placement, _label_name(referred) or _label_name(label), out, path, entities)
        return
    if XCAFDoc_ShapeTool.IsAssembly_s(label):
        components = Sequence_TDF_Label()
        XCAFDoc_ShapeTool.GetComponents_s(label, components)
        for index in range(1, components.Length() + 1):
            _collect(components.Value(index), parent2world, None, out, path, entities)
        return
    shape = XCAFDoc_ShapeTool.GetShape_s(label)
    if shape.IsNull():
        return
    name = name or _label_name(label) or f"part{len(out) + 1}"
    density_g_mm3 = XCAFDoc_MaterialTool.GetDensityForShape_s(label)
    # The document is in mm, so a STEP density (mass per volume) comes as g/mm^3.
    density_kg_m3 = density_g_mm3 * 1e6 if density_g_mm3 > 0 else None
    # A shape may carry its own location; keep it out of the part frame (the frame is the placement).
    shape_location = trsf_to_matrix(shape.Location().Transformation())
    local = shape.Located(TopLoc_Location())
    solids = _solids_of(local, name, path, entities)
    for count, solid in enumerate(solids):
        part_name = name if len(solids) == 1 else f"{name}_{count + 1}"
        out.append(StepSolid(part_name, solid, parent2world @ shape_location, f"{entities.of(solid)} {part_name!r}",
                             density_kg_m3))


def _solids_of(shape: TopoDS_Shape, name: str, path: Path, entities: _EntityNames) -> list[TopoDS_Shape]:
    """The checked solids of a leaf shape; an open shell or a degenerate solid raises CadError."""
    solids = []
    explorer = TopExp_Explorer(shape, TopAbs_SOLID)
    while explorer.More():
        solids.append(TopoDS.Solid(explorer.Current()))
        explorer.Next()
    if not solids:
        shells = TopExp_Explorer(shape, TopAbs_SHELL)
        if shells.More():
            shell = TopoDS.Shell(shells.Current())
            state = "an open shell" if not BRep_Tool.IsClosed_s(shell) else "a closed shell that is not a solid"
            raise CadError(f"{path}: {entities.of(shell)} {name!r} is {state}; expected a solid")
        faces = TopExp_Explorer(shape, TopAbs_FACE)
        if faces.More():
            raise CadError(f"{path}: {entities.of(faces.Current())} {name!r} holds faces but no solid")
        return []
    for solid in solids:
        what = f"{path}: {entities.of(solid)} {name!r}"
        shells = TopExp_Explorer(solid, TopAbs_SHELL)
        while shells.More():
            if not BRep_Tool.IsClosed_s(TopoDS.Shell(shells.Current())):
                raise CadError(f"{what}: the solid is bounded by an open shell")
            shells.Next()
        properties = GProp_GProps()
        BRepGProp.VolumeProperties_s(solid, properties)
        volume = properties.Mass()
        if abs(volume) < MIN_VOLUME_MM3:
            raise CadError(f"{what}: the solid has zero volume ({volume:.3g} mm^3)")
        if volume < 0:
            raise CadError(f"{what}: the solid is inside out (volume {volume:.3g} mm^3)")
        if not BRepCheck_Analyzer(solid).IsValid():
            raise CadError(f"{what}: the solid is not valid B-rep (Open CASCADE's shape check fails)")
    return solids


def write_step(path: str | Path, parts: list[tuple[str, TopoDS_Shape, np.ndarray, float | None]],
               assembly_name: str = "assembly") -> Path:
    """Write a STEP AP214 assembly: (name, shape [mm], part2world [mm] (4, 4), density kg/m^3 or None) per part.

    Each part is a product placed by a component location; a density is written as STEP
    material data. One part without a placement may be written as a plain single-part file by
    giving one part and ``assembly_name=None``.
    """
    path = Path(path)
    document = TDocStd_Document(TCollection_ExtendedString("XmlXCAF"))
    XCAFDoc_DocumentTool.SetLengthUnit_s(document, MM_TO_M)
    shapes = XCAFDoc_DocumentTool.ShapeTool_s(document.Main())
    materials = XCAFDoc_DocumentTool.MaterialTool_s(document.Main())
    root = None
    if assembly_name is not None:
        root = shapes.NewShape()
        TDataStd_Name.Set_s(root, TCollection_ExtendedString(assembly_name))
    for name, shape, part2world, density in parts:
        label = shapes.AddShape(shape, False)
        TDataStd_Name.Set_s(label, TCollection_ExtendedString(name))
        if density is not None:
            # Open CASCADE writes material density in g/cm^3.
            materials.SetMaterial(label, TCollection_HAsciiString(f"{name}_material"), TCollection_HAsciiString(""),
                                  density / 1000.0, TCollection_HAsciiString("density"),
                                  TCollection_HAsciiString("POSITIVE_RATIO_MEASURE"))
        if root is not None:
            shapes.AddComponent(root, label, TopLoc_Location(matrix_to_trsf(part2world)))
    shapes.UpdateAssemblies()
    writer = STEPCAFControl_Writer()
    writer.SetNameMode(True)
    writer.SetMaterialMode(True)
    if not writer.Transfer(document, STEPControl_AsIs) or writer.Write(str(path)) != IFSelect_RetDone:
        raise CadError(f"{path}: the STEP file could not be written")
    return path

