"""The pycolmap backend on COLMAP's synthetic datasets (exact truth) and on small images."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pycolmap
import pytest

from rdc.formats.colmap_model import images_by_name, read_model, write_model
from rdc.sfm.backend import (
    FAST_GLOBAL_GROWTH,
    BundleOptions,
    ExhaustivePairing,
    ExtractionOptions,
    MappingOptions,
    MatchingOptions,
    SequentialPairing,
    first_octave,
)
from rdc.sfm.pycolmap_backend import (
    PycolmapBackend,
    ensure_descriptors,
    images_without_features,
    verification_options,
)


def _synthetic(tmp_path: Path, frames: int = 24) -> tuple[Path, pycolmap.Reconstruction]:
    database = tmp_path / "scene.db"
    options = pycolmap.SyntheticDatasetOptions(
        num_rigs=1,
        num_cameras_per_rig=1,
        num_frames_per_rig=frames,
        num_points3D=400,
        camera_model_id=pycolmap.CameraModelId.PINHOLE,
        camera_params=[800.0, 800.0, 512.0, 384.0],
    )
    db = pycolmap.Database.open(database)
    truth = pycolmap.synthesize_dataset(options, db)
    db.close()
    return database, truth


def _centres(rec: pycolmap.Reconstruction, names: list[str]) -> np.ndarray:
    by_name = images_by_name(rec)
    return np.array([rec.images[by_name[n]].projection_center() for n in names])


def _sim3_residual(source: np.ndarray, target: np.ndarray) -> float:
    """Largest distance after the best similarity mapping source onto target (Umeyama)."""
    mu_s, mu_t = source.mean(0), target.mean(0)
    s, t = source - mu_s, target - mu_t
    u, d, vt = np.linalg.svd(t.T @ s)
    sign = np.diag([1, 1, np.sign(np.linalg.det(u @ vt))])
    rotation = u @ sign @ vt
    scale = np.trace(np.diag(d) @ sign) / (s**2).sum()
    return float(np.linalg.norm(t - scale * s @ rotation.T, axis=1).max())


def test_map_a_subset_then_register_the_rest(tmp_path: Path) -> None:
    database, truth = _synthetic(tmp_path)
    names = sorted(image.name for image in truth.images.values())
    first, rest = names[:14], names[14:]
    backend = PycolmapBackend()
    models = backend.map(
        database, tmp_path, tmp_path / "sparse", MappingOptions(image_names=tuple(first))
    )
    mapped = read_model(models[0])
    assert {i.name for i in mapped.images.values() if i.has_pose} == set(first)

    before = {n: _centres(mapped, [n])[0] for n in first}
    report = backend.register(database, tmp_path, models[0], tmp_path / "registered", rest)
    assert sorted(report.registered) == rest and not report.failed
    registered = read_model(tmp_path / "registered")
    for name in first:  # the map does not move
        np.testing.assert_allclose(_centres(registered, [name])[0], before[name], atol=1e-9)
    assert _sim3_residual(_centres(registered, names), _centres(truth, names)) < 1e-3

    adjusted = backend.bundle_adjust(
        tmp_path / "registered", tmp_path / "adjusted", BundleOptions(max_num_iterations=20)
    )
    assert read_model(adjusted).num_reg_images() == len(names)


def test_the_fast_global_adjustment_maps_the_model_as_well(tmp_path: Path) -> None:
    backend = PycolmapBackend()
    fast = backend._pipeline_options(MappingOptions(fast_global_adjustment=True))
    colmap = backend._pipeline_options(MappingOptions())
    assert fast.ba_global_frames_ratio == fast.ba_global_points_ratio == FAST_GLOBAL_GROWTH
    assert fast.mapper.ba_global_ignore_redundant_points3D
    assert colmap.ba_global_frames_ratio == pytest.approx(1.1)  # COLMAP's own
    assert not colmap.mapper.ba_global_ignore_redundant_points3D
    database, truth = _synthetic(tmp_path, frames=30)
    names = sorted(image.name for image in truth.images.values())
    models = backend.map(
        database, tmp_path, tmp_path / "sparse", MappingOptions(fast_global_adjustment=True)
    )
    mapped = read_model(models[0])
    assert mapped.num_reg_images() == len(names)
    assert _sim3_residual(_centres(mapped, names), _centres(truth, names)) < 1e-3


def test_an_image_that_cannot_register_is_reported_not_fatal(tmp_path: Path) -> None:
    import sqlite3

    database, truth = _synthetic(tmp_path)
    names = sorted(image.name for image in truth.images.values())
    backend = PycolmapBackend()
    models = backend.map(
        database, tmp_path, tmp_path / "sparse", MappingOptions(image_names=tuple(names[:14]))
    )
    # the last two images only match each other: neither can register (no 3D point to see)
    with sqlite3.connect(database) as db:
        ids = [
            db.execute("SELECT image_id FROM images WHERE name = ?", (n,)).fetchone()[0]
            for n in names[-2:]
        ]
        pair = min(ids) * 2147483647 + max(ids)
        for table in ("matches", "two_view_geometries"):
            for lost in ids:
                db.execute(
                    f"DELETE FROM {table} WHERE pair_id != ? AND "
                    "(pair_id / 2147483647 = ? OR pair_id % 2147483647 = ?)",
                    (pair, lost, lost),
                )
    report = backend.register(database, tmp_path, models[0], tmp_path / "registered", names[14:])
    assert report.failed == names[-2:] and sorted(report.registered) == names[14:-2]
    assert read_model(tmp_path / "registered").num_reg_images() == len(names) - 2


def test_continue_mapping_from_a_model_with_fixed_frames(tmp_path: Path) -> None:
    database, truth = _synthetic(tmp_path)
    names = sorted(image.name for image in truth.images.values())
    backend = PycolmapBackend()
    first = backend.map(
        database, tmp_path, tmp_path / "sparse", MappingOptions(image_names=tuple(names[:12]))
    )[0]
    base = read_model(first)
    continued = backend.map(
        database,
        tmp_path,
        tmp_path / "continued",
        MappingOptions(
            input_model=first, fix_existing_images=True, constant_camera_ids=frozenset({1})
        ),
    )[0]
    rec = read_model(continued)
    assert rec.num_reg_images() == len(names)
    for name in names[:12]:
        np.testing.assert_allclose(_centres(rec, [name]), _centres(base, [name]), atol=1e-6)
    np.testing.assert_allclose(rec.cameras[1].params, base.cameras[1].params)


def test_sequential_matching_with_loop_detection_survives_featureless_rows(tmp_path: Path) -> None:
    database, truth = _synthetic(tmp_path, frames=12)
    db = pycolmap.Database.open(database)
    camera_id = next(iter(truth.cameras))
    for i in range(3):  # rows reserved for frames whose features are not extracted yet
        image = pycolmap.Image(name=f"later/frame_{i}.jpg", camera_id=camera_id)
        db.write_image(image)
    db.close()
    assert len(images_without_features(database, [f"later/frame_{i}.jpg" for i in range(3)])) == 3
    backend = PycolmapBackend()
    tree = backend.build_vocab_tree(database, tmp_path / "tree.bin", num_words=64)
    db = pycolmap.Database.open(database)
    db.clear_matches()
    db.clear_two_view_geometries()
    db.close()
    backend.match(
        database,
        SequentialPairing(overlap=3, loop_detection=True, vocab_tree=tree),
        MatchingOptions(guided=False),
    )
    db = pycolmap.Database.open(database)
    assert db.num_matched_image_pairs() > 0
    db.close()
    assert ensure_descriptors(database) == []  # already done by match


def _textured(size: tuple[int, int], seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 255, (size[1] // 8, size[0] // 8, 3), dtype=np.uint8)
    image = cv2.resize(small, size, interpolation=cv2.INTER_CUBIC)
    for _ in range(40):
        x, y = rng.integers(0, size[0]), rng.integers(0, size[1])
        cv2.circle(
            image, (int(x), int(y)), int(rng.integers(4, 20)), rng.integers(0, 255, 3).tolist(), -1
        )
    return image


def test_extraction_with_and_without_masks_and_matching(tmp_path: Path) -> None:
    root = tmp_path / "images"
    (root / "cam").mkdir(parents=True)
    base = _textured((400, 300), 0)
    names = []
    for i in range(3):
        shifted = np.roll(base, 15 * i, axis=1)
        names.append(f"cam/{i}.jpg")
        cv2.imwrite(str(root / names[-1]), shifted)
    masks = tmp_path / "masks"
    (masks / "cam").mkdir(parents=True)
    mask = np.full((300, 400), 255, np.uint8)
    mask[:100] = 0
    cv2.imwrite(str(masks / "cam" / "0.jpg.png"), mask)  # only the first image has a mask
    database = tmp_path / "db.db"
    backend = PycolmapBackend()
    backend.extract_features(
        database, root, names, ExtractionOptions(camera_model="PINHOLE", mask_root=masks)
    )
    assert images_without_features(database, names) == []
    db = pycolmap.Database.open(database)
    keypoints = db.read_keypoints(db.read_image_with_name("cam/0.jpg").image_id)
    assert keypoints[:, 1].min() >= 100 - 1  # nothing found where the mask is black
    assert db.num_cameras() == 1  # one camera per folder
    db.close()
    backend.match(database, ExhaustivePairing(), MatchingOptions())
    db = pycolmap.Database.open(database)
    assert db.num_verified_image_pairs() >= 2
    db.close()


def test_missing_images_are_refused(tmp_path: Path) -> None:
    from rdc.errors import RdcError

    with pytest.raises(RdcError, match="missing"):
        PycolmapBackend().extract_features(
            tmp_path / "db.db", tmp_path, ["nope.jpg"], ExtractionOptions()
        )


def test_merge_two_models_in_different_frames(tmp_path: Path) -> None:
    from rdc.sfm.align import merge_models

    database, truth = _synthetic(tmp_path)
    names = sorted(image.name for image in truth.images.values())
    backend = PycolmapBackend()
    a = read_model(
        backend.map(
            database, tmp_path, tmp_path / "a", MappingOptions(image_names=tuple(names[:14]))
        )[0]
    )
    b = read_model(
        backend.map(
            database, tmp_path, tmp_path / "b", MappingOptions(image_names=tuple(names[9:]))
        )[0]
    )
    merged = merge_models(a, b, align=True)
    assert sorted(i.name for i in merged.images.values() if i.has_pose) == names
    # the scene's points are seen by both models: one point each, its track extended into b's
    # images (not a second copy), as COLMAP's model_merger
    assert a.num_points3D() <= merged.num_points3D() < a.num_points3D() + b.num_points3D() / 2
    assert merged.compute_num_observations() > a.compute_num_observations()
    b_only = {image_id for image_id, image in merged.images.items() if image.name in names[14:]}
    extended = sum(
        any(e.image_id in b_only for e in point.track.elements)
        for point in merged.points3D.values()
    )
    assert extended > 0.9 * merged.num_points3D()
    for name in names[:14]:  # the target does not move
        np.testing.assert_allclose(_centres(merged, [name]), _centres(a, [name]), atol=1e-9)
    assert _sim3_residual(_centres(merged, names), _centres(truth, names)) < 1e-3
    assert merged.compute_mean_reprojection_error() < 1e-3


def test_georegistration_rejects_a_bad_gps_fix(tmp_path: Path) -> None:
    from rdc.sfm.align import georegister

    database, truth = _synthetic(tmp_path)
    rec = read_model(PycolmapBackend().map(database, tmp_path, tmp_path / "s", MappingOptions())[0])
    rng = np.random.default_rng(0)
    true_centres = {
        i.name: 10.0 * i.projection_center() + [100, 50, 3] for i in truth.images.values()
    }
    references = {n: c + rng.normal(0, 0.05, 3) for n, c in true_centres.items()}
    bad = sorted(references)[3]
    references[bad] = references[bad] + [6.0, 0, 0]
    sim3 = georegister(rec, references, max_error=1.0)
    assert sim3 is not None
    errors = {
        i.name: np.linalg.norm(i.projection_center() - true_centres[i.name])
        for i in rec.images.values()
    }
    assert max(errors.values()) < 0.2
    assert georegister(rec, dict(list(references.items())[:2])) is None


def test_the_first_octave_doubles_small_images_only(tmp_path: Path) -> None:
    assert first_octave(639, 640) == -1 and first_octave(640, 640) == 0
    assert first_octave(320, 0) == 0 and first_octave(3840, 100000) == -1
    root = tmp_path / "images"
    (root / "cam").mkdir(parents=True)
    cv2.imwrite(str(root / "cam/0.jpg"), _textured((640, 360), 2))
    found = {}
    for octave in (-1, 0):
        database = tmp_path / f"octave{octave}.db"
        PycolmapBackend().extract_features(
            database, root, ["cam/0.jpg"], ExtractionOptions(first_octave=octave)
        )
        with pycolmap.Database.open(database) as db:
            keypoints = db.read_keypoints(db.read_image_with_name("cam/0.jpg").image_id)
        found[octave] = keypoints
    # at its own size SIFT finds fewer features, none at the doubled image's finest scales
    assert 0 < len(found[0]) < len(found[-1])
    scale = {octave: np.hypot(k[:, 2], k[:, 3]) for octave, k in found.items()}
    assert scale[0].min() > 1.5 * scale[-1].min()


def test_rows_given_empty_features_are_extracted_later(tmp_path: Path) -> None:
    root = tmp_path / "images"
    (root / "cam").mkdir(parents=True)
    for i in range(2):
        cv2.imwrite(str(root / f"cam/{i}.jpg"), np.roll(_textured((400, 300), 1), 10 * i, axis=1))
    database = tmp_path / "db.db"
    backend = PycolmapBackend()
    backend.extract_features(database, root, ["cam/0.jpg"], ExtractionOptions())
    db = pycolmap.Database.open(database)
    db.write_image(pycolmap.Image(name="cam/1.jpg", camera_id=1))
    db.close()
    assert ensure_descriptors(database) == ["cam/1.jpg"]
    backend.extract_features(database, root, ["cam/1.jpg"], ExtractionOptions())
    assert images_without_features(database, ["cam/0.jpg", "cam/1.jpg"]) == []


def test_copying_an_image_whose_frame_id_is_taken_gives_it_a_new_one() -> None:
    from rdc.formats.colmap_model import copy_image

    rec = pycolmap.synthesize_dataset(
        pycolmap.SyntheticDatasetOptions(num_frames_per_rig=3, num_points3D=20)
    )
    first, second = sorted(rec.images)[:2]
    target = pycolmap.Reconstruction()
    copy_image(target, rec, first)
    taken = target.images[first].frame_id
    # A source model where the second image's frame has the id the target gave the first.
    source = pycolmap.Reconstruction()
    image = rec.images[second]
    source.add_camera(rec.cameras[image.camera_id])
    source.add_rig(rec.rigs[rec.frames[image.frame_id].rig_id])
    frame = pycolmap.Frame()
    frame.frame_id = taken
    frame.rig_id = rec.frames[image.frame_id].rig_id
    frame.add_data_id(image.data_id)
    frame.rig_from_world = rec.frames[image.frame_id].rig_from_world
    source.add_frame(frame)
    copy = pycolmap.Image(name=image.name, camera_id=image.camera_id, image_id=second)
    copy.frame_id = taken
    source.add_image(copy)
    source.register_frame(taken)

    copy_image(target, source, second)
    assert target.images[second].frame_id != taken
    np.testing.assert_allclose(
        target.images[second].cam_from_world().matrix(), image.cam_from_world().matrix()
    )
    np.testing.assert_allclose(
        target.images[first].cam_from_world().matrix(), rec.images[first].cam_from_world().matrix()
    )


def test_bundle_adjustment_keeps_known_cameras_constant(tmp_path: Path) -> None:
    _, truth = _synthetic(tmp_path, frames=10)
    write_dir = tmp_path / "model"
    rec = pycolmap.Reconstruction(truth)
    camera_id = next(iter(rec.cameras))
    rec.cameras[camera_id].params = rec.cameras[camera_id].params * [1.02, 1.02, 1.0, 1.0]
    write_model(rec, write_dir)
    backend = PycolmapBackend()
    fixed = read_model(
        backend.bundle_adjust(
            write_dir, tmp_path / "fixed", BundleOptions(constant_camera_ids=frozenset({camera_id}))
        )
    )
    np.testing.assert_allclose(fixed.cameras[camera_id].params, rec.cameras[camera_id].params)
    free = read_model(backend.bundle_adjust(write_dir, tmp_path / "free", BundleOptions()))
    assert abs(free.cameras[camera_id].params[0] - 800.0) < abs(
        rec.cameras[camera_id].params[0] - 800.0
    )


def test_bundle_adjustment_keeps_constant_images_in_place(tmp_path: Path) -> None:
    _, truth = _synthetic(tmp_path, frames=10)
    rec = pycolmap.Reconstruction(truth)
    ids = sorted(rec.reg_image_ids())
    fixed, moved = ids[:7], ids[7:]
    for image_id in moved:  # pushed off their true place
        frame = rec.frames[rec.images[image_id].frame_id]
        pose = frame.rig_from_world
        shifted = pose.translation + np.array([0.05, 0.0, 0.0])
        frame.rig_from_world = pycolmap.Rigid3d(pose.rotation, shifted)
    write_model(rec, tmp_path / "model")
    backend = PycolmapBackend()
    adjusted = read_model(
        backend.bundle_adjust(
            tmp_path / "model",
            tmp_path / "adjusted",
            BundleOptions(
                constant_camera_ids=frozenset(rec.cameras), constant_image_ids=frozenset(fixed)
            ),
        )
    )
    for image_id in fixed:
        np.testing.assert_allclose(
            adjusted.images[image_id].cam_from_world().matrix(),
            rec.images[image_id].cam_from_world().matrix(),
            atol=1e-12,
        )
    for image_id in moved:  # back where the fixed images and the points say, in their frame
        np.testing.assert_allclose(
            adjusted.images[image_id].projection_center(),
            truth.images[image_id].projection_center(),
            atol=1e-3,
        )


def test_a_tree_built_from_a_database_has_words_for_its_images() -> None:
    from rdc.sfm.backend import tree_words

    # 10 words an image, from 256 (a few images) to 4096 (COLMAP's small tree)
    assert [tree_words(n) for n in (0, 5, 100, 300, 10_000)] == [256, 256, 1000, 3000, 4096]


def test_the_verification_runs_ransac_as_the_originals_colmap() -> None:
    # no least number of trials (pycolmap 4 asks for 100): RANSAC stops at its confidence
    verification = verification_options(MatchingOptions(min_num_inliers=20))
    assert verification.ransac.min_num_trials == 0
    assert verification.ransac.max_num_trials == 10_000  # SiftMatching.max_num_trials
    assert verification.ransac.confidence == pytest.approx(0.999)
    assert verification.min_num_inliers == 20
