"""rdc: the rigid depth constructor.

Builds depth validation datasets from a rigid scene's drone photos, drone videos
and a lidar scan. See README.md for the pipeline and its scripts.
"""

# Python's zlib must be loaded before pycolmap (which bundles its own): the other way
# round, later gzip and PNG writes abort. Importing any rdc module takes care of it.
import zlib  # noqa: F401

__version__ = "0.1.0"
