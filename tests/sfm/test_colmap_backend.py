"""The COLMAP-executable backend (`--colmap`) against a real COLMAP 3 (Debian's 3.8).

Skipped without `colmap` on PATH. The photogrammetry runs on rendered images
with exact poses (`rendered_scene`) and on pycolmap's synthetic databases; the
database is shared with pycolmap both ways, as in the pipeline.
"""

from __future__ import annotations

import logging
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pycolmap
import pytest

from rdc.errors import RdcError
from rdc.formats.colmap_model import images_by_name, read_model, write_model
from rdc.formats.database import CameraRow, ImageRow, write_rows
from rdc.sfm.backend import (
    FAST_GLOBAL_GROWTH,
    BundleOptions,
    ExhaustivePairing,
    ExtractionOptions,
    ImportedPairs,
    MappingOptions,
    MatchingOptions,
    SequentialPairing,
    SpatialPairing,
    VocabTreePairing,
)
from rdc.sfm.colmap_backend import ColmapBackend, supports_delaunay_meshing, vocab_tree_kind
from rdc.sfm.pycolmap_backend import PycolmapBackend, images_without_features
from tests.sfm.rendered_scene import RenderedScene, render_scene
from tests.sfm.test_pycolmap_backend import _centres, _sim3_residual, _synthetic

COLMAP = shutil.which("colmap")
needs_colmap = pytest.mark.skipif(
    COLMAP is None, reason="missing colmap: no colmap on the PATH (apt-get install colmap)"
)

#: Few features: COLMAP 3.8's CPU matcher is slow (the scene's 66 pairs take ~10 s).
FEATURES = ExtractionOptions(camera_model="PINHOLE", max_num_features=1000)
#: Largest camera-centre error after a similarity, metres, over the rendered scene's 4 m
#: (measured: 1 to 2 cm).
CENTRE_TOLERANCE_M = 0.04


def _backend() -> ColmapBackend:
    assert COLMAP is not None
    return ColmapBackend(COLMAP)


def _pairs(database: Path) -> set[tuple[str, str]]:
    """Verified image pairs, by name."""
    db = pycolmap.Database.open(database)
    try:
        names = {image.image_id: image.name for image in db.read_all_images()}
        pair_ids, geometries = db.read_two_view_geometries()
        pairs = set()
        for pair_id, geometry in zip(pair_ids, geometries, strict=True):
            if len(geometry.inlier_matches) > 0:
                a, b = pycolmap.pair_id_to_image_pair(pair_id)
                pairs.add(tuple(sorted((names[a], names[b]))))
        return pairs  # type: ignore[return-value]
    finally:
        db.close()


def _true_centres(scene: RenderedScene, names: list[str]) -> np.ndarray:
    return np.array([scene.centre(n) for n in names])


@pytest.fixture(scope="module")
def matched(tmp_path_factory: pytest.TempPathFactory) -> tuple[RenderedScene, Path]:
    """12 rendered images, their features and exhaustive matches by COLMAP (read-only)."""
    if COLMAP is None:
        pytest.skip("missing colmap: no colmap on the PATH (apt-get install colmap)")
    root = tmp_path_factory.mktemp("colmap_scene")
    scene = render_scene(root / "images", grid=(4, 3))
    database = root / "scene.db"
    backend = _backend()
    backend.extract_features(database, scene.root, scene.names, FEATURES)
    backend.match(database, ExhaustivePairing(), MatchingOptions())
    return scene, database


def _copy(database: Path, tmp_path: Path) -> Path:
    copy = tmp_path / database.name
    shutil.copyfile(database, copy)
    return copy


# ------------------------------------------------------------------------ features, matching


@needs_colmap
def test_extraction_and_matching_leave_a_database_pycolmap_uses(
    matched: tuple[RenderedScene, Path],
) -> None:
    scene, database = matched
    assert images_without_features(database, scene.names) == []
    db = pycolmap.Database.open(database)
    assert db.num_cameras() == 1  # one camera per folder
    assert db.num_frames() == db.num_images() == len(scene.names)  # frames added for pycolmap
    assert db.num_rigs() == 1
    db.close()
    pairs = _pairs(database)
    assert len(pairs) >= len(scene.names) * 2  # neighbours matched
    with sqlite3.connect(database) as db:  # COLMAP 3.8's own columns are there
        columns = {row[1] for row in db.execute("PRAGMA table_info(images)")}
    assert {"prior_tx", "prior_qw"} <= columns


@needs_colmap
def test_pycolmap_maps_what_colmap_extracted_and_matched(
    matched: tuple[RenderedScene, Path], tmp_path: Path
) -> None:
    scene, database = matched
    database = _copy(database, tmp_path)
    models = PycolmapBackend().map(database, scene.root, tmp_path / "sparse", MappingOptions())
    rec = read_model(models[0])
    assert rec.num_reg_images() == len(scene.names)
    residual = _sim3_residual(_centres(rec, scene.names), _true_centres(scene, scene.names))
    assert residual < CENTRE_TOLERANCE_M


@needs_colmap
def test_pre_created_rows_and_masks_are_used(tmp_path: Path) -> None:
    import cv2

    scene = render_scene(tmp_path / "images", grid=(3, 1), spacing_m=1.0)
    database = tmp_path / "db.db"
    known = CameraRow("PINHOLE", *scene.size, scene.pinhole_params)
    rows = [ImageRow(100 + i, n, 7, tuple(scene.centre(n))) for i, n in enumerate(scene.names)]
    write_rows(database, {7: known}, rows[:2])  # the third one is new to the database
    masks = tmp_path / "masks"
    mask = np.full(scene.size[::-1], 255, np.uint8)
    mask[:120] = 0
    (masks / "cam").mkdir(parents=True)
    cv2.imwrite(str(masks / f"{scene.names[0]}.png"), mask)  # only the first image has one
    backend = _backend()
    backend.extract_features(
        database, scene.root, scene.names, ExtractionOptions(camera_model="OPENCV", mask_root=masks)
    )
    db = pycolmap.Database.open(database)
    try:
        ids = {image.name: (image.image_id, image.camera_id) for image in db.read_all_images()}
        assert ids[scene.names[0]] == (100, 7) and ids[scene.names[1]] == (101, 7)
        assert ids[scene.names[2]][1] == 7  # the folder's camera
        camera = db.read_camera(7)
        assert camera.model == pycolmap.CameraModelId.PINHOLE
        np.testing.assert_allclose(camera.params, scene.pinhole_params)
        keypoints = db.read_keypoints(100)
        assert len(keypoints) > 50 and keypoints[:, 1].min() >= 120 - 1  # masked at the top
        assert len(db.read_keypoints(ids[scene.names[2]][0])) > 50
        assert db.num_pose_priors() == 2 and db.num_frames() == 3
    finally:
        db.close()

    # Spatial matching reads the pose priors (CARTESIAN, metres): the two images with a
    # prior are 1 m apart; the third has none.
    backend.match(database, SpatialPairing(max_distance=1.5), MatchingOptions())
    assert _pairs(database) == {(scene.names[0], scene.names[1])}


@needs_colmap
def test_sequential_loop_detection_vocab_tree_and_imported_pairs(
    matched: tuple[RenderedScene, Path], tmp_path: Path
) -> None:
    scene, database = matched
    database = _copy(database, tmp_path)
    backend = _backend()
    tree = backend.build_vocab_tree(database, tmp_path / "tree.bin", num_words=256)
    assert vocab_tree_kind(tree) == "colmap3"

    def cleared() -> Path:
        db = pycolmap.Database.open(database)
        db.clear_matches()
        db.clear_two_view_geometries()
        db.close()
        return database

    backend.match(
        cleared(),
        SequentialPairing(overlap=2, loop_detection=True, vocab_tree=tree),
        MatchingOptions(guided=False),
    )
    pairs = _pairs(database)
    assert (scene.names[0], scene.names[1]) in pairs
    assert any(abs(int(a[4:7]) - int(b[4:7])) > 2 for a, b in pairs)  # loops found

    backend.match(
        cleared(), VocabTreePairing(vocab_tree=tree, num_images=3), MatchingOptions(guided=False)
    )
    assert len(_pairs(database)) >= len(scene.names)

    listed = tmp_path / "pairs.txt"
    listed.write_text(f"{scene.names[0]} {scene.names[1]}\n{scene.names[1]} {scene.names[5]}\n")
    backend.match(cleared(), ImportedPairs(pairs_file=listed), MatchingOptions())
    assert _pairs(database) == {(scene.names[0], scene.names[1]), (scene.names[1], scene.names[5])}


@needs_colmap
def test_a_pycolmap_vocab_tree_is_matched_by_pycolmap(
    matched: tuple[RenderedScene, Path], tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    _, database = matched
    database = _copy(database, tmp_path)
    tree = PycolmapBackend().build_vocab_tree(database, tmp_path / "tree.bin", num_words=64)
    assert vocab_tree_kind(tree) == "pycolmap4"  # COLMAP 3.8 aborts on it
    db = pycolmap.Database.open(database)
    db.clear_matches()
    db.clear_two_view_geometries()
    db.close()
    with caplog.at_level(logging.WARNING):
        _backend().match(
            database, VocabTreePairing(vocab_tree=tree, num_images=3), MatchingOptions()
        )
    assert "pycolmap does this matching" in caplog.text
    assert len(_pairs(database)) > 0


# ------------------------------------------------------------------------ mapping


@needs_colmap
def test_mapping_matches_the_truth_and_held_back_images_register(
    matched: tuple[RenderedScene, Path], tmp_path: Path
) -> None:
    scene, database = matched
    database = _copy(database, tmp_path)
    backend = _backend()
    first, rest = scene.names[:9], scene.names[9:]
    models = backend.map(
        database, scene.root, tmp_path / "sparse", MappingOptions(image_names=tuple(first))
    )
    assert models == [tmp_path / "sparse" / "0"]
    mapped = read_model(models[0])
    assert {i.name for i in mapped.images.values() if i.has_pose} == set(first)
    assert len(mapped.rigs) == 1 and len(mapped.frames) == len(first)  # a pycolmap model
    residual = _sim3_residual(_centres(mapped, first), _true_centres(scene, first))
    assert residual < CENTRE_TOLERANCE_M

    report = backend.register(database, scene.root, models[0], tmp_path / "registered", rest)
    assert sorted(report.registered) == rest and not report.failed
    registered = read_model(tmp_path / "registered")
    np.testing.assert_allclose(_centres(registered, first), _centres(mapped, first), atol=1e-9)
    residual = _sim3_residual(_centres(registered, scene.names), _true_centres(scene, scene.names))
    assert residual < CENTRE_TOLERANCE_M
    assert registered.num_points3D() > mapped.num_points3D()  # the new images' points

    # Only the images asked for are registered.
    one = backend.register(database, scene.root, models[0], tmp_path / "one", rest[:1])
    assert one.registered == rest[:1]
    assert read_model(tmp_path / "one").num_reg_images() == len(first) + 1

    # Triangulation keeps the poses.
    triangulated = read_model(
        backend.triangulate(models[0], database, scene.root, tmp_path / "triangulated")
    )
    np.testing.assert_allclose(_centres(triangulated, first), _centres(mapped, first), atol=1e-12)


@needs_colmap
def test_continue_mapping_a_pycolmap_database_from_a_model_with_fixed_frames(
    tmp_path: Path,
) -> None:
    database, truth = _synthetic(tmp_path)  # features and matches written by pycolmap
    names = sorted(image.name for image in truth.images.values())
    backend = _backend()
    first = backend.map(
        database, tmp_path, tmp_path / "sparse", MappingOptions(image_names=tuple(names[:12]))
    )[0]
    base = read_model(first)
    assert _sim3_residual(_centres(base, names[:12]), _centres(truth, names[:12])) < 1e-3
    camera_params = base.cameras[1].params.copy()
    continued = backend.map(
        database,
        tmp_path,
        tmp_path / "continued",
        MappingOptions(
            input_model=first, fix_existing_images=True, constant_camera_ids=frozenset({1})
        ),
    )
    assert continued == [tmp_path / "continued"]
    rec = read_model(continued[0])
    assert rec.num_reg_images() == len(names)
    # COLMAP 3.8 normalizes the model; the backend puts it back in the input's frame.
    np.testing.assert_allclose(_centres(rec, names[:12]), _centres(base, names[:12]), atol=1e-6)
    np.testing.assert_allclose(rec.cameras[1].params, camera_params)
    assert _sim3_residual(_centres(rec, names), _centres(truth, names)) < 1e-3

    # pycolmap goes on from COLMAP's model and database.
    report = PycolmapBackend().register(database, tmp_path, first, tmp_path / "py", names[12:])
    assert sorted(report.registered) == names[12:]


@needs_colmap
def test_the_mapper_starts_from_the_pair_it_is_given(
    matched: tuple[RenderedScene, Path], tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    scene, database = matched
    database = _copy(database, tmp_path)
    names = tuple(scene.names[:9])
    db = pycolmap.Database.open(database)
    # A pair with a baseline: from names[3] and names[4] COLMAP 3.8's first bundle adjustment
    # drifted in 1 run of 5 (a 2 m residual, or no third image); from these, none of 24.
    pair = (names[2], names[5])
    ids = [db.read_image_with_name(n).image_id for n in pair]
    db.close()
    with caplog.at_level(logging.DEBUG):
        models = _backend().map(
            database,
            scene.root,
            tmp_path / "sparse",
            MappingOptions(
                image_names=names,
                initial_pair=(ids[0], ids[1]),
                position_priors=True,
                fast_global_adjustment=True,
            ),
        )
    assert f"--Mapper.init_image_id1 {ids[0]} --Mapper.init_image_id2 {ids[1]}" in caplog.text
    assert f"--Mapper.ba_global_images_ratio {FAST_GLOBAL_GROWTH}" in caplog.text
    assert "maps without the position priors" in caplog.text  # COLMAP 3 has none
    mapped = read_model(models[0])
    # The model grows from the pair given. How far COLMAP 3.8's multi-threaded mapper takes
    # it may vary from run to run; its accuracy over what it registered is checked here.
    by_name = images_by_name(mapped)
    registered = [n for n in names if n in by_name and mapped.images[by_name[n]].has_pose]
    assert set(pair) <= set(registered) and len(registered) >= 3, registered
    residual = _sim3_residual(_centres(mapped, registered), _true_centres(scene, registered))
    assert residual < CENTRE_TOLERANCE_M


@needs_colmap
def test_only_some_constant_cameras_are_mapped_by_pycolmap(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    database = tmp_path / "two_cameras.db"
    options = pycolmap.SyntheticDatasetOptions(
        num_rigs=2, num_cameras_per_rig=1, num_frames_per_rig=8, num_points3D=300
    )
    db = pycolmap.Database.open(database)
    truth = pycolmap.synthesize_dataset(options, db)
    db.close()
    assert len(truth.cameras) == 2
    with caplog.at_level(logging.WARNING):
        models = _backend().map(
            database,
            tmp_path,
            tmp_path / "sparse",
            MappingOptions(constant_camera_ids=frozenset({2})),
        )
    assert "pycolmap maps" in caplog.text
    assert read_model(models[0]).num_reg_images() > 0


# ------------------------------------------------------------------------ bundle adjustment


@needs_colmap
def test_bundle_adjustment_keeps_constant_cameras(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    glog_dir = tmp_path / "glog"  # where COLMAP's glog would write its log files
    glog_dir.mkdir()
    monkeypatch.setenv("GLOG_log_dir", str(glog_dir))
    _, truth = _synthetic(tmp_path, frames=10)
    rec = pycolmap.Reconstruction(truth)
    camera_id = next(iter(rec.cameras))
    rec.cameras[camera_id].params = rec.cameras[camera_id].params * [1.02, 1.02, 1.0, 1.0]
    write_model(rec, tmp_path / "model")
    backend = _backend()
    fixed = read_model(
        backend.bundle_adjust(
            tmp_path / "model",
            tmp_path / "fixed",
            BundleOptions(constant_camera_ids=frozenset({camera_id})),
        )
    )
    np.testing.assert_allclose(fixed.cameras[camera_id].params, rec.cameras[camera_id].params)
    assert len(fixed.frames) == rec.num_reg_images()
    free = read_model(backend.bundle_adjust(tmp_path / "model", tmp_path / "free", BundleOptions()))
    assert abs(free.cameras[camera_id].params[0] - 800.0) < 0.5 * abs(
        rec.cameras[camera_id].params[0] - 800.0
    )
    # Every image constant: only the points move.
    points = read_model(
        backend.bundle_adjust(
            tmp_path / "model",
            tmp_path / "points",
            BundleOptions(
                constant_camera_ids=frozenset(rec.cameras),
                constant_image_ids=frozenset(rec.reg_image_ids()),
            ),
        )
    )
    for image_id in rec.reg_image_ids():
        np.testing.assert_allclose(
            points.images[image_id].cam_from_world().matrix(),
            rec.images[image_id].cam_from_world().matrix(),
            atol=1e-12,
        )
    assert not list(glog_dir.iterdir()), "COLMAP's log went to files, not to rdc's log"


@needs_colmap
def test_bundle_adjustment_with_some_constant_images_is_done_by_pycolmap(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    _, truth = _synthetic(tmp_path, frames=10)
    rec = pycolmap.Reconstruction(truth)
    ids = sorted(rec.reg_image_ids())
    fixed, moved = ids[:7], ids[7:]
    for image_id in moved:
        frame = rec.frames[rec.images[image_id].frame_id]
        pose = frame.rig_from_world
        frame.rig_from_world = pycolmap.Rigid3d(
            pose.rotation, pose.translation + np.array([0.05, 0, 0])
        )
    write_model(rec, tmp_path / "model")
    with caplog.at_level(logging.WARNING):
        adjusted = read_model(
            _backend().bundle_adjust(
                tmp_path / "model",
                tmp_path / "adjusted",
                BundleOptions(
                    constant_camera_ids=frozenset(rec.cameras),
                    constant_image_ids=frozenset(fixed),
                ),
            )
        )
    assert "pycolmap adjusts" in caplog.text
    for image_id in moved:
        np.testing.assert_allclose(
            adjusted.images[image_id].projection_center(),
            truth.images[image_id].projection_center(),
            atol=1e-3,
        )


# ------------------------------------------------------------------------ the executable


def _fake(tmp_path: Path, banner: str) -> Path:
    tmp_path.mkdir(parents=True, exist_ok=True)
    exe = tmp_path / "colmap"
    exe.write_text(f'#!/bin/sh\necho "{banner}"\n')
    exe.chmod(0o755)
    return exe


def test_backend_for_checks_the_executable(tmp_path: Path) -> None:
    from rdc.sfm.thorough import backend_for

    with pytest.raises(RdcError, match="apt-get install colmap"):
        backend_for(tmp_path / "nowhere" / "colmap")
    with pytest.raises(RdcError, match="does not say it is COLMAP"):
        backend_for(_fake(tmp_path / "a", "hello"))
    with pytest.raises(RdcError, match=r"COLMAP 4\.1: rdc drives the command line of COLMAP 3"):
        backend_for(_fake(tmp_path / "b", "COLMAP 4.1 -- SfM"))
    assert backend_for(None).name == "pycolmap"


@needs_colmap
def test_backend_for_gives_the_colmap_backend() -> None:
    from rdc.sfm.thorough import backend_for

    assert COLMAP is not None
    backend = backend_for(Path(COLMAP))
    assert backend.name == "colmap"
    assert isinstance(backend, ColmapBackend) and backend.version[0] == 3


# ------------------------------------------------------------------------ delaunay_mesher


def _colmap_has_cgal() -> bool:
    return COLMAP is not None and supports_delaunay_meshing(COLMAP)


def _dense_folder(tmp_path: Path) -> Path:
    """A dense workspace of a 20 m x 20 m plane seen by 3 cameras above it (every point seen
    by all): `fused.ply` with normals, `fused.ply.vis`, `sparse/`."""
    from rdc.formats.vis import Visibility, write_vis
    from rdc.gt.occlusion_mesh import write_oriented_points

    dense = tmp_path / "dense"
    x, y = np.meshgrid(np.linspace(-10, 10, 41), np.linspace(-10, 10, 41))
    xyz = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    normals = np.tile([0.0, 0.0, 1.0], (len(xyz), 1))
    dense.mkdir()
    write_oriented_points(dense / "fused.ply", xyz, normals)
    write_vis(dense / "fused.ply.vis", Visibility.from_lists([[0, 1, 2]] * len(xyz)))
    rec = pycolmap.Reconstruction()
    camera = pycolmap.Camera.create_from_model_name(1, "PINHOLE", 300.0, 320, 240)
    rec.add_camera_with_trivial_rig(camera)
    looking_down = np.diag([1.0, -1.0, -1.0])
    for image_id, cx in enumerate((-3.0, 0.0, 3.0), start=1):
        image = pycolmap.Image(name=f"{image_id}.jpg", camera_id=1, image_id=image_id)
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(looking_down), -looking_down @ [cx, 0, 15])
        rec.add_image_with_trivial_frame(image, pose)
    write_model(rec, dense / "sparse")
    return dense


@pytest.mark.skipif(not _colmap_has_cgal(), reason="no colmap with CGAL (delaunay_mesher)")
def test_delaunay_mesher_of_a_real_colmap_makes_a_mesh(tmp_path: Path) -> None:
    from rdc.gt.occlusion_mesh import delaunay_occlusion_mesh

    assert COLMAP is not None
    mesh = delaunay_occlusion_mesh(Path(COLMAP), _dense_folder(tmp_path), tmp_path / "mesh.ply")
    assert len(mesh) > 100
    assert np.abs(mesh.vertices[:, 2]).max() < 0.5


@pytest.mark.skipif(
    COLMAP is None or _colmap_has_cgal(), reason="needs a colmap without CGAL (Debian's)"
)
def test_delaunay_mesher_without_cgal_is_a_clear_error(tmp_path: Path) -> None:
    from rdc.gt.occlusion_mesh import delaunay_occlusion_mesh

    assert COLMAP is not None
    with pytest.raises(RdcError, match="requires CGAL") as error:
        delaunay_occlusion_mesh(Path(COLMAP), _dense_folder(tmp_path), tmp_path / "mesh.ply")
    assert "leave --colmap out to use Poisson meshing" in str(error.value)
    assert not (tmp_path / "mesh.ply").exists()
