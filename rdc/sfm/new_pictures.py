"""`picture_localization.py`, step 2: the new pictures registered in the georeferenced model.

As COLMAP's FAQ "Register/localize new images into an existing reconstruction" and the
original's script:

1. the new pictures (`new_pictures.txt`) matched against the database's images by
   `--match_method`: `exhaustive`, every new picture against every image with features;
   `vocab_tree`, the vocabulary tree's nearest images of each new picture (COLMAP's
   `match_list_path`); `spatial`, by GPS priors (pairs matched before are skipped);
   `auto`, spatial when every new picture and most images have a GPS prior, the
   vocabulary tree otherwise;
2. registered into the model they can match: `Thorough/georef` (the thorough images,
   whose features are those of `scan_thorough.db`), or `Thorough/georef_extended` when
   an earlier run added pictures: image registration, or with `--map_new_images` the
   incremental mapper continuing from that model with its frames fixed;
3. bundle adjustment (`--bundle_adjuster_steps` iterations) in which the model's images
   keep their poses and its cameras their intrinsics: the model keeps its frame, so the
   lidar registration (`matrix_thorough.txt`, `aligned.mlp`) stays valid; the new
   cameras' distortion is refined, and their focal length only with
   `--refine_new_focal_lengths`: the registration of a camera's first picture refines it
   against the model's fixed points already (an EXIF focal length rounded to 551.1 px
   came out 552.1 px, the truth 551.9), while the adjustment, free to move the points
   too, drifted it by 0.7 to 1.6 % (fx and fy apart) with two pictures of a new camera,
   and with it their centres by 0.3 m along their lines of sight (the tiny scene's test;
   docs/scripts.md);
4. the result written as `Thorough/georef_extended`, and its new pictures (with their
   points) merged into `Thorough/georef_full` (when this step is done again, the
   pictures' earlier poses there are replaced).
"""

from __future__ import annotations

import logging
import tempfile
from pathlib import Path

import pycolmap

from rdc.errors import RdcError
from rdc.formats.colmap_model import images_by_name, model_format, read_model, write_model
from rdc.formats.lists import list_text, read_list
from rdc.fsutil import atomic_path
from rdc.layout import Workspace
from rdc.options import MatchMethod
from rdc.sfm.align import merge_models
from rdc.sfm.backend import (
    BundleOptions,
    ImportedPairs,
    MappingOptions,
    MatchingOptions,
    Pairing,
    PhotogrammetryBackend,
    SpatialPairing,
    VocabTreePairing,
)
from rdc.sfm.pairs import database_priors
from rdc.sfm.pycolmap_backend import images_without_features
from rdc.sfm.thorough import matching_of, workspace_vocab_tree
from rdc.step_options import NewPicturesRegistrationStepOptions

logger = logging.getLogger(__name__)


def read_new_pictures(workspace: Workspace) -> list[str]:
    """The image names of the pictures the last run added (`new_pictures.txt`)."""
    names = read_list(workspace.new_pictures_list)
    if not names:
        raise RdcError(
            "no list of new pictures",
            path=workspace.new_pictures_list,
            fix="run picture_localization.py from its step 1 (leave --begin_step out)",
        )
    return names


def base_model(workspace: Workspace) -> Path:
    """The model the new pictures are registered into (module docstring)."""
    if model_format(workspace.georef_extended) is not None:
        return workspace.georef_extended
    return workspace.georef


def _images_with_features(database: Path) -> list[str]:
    with pycolmap.Database.open(database) as db:
        names = [image.name for image in db.read_all_images()]
    without = set(images_without_features(database, names))
    return [name for name in names if name not in without]


def _pairing(
    options: NewPicturesRegistrationStepOptions,
    workspace: Workspace,
    backend: PhotogrammetryBackend,
    new: list[str],
    scratch: Path,
) -> Pairing:
    candidates = _images_with_features(workspace.thorough_db)
    method = options.match_method
    if method is MatchMethod.AUTO:
        placed = database_priors(workspace.thorough_db, candidates)
        unplaced_new = [name for name in new if name not in placed]
        if unplaced_new:  # COLMAP's spatial matcher would leave them unmatched
            logger.info(
                "--match_method auto: vocab_tree (%d of the %d new pictures without a GPS "
                "position)",
                len(unplaced_new), len(new),
            )  # fmt: skip
            method = MatchMethod.VOCAB_TREE
        else:
            method = matching_of(method, len(placed), len(candidates))
    if method is MatchMethod.SPATIAL:
        return SpatialPairing(max_num_neighbors=min(50, max(5, len(candidates) - 1)))
    if method is MatchMethod.EXHAUSTIVE:
        wanted = set(new)
        others = [name for name in candidates if name not in wanted]
        pairs = [(a, b) for i, a in enumerate(new) for b in [*new[i + 1 :], *others]]
        path = scratch / "pairs.txt"
        path.write_text("".join(f"{a} {b}\n" for a, b in pairs))
        return ImportedPairs(pairs_file=path)
    path = scratch / "new_pictures.txt"
    path.write_text(list_text(new))
    return VocabTreePairing(
        vocab_tree=workspace_vocab_tree(options.vocab_tree, workspace, backend),
        num_images=min(100, max(5, len(candidates) - 1)),
        match_list=path,
    )


def _without(rec: pycolmap.Reconstruction, names: set[str]) -> int:
    """Deregister the images of `rec` named in `names` (their points go); how many were."""
    count = 0
    for name, image_id in images_by_name(rec).items():
        if name in names and rec.images[image_id].has_pose:
            rec.deregister_frame(rec.images[image_id].frame_id)
            count += 1
    return count


def _reset_cameras(rec: pycolmap.Reconstruction, database: Path) -> None:
    """Give the cameras no registered image uses their parameters in `database` back."""
    used = {rec.images[i].camera_id for i in rec.reg_image_ids()}
    with pycolmap.Database.open(database) as db:
        for camera_id, camera in rec.cameras.items():
            if camera_id not in used and db.exists_camera(camera_id):
                camera.params = db.read_camera(camera_id).params


def register_new_pictures(
    options: NewPicturesRegistrationStepOptions,
    workspace: Workspace,
    backend: PhotogrammetryBackend,
    new: list[str],
) -> list[str]:
    """Steps 1 to 4 of the module docstring; the names of the pictures registered."""
    database, root = workspace.thorough_db, workspace.colmap_img_root
    wanted = set(new)
    with tempfile.TemporaryDirectory(prefix="rdc_new_pictures_") as scratch:
        backend.match(
            database,
            _pairing(options, workspace, backend, new, Path(scratch)),
            MatchingOptions(max_num_matches=options.max_num_matches),
        )
        source = into = base_model(workspace)
        base = read_model(source)
        if _without(base, wanted):  # this step done again: they are registered afresh
            _reset_cameras(base, database)
            source = write_model(base, Path(scratch) / "base")
        fixed_images = frozenset(base.reg_image_ids())
        fixed_cameras = frozenset(base.images[i].camera_id for i in fixed_images)
        logger.info(
            "registering %d new pictures into %s (%d images)", len(new), into, len(fixed_images)
        )
        with atomic_path(workspace.georef_extended) as extended:
            if options.map_new_images:
                names = sorted(base.images[i].name for i in fixed_images)
                backend.map(
                    database,
                    root,
                    extended,
                    MappingOptions(
                        input_model=source,
                        fix_existing_images=True,
                        constant_camera_ids=fixed_cameras,
                        image_names=tuple(names + new),
                    ),
                )
            else:
                backend.register(database, root, source, extended, new)
            backend.bundle_adjust(
                extended,
                extended,
                BundleOptions(
                    max_num_iterations=options.bundle_adjuster_steps,
                    refine_focal_length=options.refine_new_focal_lengths,
                    constant_camera_ids=fixed_cameras,
                    constant_image_ids=fixed_images,
                ),
            )
            rec = read_model(extended)
            by_name = images_by_name(rec)
            registered = [n for n in new if n in by_name and rec.images[by_name[n]].has_pose]
            if not registered:
                raise RdcError(
                    f"none of the {len(new)} new pictures could be registered in {into}",
                    path=workspace.new_pictures_list,
                    fix="check that they overlap the pictures of the reconstruction; try "
                    "--map_new_images or --match_method exhaustive, then pass --begin_step 2",
                )
    failed = [n for n in new if n not in set(registered)]
    if failed:
        logger.warning(
            "%d of the %d new pictures could not be registered: %s",
            len(failed),
            len(new),
            ", ".join(failed),
        )
    full = read_model(workspace.georef_full)
    _without(full, wanted)
    merged = merge_models(full, rec)
    for camera_id in {rec.images[by_name[n]].camera_id for n in registered} - fixed_cameras:
        merged.cameras[camera_id].params = list(rec.cameras[camera_id].params)  # as refined now
    write_model(merged, workspace.georef_full)
    logger.info("%d of %d new pictures registered", len(registered), len(new))
    return registered
