"""The run's report: one HTML page a person looks at, `Converted_output/report/index.html`.

Written at the end of every run of the three pipeline scripts (`write_run_report`, which
never raises) and by `python -m rdc.cli.report` for an existing run. It is self-contained:
no script, no font or style from the network; its plots (matplotlib, Agg) and frames are
PNG files beside it. Sections, one module each:

- `run`: the inputs found, each step's state and time (`Workspace/.rdc/steps`), the
  options the steps recorded, the versions installed, the warnings (`--log`, else what
  the workspace records);
- `videos`: per video, a top view of the telemetry and the localized positions over the
  lidar, the state of each frame (localized, interpolated, not registered), its
  ground-truth density, a few 4-panel frames, and a link to its frame viewer (`viewer`:
  `videos/<WxH>_<stem>.html`, every frame's image with its depth, occlusion and error
  over it, to step through); the videos step 6 could not localize;
- `registration`: the similarity of `matrix_thorough.txt` and a histogram of the
  reconstruction's distances to the lidar;
- `occlusion`: the occlusion mesh's and the splats' sizes;
- `scores`: a demo's or synthetic scene's scores against its truth.

A run that stopped early gets a report of what exists, listing what is missing. Clouds
and depth maps are sampled (`rdc.report.clouds`, `rdc.report.density`): a bounded time
and memory whatever the run's size (docs/report.md).
"""

from rdc.report.build import report_folder, write_report, write_report_safely, write_run_report

__all__ = ["report_folder", "write_report", "write_report_safely", "write_run_report"]
