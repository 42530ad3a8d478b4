"""The dataset's steps: adapters between the step runner (`rdc.steps`) and `rdc.dataset`.

- step 11, `run_conversion`: every video with ground truth converted, the evaluation list
  (`rdc.dataset.conversion.convert_workspace`);
- `picture_localization.py`'s step 5, `run_new_pictures_conversion`: the new pictures'
  folders converted (`rdc.dataset.conversion.convert_picture_folders`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from rdc.dataset.conversion import convert_picture_folders, convert_workspace
from rdc.gt.new_pictures import registered_new_pictures

if TYPE_CHECKING:
    from rdc.step_options import ConversionStepOptions
    from rdc.steps import Context


def run_conversion(ctx: Context[ConversionStepOptions]) -> list[Path]:
    """Step 11 (`rdc.dataset.conversion`), a unit (resumable) per video."""
    return convert_workspace(ctx.layout, ctx.options, ctx.units())


def run_new_pictures_conversion(ctx: Context[ConversionStepOptions]) -> list[Path]:
    """`picture_localization.py`'s step 5: the folders of the new pictures registered in
    `georef_full` (`rdc.gt.new_pictures.registered_new_pictures`)."""
    pictures = set(registered_new_pictures(ctx.layout.workspace))
    return convert_picture_folders(ctx.layout, pictures, ctx.options.downscale)
