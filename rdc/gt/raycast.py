"""Occlusion depth by ray casting (Embree, through embreex): the depth of the first surface hit.

One ray per pixel centre, from the camera centre along the exact COLMAP ray
of that pixel (`rdc.gt.camera.camera_rays`, distortion included), scaled to
z = 1 in the camera frame so that the hit parameter is the z-depth. This
replaces ETH3D's OpenGL rasterisation, which could only render the
undistorted pinhole part of a camera model.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import embreex.mesh_construction as embree_mesh
import embreex.rtcore_scene as embree_scene
import numpy as np

from rdc.formats.mesh import TriangleMesh
from rdc.gt.camera import CameraRays

logger = logging.getLogger(__name__)

EMBREE_MISS = 1e37
"""What embreex returns as distance for a ray that hits nothing (its initial tfar)."""


class OcclusionScene:
    """An Embree scene of occluding triangle meshes (world frame, metres)."""

    def __init__(self, meshes: Sequence[TriangleMesh]):
        self.num_triangles = int(sum(len(m) for m in meshes))
        self._scene = embree_scene.EmbreeScene() if self.num_triangles else None
        self._keep: list[TriangleMesh] = []
        for mesh in meshes:
            if len(mesh) == 0:
                continue
            vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float32)
            faces = np.ascontiguousarray(mesh.faces, dtype=np.int32)
            embree_mesh.TriangleMesh(self._scene, vertices, faces)
            self._keep.append(TriangleMesh(vertices, faces))
        # Embree builds its tree at the first ray: here, once, rather than in each process
        # forked to render frames (which would each build their own, per process and video:
        # docs/sfm_profile.md, "Embree's tree built once")
        self.cast(np.zeros(3), np.array([[0.0, 0.0, 1.0]]))

    @property
    def built(self) -> bool:
        """Embree's tree is built (always, once constructed: see `__init__`)."""
        return self._scene is None or bool(self._scene.is_committed)

    def cast(
        self,
        origin: np.ndarray,
        directions: np.ndarray,
        max_t: float = np.inf,
    ) -> np.ndarray:
        """(P,) float32 ray parameter of the first hit of rays `origin + t * directions`.

        `origin` (3,) or (P, 3) and `directions` (P, 3) in the world frame; `inf` where a
        ray hits nothing before `max_t` (hits at `max_t` or beyond count as none).
        """
        n = len(directions)
        if self._scene is None or n == 0:
            return np.full(n, np.inf, dtype=np.float32)
        origins = np.broadcast_to(np.asarray(origin, dtype=np.float32), (n, 3))
        directions = np.ascontiguousarray(directions, dtype=np.float32)
        if np.isfinite(max_t):
            limit = np.full(n, max_t, dtype=np.float32)
            t = self._scene.run(origins, directions, dists=limit, query="DISTANCE")
            t = np.asarray(t, dtype=np.float32)
            t[t >= np.float32(max_t)] = np.inf
        else:
            t = np.asarray(self._scene.run(origins, directions, query="DISTANCE"), np.float32)
            t[t >= EMBREE_MISS] = np.inf
        return t

    def depth_map(
        self,
        rays: CameraRays,
        rotation_cam_from_world: np.ndarray,
        centre_world: np.ndarray,
        max_depth_m: float = np.inf,
    ) -> np.ndarray:
        """(H, W) float32 occlusion z-depth (metres) of a camera at `centre_world`; `inf` = none.

        `rotation_cam_from_world` (3, 3) is R of the pose x_cam = R x_world + t.
        """
        # a C-contiguous float32 rotation: numpy's matmul is 20x slower on a strided one
        rotation = np.ascontiguousarray(rotation_cam_from_world, dtype=np.float32)
        directions_world = rays.directions @ rotation
        hits = self.cast(centre_world, directions_world, max_depth_m)
        if len(rays.pixels) == rays.num_pixels:  # every pixel has a ray (perspective cameras)
            return hits.reshape(rays.height, rays.width)
        depth = np.full(rays.num_pixels, np.inf, dtype=np.float32)
        depth[rays.pixels] = hits
        return depth.reshape(rays.height, rays.width)

    def depth_map_by_row(
        self,
        rays: CameraRays,
        rotations_cam_from_world: np.ndarray,
        centres_world: np.ndarray,
        max_depth_m: float = np.inf,
    ) -> np.ndarray:
        """`depth_map` of a camera whose rows each have their own pose (a rolling shutter):
        row r seen from `centres_world[r]` (H, 3) with `rotations_cam_from_world[r]`
        (H, 3, 3); each pixel's depth is the z-depth in its row's camera."""
        rows = rays.pixels // rays.width
        rotations = np.ascontiguousarray(rotations_cam_from_world, dtype=np.float32)
        # d_world = R_row^T d_cam, one rotation per ray's row
        directions_world = np.einsum("pj,pjk->pk", rays.directions, rotations[rows])
        origins = np.asarray(centres_world, dtype=np.float32)[rows]
        hits = self.cast(origins, directions_world, max_depth_m)
        depth = np.full(rays.num_pixels, np.inf, dtype=np.float32)
        depth[rays.pixels] = hits
        return depth.reshape(rays.height, rays.width)
