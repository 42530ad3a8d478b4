"""`PhotogrammetryBackend` on pycolmap (COLMAP's own bindings), on the CPU.

The traps measured in pycolmap 4.2.1 (see the project's notes) are handled here:
an image whose mask is missing would be skipped silently, so images with and
without masks are extracted apart; matching with a vocabulary tree aborts the
process when an image has no descriptors, so empty ones are written first;
mapping from an existing model still refines intrinsics unless told otherwise.
COLMAP's log lines go to the `--log` file (`rdc.sfm.native_log`).
"""

from __future__ import annotations

import contextlib
import logging
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pycolmap
from PIL import Image

from rdc.formats.colmap_model import read_model, write_model
from rdc.formats.database import position_uncertainty, sqlite_connection
from rdc.fsutil import atomic_path
from rdc.sfm.backend import (
    FAST_GLOBAL_GROWTH,
    RANDOM_SEED,
    BundleOptions,
    ExhaustivePairing,
    ExtractionOptions,
    ImportedPairs,
    MappingOptions,
    MatchingOptions,
    Pairing,
    RegistrationReport,
    SequentialPairing,
    SpatialPairing,
    VocabTreePairing,
    images_to_extract,
    tree_words,
    write_mapped_models,
)
from rdc.sfm.native_log import native_output_to_log
from rdc.sfm.opencv_sift import SiftSettings, extract_into_database

logger = logging.getLogger(__name__)

TREE_DESCRIPTORS_PER_WORD = 50
"""Training descriptors per visual word when a vocabulary tree is built from a database."""

REFINE_EVERY = 5
"""`register` adjusts the bundle around every fifth image it registers (the model's own
images held): without it, a run of video frames registered each against the points the
frames before it triangulated can drift (1.1 m over 15 frames on the small scene, seed 1,
between two low-fps frames placed to 0.3 m). Around every image it cost 10 times the
registration's time; every fifth image, 1.3 times, and the drift was gone (0.31 m at
most); every tenth left 0.40 m."""
LOCAL_REFINEMENTS = 2
"""Local bundle adjustments at most in one refinement (COLMAP's mapper: 2)."""
LOCAL_REFINEMENT_CHANGE = 0.0005
"""A refinement stops once fewer than this share of the observations changed (COLMAP's)."""

MIN_RANSAC_TRIALS = 0
"""The fewest RANSAC trials of a pair's geometric verification: none, as in the COLMAP
of the original (3.x), where RANSAC stops as soon as its confidence (99.9 %, its trials
tripled) is reached. pycolmap 4 tries at least 100 models, which only binds on pairs
whose inliers are so many that fewer trials were already sure (a few dozen for a pair of
video frames); on hard pairs, with few inliers, RANSAC needs far more than 100 trials
either way. On the small demo's first video (`python benchmarks/verification.py --demo
DIR`, one setting after the other) its 1165 pairs of frames were matched and verified in
about 30 % less CPU time (the verification's own share cut to under two fifths), the same
1146 pairs verified, their inlier matches within 0.01 % (0.26 % fewer in one run of four:
RANSAC is random; docs/sfm_profile.md, "Step 7's fusion on every second pixel and beside
its depth maps; RANSAC as the original's")."""

_EMPTY_KEYPOINTS = np.zeros((0, 6), dtype=np.float32)


def verification_options(options: MatchingOptions) -> pycolmap.TwoViewGeometryOptions:
    """The geometric verification of `match`: COLMAP's, with the original's RANSAC
    (`MIN_RANSAC_TRIALS`) and `options.min_num_inliers`."""
    verification = pycolmap.TwoViewGeometryOptions()
    verification.min_num_inliers = options.min_num_inliers
    verification.ransac.min_num_trials = MIN_RANSAC_TRIALS
    verification.ransac.random_seed = RANDOM_SEED
    return verification


def _empty_descriptors() -> pycolmap.FeatureDescriptors:
    return pycolmap.FeatureDescriptors(
        pycolmap.FeatureExtractorType.SIFT, np.zeros((0, 128), dtype=np.uint8)
    )


def ensure_descriptors(database: Path) -> list[str]:
    """Give every image row without features empty keypoints and descriptors.

    Returns the names of those images. Vocabulary-tree matching and loop
    detection abort the whole process on an image without descriptors.
    """
    with pycolmap.Database.open(database) as db:
        empty = []
        for image in db.read_all_images():
            if not db.exists_keypoints(image.image_id):
                db.write_keypoints(image.image_id, _EMPTY_KEYPOINTS)
            if not db.exists_descriptors(image.image_id):
                db.write_descriptors(image.image_id, _empty_descriptors())
                empty.append(image.name)
        return empty


def forget_empty_features(database: Path, names: Sequence[str]) -> None:
    """Delete the empty keypoints and descriptors of `names` (written by `ensure_descriptors`):
    COLMAP's extractor skips an image that already has them, empty or not."""
    if not Path(database).is_file():
        return
    with sqlite_connection(Path(database)) as db:
        db.execute("CREATE TEMP TABLE wanted (name TEXT PRIMARY KEY)")
        db.executemany("INSERT OR IGNORE INTO wanted VALUES (?)", [(n,) for n in names])
        ids = "SELECT image_id FROM images WHERE name IN (SELECT name FROM wanted)"
        for table in ("keypoints", "descriptors"):
            db.execute(f"DELETE FROM {table} WHERE rows = 0 AND image_id IN ({ids})")


def images_without_features(database: Path, names: Sequence[str]) -> list[str]:
    """Those of `names` that have no row, or no keypoints, in `database`."""
    with pycolmap.Database.open(database) as db:
        without = []
        for name in names:
            image = db.read_image_with_name(name)
            if image is None or db.num_keypoints_for_image(image.image_id) == 0:
                without.append(name)
        return without


def finish_extraction(database: Path, names: Sequence[str]) -> None:
    """After an extraction: a warning naming the images of `names` that gave no features,
    and empty features for every row without (`ensure_descriptors`)."""
    without = images_without_features(database, names)
    if without:
        logger.warning(
            "%d image(s) gave no features (unreadable, or blank), e.g. %s",
            len(without),
            without[0],
        )
    ensure_descriptors(database)


class PycolmapBackend:
    name = "pycolmap"

    def __init__(self, device: pycolmap.Device = pycolmap.Device.cpu):
        self.device = device

    # ---------------------------------------------------------------- features

    def extract_features(
        self,
        database: Path,
        image_root: Path,
        image_names: Sequence[str],
        options: ExtractionOptions,
    ) -> None:
        names = images_to_extract(image_root, image_names)
        forget_empty_features(database, names)
        if self.opencv_sift(options) is not None:
            self._extract_by_opencv(database, image_root, names, options)
        else:
            self._extract_by_colmap(database, image_root, names, options)
        finish_extraction(database, names)

    def opencv_sift(self, options: ExtractionOptions) -> SiftSettings | None:
        """The settings of OpenCV's SIFT where `extract_features` uses it with `options`
        (asked for, on a CPU, without `more_features`); None where COLMAP's extracts."""
        if not options.opencv or options.more_features or self.device is not pycolmap.Device.cpu:
            return None
        return SiftSettings(
            max_num_features=options.max_num_features,
            first_octave=options.first_octave,
            max_image_size=options.max_image_size,
        )

    def _extract_by_colmap(
        self, database: Path, image_root: Path, names: list[str], options: ExtractionOptions
    ) -> None:
        """COLMAP's extractor: the rows, cameras and features."""
        extraction = pycolmap.FeatureExtractionOptions()
        extraction.num_threads = options.num_threads
        extraction.max_image_size = options.max_image_size
        extraction.sift.max_num_features = options.max_num_features
        extraction.sift.first_octave = options.first_octave
        if options.more_features:
            extraction.sift.domain_size_pooling = True
            extraction.sift.estimate_affine_shape = True
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = options.camera_model
        with contextlib.ExitStack() as stack:
            if options.mask_root is not None:
                reader.mask_path = str(
                    stack.enter_context(_complete_masks(options.mask_root, image_root, names))
                )
            logger.info("extracting features of %d images", len(names))
            with native_output_to_log():
                pycolmap.extract_features(
                    database,
                    image_root,
                    image_names=names,
                    camera_mode=pycolmap.CameraMode.PER_FOLDER,
                    reader_options=reader,
                    extraction_options=extraction,
                    device=self.device,
                )

    def _extract_by_opencv(
        self, database: Path, image_root: Path, names: list[str], options: ExtractionOptions
    ) -> None:
        """The rows and cameras by COLMAP's image reader, the features by OpenCV
        (`rdc.sfm.opencv_sift`)."""
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = options.camera_model
        logger.info("extracting features of %d images (OpenCV SIFT)", len(names))
        with pycolmap.Database.open(database):  # import_images wants the file there
            pass
        with native_output_to_log():
            pycolmap.import_images(
                database,
                image_root,
                camera_mode=pycolmap.CameraMode.PER_FOLDER,
                image_names=names,
                options=reader,
            )
        settings = self.opencv_sift(options)
        assert settings is not None
        extract_into_database(
            database,
            image_root,
            names,
            settings,
            mask_root=options.mask_root,
            num_threads=options.num_threads,
        )

    # ---------------------------------------------------------------- matching

    def match(self, database: Path, pairing: Pairing, options: MatchingOptions) -> None:
        matching = pycolmap.FeatureMatchingOptions()
        matching.max_num_matches = options.max_num_matches
        matching.guided_matching = options.guided
        matching.num_threads = options.num_threads
        ensure_descriptors(database)
        common: dict[str, Any] = {
            "matching_options": matching,
            "verification_options": verification_options(options),
            "device": self.device,
        }
        with native_output_to_log():
            if isinstance(pairing, ExhaustivePairing):
                exhaustive = pycolmap.ExhaustivePairingOptions()
                exhaustive.block_size = pairing.block_size
                pycolmap.match_exhaustive(database, pairing_options=exhaustive, **common)
            elif isinstance(pairing, SequentialPairing):
                sequential = pycolmap.SequentialPairingOptions()
                sequential.overlap = pairing.overlap
                if pairing.loop_detection:
                    if pairing.vocab_tree is None:
                        raise ValueError("loop detection needs a vocabulary tree")
                    sequential.loop_detection = True
                    sequential.vocab_tree_path = str(pairing.vocab_tree)
                pycolmap.match_sequential(database, pairing_options=sequential, **common)
            elif isinstance(pairing, SpatialPairing):
                spatial = pycolmap.SpatialPairingOptions()
                spatial.max_num_neighbors = pairing.max_num_neighbors
                spatial.max_distance = pairing.max_distance
                spatial.ignore_z = pairing.ignore_z
                pycolmap.match_spatial(database, pairing_options=spatial, **common)
            elif isinstance(pairing, VocabTreePairing):
                vocab = pycolmap.VocabTreePairingOptions()
                vocab.vocab_tree_path = str(pairing.vocab_tree)
                vocab.num_images = pairing.num_images
                if pairing.match_list is not None:
                    vocab.match_list_path = str(pairing.match_list)
                pycolmap.match_vocabtree(database, pairing_options=vocab, **common)
            elif isinstance(pairing, ImportedPairs):
                imported = pycolmap.ImportedPairingOptions()
                imported.match_list_path = str(pairing.pairs_file)
                pycolmap.match_image_pairs(database, pairing_options=imported, **common)
            else:  # pragma: no cover - the union is closed
                raise TypeError(f"unknown pairing {pairing!r}")

    def build_vocab_tree(
        self, database: Path, output: Path, *, num_words: int | None = None
    ) -> Path:
        with pycolmap.Database.open(database) as db:
            chunks = [
                db.read_descriptors(image.image_id).data
                for image in db.read_all_images()
                if db.exists_descriptors(image.image_id)
            ]
        chunks = [c for c in chunks if len(c)]
        if num_words is None:
            num_words = tree_words(len(chunks))
        descriptors = np.concatenate(chunks, axis=0)
        available = len(descriptors)
        if available > TREE_DESCRIPTORS_PER_WORD * num_words:
            # k-means costs descriptors x words x iterations: a fixed random sample of 50 per
            # word trains the words as well (a 1000-image database holds millions)
            rng = np.random.default_rng(0)
            chosen = rng.choice(available, TREE_DESCRIPTORS_PER_WORD * num_words, replace=False)
            descriptors = descriptors[np.sort(chosen)]
        if len(descriptors) < 4 * num_words:
            num_words = max(16, len(descriptors) // 4)
        logger.info(
            "building a %d-word vocabulary tree from %d of the database's %d descriptors",
            num_words,
            len(descriptors),
            available,
        )
        index = pycolmap.VisualIndex.create(128, 64)
        build = pycolmap.VisualIndex.BuildOptions()
        build.num_visual_words = num_words
        build.num_iterations = 20
        build.num_rounds = 1
        with native_output_to_log():
            index.build(
                build,
                pycolmap.FeatureDescriptors(
                    pycolmap.FeatureExtractorType.SIFT, descriptors
                ).to_float(),
            )
        with atomic_path(output) as tmp:
            index.write(str(tmp))
        return output

    # ---------------------------------------------------------------- mapping

    def _pipeline_options(self, options: MappingOptions) -> pycolmap.IncrementalPipelineOptions:
        pipeline = pycolmap.IncrementalPipelineOptions()
        pipeline.multiple_models = options.multiple_models
        pipeline.min_num_matches = options.min_num_matches
        pipeline.num_threads = options.num_threads
        pipeline.random_seed = RANDOM_SEED
        pipeline.fix_existing_frames = options.fix_existing_images
        pipeline.constant_cameras = set(options.constant_camera_ids)
        if options.image_names:
            pipeline.image_names = list(options.image_names)
        if options.initial_pair is not None:
            pipeline.init_image_id1, pipeline.init_image_id2 = options.initial_pair
        if options.position_priors:
            pipeline.use_prior_position = True
            pipeline.use_robust_loss_on_prior_position = True
        if options.fast_global_adjustment:
            pipeline.ba_global_frames_ratio = FAST_GLOBAL_GROWTH
            pipeline.ba_global_points_ratio = FAST_GLOBAL_GROWTH
            pipeline.mapper.ba_global_ignore_redundant_points3D = True
        return pipeline

    def map(
        self, database: Path, image_root: Path, output: Path, options: MappingOptions
    ) -> list[Path]:
        pipeline = self._pipeline_options(options)
        sigma = options.gps_noise_m
        with (
            native_output_to_log(),
            _scratch(output) as scratch,
            position_uncertainty(database, sigma, 2 * sigma)
            if options.position_priors
            else contextlib.nullcontext(),
        ):
            models = pycolmap.incremental_mapping(
                database,
                image_root,
                scratch,
                pipeline,
                input_path=str(options.input_model) if options.input_model else "",
            )
        return write_mapped_models(
            list(models.values()),
            output,
            continued=options.input_model is not None,
            database=database,
        )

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
        rec = read_model(input_model)
        with pycolmap.Database.open(database) as db:
            cache_options = pycolmap.DatabaseCacheOptions()
            cache_options.min_num_matches = min_num_matches
            with native_output_to_log():
                cache = pycolmap.DatabaseCache.create(db, cache_options)
        mapper = pycolmap.IncrementalMapper(cache)
        mapper_options = pycolmap.IncrementalMapperOptions()
        mapper_options.fix_existing_frames = True  # the model's own images never move
        mapper_options.random_seed = RANDOM_SEED
        triangulation = pycolmap.IncrementalTriangulatorOptions()
        triangulation.random_seed = RANDOM_SEED
        adjustment = _registration_adjustment()
        wanted = list(dict.fromkeys(image_names))
        with native_output_to_log():
            mapper.begin_reconstruction(rec)
            by_name = {image.name: image_id for image_id, image in rec.images.items()}
            pending = [
                by_name[n] for n in wanted if n in by_name and not rec.images[by_name[n]].has_pose
            ]
            # Passes in sequence order until nothing more registers: a frame far from the
            # map may register once its neighbours have added points.
            count = 0
            while pending:
                still = []
                for image_id in pending:
                    if not mapper.register_next_image(mapper_options, image_id):
                        still.append(image_id)
                        continue
                    mapper.triangulate_image(triangulation, image_id)
                    count += 1
                    if count % REFINE_EVERY == 0:
                        mapper.iterative_local_refinement(
                            LOCAL_REFINEMENTS,
                            LOCAL_REFINEMENT_CHANGE,
                            mapper_options,
                            adjustment,
                            triangulation,
                            image_id,
                        )
                if len(still) == len(pending):
                    break
                pending = still
            mapper.end_reconstruction(False)
        # ending the reconstruction tears it down: images left without a pose are removed
        registered = [
            n
            for n in wanted
            if n in by_name and rec.exists_image(by_name[n]) and rec.images[by_name[n]].has_pose
        ]
        failed = [n for n in wanted if n not in set(registered)]
        write_model(rec, output_model)
        logger.info("registered %d of %d images", len(registered), len(wanted))
        return RegistrationReport(registered, failed)

    def bundle_adjust(self, model: Path, output: Path, options: BundleOptions) -> Path:
        rec = read_model(model)
        ba = pycolmap.BundleAdjustmentOptions()
        ba.refine_focal_length = options.refine_focal_length
        ba.refine_principal_point = options.refine_principal_point
        ba.refine_extra_params = options.refine_extra_params
        ba.print_summary = False
        ba.ceres.solver_options.max_num_iterations = options.max_num_iterations
        config = pycolmap.BundleAdjustmentConfig()
        registered = set(rec.reg_image_ids())
        for image_id in registered:
            config.add_image(image_id)
        for camera_id in options.constant_camera_ids:
            if rec.exists_camera(camera_id):
                config.set_constant_cam_intrinsics(camera_id)
        constant = sorted(options.constant_image_ids & registered)
        for frame_id in sorted({rec.images[image_id].frame_id for image_id in constant}):
            config.set_constant_rig_from_world_pose(frame_id)
        if len(constant) < 2:
            config.fix_gauge(pycolmap.BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD)
        with native_output_to_log():
            pycolmap.create_default_bundle_adjuster(ba, config, rec).solve()
        return write_model(rec, output)

    def triangulate(self, model: Path, database: Path, image_root: Path, output: Path) -> Path:
        rec = read_model(model)
        with native_output_to_log(), _scratch(output) as scratch:
            result = pycolmap.triangulate_points(
                rec, database, image_root, scratch, clear_points=False
            )
        return write_model(result, output)


@contextlib.contextmanager
def _complete_masks(mask_root: Path, image_root: Path, names: Sequence[str]) -> Iterator[Path]:
    """A mask root where every image has a mask: COLMAP skips an image whose mask is missing.

    Images with a mask in `mask_root` get it (linked); the others get an all-white
    mask (features everywhere), in a temporary tree removed afterwards.
    """
    if all((mask_root / f"{n}.png").is_file() for n in names):
        yield mask_root
        return
    with tempfile.TemporaryDirectory(prefix="rdc_masks_") as tmp:
        for name in names:
            target = Path(tmp) / f"{name}.png"
            target.parent.mkdir(parents=True, exist_ok=True)
            mask = mask_root / f"{name}.png"
            if mask.is_file():
                target.symlink_to(mask.resolve())
            else:
                with Image.open(image_root / name) as image:
                    size = image.size
                Image.new("L", size, 255).save(target)
        yield Path(tmp)


class _scratch:
    """A scratch folder beside `final` for pycolmap to write into, removed afterwards."""

    def __init__(self, final: Path):
        self.path = Path(final).parent / f".{Path(final).name}.scratch"

    def __enter__(self) -> Path:
        if self.path.exists():
            shutil.rmtree(self.path)
        self.path.mkdir(parents=True)
        return self.path

    def __exit__(self, *exc: object) -> None:
        shutil.rmtree(self.path, ignore_errors=True)


def _registration_adjustment() -> pycolmap.BundleAdjustmentOptions:
    """`register`'s local bundle adjustments: poses and points, the cameras as they are."""
    adjustment = pycolmap.BundleAdjustmentOptions()
    adjustment.refine_focal_length = False
    adjustment.refine_principal_point = False
    adjustment.refine_extra_params = False
    adjustment.print_summary = False
    return adjustment
