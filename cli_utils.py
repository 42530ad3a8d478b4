"""The original's option groups, for scripts and notebooks importing `cli_utils` as before.

The options live in `rdc.options` (one place); this module only re-exports them.
"""

from rdc.options import (
    PipelineOptions,
    add_option_groups,
    default_of,
    full_parser,
    new_images_parser,
    no_lidar_parser,
    options_from_args,
    parse_options,
)
from rdc.pipelines import PIPELINE_STEPS
from rdc.steps import format_steps

set_full_argparser = full_parser
set_full_argparser_no_lidar = no_lidar_parser
set_new_images_argparser = new_images_parser
set_new_images_arparser = new_images_parser  # the original's spelling


def print_workflow() -> None:
    """Print the steps, as `--show_steps` does."""
    print(format_steps(PIPELINE_STEPS))


__all__ = [
    "PIPELINE_STEPS",
    "PipelineOptions",
    "add_option_groups",
    "default_of",
    "full_parser",
    "new_images_parser",
    "no_lidar_parser",
    "options_from_args",
    "parse_options",
    "print_workflow",
    "set_full_argparser",
    "set_full_argparser_no_lidar",
    "set_new_images_argparser",
    "set_new_images_arparser",
]
