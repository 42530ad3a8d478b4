"""Ray casting with Embree: images and true z-depth of a camera view, lidar returns.

Every pixel's ray goes through its centre (COLMAP convention, see
`SyntheticCamera.pixel_rays`) with the exact camera model, distortion included, so
the image, the depth map and the intrinsics agree. Rays are scaled so that
their z in the camera frame is 1: Embree's hit distance is then the z-depth.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh
from numpy.typing import NDArray

from rdc.synthetic.cameras import SyntheticCamera
from rdc.synthetic.mesh import Mesh
from rdc.synthetic.texture import (
    SUN_DIRECTION,
    TextureBank,
    facing_normals,
    shade,
    sky,
    sun_lambert,
)

logger = logging.getLogger(__name__)

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]


def dot3(vectors: F32 | F64, axis: F32 | F64) -> F32 | F64:
    """`vectors @ axis` for (N, 3) vectors and one (3,) axis, without BLAS (slow for N x 3)."""
    a = np.asarray(axis, dtype=vectors.dtype)
    return vectors[:, 0] * a[0] + vectors[:, 1] * a[1] + vectors[:, 2] * a[2]


class RayCaster:
    """First hit of rays on a triangle soup (Embree, float32)."""

    def __init__(self, triangles: F64 | F32):
        tris = np.ascontiguousarray(triangles, dtype=np.float32)
        if tris.ndim != 3 or tris.shape[1:] != (3, 3):
            raise ValueError(f"{tris.shape=} but expected (N, 3, 3) triangles")
        self._scene = rtcs.EmbreeScene()
        self._mesh = TriangleMesh(self._scene, tris)

    def cast(self, origins: F64 | F32, directions: F64 | F32) -> tuple[NDArray[np.int32], F32]:
        """Index of the first triangle hit (-1: none) and the hit distance in units of `directions`.

        `origins` is (3,) or (N, 3); `directions` (N, 3), any length. Missed rays
        get distance `inf`.
        """
        d = np.ascontiguousarray(directions, dtype=np.float32)
        o = np.asarray(origins, dtype=np.float32)
        if o.ndim == 1:
            o = np.broadcast_to(o, d.shape)
        o = np.ascontiguousarray(o)
        if len(d) == 0:
            return np.empty(0, dtype=np.int32), np.empty(0, dtype=np.float32)
        hits = self._scene.run(o, d, output=1)
        prim = np.asarray(hits["primID"], dtype=np.int32)
        t = np.where(prim >= 0, hits["tfar"], np.inf).astype(np.float32)
        return prim, t

    def occluded(self, origins: F64 | F32, direction: F64 | F32) -> NDArray[np.bool_]:
        """Whether rays from `origins` (N, 3) along `direction` ((3,) or (N, 3)) hit anything."""
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.asarray(direction, dtype=np.float32)
        if d.ndim == 1:
            d = np.broadcast_to(d, o.shape)
        if len(o) == 0:
            return np.zeros(0, dtype=bool)
        hits = self._scene.run(o, np.ascontiguousarray(d), query="OCCLUDED")
        return np.asarray(hits) >= 0


class ShadowMap:
    """Where the sun is blocked: an orthographic depth map seen from the sun, over a region.

    Built once by ray casting (one ray per texel, from above along the sun
    direction). A point is lit when nothing lies between it and the sun, decided
    with a 2 x 2 percentage-closer filter (a penumbra of about one texel). This
    depends on the 3D point only, like a cast shadow. Outside the region: lit.
    """

    def __init__(
        self,
        caster: RayCaster,
        region: tuple[float, float, float, float, float, float],
        texel_m: float,
        sun_direction: F64,
    ):
        xmin, xmax, ymin, ymax, zmin, zmax = region
        sun = np.asarray(sun_direction, dtype=np.float64)
        self.sun = sun / np.linalg.norm(sun)
        e1 = np.cross(self.sun, [0.0, 0.0, 1.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(self.sun, e1)
        self.axes = np.stack([e1, e2]).astype(np.float32)
        corners = np.array([[x, y, z] for x in (xmin, xmax) for y in (ymin, ymax)
                            for z in (zmin, zmax)])  # fmt: skip
        st = corners @ self.axes.T.astype(np.float64)
        self.origin_st = st.min(axis=0)
        self.top = float((corners @ self.sun).max() + 1.0)
        self.texel_m = float(texel_m)
        ns, nt = np.ceil((st.max(axis=0) - self.origin_st) / texel_m).astype(int) + 1
        depth = np.empty(nt * ns, dtype=np.float32)
        s = self.origin_st[0] + (np.arange(ns) + 0.5) * texel_m
        rows_per_chunk = max(1, 1_000_000 // ns)
        for r0 in range(0, nt, rows_per_chunk):
            t = self.origin_st[1] + (np.arange(r0, min(r0 + rows_per_chunk, nt)) + 0.5) * texel_m
            ss, tt = np.meshgrid(s, t)
            origins = ss.reshape(-1, 1) * e1 + tt.reshape(-1, 1) * e2 + self.top * self.sun
            _, dist = caster.cast(origins, np.broadcast_to(-self.sun, origins.shape))
            depth[r0 * ns : r0 * ns + len(dist)] = dist
        self.depth = depth.reshape(nt, ns)

    def light(self, points: F32 | F64, cos_sun: F32) -> F32:
        """Share (0..1) of the sun reaching each point; `cos_sun` = cos(incidence) > 0."""
        p = np.asarray(points, dtype=np.float32)
        inv = np.float32(1.0 / self.texel_m)
        x = (dot3(p, self.axes[0]) - np.float32(self.origin_st[0])) * inv - np.float32(0.5)
        y = (dot3(p, self.axes[1]) - np.float32(self.origin_st[1])) * inv - np.float32(0.5)
        dist = np.float32(self.top) - dot3(p, self.sun)
        tan = np.sqrt(np.maximum(1.0 - cos_sun * cos_sun, 0.0)) / np.maximum(cos_sun, 1e-3)
        reach = dist - (np.float32(0.01) + np.float32(1.5 * self.texel_m) * np.minimum(tan, 8.0))
        nt, ns = self.depth.shape
        x0 = np.floor(x).astype(np.int32)
        y0 = np.floor(y).astype(np.int32)
        inside = (x0 >= 0) & (x0 < ns - 1) & (y0 >= 0) & (y0 < nt - 1)
        light = np.ones(len(p), dtype=np.float32)
        i = np.flatnonzero(inside)
        fx, fy = x[i] - x0[i], y[i] - y0[i]
        reach = reach[i]
        flat = self.depth.ravel()
        k = y0[i].astype(np.int64) * ns + x0[i]
        total = (1 - fx) * (1 - fy) * (reach <= np.take(flat, k))
        total += fx * (1 - fy) * (reach <= np.take(flat, k + 1))
        total += (1 - fx) * fy * (reach <= np.take(flat, k + ns))
        total += fx * fy * (reach <= np.take(flat, k + ns + 1))
        light[i] = total
        return light


@dataclass
class View:
    """One rendered camera view."""

    rgb: NDArray[np.uint8]
    """(H, W, 3) colour image."""
    depth_m: F32
    """(H, W) z-depth along the optical axis, metres; `inf` on sky."""


class Renderer:
    """Colours and depths of camera views and of lidar returns over one mesh."""

    def __init__(
        self,
        mesh: Mesh,
        textures: TextureBank,
        shadow_region: tuple[float, float, float, float, float, float] | None = None,
        shadow_texel_m: float = 0.05,
    ):
        """`shadow_region` (xmin, xmax, ymin, ymax, zmin, zmax): where shadows are cast."""
        self.mesh = mesh
        self.textures = textures
        self.caster = RayCaster(mesh.triangles)
        self.normals = mesh.normals
        self.shadows = (
            ShadowMap(self.caster, shadow_region, shadow_texel_m, SUN_DIRECTION)
            if shadow_region is not None
            else None
        )
        self._rays: dict[SyntheticCamera, tuple[F32, F32]] = {}

    def camera_rays(self, camera: SyntheticCamera) -> tuple[F32, F32]:
        """Cached `camera.pixel_rays()` (float32) and their lengths."""
        if camera not in self._rays:
            rays = camera.pixel_rays().astype(np.float32)
            self._rays[camera] = (rays, np.linalg.norm(rays, axis=1))
        return self._rays[camera]

    def surface_colour(
        self,
        prim: NDArray[np.int32],
        points: F32 | F64,
        directions: F32,
        footprint_m: F32 | F64,
        direction_norms: F32 | None = None,
    ) -> F32:
        """Shaded colour (n, 3), 0..1, of hit points on faces `prim` seen along `directions`.

        `footprint_m` is the pixel's (or beam's) size across the ray at the point;
        `direction_norms` the lengths of `directions` (None: unit directions).
        """
        mesh = self.mesh
        u = np.einsum("ij,ij->i", points, mesh.u_axis[prim]) + mesh.uv_offset[prim, 0]
        v = np.einsum("ij,ij->i", points, mesh.v_axis[prim]) + mesh.uv_offset[prim, 1]
        normals = self.normals[prim]
        cos = np.abs(np.einsum("ij,ij->i", normals, directions))
        if direction_norms is not None:
            cos /= direction_norms
        footprint = footprint_m / np.maximum(cos, 0.3)
        albedo = self.textures.albedo(mesh.material[prim], u, v, footprint)
        albedo *= mesh.tint[prim]
        facing = facing_normals(normals, directions)
        lambert = sun_lambert(facing)
        if self.shadows is not None:  # cast shadows
            lit = np.flatnonzero(lambert > 0)
            lambert[lit] *= self.shadows.light(points[lit], lambert[lit])
        return shade(albedo, lambert)

    def render(self, camera: SyntheticCamera, cam_from_world: F64, centre: F64) -> View:
        """Render `camera` with rotation `cam_from_world` (3, 3) at `centre` (3,), mesh frame."""
        rays, norms = self.camera_rays(camera)
        r = np.asarray(cam_from_world, dtype=np.float32)
        # world direction = R^T @ ray, i.e. the rows of R weighted by the ray's coordinates
        directions = rays[:, 0:1] * r[0] + rays[:, 1:2] * r[1] + rays[:, 2:3] * r[2]
        prim, depth = self.caster.cast(centre, directions)
        hit = prim >= 0
        colour = np.empty((len(prim), 3), dtype=np.float32)
        colour[~hit] = sky(directions[~hit])
        idx = np.flatnonzero(hit)
        d = directions[idx]
        points = np.asarray(centre, dtype=np.float32) + depth[idx, None] * d
        footprint = depth[idx] * np.float32(1.0 / camera.focal_px)
        colour[idx] = self.surface_colour(prim[idx], points, d, footprint, norms[idx])
        rgb = np.clip(colour * 255.0 + 0.5, 0, 255).astype(np.uint8)
        shape = (camera.height, camera.width)
        return View(rgb=rgb.reshape(*shape, 3), depth_m=depth.reshape(shape))

    def render_rows(
        self, camera: SyntheticCamera, rotations: F64, centres: F64
    ) -> tuple[F32, F32, F32]:
        """Render `camera` with a pose per image row: `cam_from_world` (H, 3, 3) and centres
        (H, 3), mesh frame (a rolling shutter's rows, each at its time).

        Returns the colour (H*W, 3) before quantization (0..1, albedo times light), the
        z-depth (H*W,) and the rays' world directions (H*W, 3, z-depth 1), row-major.
        """
        rays, norms = self.camera_rays(camera)
        h, w = camera.height, camera.width
        r = np.asarray(rotations, dtype=np.float32)
        # world direction = R^T @ ray for each row's R
        directions = np.matmul(rays.reshape(h, w, 3), r).reshape(-1, 3)
        origins = np.repeat(np.asarray(centres, dtype=np.float32), w, axis=0)
        prim, depth = self.caster.cast(origins, directions)
        hit = prim >= 0
        colour = np.empty((len(prim), 3), dtype=np.float32)
        colour[~hit] = sky(directions[~hit])
        idx = np.flatnonzero(hit)
        d = directions[idx]
        points = origins[idx] + depth[idx, None] * d
        footprint = depth[idx] * np.float32(1.0 / camera.focal_px)
        colour[idx] = self.surface_colour(prim[idx], points, d, footprint, norms[idx])
        return colour, depth, directions
