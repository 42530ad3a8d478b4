"""rdc: the rigid depth constructor.

Builds depth validation datasets from a rigid scene's drone photos, drone videos
and a lidar scan. See README.md for the pipeline and its scripts.
"""

__version__ = "0.1.0"
