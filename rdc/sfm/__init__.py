"""Photogrammetry: the COLMAP backends, video localization, models and trajectories."""
