"""Photogrammetry: the COLMAP backends, video localization, models and trajectories.

Steps 4 to 7 and `picture_localization.py`'s step 2: their work in `thorough`,
`localization`, `densify` and `new_pictures`; `step`, their adapters for the step runner.
"""
