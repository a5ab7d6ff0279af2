"""Ray casting with Open3D's ``RaycastingScene``: one ray per pixel through the pixel centre
(OpenCV convention: pixel (u, v) has its centre at integer coordinates, camera-frame direction
((u - cx) / fx, (v - cy) / fy, 1)), rotated into the world (pallet) frame. With that
unnormalised direction the ray parameter of a hit equals the camera z-depth.

Outputs per pixel: what was hit (global triangle index, hence item, part and material), the
ray parameter, the surface normal facing the camera, material properties (albedo with
textures), and the first film in front of it with whether that film returns light."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from framework.types import Camera
from plugins.synth.assemble import SceneGeometry
from plugins.synth.meshes import Mesh
from plugins.synth.sensor import Surfaces

INVALID = np.uint32(o3d.t.geometry.RaycastingScene.INVALID_ID)


def pixel_rays(camera: Camera, world_from_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origins and unnormalised world directions of every pixel's ray.

    Returns
    -------
    origin : (3,) float64 camera centre, world frame.
    dirs : (H, W, 3) float32; the camera-frame z component of each direction is 1.
    """
    u = ((np.arange(camera.width) - camera.cx) / camera.fx).astype(np.float32)
    v = ((np.arange(camera.height) - camera.cy) / camera.fy).astype(np.float32)
    R = world_from_camera[:3, :3].astype(np.float32)
    dirs = u[None, :, None] * R[:, 0] + v[:, None, None] * R[:, 1] + R[:, 2]
    return world_from_camera[:3, 3].copy(), dirs.astype(np.float32)


def triangle_normals(mesh: Mesh) -> np.ndarray:
    """(M, 3) float32 unit normals of a mesh's triangles (orientation arbitrary)."""
    v = mesh.vertices[mesh.triangles]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return (n / np.where(norm > 0, norm, 1.0)).astype(np.float32)


def _rays(origins: np.ndarray, dirs: np.ndarray) -> o3d.core.Tensor:
    rays = np.empty((dirs.shape[0], 6), dtype=np.float32)
    rays[:, :3] = origins
    rays[:, 3:] = dirs
    return o3d.core.Tensor(rays)


class Caster:
    """A ray-casting scene of one mesh."""

    def __init__(self, mesh: Mesh) -> None:
        self.scene = o3d.t.geometry.RaycastingScene()
        self.empty = mesh.n_triangles == 0
        if not self.empty:
            self.scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                                     o3d.core.Tensor(mesh.triangles.astype(np.uint32)))
        self.normals = triangle_normals(mesh) if not self.empty else np.zeros((0, 3))

    def cast(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First hits of (N, 3) rays: ray parameter (N,) float32 (inf = none) and triangle (N,)
        int64 (-1 = none)."""
        n = dirs.shape[0]
        if self.empty or n == 0:
            return np.full(n, np.inf, np.float32), np.full(n, -1, np.int64)
        ans = self.scene.cast_rays(_rays(origins, dirs))
        prim = ans["primitive_ids"].numpy()
        tri = prim.astype(np.int64)
        tri[prim == INVALID] = -1
        return ans["t_hit"].numpy(), tri

    def blocked(self, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """(N,) bool: something lies on the segment from each origin to origin + direction."""
        if self.empty or dirs.shape[0] == 0:
            return np.zeros(dirs.shape[0], dtype=bool)
        return self.scene.test_occlusions(_rays(origins, dirs), tnear=0.0, tfar=1.0).numpy().astype(bool)


@dataclass(frozen=True)
class Render:
    """The noise-free rendering of one scene.

    Attributes
    ----------
    surfaces : what the sensor model needs (see :class:`~plugins.synth.sensor.Surfaces`).
    item : (H, W) int32, 0 = background, i + 1 = scene item i (opaque hit, films ignored).
    part : (H, W) uint8 part tag of the opaque hit.
    t : (H, W) float32 clean z-depth of the opaque hit (inf = none).
    origin : (3,), dirs : (H, W, 3) the camera rays (world frame).
    """

    surfaces: Surfaces
    item: np.ndarray
    part: np.ndarray
    t: np.ndarray
    origin: np.ndarray
    dirs: np.ndarray


def _albedo(geo: SceneGeometry, mat: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Per-hit albedo: material base, replaced by the material's texture where it has one.

    Parameters
    ----------
    mat : (N,) material per hit; pts : (N, 3) world hit points.
    """
    base = np.array([m.albedo for m in geo.materials], dtype=np.float32)
    out = base[mat]
    textured = np.array([m.texture is not None for m in geo.materials])
    for m in (0, 1):  # floor and pallet: textures in the world frame
        if textured[m]:
            px = np.flatnonzero(mat == m)
            out[px] = geo.materials[m].texture.sample(pts[px, :2])
    textured[:2] = False
    sel = np.flatnonzero(textured[mat])
    if sel.size:
        order = sel[np.argsort(mat[sel], kind="stable")]
        sorted_mat = mat[order]
        ids = np.flatnonzero(np.bincount(sorted_mat, minlength=len(geo.materials)))
        starts = np.searchsorted(sorted_mat, ids, side="left")
        ends = np.searchsorted(sorted_mat, ids, side="right")
        for m, a, b in zip(ids, starts, ends, strict=True):
            px = order[a:b]
            F = geo.material_frame[m]
            local = pts[px, :2] @ F[:2, :2].T + (pts[px, 2:3] * F[:2, 2] + F[:2, 3])
            out[px] = geo.materials[m].texture.sample(local)
    return out


def _film_returns(geo: SceneGeometry, item: np.ndarray, pts: np.ndarray) -> np.ndarray:
    out = np.zeros(item.size, dtype=bool)
    for i in np.unique(item):
        tex = geo.film_returns[i - 1]
        if tex is None:
            continue
        px = np.flatnonzero(item == i)
        F = np.linalg.inv(geo.items[i - 1].world_from_build)
        local = pts[px] @ F[:3, :3].T + F[:3, 3]
        out[px] = tex.sample(local[:, :2]) > 0.5
    return out


def film_pixels(geo: SceneGeometry) -> np.ndarray:
    """(H, W) bool: pixels whose ray may meet a film (inside the projection of a film's
    bounding box), so film rays are cast only there."""
    cam = geo.camera
    mask = np.zeros((cam.height, cam.width), dtype=np.uint8)
    if geo.film.n_triangles == 0:
        return mask.astype(bool)
    cfw = np.linalg.inv(geo.world_from_camera)
    order = np.argsort(geo.film_item, kind="stable")
    ids, starts = np.unique(geo.film_item[order], return_index=True)
    ends = np.append(starts[1:], order.size)
    for a, b in zip(starts, ends, strict=True):
        v = geo.film.vertices[np.unique(geo.film.triangles[order[a:b]])]
        lo, hi = v.min(0), v.max(0)
        box = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        c = box @ cfw[:3, :3].T + cfw[:3, 3]
        if (c[:, 2] <= 1e-6).any():
            mask[:] = 1
            break
        uv = cam.project(c)
        u0, v0 = np.floor(uv.min(0)).astype(int) - 1
        u1, v1 = np.ceil(uv.max(0)).astype(int) + 1
        mask[max(v0, 0):max(v1 + 1, 0), max(u0, 0):max(u1 + 1, 0)] = 1
    return mask.astype(bool)


def render(geo: SceneGeometry, opaque: Caster, film: Caster) -> Render:
    """Cast every pixel's ray against the opaque scene and the films."""
    cam = geo.camera
    h, w = cam.height, cam.width
    origin, dirs = pixel_rays(cam, geo.world_from_camera)
    flat = dirs.reshape(-1, 3)
    o32 = origin.astype(np.float32)
    t, tri = opaque.cast(o32, flat)
    hit = tri >= 0
    tri_safe = np.where(hit, tri, 0)
    pts = o32 + flat * np.where(hit, t, 0.0).astype(np.float32)[:, None]
    n = opaque.normals[tri_safe]
    n *= np.where(np.einsum("nc,nc->n", n, flat) > 0, -1.0, 1.0).astype(np.float32)[:, None]
    mat = geo.opaque.material[tri_safe]
    albedo = np.where(hit, _albedo(geo, mat, pts), 0.0).astype(np.float32)
    ret = np.array([m.return_prob for m in geo.materials], dtype=np.float32)[mat]
    spec = np.array([m.specular for m in geo.materials], dtype=np.float32)[mat]
    item = np.where(hit, geo.tri_item[tri_safe], 0).astype(np.int32)
    part = np.where(hit, geo.opaque.part[tri_safe], 0).astype(np.uint8)

    front = np.zeros(h * w, dtype=bool)
    tf = np.full(h * w, np.inf, dtype=np.float32)
    fn = np.zeros((h * w, 3), dtype=np.float32)
    returns = np.zeros(h * w, dtype=bool)
    cand = np.flatnonzero(film_pixels(geo).reshape(-1))
    if cand.size:
        tc, tric = film.cast(o32, flat[cand])
        ok = (tric >= 0) & (tc < t[cand] - 1e-4)
        fidx = cand[ok]
        front[fidx] = True
        tf[fidx] = tc[ok]
        nf = film.normals[tric[ok]]
        nf *= np.where(np.einsum("nc,nc->n", nf, flat[fidx]) > 0, -1.0, 1.0).astype(np.float32)[:, None]
        fn[fidx] = nf
        if fidx.size:
            fpts = origin + flat[fidx] * tc[ok, None]
            returns[fidx] = _film_returns(geo, geo.film_item[tric[ok]], fpts)
    surf = Surfaces(hit=hit.reshape(h, w), t=np.where(hit, t, np.inf).reshape(h, w), normal=n.reshape(h, w, 3),
                    albedo=albedo.reshape(h, w), return_prob=np.where(hit, ret, 0.0).reshape(h, w),
                    specular=np.where(hit, spec, 0.0).reshape(h, w), film_front=front.reshape(h, w),
                    film_return=returns.reshape(h, w), film_t=tf.reshape(h, w), film_normal=fn.reshape(h, w, 3))
    return Render(surfaces=surf, item=item.reshape(h, w), part=part.reshape(h, w),
                  t=np.where(hit, t, np.inf).reshape(h, w), origin=origin, dirs=dirs)
