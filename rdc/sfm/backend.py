"""The photogrammetry backend: one interface, implemented by pycolmap (default, CPU).

Steps 4 to 7 call COLMAP's operations only through `PhotogrammetryBackend`, so
an implementation driving a COLMAP executable (`--colmap`) can be added without
touching them. Everything goes through files, as with COLMAP itself: a database
path, an image root (image names are relative to it), model folders.

Operations that only reshape models (alignment to GPS positions, merging,
extracting a video) work on `pycolmap.Reconstruction` objects whatever the
backend, in `rdc.sfm.align` and `rdc.formats.colmap_model`.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import pycolmap

from rdc.errors import RdcError
from rdc.formats.colmap_model import write_model

logger = logging.getLogger(__name__)

RANDOM_SEED = 0
"""The seed of COLMAP's random choices through pycolmap: every RANSAC (a pair's geometric
verification, the registrations, the alignments to GPS) and the mapper's and the
triangulator's. With it the same input gives the same models, however the threads share
the pairs; COLMAP's default (-1) draws a seed from the clock, and on the tiny scene's
3019 pairs two runs of the verification differed in 386 pairs' inliers (2 matches each on
average), which made two runs of the pipeline differ by up to a fifth in depth error
(docs/robustness.md, "Reproducible runs"). A COLMAP executable (`--colmap`) draws its own."""


@dataclass(frozen=True, kw_only=True)
class ExtractionOptions:
    camera_model: str = "OPENCV"
    """Model of the cameras created for images without a pre-created database row."""
    mask_root: Path | None = None
    """Masks folder: the mask of `rel/x.jpg` is `<mask_root>/rel/x.jpg.png`."""
    more_features: bool = False
    """Domain-size pooling and affine shape (`--more_sift_features`): more matches, slower."""
    opencv: bool = False
    """OpenCV's SIFT on a CPU (`rdc.sfm.opencv_sift`; step 6's `--video_sift_extractor`),
    not COLMAP's; ignored by a COLMAP executable, on a GPU and with `more_features`."""
    max_num_features: int = 8192
    max_image_size: int = 3200
    first_octave: int = -1
    """SIFT's first octave: -1 (COLMAP's default) finds features on the image doubled, 0 on
    the image at its own size (a quarter of the pixels: 3 times faster)."""
    num_threads: int = -1


def first_octave(longest_side: int, doubling_below: int) -> int:
    """SIFT's first octave for an image whose longest side is `longest_side` pixels: -1
    (doubled) below `doubling_below` pixels, 0 (its own size) from there on."""
    return -1 if longest_side < doubling_below else 0


@dataclass(frozen=True, kw_only=True)
class MatchingOptions:
    max_num_matches: int = 32768
    guided: bool = False
    """Guided matching: after the geometric verification, match again under the epipolar
    geometry found. The original asks for it in the thorough photogrammetry only (on a GPU);
    on a CPU it doubles the inlier matches of the same pairs in 5.4 times pycolmap's matching
    time (COLMAP 3.8's: 2.3 times; exhaustive, the tiny scene's 25 pictures:
    `python benchmarks/sfm.py --preset tiny`) (`--guided_matching`)."""
    min_num_inliers: int = 15
    num_threads: int = -1


@dataclass(frozen=True, kw_only=True)
class ExhaustivePairing:
    block_size: int = 50


@dataclass(frozen=True, kw_only=True)
class SequentialPairing:
    overlap: int = 10
    loop_detection: bool = False
    vocab_tree: Path | None = None
    """Needed with loop detection."""


@dataclass(frozen=True, kw_only=True)
class SpatialPairing:
    max_num_neighbors: int = 50
    max_distance: float = 100.0
    """Metres, between pose priors."""
    ignore_z: bool = True
    """Neighbours by horizontal distance (COLMAP's default): drone pictures and frames taken
    at different heights over the same ground see it together."""


@dataclass(frozen=True, kw_only=True)
class VocabTreePairing:
    vocab_tree: Path
    num_images: int = 100
    match_list: Path | None = None
    """Only these images (one name a line) are matched, each against the whole database."""


@dataclass(frozen=True, kw_only=True)
class ImportedPairs:
    pairs_file: Path
    """One `name1 name2` pair a line."""


Pairing = ExhaustivePairing | SequentialPairing | SpatialPairing | VocabTreePairing | ImportedPairs


@dataclass(frozen=True, kw_only=True)
class MappingOptions:
    multiple_models: bool = False
    """Let the mapper build several models (the caller keeps the biggest)."""
    input_model: Path | None = None
    """Continue from this model instead of starting from scratch."""
    fix_existing_images: bool = False
    """With `input_model`: the existing images' poses do not move."""
    constant_camera_ids: frozenset[int] = field(default_factory=frozenset)
    """Cameras whose intrinsics are known and must not be refined."""
    image_names: tuple[str, ...] = ()
    """Map only these images (default: every image of the database with features)."""
    initial_pair: tuple[int, int] | None = None
    """Image ids of the pair to start from (default: the mapper chooses)."""
    position_priors: bool = False
    """Weigh the database's position priors in the bundle adjustments (robust loss), so
    the model is mapped in their frame and cannot drift far from them."""
    gps_noise_m: float = 2.0
    """With `position_priors`: the priors' horizontal standard deviation (vertical twice)."""
    fast_global_adjustment: bool = False
    """Adjust the whole model again once it has grown by `FAST_GLOBAL_GROWTH` in images or
    points (COLMAP: 1.1), leaving out the points that others already constrain (COLMAP's
    `ba_global_ignore_redundant_points3D`); COLMAP 3 executables have the growth only."""
    min_num_matches: int = 15
    num_threads: int = -1


FAST_GLOBAL_GROWTH = 1.4
"""With `MappingOptions.fast_global_adjustment`: the growth between global adjustments."""


@dataclass(frozen=True, kw_only=True)
class BundleOptions:
    max_num_iterations: int = 100
    refine_focal_length: bool = True
    refine_principal_point: bool = False
    refine_extra_params: bool = True
    constant_camera_ids: frozenset[int] = field(default_factory=frozenset)
    """Cameras whose intrinsics are known: none of their parameters is refined."""
    constant_image_ids: frozenset[int] = field(default_factory=frozenset)
    """Images whose poses do not move (they then fix the model's frame and scale)."""


@dataclass(frozen=True)
class RegistrationReport:
    registered: list[str]
    failed: list[str]


TREE_WORDS_PER_IMAGE = 10
TREE_WORDS = (256, 4096)
"""The fewest and the most words of a vocabulary tree built from a database."""


def tree_words(images: int) -> int:
    """The words of a tree built from `images` images' descriptors: 10 an image, from 256 to
    4096. Its training costs the square of its words (50 descriptors a word, each compared
    with every word), and retrieval among a few hundred images needs far fewer (the time of
    4096 words for the small scene's 100 images: docs/sfm_profile.md, "Figures behind some
    defaults of steps 4, 8 and 9")."""
    low, high = TREE_WORDS
    return int(min(high, max(low, TREE_WORDS_PER_IMAGE * images)))


class PhotogrammetryBackend(Protocol):
    name: str

    def extract_features(
        self,
        database: Path,
        image_root: Path,
        image_names: Sequence[str],
        options: ExtractionOptions,
    ) -> None:
        """SIFT features of `image_names` into `database`, reusing existing image rows."""

    def match(self, database: Path, pairing: Pairing, options: MatchingOptions) -> None:
        """Match and verify the image pairs that `pairing` proposes."""

    def build_vocab_tree(
        self, database: Path, output: Path, *, num_words: int | None = None
    ) -> Path:
        """A vocabulary tree built from the database's own descriptors, of `num_words`
        words (default: `tree_words` of the images with descriptors)."""

    def map(
        self, database: Path, image_root: Path, output: Path, options: MappingOptions
    ) -> list[Path]:
        """Incremental mapping; the model folders written, the biggest first."""

    def register(
        self,
        database: Path,
        image_root: Path,
        input_model: Path,
        output_model: Path,
        image_names: Sequence[str],
        *,
        min_num_matches: int = 15,
    ) -> RegistrationReport:
        """Register `image_names` into the model: its images keep their poses and cameras
        (its points may be refined by bundle adjustments around the new images)."""

    def bundle_adjust(self, model: Path, output: Path, options: BundleOptions) -> Path:
        """Bundle adjustment of `model`, written to `output`."""

    def triangulate(self, model: Path, database: Path, image_root: Path, output: Path) -> Path:
        """Triangulate points of the registered images, keeping the poses."""


def images_to_extract(image_root: Path, image_names: Sequence[str]) -> list[str]:
    """`image_names` without repeats, in order; `RdcError` when a file is missing under
    `image_root` (every backend refuses before extracting anything)."""
    names = list(dict.fromkeys(image_names))
    missing = [n for n in names if not (Path(image_root) / n).is_file()]
    if missing:
        raise RdcError(
            f"{len(missing)} image(s) to extract are missing, e.g. {missing[0]}",
            path=image_root,
            fix="extract the frames first (step 3, or step 6 with --save_space)",
        )
    return names


def write_mapped_models(
    models: Sequence[pycolmap.Reconstruction], output: Path, *, continued: bool, database: Path
) -> list[Path]:
    """Write what a mapper made, the biggest first: when it `continued` an input model, the
    biggest into `output` itself, otherwise every one as `output/0`, `output/1`, ... by size.
    `RdcError` when it made none with a registered image."""
    ranked = sorted(
        (rec for rec in models if rec.num_reg_images() > 0), key=lambda r: -r.num_reg_images()
    )
    if not ranked:
        raise RdcError(
            "the mapper could not build any model",
            path=database,
            fix="check the images overlap and have texture; try --match_method exhaustive",
        )
    if continued:
        written = [write_model(ranked[0], output)]
    else:
        output.mkdir(parents=True, exist_ok=True)
        written = [write_model(rec, output / str(i)) for i, rec in enumerate(ranked)]
    for path, rec in zip(written, ranked[: len(written)], strict=True):
        logger.info("model %s: %s images", path, rec.num_reg_images())
    return written
