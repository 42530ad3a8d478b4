"""Steps 4 and 5: the thorough photogrammetry and its georegistration.

Step 4 (`thorough_photogrammetry`, the step's function
`rdc.sfm.step.run_thorough_photogrammetry`): features of the individual pictures and of the video
frames sampled for the thorough scan (`video_frames_for_thorough_scan.txt`),
into `scan_thorough.db` whose rows steps 2 and 3 reserved; matching by
`--match_method`; incremental mapping into `Thorough/<n>` (several models with
`--multiple_models`); a final bundle adjustment of the biggest model that also
refines the distortion and the principal points. Only the video cameras a calibration
gives are held: intrinsics from telemetry are refined with the pictures' cameras, and
`Thorough/video_cameras.json` gives each video camera's prior and refined values, gated
by `--max_focal_change` (`rdc.sfm.video_cameras`).

Step 5 (`georegister_thorough`, the step's function `rdc.sfm.step.run_georegistration`):
the biggest model aligned onto the GPS positions of `georef.txt` (RANSAC, 5 m, as the
original's model_aligner call), written to `Thorough/georef` and as the first
`Thorough/georef_full`.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import pycolmap

from rdc.errors import RdcError
from rdc.formats.colmap_model import model_format, read_model, write_model
from rdc.formats.lists import read_georef
from rdc.frames import cam_from_world_from_ned_quat
from rdc.fsutil import atomic_path
from rdc.layout import Workspace
from rdc.media.metadata import QUATERNION_COLUMNS, read_video_metadata
from rdc.options import FocalGate, GlobalAdjustment, MatchMethod
from rdc.sfm.align import georegister
from rdc.sfm.backend import (
    BundleOptions,
    ExhaustivePairing,
    ExtractionOptions,
    ImportedPairs,
    MappingOptions,
    MatchingOptions,
    Pairing,
    PhotogrammetryBackend,
    SpatialPairing,
    VocabTreePairing,
)
from rdc.sfm.initial_pair import picture_pairs_by_inliers
from rdc.sfm.pairs import database_priors, prior_pairs, sequence_pairs, write_pairs
from rdc.sfm.profile import ProfiledBackend
from rdc.sfm.pycolmap_backend import PycolmapBackend
from rdc.sfm.quality import GPS_NOISE_M, Gate, ModelQuality, gate_of, model_quality, problems
from rdc.sfm.video_cameras import (
    CameraChange,
    calibrated_cameras,
    camera_changes,
    check_changes,
    free_adjustment,
    video_cameras,
    write_changes,
)
from rdc.step_options import SfmStepOptions, ThoroughStepOptions

logger = logging.getLogger(__name__)

GEOREGISTRATION_MAX_ERROR_M = 5.0
SPATIAL_NEIGHBOURS = 50
"""Images matched with each one by `--match_method spatial`: its nearest by horizontal GPS
distance (COLMAP's defaults). A pair whose views do not overlap costs over ten times one
whose views do (the geometric verification runs to its last trial), so the pairs are what
the thorough photogrammetry's time is made of, and exhaustive matching's grow with the
square of the images: 4950 for the small demo scene's 100 (the times of both:
docs/sfm_profile.md, "Figures behind some defaults of steps 4, 8 and 9")."""
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


def backend_for(colmap: Path | None) -> PhotogrammetryBackend:
    """The photogrammetry backend of `--colmap`: that executable (checked: it must run
    `colmap help` and be COLMAP 3), else pycolmap."""
    if colmap is not None:
        from rdc.sfm.colmap_backend import ColmapBackend

        return ColmapBackend(colmap)
    return PycolmapBackend()


def thorough_images(workspace: Workspace) -> list[str]:
    """Image names (relative to the image root) of the thorough photogrammetry."""
    root = workspace.colmap_img_root
    pictures = sorted(
        p.relative_to(root).as_posix()
        for p in workspace.individual_pictures.rglob("*")
        if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
    )
    frames_list = workspace.video_frames_for_thorough_scan
    frames = frames_list.read_text().split() if frames_list.is_file() else []
    return pictures + [f for f in frames if f not in set(pictures)]


def _checked_vocab_tree(tree: Path, backend: PhotogrammetryBackend) -> Path:
    if not tree.is_file():
        raise RdcError(
            "vocabulary tree not found",
            path=tree,
            fix="give the right --vocab_tree, or leave it out to build one from the images",
        )
    if backend.name == PycolmapBackend.name and _is_colmap3_tree(tree):
        # pycolmap 4 aborts the whole process (SIGABRT) on a tree in COLMAP 3's format
        raise RdcError(
            "a vocabulary tree in COLMAP 3's format (e.g. the downloadable ones), which "
            "pycolmap 4 cannot read",
            path=tree,
            fix="leave --vocab_tree out (a tree is built from the database's descriptors), or "
            "use it with a COLMAP 3 executable (--colmap)",
        )
    return tree


def _is_colmap3_tree(tree: Path) -> bool:
    from rdc.sfm.colmap_backend import vocab_tree_kind

    return vocab_tree_kind(tree) == "colmap3"


def workspace_vocab_tree(
    vocab_tree: Path | None, workspace: Workspace, backend: PhotogrammetryBackend
) -> Path:
    """`--vocab_tree`, else the workspace's `indexed_vocab_tree.bin`, built from the thorough
    database's descriptors when it is not there yet (or was built by a COLMAP 3 executable
    and the backend is pycolmap's)."""
    if vocab_tree is not None:
        return _checked_vocab_tree(vocab_tree, backend)
    tree = workspace.indexed_vocab_tree
    if tree.is_file() and not (backend.name == PycolmapBackend.name and _is_colmap3_tree(tree)):
        return tree
    return backend.build_vocab_tree(workspace.thorough_db, tree)


def _pairing(
    workspace: Workspace,
    options: SfmStepOptions,
    backend: PhotogrammetryBackend,
    names: list[str],
    pairs_file: Path,
) -> Pairing:
    n_images = len(names)
    method = options.match_method
    if method is MatchMethod.EXHAUSTIVE:
        return ExhaustivePairing()
    if method in (MatchMethod.SPATIAL, MatchMethod.AUTO):
        orientations, _ = video_priors(workspace.full_metadata)
        priors = database_priors(workspace.thorough_db, names, orientations)
        method = matching_of(method, len(priors), n_images)
    if method is MatchMethod.SPATIAL:
        if len(priors) >= 2 and not any(" " in name for name in names):
            pairs = prior_pairs(priors)
            unplaced = [name for name in names if name not in priors]
            along = sequence_pairs(unplaced)
            logger.info(
                "%d pairs from the positions of %d images (%d with an orientation), %d along "
                "the folders of the %d without a position",
                len(pairs),
                len(priors),
                sum(p.direction is not None for p in priors.values()),
                len(along),
                len(unplaced),
            )
            return ImportedPairs(pairs_file=write_pairs(pairs_file, pairs + along))
        return SpatialPairing(max_num_neighbors=min(SPATIAL_NEIGHBOURS, max(5, n_images - 1)))
    tree = options.vocab_tree
    if tree is None:
        tree = backend.build_vocab_tree(workspace.thorough_db, workspace.indexed_vocab_tree)
    else:
        _checked_vocab_tree(tree, backend)
    return VocabTreePairing(vocab_tree=tree, num_images=min(100, max(5, n_images - 1)))


AUTO_SPATIAL_SHARE = 0.8
"""`--match_method auto` pairs by position when at least this share of the images has one."""


def matching_of(method: MatchMethod, with_position: int, images: int) -> MatchMethod:
    """The matching `--match_method` gives for `images` of which `with_position` have a
    position prior: `auto` is spatial when at least `AUTO_SPATIAL_SHARE` of them have one
    (the others are paired along their folders, then given the second chance of the images
    left out, by retrieval, after mapping: the small demo's video without telemetry gives 5
    of its 100 images), the vocabulary tree otherwise."""
    if method is not MatchMethod.AUTO:
        return method
    placed = with_position >= 2 and with_position >= AUTO_SPATIAL_SHARE * images
    chosen = MatchMethod.SPATIAL if placed else MatchMethod.VOCAB_TREE
    logger.info(
        "--match_method auto: %s (%d of %d images with a position prior)",
        chosen, with_position, images,
    )  # fmt: skip
    return chosen


def prior_positions(database: Path, names: list[str]) -> dict[str, np.ndarray]:
    """name -> position prior (world frame) of the images of `names` that have one."""
    return {name: prior.position for name, prior in database_priors(database, names).items()}


def thorough_photogrammetry(workspace: Workspace, options: ThoroughStepOptions) -> Path:
    """Features, matches and the gated mapping of the workspace's thorough images
    (`thorough_images`) into `Thorough/<n>`; the model kept."""
    backend = ProfiledBackend(backend_for(options.colmap))
    names = thorough_images(workspace)
    if len(names) < 2:
        raise RdcError(
            f"only {len(names)} image(s) for the thorough photogrammetry",
            path=workspace.colmap_img_root,
            fix="add pictures, or videos whose frames can be sampled (steps 2 and 3)",
        )
    if not workspace.thorough_db.is_file():
        raise RdcError("no database", path=workspace.thorough_db, fix="run steps 2 and 3 first")
    logger.info("thorough photogrammetry on %d images", len(names))
    database = workspace.thorough_db
    backend.extract_features(
        database,
        workspace.colmap_img_root,
        names,
        ExtractionOptions(
            camera_model=options.generic_model,
            mask_root=workspace.masks,
            more_features=options.more_sift_features,
        ),
    )
    matching = MatchingOptions(
        max_num_matches=options.max_num_matches, guided=options.guided_matching
    )
    with tempfile.TemporaryDirectory(prefix="rdc_pairs_") as scratch:
        backend.match(
            database,
            _pairing(workspace, options, backend, names, Path(scratch) / "pairs.txt"),
            matching,
        )
    mapping = ThoroughMapping(workspace, options, backend, names, gate_of(options))
    with atomic_path(workspace.thorough) as tmp:
        best = mapping.run(tmp, matching)
        changes = record_video_cameras(workspace, backend, best, options)
    logger.info("thorough photogrammetry: %s", backend.profile.describe())
    backend.profile.write(workspace.sfm_profile("thorough_photogrammetry"))
    check_changes(
        changes,
        options.max_focal_change,
        options.focal_gate is FocalGate.STOP,
        workspace.video_cameras,
    )
    return workspace.thorough / best.name


def record_video_cameras(
    workspace: Workspace,
    backend: PhotogrammetryBackend,
    model: Path,
    options: ThoroughStepOptions,
) -> list[CameraChange]:
    """The video cameras' prior and refined intrinsics in `model`, written beside it
    (`video_cameras.json`); a calibration checked by a free bundle adjustment of a copy."""
    cameras = video_cameras(workspace.videos)
    rec = read_model(model)
    calibrated = [
        i for i, c in cameras.items() if c.origin == "calibration" and rec.exists_camera(i)
    ]
    free = free_adjustment(backend, model) if calibrated else None
    changes = camera_changes(workspace.thorough_db, rec, cameras, free)
    write_changes(model.parent / workspace.video_cameras.name, changes, options.max_focal_change)
    return changes


class ThoroughMapping:
    """Step 4's mapping with its quality gate (`rdc.sfm.quality`) and remedies, in order:

    1. mapping started from the best connected pair of pictures (`rdc.sfm.initial_pair`),
       with the GPS priors where at least 3 images have one;
    2. mapping started where the mapper chooses;
    3. the images left out matched with every image of the scan, and mapping again.

    After each mapping the images left out get a second chance (retrieval among the
    registered images by the vocabulary tree, then registration) and the model its final
    bundle adjustment. The first model that passes the gate is kept; when none does, the
    step stops with the figures at fault, never passing a wrong model on.
    """

    def __init__(
        self,
        workspace: Workspace,
        options: ThoroughStepOptions,
        backend: PhotogrammetryBackend,
        names: list[str],
        gate: Gate | None = None,
    ):
        self.options = options
        self.gate = gate or Gate()
        self.backend = backend
        self.names = names
        self.workspace = workspace
        self.database = self.workspace.thorough_db
        self.positions = prior_positions(self.database, names)
        self.use_priors = len(self.positions) >= 3 and backend.name == PycolmapBackend.name
        self.constant = calibrated_cameras(workspace.videos)

    def run(self, folder: Path, matching: MatchingOptions) -> Path:
        starts = picture_pairs_by_inliers(self.database, self.names)[:1]
        attempts: list[tuple[str, tuple[int, int] | None]] = [
            (f"started from pictures {pair[0]} and {pair[1]}", pair) for pair in starts
        ] + [("started where the mapper chose", None)]
        failures: list[str] = []
        for number, (how, start) in enumerate(attempts, 1):
            model, found = self._attempt(folder, start, number, how)
            if not found:
                return model
            failures.append(f"{how}: " + "; ".join(found))
        left_out = self._quality(model).missing if model.exists() else tuple(self.names)
        if left_out:
            logger.warning(
                "the thorough model fails its checks: %d images left out matched with every "
                "image of the scan, and mapping again",
                len(left_out),
            )
            self._match_left_out(left_out, matching)
            again = picture_pairs_by_inliers(self.database, self.names)[:1]
            model, found = self._attempt(
                folder, again[0] if again else None, len(attempts) + 1, "after more pairs"
            )
            if not found:
                return model
            failures.append(
                "after matching the images left out with every image: " + "; ".join(found)
            )
        raise RdcError(
            "the thorough model is wrong, whatever the start: " + " | ".join(failures),
            path=self.database,
            fix="check the pictures and video frames overlap and their GPS positions are right "
            "(the images named above); try --match_method exhaustive, more --total_frames, or "
            "pictures taken for photogrammetry",
        )

    def _attempt(
        self, folder: Path, start: tuple[int, int] | None, number: int, how: str
    ) -> tuple[Path, list[str]]:
        if folder.exists():
            shutil.rmtree(folder)  # the previous attempt's
        try:
            models = self.backend.map(
                self.database,
                self.workspace.colmap_img_root,
                folder,
                MappingOptions(
                    multiple_models=self.options.multiple_models,
                    constant_camera_ids=self.constant,
                    image_names=tuple(self.names),
                    initial_pair=start,
                    position_priors=self.use_priors,
                    gps_noise_m=GPS_NOISE_M,
                    fast_global_adjustment=self.options.global_adjustment is GlobalAdjustment.FAST,
                ),
            )
        except RdcError as error:
            logger.warning("mapping %d (%s): %s", number, how, error)
            return folder / "0", ["the mapper built no model"]
        best = models[0]
        if not self.options.multiple_models:
            for other in models[1:]:
                shutil.rmtree(other)
        self._second_chance(best)
        # The original's last `colmap bundle_adjuster`, refining the distortion and the
        # principal point too (neither EXIF nor telemetry gives one); only calibrations stay.
        self.backend.bundle_adjust(
            best,
            best,
            BundleOptions(
                refine_extra_params=True,
                refine_principal_point=True,
                constant_camera_ids=self.constant,
            ),
        )
        quality = self._quality(best)
        found = problems(quality, self.gate, metric=self.use_priors)
        logger.log(
            logging.INFO if not found else logging.WARNING,
            "mapping %d (%s): %s%s",
            number,
            how,
            quality.describe(),
            "" if not found else " -- " + "; ".join(found),
        )
        return best, found

    def _quality(self, model: Path) -> ModelQuality:
        return model_quality(
            "thorough model", read_model(model), self.names, self.positions, gate=self.gate
        )

    def _second_chance(self, model: Path) -> None:
        """Images the mapper left out: matched with the images the vocabulary tree finds
        like them, then registered into the model."""
        rec = read_model(model)
        posed = {im.name for im in rec.images.values() if im.has_pose}
        left_out = [n for n in self.names if n not in posed]
        if not left_out:
            return
        tree = workspace_vocab_tree(self.options.vocab_tree, self.workspace, self.backend)
        with tempfile.TemporaryDirectory(prefix="rdc_left_out_") as scratch:
            listed = Path(scratch) / "left_out.txt"
            listed.write_text("".join(f"{n}\n" for n in left_out))
            self.backend.match(
                self.database,
                VocabTreePairing(
                    vocab_tree=tree,
                    num_images=min(50, max(5, len(self.names) - 1)),
                    match_list=listed,
                ),
                MatchingOptions(max_num_matches=self.options.max_num_matches),
            )
        report = self.backend.register(
            self.database, self.workspace.colmap_img_root, model, model, left_out
        )
        logger.info(
            "second chance: %d of the %d images left out registered",
            len(report.registered),
            len(left_out),
        )

    def _match_left_out(self, left_out: Sequence[str], matching: MatchingOptions) -> None:
        pairs = sorted(
            {(a, b) if a < b else (b, a) for a in left_out for b in self.names if a != b}
        )
        with tempfile.TemporaryDirectory(prefix="rdc_pairs_") as scratch:
            self.backend.match(
                self.database,
                ImportedPairs(pairs_file=write_pairs(Path(scratch) / "pairs.txt", sorted(pairs))),
                matching,
            )


def biggest_model(thorough: Path) -> Path:
    """The numbered model of `Thorough` with the most registered images."""
    candidates = (
        [p for p in thorough.iterdir() if p.name.isdigit() and model_format(p)]
        if thorough.is_dir()
        else []
    )
    if not candidates:
        raise RdcError("no thorough model", path=thorough, fix="run step 4 first")
    return max(candidates, key=lambda p: (read_model(p).num_reg_images(), -int(p.name)))


def video_priors(
    full_metadata: Path,
) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """From `full_metadata.csv`: measured `cam_from_world` rotations and each frame's video.

    Both by image name; frames without a (valid) orientation have no rotation.
    """
    if not full_metadata.is_file():
        return {}, {}
    table = read_video_metadata(full_metadata, required=("image_path", "video"))
    groups = dict(zip(table["image_path"], table["video"].astype(str), strict=True))
    return frame_orientations(table), groups


def frame_orientations(table: pd.DataFrame) -> dict[str, np.ndarray]:
    """image name -> measured `cam_from_world` rotation of the frames of a metadata table
    that have a valid orientation."""
    orientations: dict[str, np.ndarray] = {}
    if all(c in table for c in QUATERNION_COLUMNS):
        quaternions = table[list(QUATERNION_COLUMNS)].to_numpy(dtype=np.float64)
        valid = np.isfinite(quaternions).all(axis=1)
        if "location_valid" in table:
            valid &= table["location_valid"].to_numpy(dtype=bool)
        for name, q in zip(table["image_path"][valid], quaternions[valid], strict=True):
            orientations[name] = cam_from_world_from_ned_quat(q)
    return orientations


def georegister_thorough(workspace: Workspace, gate: Gate | None = None) -> list[Path]:
    """The biggest thorough model aligned onto the GPS of `georef.txt`, with the video
    orientations and per-video GPS bias of `full_metadata`, gated by `gate` (the default
    thresholds without); written as `Thorough/georef` and `Thorough/georef_full`."""
    rec = read_model(biggest_model(workspace.thorough))
    references = read_georef(workspace.georef_txt) if workspace.georef_txt.is_file() else {}
    orientations, groups = video_priors(workspace.full_metadata)
    names = [im.name for im in rec.images.values()]
    georegister(
        rec,
        references,
        max_error=GEOREGISTRATION_MAX_ERROR_M,
        orientations=orientations,
        groups=groups,
    )
    check_georegistration(rec, names, references, gate)
    write_model(rec, workspace.georef)
    write_model(rec, workspace.georef_full)
    return [workspace.georef, workspace.georef_full]


def check_georegistration(
    rec: pycolmap.Reconstruction,
    names: list[str],
    references: dict[str, np.ndarray],
    gate: Gate | None = None,
) -> None:
    """Step 5's gate: the georeferenced model's cameras within the GPS noise of their
    positions, at the GPS's scale (`rdc.sfm.quality`; `gate`, step 4's thresholds);
    `RdcError` naming the figure."""
    quality = model_quality("georeferenced model", rec, names, references, gate=gate)
    found = problems(quality, gate, metric=True)
    logger.info("%s", quality.describe())
    if found:
        raise RdcError(
            "the georegistration is implausible: " + "; ".join(found),
            fix="the thorough model (step 4) or the GPS positions of the images named are "
            "wrong: check them, then run step 4 again",
        )
