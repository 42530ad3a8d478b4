"""Quality gates: a right model passes, a distorted, unscaled or partial one is named."""

from __future__ import annotations

import numpy as np
import pycolmap
import pytest

from rdc.options import PipelineOptions
from rdc.sfm.quality import Gate, gate_of, model_quality, problems
from rdc.step_options import LocalizationStepOptions, ThoroughStepOptions


def _model() -> pycolmap.Reconstruction:
    return pycolmap.synthesize_dataset(
        pycolmap.SyntheticDatasetOptions(num_rigs=1, num_frames_per_rig=20, num_points3D=200)
    )


def _gps(rec: pycolmap.Reconstruction, noise_m: float, seed: int = 0) -> dict[str, np.ndarray]:
    """Each image's centre in a world frame 10 times the model's, with GPS noise."""
    rng = np.random.default_rng(seed)
    return {
        im.name: 10 * im.projection_center() + rng.normal(0, noise_m, 3)
        for im in rec.images.values()
    }


def test_a_right_model_passes_and_its_figures_are_measured() -> None:
    rec = _model()
    names = [im.name for im in rec.images.values()]
    quality = model_quality("m", rec, names, _gps(rec, 0.5), gps_noise_m=2.0)
    assert quality.registered == quality.images == 20 and quality.gps_images == 20
    assert quality.gps_inlier_share == 1.0 and quality.missing == ()
    assert quality.scale == pytest.approx(10, rel=0.05)
    assert quality.gps_median_m is not None and quality.gps_median_m < 1.5
    assert problems(quality, metric=False) == []
    # mapped with the priors, it should already be at their scale: it is not
    assert "left its priors" in problems(quality, metric=True)[0]
    assert "20 of 20 images registered" in quality.describe()


def test_a_distorted_model_is_caught_by_its_gps_residuals() -> None:
    rec = _model()
    names = [im.name for im in rec.images.values()]
    gps = _gps(rec, 0.3)
    # the model folds: a third of the cameras 30 m (in the world) from where they are
    for name in names[::3]:
        gps[name] = gps[name] + np.array([30.0, -20.0, 10.0])
    quality = model_quality("m", rec, names, gps, gps_noise_m=2.0)
    found = problems(quality, metric=False)
    assert len(found) == 1 and "within 3 sigma of their GPS" in found[0]
    assert quality.farthest[0][0] in names[::3] and quality.farthest[0][1] > 20


def test_images_left_out_and_a_high_reprojection_error_are_named() -> None:
    rec = _model()
    names = [im.name for im in rec.images.values()] + ["left_out_1.jpg", "left_out_2.jpg"]
    quality = model_quality("m", rec, names, {}, gps_noise_m=2.0)
    assert quality.missing == ("left_out_1.jpg", "left_out_2.jpg")
    assert quality.gps_images == 0 and quality.gps_inlier_share is None
    strict = Gate(min_registered_share=0.95, max_reprojection_px=-1.0)
    found = problems(quality, strict, metric=True)
    assert "only 20 of 22 images registered" in found[0] and "left_out_1.jpg" in found[0]
    assert "reprojection error" in found[1]
    assert problems(quality, metric=True) == []  # 91 % registered: the default gate passes


def test_the_gates_thresholds_are_options() -> None:
    """`--min_registered_share`, `--min_gps_inlier_share`, `--max_gps_scale_ratio` and
    `--max_reprojection_error` move the gates of steps 4 and 6 (their defaults: `Gate()`)."""
    assert gate_of(ThoroughStepOptions.of(PipelineOptions())) == Gate()
    moved = PipelineOptions(
        min_registered_share=0.3, min_gps_inlier_share=0.5, max_gps_scale_ratio=2.0,
        max_reprojection_error=4.0,
    )  # fmt: skip
    gate = gate_of(ThoroughStepOptions.of(moved))
    assert (gate.min_registered_share, gate.min_gps_inlier_share) == (0.3, 0.5)
    assert (gate.max_scale_ratio, gate.max_reprojection_px) == (2.0, 4.0)
    # step 6 judges every video's model, whose images are all registered
    video = gate_of(LocalizationStepOptions.of(moved), min_registered_share=0.0)
    assert video.min_registered_share == 0.0 and video.max_reprojection_px == 4.0

    rec = _model()
    names = [im.name for im in rec.images.values()] + [f"left_out_{i}.jpg" for i in range(10)]
    quality = model_quality("m", rec, names, {}, gps_noise_m=2.0)  # 20 of 30 registered
    assert "only 20 of 30 images registered" in problems(quality, Gate(), metric=True)[0]
    assert problems(quality, gate, metric=True) == []  # a partial model, accepted


def test_step_5_judges_with_the_same_moved_thresholds() -> None:
    """A model that a moved `--min_gps_inlier_share` lets through step 4 is not refused by
    step 5's default gate: step 5 takes the same options."""
    from rdc.errors import RdcError
    from rdc.sfm.thorough import check_georegistration
    from rdc.step_options import GeoregistrationStepOptions

    rec = _model()
    rng = np.random.default_rng(1)
    names = sorted(im.name for im in rec.images.values())
    centres = {im.name: im.projection_center() for im in rec.images.values()}
    # GPS on the centres (0.3 m noise), a third of the images 40 m off theirs
    references = {
        n: centres[n] + rng.normal(0, 0.3, 3) + (40.0 if k % 3 == 0 else 0.0)
        for k, n in enumerate(names)
    }
    with pytest.raises(RdcError, match="within 3 sigma"):
        check_georegistration(rec, names, references)
    moved = GeoregistrationStepOptions.of(PipelineOptions(min_gps_inlier_share=0.6))
    check_georegistration(rec, names, references, gate_of(moved))  # 13 of 20 within: passes
