"""`PhotogrammetryBackend` driving a COLMAP executable (`--colmap`), tested with COLMAP 3.8.

Each operation runs one COLMAP command (`rdc.external.run_program`: the command
line and COLMAP's output go to the `--log` file), on the CPU unless `use_gpu`:

- `extract_features`: `feature_extractor` (an image list, masks, one camera per
  folder, existing image rows and their cameras reused);
- `match`: `exhaustive_matcher`, `sequential_matcher` (loop detection with a
  vocabulary tree), `spatial_matcher` (pose priors), `vocab_tree_matcher`,
  `matches_importer`;
- `build_vocab_tree`: `vocab_tree_builder`, a COLMAP 3 tree (pycolmap 4
  cannot read it, nor COLMAP 3.8 a pycolmap one: both abort);
- `map`: `mapper`, from scratch or continuing an input model
  (`--Mapper.fix_existing_images`);
- `register`: `image_registrator`, `point_triangulator` between passes;
- `bundle_adjust`: `bundle_adjuster`;
- `triangulate`: `point_triangulator --clear_points 0`.

The database stays the one pycolmap uses elsewhere: `rdc.sfm.colmap_database`
makes it readable and writable by both (COLMAP 3.8 cannot open a pycolmap 4
database as it is) and gives the images COLMAP creates the frames pycolmap
needs. Models go to COLMAP through pycolmap's binary files (3.8 reads them,
ignoring rigs and frames) and come back rewritten by pycolmap, with a rig per
camera and a frame per image.

COLMAP 3.8 cannot keep only some cameras' intrinsics constant (its
`--Mapper.ba_refine_*` and `--BundleAdjustment.refine_*` flags are for all
cameras), nor only some images' poses (`--BundleAdjustment.refine_extrinsics`
is for all). When `constant_camera_ids` covers every camera involved, or none,
the flags say it exactly; when it covers only some (e.g. video cameras known
from metadata beside pictures' cameras), and when `constant_image_ids` holds
some images but not all, that one `map` or `bundle_adjust` is done by pycolmap
on the same files instead, with a warning: the result is the one asked for.
So is a match whose vocabulary tree was built by pycolmap (3.8 aborts on it).
"""

from __future__ import annotations

import contextlib
import logging
import re
import shutil
import subprocess
import tempfile
from collections.abc import Iterator, Sequence
from functools import lru_cache
from pathlib import Path

import numpy as np
import pycolmap

from rdc.errors import RdcError
from rdc.external import run_program
from rdc.formats.colmap_model import images_by_name, read_model, write_model
from rdc.fsutil import atomic_path
from rdc.sfm.backend import (
    FAST_GLOBAL_GROWTH,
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
from rdc.sfm.colmap_database import (
    complete_for_pycolmap,
    prepare_for_colmap3,
    write_prior_positions,
)
from rdc.sfm.pycolmap_backend import (
    PycolmapBackend,
    _complete_masks,
    ensure_descriptors,
    finish_extraction,
    forget_empty_features,
)

logger = logging.getLogger(__name__)

TESTED_VERSION = (3, 8)
INSTALL_FIX = (
    "give --colmap the path of a COLMAP 3 executable (tested: 3.8; on Debian or Ubuntu "
    "`apt-get install colmap`), or leave --colmap out: pycolmap does the same work"
)
_VERSION = re.compile(r"COLMAP (\d+)\.(\d+)")


@lru_cache(maxsize=8)
def _checked_version(executable: str) -> tuple[int, int]:
    """Run `colmap help` (it must work) and read the version `colmap database_creator -h`
    prints first. COLMAP 4 is refused: its options and database differ."""
    run_program([executable, "help"], fix=INSTALL_FIX)
    completed = run_program([executable, "database_creator", "-h"], fix=INSTALL_FIX)
    found = _VERSION.search("\n".join(completed.stdout_tail + completed.stderr_tail))
    if found is None:
        raise RdcError(
            "this does not say it is COLMAP (no 'COLMAP <version>' in its help)",
            path=executable,
            fix=INSTALL_FIX,
        )
    version = (int(found.group(1)), int(found.group(2)))
    if version[0] != 3:
        raise RdcError(
            f"COLMAP {version[0]}.{version[1]}: rdc drives the command line of COLMAP 3 "
            "(tested with 3.8); COLMAP 4 renamed its options and changed its database",
            path=executable,
            fix=INSTALL_FIX,
        )
    if version != TESTED_VERSION:
        logger.warning(
            "COLMAP %d.%d at %s: rdc was tested with COLMAP %d.%d",
            *version,
            executable,
            *TESTED_VERSION,
        )
    return version


def vocab_tree_kind(path: Path) -> str | None:
    """`"colmap3"` for a tree in the format of COLMAP 3's `vocab_tree_builder`, `"pycolmap4"`
    for one written by pycolmap 4 (`VisualIndex.write`), None when unknown.

    Each program aborts (SIGABRT) on the other's trees, so they are told apart first.
    """
    with Path(path).open("rb") as stream:
        head = stream.read(16)
    if len(head) < 16:
        return None
    num_words, dimension = (int(v) for v in np.frombuffer(head, dtype="<u8"))
    if dimension == 128 and 0 < num_words < 2**32:
        return "colmap3"
    if tuple(int(v) for v in np.frombuffer(head[:12], dtype="<i4"))[1:] == (128, 64):
        return "pycolmap4"
    return None


def _help_of(executable: Path | str, command: str) -> str | None:
    """What `executable command -h` prints, or None when it cannot run or fails."""
    try:
        probe = subprocess.run(
            [str(executable), command, "-h"],
            capture_output=True,
            text=True,
            check=False,
            stdin=subprocess.DEVNULL,
        )
    except OSError:
        return None
    return probe.stdout + probe.stderr if probe.returncode == 0 else None


def supports_delaunay_meshing(executable: Path | str) -> bool:
    """Whether this COLMAP's `delaunay_mesher` works: it needs CGAL, which Debian's COLMAP 3.8
    lacks (it then prints "Delaunay meshing requires CGAL" and exits with status 1)."""
    text = _help_of(executable, "delaunay_mesher")
    return text is not None and "requires CGAL" not in text


def supports_patch_match(executable: Path | str) -> bool:
    """Whether this COLMAP runs `patch_match_stereo`: it needs CUDA, which Debian's COLMAP 3.8
    lacks (it then prints "Dense stereo reconstruction requires CUDA")."""
    text = _help_of(executable, "patch_match_stereo")
    return text is not None and "requires CUDA" not in text


def _flag(value: bool) -> str:
    return "1" if value else "0"


@contextlib.contextmanager
def _list_file(names: Sequence[str], near: Path) -> Iterator[Path]:
    """A temporary file of `names`, one a line."""
    with tempfile.NamedTemporaryFile(
        "w", prefix=".rdc_list_", suffix=".txt", dir=near, delete=False
    ) as stream:
        stream.write("".join(f"{name}\n" for name in names))
    path = Path(stream.name)
    try:
        yield path
    finally:
        path.unlink(missing_ok=True)


@contextlib.contextmanager
def _scratch_dir(near: Path) -> Iterator[Path]:
    Path(near).mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".rdc_colmap_", dir=near) as folder:
        yield Path(folder)


def _export_model(model: Path, folder: Path) -> Path:
    """`model` as binary files COLMAP 3 reads (pycolmap's: registered images only)."""
    folder.mkdir(parents=True, exist_ok=True)
    read_model(model).write_binary(str(folder))
    return folder


def _import_model(folder: Path, output: Path) -> Path:
    """The model COLMAP wrote in `folder`, rewritten by pycolmap (rigs and frames) at `output`."""
    return write_model(read_model(folder), output)


def _database_cameras(database: Path, names: Sequence[str] = ()) -> set[int]:
    """Cameras of `names` (default: of every image with keypoints)."""
    with pycolmap.Database.open(database) as db:
        wanted = set(names)
        return {
            image.camera_id
            for image in db.read_all_images()
            if (image.name in wanted if wanted else db.num_keypoints_for_image(image.image_id))
        }


def restore_frame(rec: pycolmap.Reconstruction, reference: pycolmap.Reconstruction) -> float:
    """Move `rec` by the similarity that best puts its images onto their poses in `reference`.

    COLMAP 3.8's mapper normalizes the model (centre and scale) after each global
    bundle adjustment, even with `--Mapper.fix_existing_images 1`: the images held
    fixed come back moved by a similarity, which this undoes. Least squares over
    the images posed in both (rotations, then scale and translation from the
    centres). Returns the largest centre distance left, in `reference` units.
    """
    ours = {rec.images[i].name: rec.images[i] for i in rec.reg_image_ids()}
    theirs = {reference.images[i].name: reference.images[i] for i in reference.reg_image_ids()}
    common = sorted(set(ours) & set(theirs))
    if not common:
        raise RdcError("the mapped model lost every image of its input model")
    r_in = np.array([theirs[n].cam_from_world().rotation.matrix() for n in common])
    r_out = np.array([ours[n].cam_from_world().rotation.matrix() for n in common])
    c_in = np.array([theirs[n].projection_center() for n in common])
    c_out = np.array([ours[n].projection_center() for n in common])
    u, _, vt = np.linalg.svd(np.einsum("kji,kjl->il", r_in, r_out))
    rotation = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt  # in_from_out
    mu_in, mu_out = c_in.mean(axis=0), c_out.mean(axis=0)
    spread = ((c_out - mu_out) ** 2).sum()
    scale = (
        float(np.einsum("ki,ki->", c_in - mu_in, (c_out - mu_out) @ rotation.T) / spread)
        if len(common) > 1 and spread > 0
        else 1.0
    )
    translation = mu_in - scale * rotation @ mu_out
    rec.transform(pycolmap.Sim3d(scale, pycolmap.Rotation3d(rotation), translation))
    moved = np.array([rec.images[ours[n].image_id].projection_center() for n in common]) - c_in
    return float(np.linalg.norm(moved, axis=1).max())


class ColmapBackend:
    """The photogrammetry of steps 4 to 7 by a COLMAP 3 executable (see the module docstring)."""

    name = "colmap"

    def __init__(self, executable: Path | str, *, use_gpu: bool = False):
        self.executable = Path(executable)
        self.version = _checked_version(str(self.executable))
        self.use_gpu = use_gpu
        self._fallback = PycolmapBackend()

    def _run(self, command: str, *args: object) -> None:
        # COLMAP's log (Ceres's too) to its stderr, which goes to rdc's --log, not to a
        # file per command in /tmp, where glog writes by default
        argv = [str(self.executable), command, "--log_to_stderr", "1", *(str(a) for a in args)]
        completed = run_program(argv, fix=f"see COLMAP's output in the --log file; {INSTALL_FIX}")
        # COLMAP 3.8 can report a database error and still exit with status 0.
        text = "\n".join(completed.stderr_tail + completed.stdout_tail)
        if "SQLite error" in text:
            raise RdcError(
                f"COLMAP {command} could not use the database:\n{text[-2000:]}",
                fix="see COLMAP's output in the --log file",
            )

    def _database(self, database: Path) -> None:
        prepare_for_colmap3(database)

    # ---------------------------------------------------------------- features

    def extract_features(
        self,
        database: Path,
        image_root: Path,
        image_names: Sequence[str],
        options: ExtractionOptions,
    ) -> None:
        names = images_to_extract(image_root, image_names)
        self._database(database)
        if not names:  # COLMAP reads every image of the root when its list is empty
            return
        forget_empty_features(database, names)
        args: list[object] = [
            "--database_path", database,
            "--image_path", image_root,
            "--ImageReader.camera_model", options.camera_model,
            "--ImageReader.single_camera_per_folder", "1",
            "--SiftExtraction.use_gpu", _flag(self.use_gpu),
            "--SiftExtraction.num_threads", options.num_threads,
            "--SiftExtraction.max_image_size", options.max_image_size,
            "--SiftExtraction.max_num_features", options.max_num_features,
            "--SiftExtraction.first_octave", options.first_octave,
            "--SiftExtraction.domain_size_pooling", _flag(options.more_features),
            "--SiftExtraction.estimate_affine_shape", _flag(options.more_features),
        ]  # fmt: skip
        with contextlib.ExitStack() as stack:
            image_list = stack.enter_context(_list_file(names, Path(database).parent))
            args += ["--image_list_path", image_list]
            if options.mask_root is not None:
                masks = stack.enter_context(_complete_masks(options.mask_root, image_root, names))
                args += ["--ImageReader.mask_path", masks]
            logger.info("extracting features of %d images with COLMAP", len(names))
            self._run("feature_extractor", *args)
        complete_for_pycolmap(database)
        finish_extraction(database, names)

    # ---------------------------------------------------------------- matching

    def _matching_args(self, database: Path, options: MatchingOptions) -> list[object]:
        return [
            "--database_path", database,
            "--SiftMatching.use_gpu", _flag(self.use_gpu),
            "--SiftMatching.num_threads", options.num_threads,
            "--SiftMatching.max_num_matches", options.max_num_matches,
            "--SiftMatching.guided_matching", _flag(options.guided),
            "--SiftMatching.min_num_inliers", options.min_num_inliers,
        ]  # fmt: skip

    def _tree(self, tree: Path) -> bool:
        """Whether COLMAP can use `tree`; False for a pycolmap one (matched by pycolmap)."""
        if not Path(tree).is_file():
            raise RdcError("vocabulary tree not found", path=tree, fix="give the right tree")
        kind = vocab_tree_kind(tree)
        if kind == "pycolmap4":
            logger.warning(
                "%s was built by pycolmap, which COLMAP %d.%d cannot read: pycolmap does this "
                "matching (remove the tree to have COLMAP build its own)",
                tree,
                *self.version,
            )
            return False
        if kind is None:
            raise RdcError(
                "not a vocabulary tree COLMAP 3 can read",
                path=tree,
                fix="give a tree from COLMAP 3's vocab_tree_builder or COLMAP's site",
            )
        return True

    def match(self, database: Path, pairing: Pairing, options: MatchingOptions) -> None:
        self._database(database)
        ensure_descriptors(database)
        args = self._matching_args(database, options)
        if isinstance(pairing, ExhaustivePairing):
            self._run(
                "exhaustive_matcher", *args, "--ExhaustiveMatching.block_size", pairing.block_size
            )
        elif isinstance(pairing, SequentialPairing):
            args += ["--SequentialMatching.overlap", pairing.overlap]
            if pairing.loop_detection:
                if pairing.vocab_tree is None:
                    raise ValueError("loop detection needs a vocabulary tree")
                if not self._tree(pairing.vocab_tree):
                    self._fallback.match(database, pairing, options)
                    return
                args += [
                    "--SequentialMatching.loop_detection", "1",
                    "--SequentialMatching.vocab_tree_path", pairing.vocab_tree,
                ]  # fmt: skip
            self._run("sequential_matcher", *args)
        elif isinstance(pairing, SpatialPairing):
            gps = write_prior_positions(database)
            if gps is None:
                logger.warning("%s: no image has a position prior: nothing to match", database)
            self._run(
                "spatial_matcher",
                *args,
                "--SpatialMatching.is_gps", _flag(bool(gps)),
                "--SpatialMatching.ignore_z", _flag(pairing.ignore_z),
                "--SpatialMatching.max_num_neighbors", pairing.max_num_neighbors,
                "--SpatialMatching.max_distance", pairing.max_distance,
            )  # fmt: skip
        elif isinstance(pairing, VocabTreePairing):
            if not self._tree(pairing.vocab_tree):
                self._fallback.match(database, pairing, options)
                return
            args += [
                "--VocabTreeMatching.vocab_tree_path", pairing.vocab_tree,
                "--VocabTreeMatching.num_images", pairing.num_images,
            ]  # fmt: skip
            if pairing.match_list is not None:
                args += ["--VocabTreeMatching.match_list_path", pairing.match_list]
            self._run("vocab_tree_matcher", *args)
        elif isinstance(pairing, ImportedPairs):
            self._run(
                "matches_importer",
                *args,
                "--match_list_path", pairing.pairs_file,
                "--match_type", "pairs",
            )  # fmt: skip
        else:  # pragma: no cover - the union is closed
            raise TypeError(f"unknown pairing {pairing!r}")

    def build_vocab_tree(
        self, database: Path, output: Path, *, num_words: int | None = None
    ) -> Path:
        self._database(database)
        with pycolmap.Database.open(database) as db:
            num_descriptors = db.num_descriptors()
            if num_words is None:
                described = sum(
                    db.exists_descriptors(image.image_id) for image in db.read_all_images()
                )
                num_words = tree_words(described)
        if num_descriptors < 4 * num_words:
            num_words = max(16, num_descriptors // 4)
        logger.info(
            "building a %d-word vocabulary tree from %d descriptors with COLMAP",
            num_words,
            num_descriptors,
        )
        with atomic_path(output) as tmp:
            self._run(
                "vocab_tree_builder",
                "--database_path", database,
                "--vocab_tree_path", tmp,
                "--num_visual_words", num_words,
                "--branching", min(256, max(2, round(num_words**0.5))),
            )  # fmt: skip
        return output

    # ---------------------------------------------------------------- mapping

    def _refined(self, constant: frozenset[int], involved: set[int]) -> bool | None:
        """Whether the cameras' intrinsics are refined: False when all `involved` cameras are
        constant, True when none is, None when only some are (3.8 cannot say it)."""
        held = constant & involved
        if not held:
            return True
        if held == involved:
            return False
        return None

    def map(
        self, database: Path, image_root: Path, output: Path, options: MappingOptions
    ) -> list[Path]:
        self._database(database)
        involved = _database_cameras(database, options.image_names)
        if options.input_model is not None:
            involved |= set(read_model(options.input_model).cameras)
        refine = self._refined(options.constant_camera_ids, involved)
        if refine is None:
            logger.warning(
                "COLMAP %d.%d cannot keep only cameras %s of %s constant: pycolmap maps",
                *self.version,
                sorted(options.constant_camera_ids & involved),
                sorted(involved),
            )
            return self._fallback.map(database, image_root, output, options)
        output = Path(output)
        with _scratch_dir(output.parent) as scratch, contextlib.ExitStack() as stack:
            written = scratch / "out"
            written.mkdir()
            args: list[object] = [
                "--database_path", database,
                "--image_path", image_root,
                "--output_path", written,
                "--Mapper.multiple_models", _flag(options.multiple_models),
                "--Mapper.min_num_matches", options.min_num_matches,
                "--Mapper.num_threads", options.num_threads,
                "--Mapper.ba_refine_focal_length", _flag(refine),
                "--Mapper.ba_refine_extra_params", _flag(refine),
                "--Mapper.ba_refine_principal_point", "0",
            ]  # fmt: skip
            if options.image_names:
                args += [
                    "--image_list_path",
                    stack.enter_context(_list_file(options.image_names, scratch)),
                ]
            if options.initial_pair is not None:
                args += [
                    "--Mapper.init_image_id1", options.initial_pair[0],
                    "--Mapper.init_image_id2", options.initial_pair[1],
                ]  # fmt: skip
            if options.position_priors:
                # COLMAP 3's mapper has no position priors: the quality gate judges the model
                logger.info("COLMAP %d.%d maps without the position priors", *self.version)
            if options.fast_global_adjustment:
                # COLMAP 3 has the growth between global adjustments, not the pruning of points
                args += [
                    "--Mapper.ba_global_images_ratio", FAST_GLOBAL_GROWTH,
                    "--Mapper.ba_global_points_ratio", FAST_GLOBAL_GROWTH,
                ]  # fmt: skip
            if options.input_model is not None:
                args += [
                    "--input_path", _export_model(options.input_model, scratch / "input"),
                    "--Mapper.fix_existing_images", _flag(options.fix_existing_images),
                ]  # fmt: skip
            self._run("mapper", *args)
            if options.input_model is not None:
                found = [written] if (written / "images.bin").is_file() else []
            else:
                found = [p for p in written.iterdir() if p.name.isdigit()]
            models = [rec for rec in map(read_model, found) if rec.num_reg_images() > 0]
            if options.input_model is not None:
                reference = read_model(options.input_model)
                for rec in models:
                    left = restore_frame(rec, reference)
                    logger.info("mapped model put back in its input's frame (%.3g left)", left)
            return write_mapped_models(
                models, output, continued=options.input_model is not None, database=database
            )

    def dense_cloud(
        self,
        model: Path,
        image_root: Path,
        dense: Path,
        output_ply: Path,
        *,
        depth_min: float,
        depth_max: float,
        max_image_size: int,
    ) -> Path:
        """The original's densification by this COLMAP (CUDA): `image_undistorter` of `model` into
        `dense`, `patch_match_stereo` with geometric consistency, `stereo_fusion` into
        `output_ply` and its `.vis` (each appears complete or not at all; nothing half-written
        is left on failure)."""
        if dense.exists():
            shutil.rmtree(dense)
        with tempfile.TemporaryDirectory(prefix="rdc_colmap_") as folder:
            self._run(
                "image_undistorter",
                "--image_path", image_root,
                "--input_path", _export_model(model, Path(folder) / "model"),
                "--output_path", dense,
                "--output_type", "COLMAP",
                "--max_image_size", max_image_size,
            )  # fmt: skip
        self._run(
            "patch_match_stereo",
            "--workspace_path", dense,
            "--workspace_format", "COLMAP",
            "--PatchMatchStereo.geom_consistency", "true",
            "--PatchMatchStereo.depth_min", depth_min,
            "--PatchMatchStereo.depth_max", depth_max,
        )  # fmt: skip
        with atomic_path(output_ply) as tmp:
            written_vis = Path(f"{tmp}.vis")
            try:
                self._run(
                    "stereo_fusion",
                    "--workspace_path", dense,
                    "--workspace_format", "COLMAP",
                    "--input_type", "geometric",
                    "--output_path", tmp,
                )  # fmt: skip
                if not written_vis.is_file():
                    raise RdcError(
                        "COLMAP's stereo_fusion wrote no visibility file",
                        path=written_vis,
                        fix="see COLMAP's output in the --log file",
                    )
            except BaseException:
                written_vis.unlink(missing_ok=True)
                raise
        written_vis.replace(f"{output_ply}.vis")  # after the cloud: the step checks both
        return output_ply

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
        """COLMAP's `image_registrator` registers every unposed image of the database: those
        not in `image_names` are dropped again before `point_triangulator` adds the points of
        the new images (it also refines the points' positions, never the poses); passes go on
        while images register, since a far image may register once its neighbours brought
        points."""
        self._database(database)
        wanted = list(dict.fromkeys(image_names))
        output_model = Path(output_model)
        with _scratch_dir(output_model.parent) as scratch:
            current = _export_model(input_model, scratch / "input")
            mapper_args = ["--Mapper.min_num_matches", min_num_matches]
            step = 0
            while True:
                rec = read_model(current)
                posed = {rec.images[i].name for i in rec.reg_image_ids()}
                pending = [n for n in wanted if n not in posed]
                if not pending:
                    break
                step += 1
                registered = scratch / f"registered{step}"
                registered.mkdir()
                self._run(
                    "image_registrator",
                    "--database_path", database,
                    "--input_path", current,
                    "--output_path", registered,
                    *mapper_args,
                )  # fmt: skip
                new = read_model(registered)
                keep = posed | set(wanted)
                for image_id in list(new.reg_image_ids()):
                    if new.images[image_id].name not in keep:
                        new.deregister_frame(new.images[image_id].frame_id)
                now = {new.images[i].name for i in new.reg_image_ids()}
                if not set(pending) & now:
                    break
                kept = scratch / f"kept{step}"
                kept.mkdir()
                new.write_binary(str(kept))
                current = scratch / f"triangulated{step}"
                current.mkdir()
                self._run(
                    "point_triangulator",
                    "--database_path", database,
                    "--image_path", image_root,
                    "--input_path", kept,
                    "--output_path", current,
                    "--clear_points", "0",
                    *mapper_args,
                )  # fmt: skip
            result = read_model(current)
            write_model(result, output_model)
        by_name = images_by_name(result)
        posed = {result.images[i].name for i in result.reg_image_ids()}
        registered_names = [n for n in wanted if n in by_name and n in posed]
        failed = [n for n in wanted if n not in set(registered_names)]
        logger.info("registered %d of %d images", len(registered_names), len(wanted))
        return RegistrationReport(registered_names, failed)

    def bundle_adjust(self, model: Path, output: Path, options: BundleOptions) -> Path:
        rec = read_model(model)
        refine = self._refined(options.constant_camera_ids, set(rec.cameras))
        registered = set(rec.reg_image_ids())
        constant_images = options.constant_image_ids & registered
        if refine is None or (constant_images and constant_images != registered):
            logger.warning(
                "COLMAP %d.%d cannot keep only some cameras or images constant: pycolmap "
                "adjusts %s",
                *self.version,
                model,
            )
            return self._fallback.bundle_adjust(model, output, options)
        output = Path(output)
        with _scratch_dir(output.parent) as scratch:
            adjusted = scratch / "adjusted"
            adjusted.mkdir()
            self._run(
                "bundle_adjuster",
                "--input_path", _export_model(model, scratch / "input"),
                "--output_path", adjusted,
                "--BundleAdjustment.max_num_iterations", options.max_num_iterations,
                "--BundleAdjustment.refine_focal_length",
                _flag(refine and options.refine_focal_length),
                "--BundleAdjustment.refine_principal_point",
                _flag(refine and options.refine_principal_point),
                "--BundleAdjustment.refine_extra_params",
                _flag(refine and options.refine_extra_params),
                "--BundleAdjustment.refine_extrinsics", _flag(not constant_images),
            )  # fmt: skip
            return _import_model(adjusted, output)

    def triangulate(self, model: Path, database: Path, image_root: Path, output: Path) -> Path:
        self._database(database)
        output = Path(output)
        with _scratch_dir(output.parent) as scratch:
            triangulated = scratch / "triangulated"
            triangulated.mkdir()
            self._run(
                "point_triangulator",
                "--database_path", database,
                "--image_path", image_root,
                "--input_path", _export_model(model, scratch / "input"),
                "--output_path", triangulated,
                "--clear_points", "0",
            )  # fmt: skip
            return _import_model(triangulated, output)
