"""`benchmarks/capture_ablation.py`: its variants are the ideal capture, each effect of
`Capture.real()` alone and all of them; its table; its command line."""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import subprocess
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from rdc.synthetic.capture import Capture

PROJECT_ROOT = Path(__file__).resolve().parents[2]
BENCHMARK = PROJECT_ROOT / "benchmarks" / "capture_ablation.py"


@pytest.fixture(scope="module")
def benchmark() -> ModuleType:
    spec = importlib.util.spec_from_file_location("capture_ablation_benchmark", BENCHMARK)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    sys.path.append(str(BENCHMARK.parent))  # its `import _common`, as when run as a script
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCHMARK.parent))
    return module


def _differing(capture: Capture, other: Capture) -> set[str]:
    return {
        f.name
        for f in dataclasses.fields(Capture)
        if getattr(capture, f.name) != getattr(other, f.name)
    }


def test_the_variants_are_ideal_each_effect_alone_and_real(benchmark: ModuleType) -> None:
    variants = benchmark.VARIANTS
    assert list(variants) == ["ideal", *benchmark.EFFECTS, "real"]
    assert variants["ideal"] == Capture.ideal()
    assert variants["real"] == Capture.real()
    ideal, real = Capture.ideal(), Capture.real()
    for name, field in benchmark.EFFECTS.items():
        capture = variants[name]
        assert _differing(capture, ideal) == {field}, name
        assert getattr(capture, field) == getattr(real, field), name
        assert not capture.is_ideal


def test_the_effects_alone_add_up_to_the_real_capture(benchmark: ModuleType) -> None:
    """Every field the real capture sets is one variant's effect, and each variant's
    alone: a new effect in `Capture.real()` needs its variant."""
    fields = list(benchmark.EFFECTS.values())
    assert len(set(fields)) == len(fields)
    assert set(fields) == _differing(Capture.real(), Capture.ideal())
    together = dataclasses.replace(
        Capture.ideal(),
        **{f: getattr(benchmark.VARIANTS[n], f) for n, f in benchmark.EFFECTS.items()},
    )
    assert together == Capture.real()


def test_changed_names_the_effect(benchmark: ModuleType) -> None:
    assert benchmark.changed(Capture.ideal()) == {}
    assert benchmark.changed(benchmark.VARIANTS["blur"]) == {"exposure_s": 0.01}
    assert benchmark.changed(benchmark.VARIANTS["telemetry_offset"]) == {
        "telemetry_offset_s": [0.12, 0.2]
    }
    assert set(benchmark.changed(Capture.real())) == set(benchmark.EFFECTS.values())


def _row(capture: Capture, abs_rel: float | None, ate: float, rotation: float) -> dict[str, Any]:
    return {
        "capture": capture.to_json(),
        "changed": {k: v for k, v in capture.to_json().items() if v != Capture().to_json()[k]},
        "frames_in_truth": 180,
        "frames_with_depth": 160,
        "frames_with_depth_share": 0.8889,
        "abs_rel_median": abs_rel,
        "outlier_rate": 0.005,
        "ate_rmse_m": ate,
        "rotation_error_median_deg": rotation,
        "scale_error": 0.002,
        "scale_error_max": 0.003,
        "pipeline_s": 120.04,
    }


def test_ratios_and_table(benchmark: ModuleType) -> None:
    variants = {
        "ideal": _row(Capture.ideal(), 0.002, 0.01, 0.1),
        "readout": _row(benchmark.VARIANTS["readout"], 0.005, 0.02, 0.1),
        "real": _row(Capture.real(), None, 0.04, 0.3),
    }
    benchmark.add_ratios(variants)
    assert variants["ideal"]["to_ideal"] == {
        "abs_rel_median": 1.0,
        "outlier_rate": 1.0,
        "ate_rmse_m": 1.0,
        "rotation_error_median_deg": 1.0,
    }
    assert variants["readout"]["to_ideal"]["abs_rel_median"] == 2.5
    assert variants["readout"]["to_ideal"]["ate_rmse_m"] == 2.0
    assert variants["real"]["to_ideal"]["abs_rel_median"] is None  # no depth scored
    assert variants["real"]["to_ideal"]["rotation_error_median_deg"] == 3.0

    lines = benchmark.markdown_table({"variants": variants}).splitlines()
    assert len(lines) == 2 + len(variants)
    columns = lines[0].count("|")
    assert all(line.count("|") == columns for line in lines)
    assert lines[2].startswith("| `ideal` | - | 160/180 (88.9 %) | 0.200 % | 0.50 % | 1.00 cm")
    assert "`readout_s` 0.03" in lines[3] and "| 2.50x | 2.00x | 1.00x |" in lines[3]
    assert "all of the above" in lines[4] and "| - | 4.00x | 3.00x |" in lines[4]

    without_ideal = {"readout": _row(benchmark.VARIANTS["readout"], 0.005, 0.02, 0.1)}
    benchmark.add_ratios(without_ideal)
    assert without_ideal["readout"]["to_ideal"] is None
    assert "| - | - | - | 120.0 s |" in benchmark.markdown_table({"variants": without_ideal})


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    return subprocess.run(
        [sys.executable, str(BENCHMARK), *args], env=env, capture_output=True, text=True
    )


def test_help_names_every_variant() -> None:
    result = _run("--help")
    assert result.returncode == 0, result.stderr
    assert "usage:" in result.stdout
    for name in ("ideal", "readout", "blur", "telemetry_offset", "altitude_bias", "real"):
        assert name in result.stdout


def test_an_unknown_variant_is_refused_before_any_work(tmp_path: Path) -> None:
    result = _run("--variants", "ideal,shaky", "--out", str(tmp_path / "out"))
    assert result.returncode == 2
    assert "unknown variant(s) shaky" in result.stderr
    assert not (tmp_path / "out").exists()
