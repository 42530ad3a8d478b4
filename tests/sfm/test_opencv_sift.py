"""OpenCV's SIFT written as COLMAP's features (`rdc.sfm.opencv_sift`), against COLMAP's own."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pycolmap
import pytest
from scipy.spatial import cKDTree

from rdc.sfm.backend import ExhaustivePairing, ExtractionOptions, MatchingOptions
from rdc.sfm.opencv_sift import SiftSettings, root_sift_bytes, sift_features
from rdc.sfm.pycolmap_backend import PycolmapBackend


def textured(size: tuple[int, int], seed: int) -> np.ndarray:
    """(H, W) uint8: blobs and edges at several scales, as a photograph has."""
    width, height = size
    rng = np.random.default_rng(seed)
    image = np.zeros((height, width), np.float32)
    for sigma in (1.5, 4.0, 10.0):
        noise = rng.normal(size=(height, width)).astype(np.float32)
        image += cv2.GaussianBlur(noise, (0, 0), sigma) * sigma
    for _ in range(40):
        x, y = rng.integers(0, width), rng.integers(0, height)
        cv2.circle(image, (int(x), int(y)), int(rng.integers(3, 25)), float(rng.normal() * 3), -1)
    image = (image - image.min()) / np.ptp(image) * 255
    return image.astype(np.uint8)


def colmap_features(gray: np.ndarray, octave: int) -> tuple[np.ndarray, np.ndarray]:
    """COLMAP's CPU SIFT: (N, 4) x, y, scale, orientation and (N, 128) descriptors."""
    options = pycolmap.FeatureExtractionOptions()
    options.num_threads = 1
    options.sift.first_octave = octave
    extractor = pycolmap.FeatureExtractor.create(options)
    keypoints, descriptors = extractor.extract(pycolmap.Bitmap.from_array(gray))
    table = [[k.x, k.y, k.compute_scale(), k.compute_orientation()] for k in keypoints]
    return np.array(table), np.asarray(descriptors.data, dtype=np.float32)


@pytest.mark.parametrize(("octave", "precise"), [(-1, 0.9), (0, 0.3)])
def test_the_features_are_colmaps(octave: int, precise: float) -> None:
    """`precise`: the share of keypoints within 0.1 pixel of one of COLMAP's (at octave 0
    the halved image's scale space is COLMAP's up to interpolation)."""
    gray = textured((640, 360), 0)
    theirs, their_descriptors = colmap_features(gray, octave)
    ours = sift_features(gray, SiftSettings(first_octave=octave))
    assert 0.8 < len(ours) / len(theirs) < 1.2
    distance, nearest = cKDTree(theirs[:, :2]).query(ours.keypoints[:, :2])
    same = distance < 1.0
    assert same.mean() > 0.7
    assert (distance < 0.1).mean() > precise
    offset = np.median(theirs[nearest[same], :2] - ours.keypoints[same, :2], axis=0)
    assert np.abs(offset).max() < 0.05  # COLMAP's pixel convention
    sigma = np.hypot(ours.keypoints[:, 2], ours.keypoints[:, 4])
    assert np.median(sigma[same] / theirs[nearest[same], 2]) == pytest.approx(1.0, abs=0.02)
    angle = np.arctan2(ours.keypoints[:, 4], ours.keypoints[:, 2])
    turn = np.angle(np.exp(1j * (angle[same] - theirs[nearest[same], 3])))
    assert np.median(np.abs(turn)) < 0.15
    a = ours.descriptors[same].astype(np.float32)
    b = their_descriptors[nearest[same]]
    cosine = np.sum(a * b, axis=1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
    assert np.median(cosine) > 0.97


def test_root_sift_bytes_are_colmaps_l1_root() -> None:
    histogram = np.zeros((2, 128), np.float32)
    histogram[0, :4] = [512 * 0.2, 512 * 0.2, 0, 0]
    histogram[1] = 3.0
    out = root_sift_bytes(histogram)
    assert out.dtype == np.uint8
    assert out[0, :4].tolist() == [255, 255, 0, 0]  # sqrt(1/2) * 512 = 362: saturated
    assert out[1].tolist() == [round(512 * np.sqrt(1 / 128))] * 128


def test_a_large_image_is_resized_and_its_keypoints_scaled_back() -> None:
    gray = textured((1600, 1200), 1)
    ours = sift_features(gray, SiftSettings(max_image_size=800))
    small = cv2.resize(gray, (800, 600), interpolation=cv2.INTER_AREA)
    reference = sift_features(small, SiftSettings())
    assert ours.keypoints[:, 0].max() > 1200 and ours.keypoints[:, 1].max() > 900
    assert np.allclose(np.sort(ours.keypoints[:, 0]), np.sort(reference.keypoints[:, 0] * 2))


def test_the_mask_drops_keypoints_on_black() -> None:
    gray = textured((400, 300), 2)
    mask = np.full(gray.shape, 255, np.uint8)
    mask[:, :200] = 0
    ours = sift_features(gray, SiftSettings(), mask)
    assert len(ours) > 100 and ours.keypoints[:, 0].min() >= 200


def test_opencv_features_match_colmaps(tmp_path: Path) -> None:
    """A database may hold both kinds (features extracted before): they match each other."""
    root = tmp_path / "images"
    (root / "a").mkdir(parents=True)
    (root / "b").mkdir(parents=True)
    scene = textured((700, 500), 3)
    turn = cv2.getRotationMatrix2D((350, 250), 8, 1.05)
    cv2.imwrite(str(root / "a/0.png"), scene[50:450, 50:650])
    cv2.imwrite(str(root / "b/0.png"), cv2.warpAffine(scene, turn, (700, 500))[50:450, 50:650])
    database = tmp_path / "mixed.db"
    backend = PycolmapBackend()
    backend.extract_features(database, root, ["a/0.png"], ExtractionOptions(opencv=True))
    backend.extract_features(database, root, ["b/0.png"], ExtractionOptions(opencv=False))
    backend.match(database, ExhaustivePairing(), MatchingOptions())
    with pycolmap.Database.open(database) as db:
        first = db.read_image_with_name("a/0.png").image_id
        second = db.read_image_with_name("b/0.png").image_id
        geometry = db.read_two_view_geometry(first, second)
    assert len(geometry.inlier_matches) > 200


def test_the_backend_writes_opencvs_features_with_their_mask(tmp_path: Path) -> None:
    root, masks = tmp_path / "images", tmp_path / "masks"
    (root / "cam").mkdir(parents=True)
    (masks / "cam").mkdir(parents=True)
    gray = textured((480, 320), 4)
    cv2.imwrite(str(root / "cam/0.png"), gray)
    mask = np.full(gray.shape, 255, np.uint8)
    mask[:120] = 0
    cv2.imwrite(str(masks / "cam/0.png.png"), mask)
    database = tmp_path / "db.db"
    threads_before = cv2.getNumThreads()
    options = ExtractionOptions(opencv=True, mask_root=masks, first_octave=0)
    PycolmapBackend().extract_features(database, root, ["cam/0.png"], options)
    with pycolmap.Database.open(database) as db:
        image = db.read_image_with_name("cam/0.png")
        keypoints = db.read_keypoints(image.image_id)
        descriptors = db.read_descriptors(image.image_id).data
        camera = db.read_camera(image.camera_id)
    expected = sift_features(gray, SiftSettings(first_octave=0), mask)
    assert np.allclose(keypoints, expected.keypoints)
    assert np.array_equal(descriptors, expected.descriptors)
    assert (camera.width, camera.height) == (480, 320)
    assert cv2.getNumThreads() == threads_before  # OpenCV's setting given back
