"""`dxf_to_ply.py` (`rdc.lidar.dxf_mesh`), on DXF files written with ezdxf: a cube's
wireframe with one diagonal a face gives its 12 triangles, a square without diagonal none;
the faces a DXF holds are taken; the 3-cycles are those of a brute-force search; the
centroid is subtracted; bad input is refused."""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np
import pytest

from rdc.cli.dxf_to_ply import main
from rdc.errors import RdcError
from rdc.formats.centroid import write_centroid
from rdc.formats.mesh import read_mesh
from rdc.lidar.dxf_mesh import dxf_to_mesh, triangles_from_edges

ezdxf = pytest.importorskip(
    "ezdxf", reason="missing ezdxf: not installed (pip install '.[dxf]'; the test extra has it)"
)

CENTROID = np.array([651_234.5, 6_861_987.25, 112.0])
CORNERS = [(x, y, z) for x in (0, 1) for y in (0, 1) for z in (0, 1)]
# One diagonal a face: those of the three faces at (0,0,0) through it, those of the three
# at (1,1,1) through that corner (no triangle inside the cube).
DIAGONALS = [
    ((0, 0, 0), (0, 1, 1)), ((0, 0, 0), (1, 0, 1)), ((0, 0, 0), (1, 1, 0)),
    ((1, 1, 1), (1, 0, 0)), ((1, 1, 1), (0, 1, 0)), ((1, 1, 1), (0, 0, 1)),
]  # fmt: skip


def _cube_edges() -> list[tuple[tuple[int, ...], tuple[int, ...]]]:
    return [
        (a, b)
        for a, b in itertools.combinations(CORNERS, 2)
        if sum(abs(i - j) for i, j in zip(a, b, strict=True)) == 1
    ]


def _placed(point: tuple[float, ...], size: float = 10.0) -> tuple[float, ...]:
    return tuple(float(c) * size + o for c, o in zip(point, CENTROID, strict=True))


def _write(path: Path, edges: list[tuple[tuple[float, ...], tuple[float, ...]]]) -> Path:
    """A DXF of 2-point 3D POLYLINEs, one an edge (the original's wireframes)."""
    document = ezdxf.new()
    space = document.modelspace()
    for a, b in edges:
        space.add_polyline3d([_placed(a), _placed(b)])
    document.saveas(path)
    return path


def _face_sets(vertices: np.ndarray, faces: np.ndarray) -> set[frozenset[tuple[float, ...]]]:
    return {frozenset(tuple(np.round(vertices[i], 6)) for i in face) for face in faces}


def test_a_cubes_wireframe_gives_its_12_triangles_minus_the_centroid(tmp_path: Path) -> None:
    dxf = _write(tmp_path / "cube.dxf", _cube_edges() + DIAGONALS)
    centroid = write_centroid(tmp_path / "cloud_centroid.txt", CENTROID)
    assert main(["--dxf", str(dxf), "--centroid_path", str(centroid), "-q"]) == 0
    mesh = read_mesh(tmp_path / "cube.ply")  # the DXF's name with .ply
    assert len(mesh.faces) == 12 and len(mesh.vertices) == 8
    np.testing.assert_allclose(mesh.vertices.min(axis=0), 0.0)
    np.testing.assert_allclose(mesh.vertices.max(axis=0), 10.0)
    expected = set()
    for a, b in DIAGONALS:  # each face: its diagonal and either of the two other corners
        others = [
            c
            for c in CORNERS
            if sum(abs(i - j) for i, j in zip(a, c, strict=True)) == 1
            and sum(abs(i - j) for i, j in zip(b, c, strict=True)) == 1
        ]
        for c in others:
            expected.add(frozenset(tuple(10.0 * np.array(p, float)) for p in (a, b, c)))
    assert len(expected) == 12
    assert _face_sets(mesh.vertices, mesh.faces) == expected
    # a closed surface: every edge in two faces
    edges = np.sort(mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts == 2).all() and len(counts) == 18


def test_a_square_without_diagonal_gives_no_face(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    square = [((0, 0, 0), (1, 0, 0)), ((1, 0, 0), (1, 1, 0)), ((1, 1, 0), (0, 1, 0))]
    square.append(((0, 1, 0), (0, 0, 0)))
    dxf = _write(tmp_path / "square.dxf", square)
    assert len(triangles_from_edges([[0, 1], [1, 2], [2, 3], [3, 0]], 4)) == 0
    out = tmp_path / "square.ply"
    assert main(["--dxf", str(dxf), "--output", str(out)]) == 2
    message = capsys.readouterr().err
    assert "square.dxf: no face: its 4 edges close no triangle" in message
    assert not out.exists()
    # with its diagonal: two triangles
    _write(tmp_path / "square.dxf", [*square, ((0, 0, 0), (1, 1, 0))])
    centroid = write_centroid(tmp_path / "c.txt", CENTROID)
    assert main(["--dxf", str(dxf), "--output", str(out), "--centroid_path", str(centroid)]) == 0
    assert len(read_mesh(out).faces) == 2


def test_the_faces_a_dxf_holds_and_its_other_edges(tmp_path: Path) -> None:
    document = ezdxf.new()
    space = document.modelspace()
    space.add_3dface([(0, 0, 0), (1, 0, 0), (0, 1, 0)])  # a triangle
    space.add_3dface([(2, 0, 0), (3, 0, 0), (3, 1, 0), (2, 1, 0)])  # a quadrilateral: two
    mesh = space.add_mesh()
    with mesh.edit_data() as data:
        data.vertices = [(4, 0, 0), (5, 0, 0), (5, 1, 0), (4, 1, 0)]
        data.faces = [(0, 1, 2, 3)]  # two
    polyface = space.add_polyface()
    polyface.append_face([(6, 0, 0), (7, 0, 0), (6, 0, 1)])  # one
    space.add_lwpolyline([(8, 0), (9, 0), (8, 1)], close=True, dxfattribs={"elevation": 2.0})
    for a, b in [((10, 0, 0), (11, 0, 0)), ((11, 0, 0), (10, 1, 0)), ((10, 1, 0), (10, 0, 0))]:
        space.add_line(a, b)  # a triangle of lines
    space.add_lwpolyline([(12, 0), (13, 0), (13, 1), (12, 1)], close=True)  # a quad: none
    block = document.blocks.new("TRIANGLE")
    block.add_polyline3d([(0, 0, 0), (1, 0, 0), (0, 0, 1)], close=True)
    space.add_blockref("TRIANGLE", (20, 0, 0))  # one, placed
    path = tmp_path / "faces.dxf"
    document.saveas(path)
    result = dxf_to_mesh(path)
    assert result.from_file == 6 and result.from_edges == 3
    corners = result.mesh.vertices[result.mesh.faces]
    assert np.isclose(corners[..., 2], 2.0).all(axis=1).sum() == 1  # the LWPOLYLINE's elevation
    first = corners[0]
    np.testing.assert_allclose(first, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])  # its winding kept
    placed = corners[(corners[..., 0] >= 20).all(axis=1)]
    assert len(placed) == 1
    assert _face_sets(placed[0], np.array([[0, 1, 2]])) == {
        frozenset({(20.0, 0.0, 0.0), (21.0, 0.0, 0.0), (20.0, 0.0, 1.0)})
    }
    assert result.entities["3DFACE"] == 2 and result.entities["LINE"] == 3


def test_triangles_from_edges_are_every_3_cycle_once() -> None:
    rng = np.random.default_rng(3)
    n = 60
    pairs = rng.integers(0, n, size=(500, 2))
    hub = np.column_stack([np.zeros(n - 1, np.int64), np.arange(1, n)])  # degree n - 1
    edges = np.concatenate([pairs, hub, pairs[:50]])  # repeated edges and loops too
    found = triangles_from_edges(edges, n)
    as_sets = [frozenset(t) for t in found.tolist()]
    assert len(as_sets) == len(set(as_sets))
    graph = {frozenset(e) for e in edges.tolist() if e[0] != e[1]}
    brute = {
        frozenset(t)
        for t in itertools.combinations(range(n), 3)
        if {frozenset(p) for p in itertools.combinations(t, 2)} <= graph
    }
    assert set(as_sets) == brute and len(brute) > 100


def test_bad_input_is_refused_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    dxf = _write(tmp_path / "far.dxf", _cube_edges() + DIAGONALS)
    with pytest.raises(RdcError, match=r"far\.dxf: its points reach .* km") as caught:
        dxf_to_mesh(dxf)  # system coordinates without the centroid: not float32
    assert "--centroid_path" in str(caught.value)
    text = tmp_path / "notes.dxf"
    text.write_text("not a DXF file\n")
    assert main(["--dxf", str(text)]) == 2
    assert "notes.dxf: not a readable DXF file" in capsys.readouterr().err
    assert main(["--dxf", str(tmp_path / "none.dxf")]) == 2
    assert "no such file" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "ezdxf", None)  # as where it is not installed
    assert main(["--dxf", str(dxf)]) == 2
    assert 'needs the ezdxf package, which is not installed\nFix: pip install ".[dxf]"' in (
        capsys.readouterr().err
    )
    assert not (tmp_path / "far.ply").exists()
