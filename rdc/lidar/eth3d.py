"""ETH3D's dataset-pipeline build folder (`--eth3d`): finding and running its programs.

`Eth3d` finds an executable at the top of the build folder or in its `bin/` and runs it,
and runs ICPScanAligner for step 8 (`--registration_method eth3d`, guide step 11,
option 1); the other programs' command lines and what is done with their files (steps 9
and 10) are the ground truth's, `rdc.gt.eth3d`, which runs them through `Eth3d` too.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from rdc.errors import RdcError
from rdc.external import find_built_program, run_program
from rdc.fsutil import atomic_path

NORMAL_ESTIMATOR = "NormalEstimator"
ICP_SCAN_ALIGNER = "ICPScanAligner"
SPLAT_CREATOR = "SplatCreator"
GROUND_TRUTH_CREATOR = "GroundTruthCreator"
PROGRAMS = (
    NORMAL_ESTIMATOR,
    ICP_SCAN_ALIGNER,
    SPLAT_CREATOR,
    GROUND_TRUTH_CREATOR,
)
NUMBER_OF_SCALES = 5
"""ICPScanAligner's `--number_of_scales` in the original's guide."""

PathLike = str | os.PathLike[str]


def find_program(build: PathLike, name: str) -> Path:
    """The executable `name` in the ETH3D build folder `build` (top level, else `bin/`)."""
    leave_out = "or leave --eth3d out to use rdc's own code"
    return find_built_program(
        build,
        name,
        owner="ETH3D's",
        option="--eth3d",
        folder_fix="give --eth3d the build folder of ETH3D's dataset-pipeline (e.g. "
        f"../dataset-pipeline/build/), {leave_out}",
        build_fix=f"build it (in dataset-pipeline/build: cmake .. && make {name}) and give "
        f"--eth3d that build folder, {leave_out}",
    )


@dataclass(frozen=True)
class Eth3d:
    """ETH3D's build folder (`--eth3d`): finds and runs its programs."""

    build: Path

    @classmethod
    def of(cls, build: Path | None) -> Eth3d:
        """`--eth3d`'s build folder (given: the caller checks that it is)."""
        if build is None:
            raise ValueError("Eth3d.of needs the --eth3d build folder")
        return cls(Path(build))

    def program(self, name: str) -> Path:
        return find_program(self.build, name)

    def run(self, args: Sequence[PathLike], outputs: Sequence[Path] = ()) -> None:
        """Run an argv built below; raise `RdcError` when an expected output is missing."""
        name = Path(args[0]).name
        run_program(
            args,
            fix=f"see {name}'s output in the --log file, or leave --eth3d out to use "
            "rdc's own code",
        )
        for output in outputs:
            if not output.exists():
                raise RdcError(
                    f"ETH3D's {name} succeeded but wrote nothing here",
                    path=output,
                    fix=f"see {name}'s output in the --log file",
                )

    def align_scans(
        self, mlp_in: Path, mlp_out: Path, number_of_scales: int = NUMBER_OF_SCALES
    ) -> None:
        """ICPScanAligner on `mlp_in`, its result written (atomically) as `mlp_out`."""
        exe = self.program(ICP_SCAN_ALIGNER)
        with atomic_path(mlp_out) as tmp:
            self.run(icp_scan_aligner_args(exe, mlp_in, tmp, number_of_scales), [tmp])


def icp_scan_aligner_args(
    exe: PathLike, mlp_in: PathLike, mlp_out: PathLike, number_of_scales: int = NUMBER_OF_SCALES
) -> list[str]:
    """`ICPScanAligner -i <mlp> -o <mlp> --number_of_scales 5` (guide step 11, option 1)."""
    return [
        os.fspath(exe),
        "-i",
        os.fspath(mlp_in),
        "-o",
        os.fspath(mlp_out),
        "--number_of_scales",
        str(int(number_of_scales)),
    ]
