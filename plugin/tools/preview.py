"""`capilla preview`: a shaded software render of a cache frame, no GPU needed.

The surface mesh (mesh/fluid_####.ply) is drawn where the frame is meshed, otherwise the particles
coloured by speed, with the scene's colliders at the frame's pose (keyframed ones where their keys
put them, deforming ones as their vertex animation has them), from a three-quarter camera that
frames the fluid.
With `wetness`, each collider is coloured by its wetness map (wetness/fluid_####.npz, one value a
boundary particle): each face takes the inverse-distance mean of its 4 nearest boundary particles
of the same obstacle, in the obstacle's own space, as the USD export does for its vertices
(plugin/export/wetness.py), from dry grey to WET_RGB.
Rendering is matplotlib's Agg with the painter's algorithm: every triangle (and every particle,
as a small disc) is projected, shaded here (two lights, sky ambient, specular and rim for the
liquid, a shadow of the fluid cast on the colliders), sorted far to near and drawn as one
PolyCollection. Large collider faces are split into tiles so the depth sort stays right where the
fluid touches them.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from baker.cache import MESH, Cache, atomic_write, frame_name
from baker.errors import CacheError
from baker.motion import Motion, collider_transforms
from baker.motion import matrix as motion_matrix
from plugin.errors import UsageError
from plugin.export.wetness import CLOSEST, NEAREST
from plugin.frames import frame_path, has_frame_pattern
from plugin.tools.cachetools import (
    box_mesh,
    collider_animations,
    colliders,
    read_surface_mesh,
    select_frames,
)
from plugin.tools.guards import record_pictures
from plugin.tools.plot import DPI

FLUID_RGB = np.array([0.16, 0.45, 0.82])
RIM_RGB = np.array([0.78, 0.9, 1.0])
COLLIDER_RGB = np.array([0.66, 0.64, 0.6])
WET_RGB = np.array([0.05, 0.5, 0.5])  # teal: apart from the liquid's blue, darker like wet stone
BG_TOP = np.array([0.95, 0.96, 0.97])
BG_BOTTOM = np.array([0.74, 0.77, 0.81])
TEXT_RGB = "#2b2f36"
FOV_DEG = 32.0  # vertical field of view: a short telephoto, little perspective distortion
AZIMUTH_DEG = -58.0  # camera from the front (-Y) and a little right (+X)
ELEVATION_DEG = 28.0
MAX_COLLIDER_TRIANGLES = 60000
# Edges in the face colour, about 0.7 px wide, cover the background that antialiasing lets
# through between adjacent triangles (thinner edges leave a speckle on small tiles).
EDGE_PT = 0.5
# Polygons are drawn without antialiasing (which lets the background through the seams between
# triangles) at SUPERSAMPLE times the size and box-filtered down: smooth edges, no seams.
SUPERSAMPLE = 2
CONTACT_BIAS_RADII = 2.0


# ---------------------------------------------------------------------------------------------
# Camera


class Camera:
    """A pinhole camera looking at `target` from azimuth/elevation, Z up."""

    def __init__(
        self, box_lo, box_hi, aspect: float, azimuth_deg=AZIMUTH_DEG, elevation_deg=ELEVATION_DEG
    ):
        lo, hi = np.asarray(box_lo, float), np.asarray(box_hi, float)
        self.target = 0.5 * (lo + hi)
        radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-3)
        az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
        direction = np.array(
            [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
        )
        self.tan_half = math.tan(math.radians(FOV_DEG) / 2)
        # Far enough that the box's bounding sphere fits the narrower side of the frame.
        fit = self.tan_half * min(1.0, aspect)
        self.eye = self.target + direction * radius / math.sin(math.atan(fit)) * 1.05
        f = self.target - self.eye
        self.forward = f / np.linalg.norm(f)
        r = np.cross(self.forward, [0.0, 0.0, 1.0])
        self.right = r / np.linalg.norm(r)
        self.up = np.cross(self.right, self.forward)
        self.near = 1e-3 * radius
        corners = np.array([[(hi if (i >> a) & 1 else lo)[a] for a in range(3)] for i in range(8)])
        xy, _ = self.project(corners)
        self.limits = _fit_limits(xy.min(axis=0), xy.max(axis=0), aspect)

    def project(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (...,3) -> screen xy (...,2) in units of the focal plane, depth (...)."""
        d = np.asarray(p, dtype=np.float64) - self.eye
        z = d @ self.forward
        zs = np.maximum(z, self.near)
        x = (d @ self.right) / zs / self.tan_half
        y = (d @ self.up) / zs / self.tan_half
        return np.stack([x, y], axis=-1), z

    def key_light(self) -> np.ndarray:
        """Upper left of the camera, from a little behind it: the shadow falls right and back."""
        v = -0.45 * self.right + 1.1 * self.up - 0.55 * self.forward
        v = v + np.array([0.0, 0.0, 0.6])
        return v / np.linalg.norm(v)

    def fill_light(self) -> np.ndarray:
        v = 0.7 * self.right + 0.1 * self.up - 0.6 * self.forward
        return v / np.linalg.norm(v)


def _fit_limits(lo, hi, aspect: float, margin: float = 0.08):
    """Screen limits around [lo, hi] with a margin, widened on one axis to the image aspect."""
    c = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo) * (1 + 2 * margin)
    half = np.maximum(half, 1e-6)
    if half[0] / half[1] < aspect:
        half[0] = half[1] * aspect
    else:
        half[1] = half[0] / aspect
    return (c[0] - half[0], c[0] + half[0]), (c[1] - half[1], c[1] + half[1])


# ---------------------------------------------------------------------------------------------
# Scene gathering


def _fluid_bounds(points_list: list[np.ndarray]):
    """Union over frames of each frame's fluid bounds; with many particles the outer 0.5 % on
    each side are left out, so a few stray droplets do not shrink the liquid to a dot."""
    boxes = []
    for p in points_list:
        if len(p) > 400:
            boxes.append((np.percentile(p, 0.5, axis=0), np.percentile(p, 99.5, axis=0)))
        elif len(p):
            boxes.append((p.min(axis=0), p.max(axis=0)))
    if not boxes:
        return None
    return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)


def _frame_box(fluid_box, collider_list: list[dict], radius_m: float):
    """What the camera frames: the fluid, plus the part of the colliders near it (a 20 m ground
    would otherwise shrink a 10 cm drop to a dot)."""
    if fluid_box is None:
        boxes = [
            (c["vertices"].min(0), c["vertices"].max(0))
            for c in collider_list
            if len(c["vertices"])
        ]
        if not boxes:
            return np.array([-0.5, -0.5, 0.0]), np.array([0.5, 0.5, 1.0])
        return np.min([b[0] for b in boxes], 0), np.max([b[1] for b in boxes], 0)
    lo, hi = fluid_box[0] - radius_m, fluid_box[1] + radius_m
    size = max(float(np.max(hi - lo)), 8 * radius_m)
    region_lo, region_hi = lo - 1.0 * size, hi + 1.0 * size
    out_lo, out_hi = lo.copy(), hi.copy()
    for c in collider_list:
        v = c["vertices"]
        if not len(v):
            continue
        clo = np.maximum(v.min(0), region_lo)
        chi = np.minimum(v.max(0), region_hi)
        if np.all(chi > clo):
            out_lo, out_hi = np.minimum(out_lo, clo), np.maximum(out_hi, chi)
    return out_lo, out_hi


def _clip_colliders(collider_list: list[dict], box_lo, box_hi) -> list[dict]:
    """Cut colliders to a region around the framed box (boxes exactly, meshes by dropping far
    triangles), then split them into tiles small enough for the depth sort and the shadow."""
    import trimesh

    size = float(np.max(box_hi - box_lo))
    region_lo, region_hi = box_lo - 0.5 * size, box_hi + 0.5 * size
    out = []
    for c in collider_list:
        v, f = c["vertices"].astype(np.float64), c["faces"]
        if c.get("shape") == "box" and len(v) == 8:
            lo, hi = np.maximum(v.min(0), region_lo), np.minimum(v.max(0), region_hi)
            if np.any(hi <= lo):
                continue
            v, f = box_mesh(lo, hi)
            v = v.astype(np.float64)
        else:
            inside = np.all((v >= region_lo) & (v <= region_hi), axis=1)
            f = f[inside[f].any(axis=1)]
            if not len(f):
                continue
        area = float(trimesh.triangles.area(v[f]).sum())
        edge = max(size / 45.0, math.sqrt(2.0 * area / MAX_COLLIDER_TRIANGLES))
        v, f = trimesh.remesh.subdivide_to_size(v, f, max_edge=edge, max_iter=8)
        watertight = c.get("shape") == "box" or trimesh.Trimesh(v, f, process=False).is_watertight
        out.append({**c, "vertices": v, "faces": f, "closed": watertight})
    return out


# ---------------------------------------------------------------------------------------------
# Shading


def _face_normals(tri: np.ndarray) -> np.ndarray:
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.maximum(length, 1e-20)


def _smooth_face_normals(v: np.ndarray, f: np.ndarray, face_n: np.ndarray) -> np.ndarray:
    """The mean of each face's area-weighted vertex normals: smooth shading from flat faces."""
    tri = v[f]
    weighted = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, f[:, k], weighted)
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-20)
    n = vn[f].sum(axis=1)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-20)
    return np.where(np.isfinite(n), n, face_n)


def _shade(base, n, view, cam: Camera, spec=0.0, rim=0.0, shadow=None, ambient=0.3) -> np.ndarray:
    """Per-face RGB: sky ambient, key and fill diffuse, Blinn specular and a rim toward the sky."""
    key, fill = cam.key_light(), cam.fill_light()
    nk = np.clip(n @ key, 0, None)
    if shadow is not None:
        nk = nk * (1.0 - 0.7 * shadow)
    nf = np.clip(n @ fill, 0, None)
    ambient = ambient + 0.12 * n[:, 2]  # faces turned up see more sky
    light = ambient + 0.72 * nk + 0.22 * nf
    base = np.asarray(base)
    rgb = (base[None, :] if base.ndim == 1 else base) * light[:, None]
    if spec:
        h = key[None, :] + view
        h /= np.linalg.norm(h, axis=1, keepdims=True)
        s = np.clip(np.sum(n * h, axis=1), 0, None) ** 60
        if shadow is not None:
            s = s * (1.0 - shadow)
        rgb = rgb + spec * s[:, None]
    if rim:
        fres = (1.0 - np.clip(np.sum(n * view, axis=1), 0, 1)) ** 3
        rgb = rgb * (1 - rim * fres[:, None]) + RIM_RGB[None, :] * (rim * fres[:, None])
    return np.clip(rgb, 0, 1)


def _shadow_of(fluid_pts: np.ndarray, centers: np.ndarray, light: np.ndarray, radius_m: float):
    """How much of the key light the fluid blocks at each point (0..1): fluid particles near the
    ray from the point toward the light, seen along the light on a plane across it."""
    if not len(fluid_pts) or not len(centers):
        return np.zeros(len(centers))
    from scipy.spatial import cKDTree

    a = np.cross(light, [1.0, 0.0, 0.0] if abs(light[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(light, a)
    basis = np.stack([a, b], axis=1)
    tree = cKDTree(fluid_pts @ basis)
    k = min(12, len(fluid_pts))
    dist, idx = tree.query(centers @ basis, k=k, distance_upper_bound=2.5 * radius_m)
    dist, idx = dist.reshape(len(centers), -1), idx.reshape(len(centers), -1)
    valid = np.isfinite(dist)
    idx = np.where(valid, idx, 0)
    along = (fluid_pts[idx] - centers[:, None, :]) @ light
    blocking = valid & (along > radius_m)
    # Soft edge: one blocker in reach gives a light shadow, five or more a full one.
    return np.clip(blocking.sum(axis=1) / 5.0, 0, 1)


# ---------------------------------------------------------------------------------------------
# One frame


def _disc_offsets(sides: int) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    return np.stack([np.cos(a), np.sin(a)], axis=1)


def _speed_colors(speed: np.ndarray, vmax: float):
    from matplotlib import colormaps

    return colormaps["viridis"](np.clip(speed / max(vmax, 1e-9), 0, 1))[:, :3]


def _render(
    cam: Camera,
    size: tuple[int, int],
    fluid: dict,
    tiles: list[dict],
    radius_m: float,
    labels: dict,
    speed_max: float,
):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import PolyCollection
    from matplotlib.figure import Figure

    w, h = size
    fig = Figure(figsize=(w / DPI, h / DPI), dpi=DPI * SUPERSAMPLE)
    FigureCanvasAgg(fig)
    ax = fig.add_axes([0, 0, 1, 1])
    ax.set_axis_off()
    (x0, x1), (y0, y1) = cam.limits
    _background(ax, cam)
    # (polygons (N,K,2), face rgb, edge rgb, line width, depth), drawn far to near
    groups = [_collider_group(cam, c, fluid["particles"], radius_m) for c in tiles]
    if fluid["mode"] == "surface" and len(fluid["faces"]):
        groups.append(_surface_group(cam, fluid))
    elif fluid["mode"] == "particles" and len(fluid["particles"]):
        groups.extend(_particle_groups(cam, fluid, radius_m, speed_max, w / (x1 - x0)))
    _draw_sorted(ax, groups, PolyCollection)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    _overlay(fig, ax, labels, fluid, speed_max)
    return fig


def _background(ax, cam: Camera) -> None:
    """A vertical sky gradient behind everything."""
    (x0, x1), (y0, y1) = cam.limits
    grad = np.linspace(0, 1, 256)[:, None, None]
    bg = BG_BOTTOM[None, None, :] * (1 - grad) + BG_TOP[None, None, :] * grad
    ax.imshow(
        bg,
        extent=(x0, x1, y0, y1),
        origin="lower",
        aspect="auto",
        zorder=-10,
        interpolation="bicubic",
    )


def _collider_group(cam: Camera, c: dict, particles: np.ndarray, radius_m: float) -> tuple:
    """One collider tile's visible faces, shaded, with the fluid's shadow on them."""
    v, f = c["vertices"], c["faces"]
    tri = v[f]
    n = _face_normals(tri)
    center = tri.mean(axis=1)
    view = cam.eye[None, :] - center
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    facing = np.sum(n * view, axis=1)
    if c["inside"]:
        keep = facing < 0  # a container: hide the walls toward the camera, see inside
        n = -n
    elif c["closed"]:
        keep = facing > 0
    else:  # an open mesh: both sides, lit from the side we see
        keep = np.ones(len(f), bool)
        n = np.where(facing[:, None] < 0, -n, n)
    tri, n, center, view = tri[keep], n[keep], center[keep], view[keep]
    shadow = _shadow_of(particles, center, cam.key_light(), radius_m)
    base = COLLIDER_RGB
    if "wet" in c:  # per face, 0 dry to 1 wet
        w = np.clip(c["wet"][keep], 0.0, 1.0)[:, None]
        base = COLLIDER_RGB[None, :] * (1 - w) + WET_RGB[None, :] * w
    rgb = _shade(base, n, view, cam, spec=0.04, shadow=shadow, ambient=0.45)
    xy, z = cam.project(tri)
    ok = (z > cam.near).all(axis=1)
    # Sorted as if 2 r farther: the board just in front of a resting drop is nearer by
    # centroid than the drop's lower half, which it would otherwise paint over.
    depth = z[ok].mean(axis=1) + CONTACT_BIAS_RADII * radius_m
    return (xy[ok], rgb[ok], rgb[ok], EDGE_PT, depth)


def _surface_group(cam: Camera, fluid: dict) -> tuple:
    """The fluid's surface mesh, front faces, smooth-shaded."""
    v, f = fluid["vertices"].astype(np.float64), fluid["faces"]
    tri = v[f]
    n = _face_normals(tri)
    # Outward normals whatever the mesher's winding: a closed surface has positive volume.
    signed_volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6
    if signed_volume < 0:
        n = -n
    sn = _smooth_face_normals(v, f, n) * (1 if signed_volume >= 0 else -1)
    center = tri.mean(axis=1)
    view = cam.eye[None, :] - center
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    keep = np.sum(n * view, axis=1) > -0.05  # back faces are hidden behind front ones
    rgb = _shade(FLUID_RGB, sn[keep], view[keep], cam, spec=0.55, rim=0.45)
    xy, z = cam.project(tri[keep])
    ok = (z > cam.near).all(axis=1)
    return (xy[ok], rgb[ok], rgb[ok], EDGE_PT, z[ok].mean(axis=1))


def _particle_groups(
    cam: Camera, fluid: dict, radius_m: float, speed_max: float, px_per_unit: float
) -> list[tuple]:
    """The particles as discs coloured by speed, each with a highlight toward the key light."""
    xy, z = cam.project(fluid["particles"])
    ok = z > cam.near
    r_screen = radius_m / np.maximum(z[ok], cam.near) / cam.tan_half
    sides = 12 if np.median(r_screen) * px_per_unit < 8 else 24
    ring = _disc_offsets(sides)
    base = _speed_colors(fluid["speed"][ok], speed_max)
    discs = xy[ok][:, None, :] + r_screen[:, None, None] * ring[None, :, :]
    # The highlight is drawn just after its disc, so the cloud reads as round drops rather than
    # flat dots.
    key = cam.key_light()
    kx, ky = key @ cam.right, key @ cam.up
    shift = np.array([kx, ky]) / max(math.hypot(kx, ky), 1e-9)
    spot = xy[ok] + 0.33 * r_screen[:, None] * shift[None, :]
    spots = spot[:, None, :] + 0.42 * r_screen[:, None, None] * ring[None, :, :]
    light = np.clip(base * 0.55 + 0.45, 0, 1)
    return [
        (discs, base * 0.92, base * 0.6, 0.4, z[ok]),
        (spots, light, light, 0.0, z[ok] - 1e-4 * radius_m),
    ]


def _draw_sorted(ax, groups: list[tuple], PolyCollection) -> None:
    """Far to near across everything, as one PolyCollection: triangles are padded to the disc's
    corner count (repeating a corner) so particles and colliders share one depth order."""
    groups = [g for g in groups if len(g[0])]
    if not groups:
        return
    k = max(g[0].shape[1] for g in groups)

    def pad(p):
        if p.shape[1] == k:
            return p
        return np.concatenate([p, np.repeat(p[:, -1:, :], k - p.shape[1], axis=1)], axis=1)

    verts = np.concatenate([pad(g[0]) for g in groups])
    face = np.concatenate([g[1] for g in groups])
    edge = np.concatenate([g[2] for g in groups])
    width = np.concatenate([np.full(len(g[0]), g[3]) for g in groups])
    depth = np.concatenate([g[4] for g in groups])
    order = np.argsort(-depth, kind="stable")
    ax.add_collection(
        PolyCollection(
            verts[order],
            facecolors=face[order],
            edgecolors=edge[order],
            linewidths=width[order],
            antialiaseds=False,
        )
    )


def _save_supersampled(fig, path: Path, size: tuple[int, int]) -> Path:
    """Render, average SUPERSAMPLE x SUPERSAMPLE pixel blocks, write the PNG atomically."""
    import io

    from matplotlib.image import imsave

    canvas = fig.canvas
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba(), dtype=np.float32)
    w, h = size
    k = SUPERSAMPLE
    rgba = rgba[: h * k, : w * k].reshape(h, k, w, k, 4).mean(axis=(1, 3))
    buf = io.BytesIO()
    imsave(buf, np.clip(rgba + 0.5, 0, 255).astype(np.uint8), format="png")
    atomic_write(path, buf.getvalue())
    return path


def _overlay(fig, ax, labels: dict, fluid: dict, speed_max: float) -> None:
    w_px = fig.get_figwidth() * DPI  # the output width; fonts are in points
    fs = max(7.0, min(14.0, w_px / 80))
    ax.annotate(
        labels["title"],
        (0, 1),
        xycoords="axes fraction",
        xytext=(fs, -fs),
        textcoords="offset points",
        ha="left",
        va="top",
        fontsize=fs * 1.15,
        color=TEXT_RGB,
        fontweight="bold",
        zorder=1e6,
    )
    ax.annotate(
        labels["time"],
        (0, 1),
        xycoords="axes fraction",
        xytext=(fs, -2.9 * fs),
        textcoords="offset points",
        ha="left",
        va="top",
        fontsize=fs,
        color=TEXT_RGB,
        zorder=1e6,
    )
    ax.text(
        0.015,
        0.02,
        labels["counts"],
        transform=ax.transAxes,
        ha="left",
        va="bottom",
        fontsize=fs * 0.85,
        color=TEXT_RGB,
        zorder=1e6,
        bbox={"boxstyle": "round,pad=0.35", "fc": (1, 1, 1, 0.65), "ec": "none"},
    )
    ax.text(
        0.985,
        0.02,
        "capilla preview",
        transform=ax.transAxes,
        ha="right",
        va="bottom",
        fontsize=fs * 0.75,
        color="#6b717b",
        zorder=1e6,
    )
    if labels.get("wetness"):
        _wetness_bar(fig, fs)
    if fluid["mode"] == "particles" and len(fluid["particles"]):
        from matplotlib import colormaps
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        cax = fig.add_axes([0.955, 0.25, 0.012, 0.5])
        sm = ScalarMappable(norm=Normalize(0, speed_max), cmap=colormaps["viridis"])
        cb = fig.colorbar(sm, cax=cax)
        cb.set_label("speed (m/s)", fontsize=fs * 0.85, color=TEXT_RGB)
        cb.ax.tick_params(labelsize=fs * 0.75, colors=TEXT_RGB)
        cb.outline.set_visible(False)
        cax.yaxis.set_ticks_position("left")
        cax.yaxis.set_label_position("left")


def _wetness_bar(fig, fs: float) -> None:
    """The colliders' colour scale, on the left (the speed's is on the right)."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import LinearSegmentedColormap, Normalize

    cmap = LinearSegmentedColormap.from_list("wetness", [COLLIDER_RGB, WET_RGB])
    cax = fig.add_axes([0.045, 0.3, 0.012, 0.4])
    cb = fig.colorbar(ScalarMappable(norm=Normalize(0, 1), cmap=cmap), cax=cax, ticks=[0, 1])
    cb.ax.set_yticklabels(["dry", "wet"])
    cb.ax.tick_params(labelsize=fs * 0.75, colors=TEXT_RGB)
    cb.set_label("wetness", fontsize=fs * 0.85, color=TEXT_RGB)
    cb.outline.set_visible(False)
    cax.yaxis.set_label_position("left")  # the ticks' words on the right


# ---------------------------------------------------------------------------------------------
# Command


def _fluid_for(cache: Cache, frame: int, show: str, meshed: set[int]) -> dict:
    p = cache.read_frame(frame)
    pos = np.asarray(p["position"], dtype=np.float64).reshape(-1, 3)
    speed = np.linalg.norm(np.asarray(p["velocity"], dtype=np.float64).reshape(-1, 3), axis=1)
    mode = "surface" if (show == "surface" or (show == "auto" and frame in meshed)) else "particles"
    out = {"mode": mode, "particles": pos, "speed": speed}
    if mode == "surface":
        if frame not in meshed:
            raise CacheError(
                f"{cache.root}: frame {frame} is not meshed (run `capilla mesh` first)"
            )
        m = read_surface_mesh(cache, frame)
        out["vertices"], out["faces"] = m["vertices"], m["faces"]
    return out


def _outputs(cache: Cache, output, frames: list[int], sequence: bool) -> list[Path]:
    if output is None:
        return [cache.preview(f) for f in frames]
    if not str(output).strip():
        raise UsageError("-o '': an empty path; name a .png file (or a folder for --frames)")
    if has_frame_pattern(output):  # shot/f_$F4.png, f_####.png, f_%04d.png
        if Path(output).suffix.lower() != ".png":
            raise UsageError(f"-o {output}: preview writes PNG; name the files *.png")
        return [frame_path(output, f) for f in frames]
    if sequence:
        folder = Path(output)
        if folder.suffix.lower() == ".png":
            raise UsageError(f"-o {output}: --frames writes one PNG per frame; give a folder")
        return [folder / frame_name(f, "png") for f in frames]
    out = Path(output)
    if out.is_dir() or str(output).endswith(("/", "\\")):
        return [out / frame_name(frames[0], "png")]
    if out.suffix.lower() != ".png":
        raise UsageError(f"-o {output}: preview writes PNG; name the file *.png")
    return [out]


class _WetnessMap:
    """Each obstacle's boundary particles at rest (boundary.npz, in the obstacle's own space) and
    how a collider face reads their wetness at a frame."""

    def __init__(self, cache: Cache, particle_radius: float):
        from scipy.spatial import cKDTree

        self.cache = cache
        self.closest = CLOSEST * particle_radius
        b = cache.read_boundary()
        pos, obj = np.asarray(b["position"], np.float64), np.asarray(b["object"])
        self.count = len(obj)
        self.trees = {}
        for i in np.unique(obj):
            where = np.flatnonzero(obj == i)
            self.trees[int(i)] = (cKDTree(pos[where]), where)

    def frame(self, frame: int) -> np.ndarray:
        value = self.cache.read_wetness(frame)
        if value is None:
            raise CacheError(
                f"{self.cache.wetness(frame)}: no wetness map for frame {frame} (a cache baked "
                "before wetness, or without boundaries): preview it without --wetness"
            )
        if len(value) != self.count:
            raise CacheError(
                f"{self.cache.wetness(frame)}: {len(value)} values for the {self.count} boundary "
                f"particles of {self.cache.boundary_path.name}: the two do not belong together"
            )
        return value

    def faces(self, tile: dict, value: np.ndarray) -> np.ndarray | None:
        """Per face of `tile` (world vertices; "to_world" its pose, identity when static), 0..1;
        None for an obstacle without particles."""
        if tile["index"] not in self.trees:
            return None
        tree, where = self.trees[tile["index"]]
        centre = tile["vertices"][tile["faces"]].mean(axis=1)
        m = tile.get("to_world")
        if m is not None:  # world = R x + t, so x = R^T (world - t)
            centre = (centre - m[:3, 3]) @ m[:3, :3]
        k = min(NEAREST, len(where))
        dist, idx = tree.query(centre, k=k)
        dist, idx = dist.reshape(len(centre), k), idx.reshape(len(centre), k)
        w = 1.0 / np.maximum(dist, self.closest)
        return (value[where][idx] * w).sum(axis=1) / w.sum(axis=1)


class _Colliders:
    """The scene's colliders as a frame shows them: static ones as read, keyframed ones at the
    frame's pose (the one the bake stored with the frame, else their keys at the frame's time),
    deforming ones (boundary[].deform) at their vertex animation's pose at the frame's time.
    The static ones are cut into tiles once for a sequence, the others at every frame. With
    `wetness`, every tile but a deforming one's carries its faces' wetness ("wet")."""

    def __init__(self, cache: Cache, manifest, frames: list[int], wetness: bool = False):
        self.manifest = manifest
        self.wetness = _WetnessMap(cache, manifest.particle_radius) if wetness else None
        raw = colliders(cache, manifest)
        animations, unreadable = collider_animations(cache, manifest)
        placed = collider_transforms(manifest.scene, manifest.frame_stats, frames)
        for reason in [c["skipped"] for c in raw if "skipped" in c] + list(unreadable.values()):
            # drawn without it, but never silently
            print(f"capilla: warning: collider left out of the preview: {reason}", file=sys.stderr)
        self.static: list[dict] = []
        self.moving: list[tuple[dict, object]] = []  # (collider, its animation or transforms)
        for c in raw:
            if "skipped" in c or c["index"] in unreadable:
                continue
            i = c["index"]
            if i in animations:
                self.moving.append(({**c, "faces": animations[i].faces}, animations[i]))
            elif i in placed:
                self.moving.append((c, placed[i]))
            else:
                self.static.append(c)
        self._static_tiles: list[dict] | None = None

    def _matrix(self, c: dict, where: dict, frame: int) -> np.ndarray:
        if "static" in where:
            return where["static"]
        if frame in where["frames"]:
            return where["frames"][frame]
        keys = self.manifest.scene["boundary"][c["index"]]["keyframe"]
        pose = Motion.from_keyframes([SimpleNamespace(**k) for k in keys]).pose(
            self.manifest.frame_time(frame)
        )
        return motion_matrix(pose.rotation, pose.translation)

    def posed(self, frame: int) -> list[dict]:
        """The moving colliders with their world vertices at `frame`; a moved box is a mesh
        (its corners are no longer axis-aligned)."""
        out = []
        for c, how in self.moving:
            if isinstance(how, dict):
                m = self._matrix(c, how, frame)
                v = np.asarray(c["vertices"], np.float64) @ m[:3, :3].T + m[:3, 3]
                # boundary.npz keeps a moving body's particles in its own space, but those of
                # one whose keys never change where they stand (baker/boundary.py)
                own = None if "static" in how else m
                out.append({**c, "vertices": v, "shape": "mesh", "to_world": own})
            else:
                v = how.pose(self.manifest.frame_time(frame))
                out.append({**c, "vertices": v, "shape": "mesh", "deforming": True})
        return out

    def tiles(self, frame: int, lo, hi) -> list[dict]:
        if self._static_tiles is None:
            self._static_tiles = _clip_colliders(self.static, lo, hi)
        tiles = self._static_tiles + _clip_colliders(self.posed(frame), lo, hi)
        if self.wetness is None:
            return tiles
        # A deforming obstacle's particles ride its triangles (baker/deforming.py): their rest
        # places are not its posed faces' own space, so it is drawn dry.
        value = self.wetness.frame(frame)
        out = []
        for t in tiles:
            wet = None if t.get("deforming") else self.wetness.faces(t, value)
            out.append(t if wet is None else {**t, "wet": wet})
        return out


def _sequence_view(cache: Cache, manifest, fluids: dict, aspect: float, wetness: bool = False):
    """(camera, colliders, framed box, speed scale) for the frames of `fluids` (frame -> its
    fluid, or None for one read here): one camera and one speed scale for the whole sequence,
    since a preview that jumps is useless. The camera frames the moving colliders at up to 8 of
    the frames."""
    chosen = list(fluids)
    radius_m = manifest.particle_radius
    pts = []
    speeds = []
    for f in chosen:
        fl = fluids[f]
        if fl is None:
            p = cache.read_frame(f)
            pos = np.asarray(p["position"], np.float64)
            spd = np.linalg.norm(np.asarray(p["velocity"], np.float64), axis=1)
        else:
            pos, spd = fl["particles"], fl["speed"]
        pts.append(pos if len(pos) < 20000 else pos[:: max(1, len(pos) // 20000)])
        speeds.append(spd)
    all_speed = np.concatenate(speeds) if speeds else np.zeros(0)
    speed_max = float(np.percentile(all_speed, 99)) if len(all_speed) else 1.0
    speed_max = speed_max if speed_max > 1e-6 else 1.0
    scene_colliders = _Colliders(cache, manifest, chosen, wetness)
    framed = list(scene_colliders.static)
    for f in chosen[:: max(1, len(chosen) // 8)]:
        framed += scene_colliders.posed(f)
    lo, hi = _frame_box(_fluid_bounds(pts), framed, radius_m)
    return Camera(lo, hi, aspect), scene_colliders, (lo, hi), speed_max


def preview(
    cache: Cache | str | Path,
    output: str | Path | None = None,
    *,
    frame: int | None = None,
    frames: tuple[int, int] | None = None,
    size: tuple[int, int] = (960, 540),
    show: str = "auto",
    wetness: bool = False,
    progress: str = "none",
) -> list[Path]:
    """Render frame `frame` (default: the last baked frame), or every baked frame in `frames`
    (A, B inclusive) with one camera for the whole sequence, to PNGs of `size` (width, height)
    pixels. `output`: a .png for one frame, a folder for a sequence (default CACHE/preview/,
    files fluid_####.png). `show`: "auto" (surface where meshed, else particles by speed),
    "surface" or "particles". `wetness`: colour the colliders by their wetness map (a
    CacheError for a frame without one). Returns the paths written. Pictures written into the
    cache are recorded there, so `free` removes them."""
    from plugin.progress import Progress

    cache = Cache.of(cache)
    manifest = cache.manifest()
    if show not in ("auto", "surface", "particles"):
        raise UsageError(f"show {show!r}: expected auto, surface or particles")
    if frame is not None and frames is not None:
        raise UsageError("preview: give frame or frames, not both")
    sequence = frames is not None
    if frame is not None:
        chosen = select_frames(cache, (frame, frame))
    elif frames is not None:
        chosen = select_frames(cache, frames)
    else:
        chosen = select_frames(cache, None)[-1:]
    paths = _outputs(cache, output, chosen, sequence)
    record_pictures(cache, paths)  # free removes what preview writes into the cache
    radius_m = manifest.particle_radius
    meshed = set(cache.frames(MESH))
    aspect = size[0] / size[1]

    fluids = {f: _fluid_for(cache, f, show, meshed) if len(chosen) <= 8 else None for f in chosen}
    cam, scene_colliders, framed, speed_max = _sequence_view(
        cache, manifest, fluids, aspect, wetness
    )

    name = manifest.scene_name or cache.root.name
    bar = Progress(progress, len(chosen), "preview")
    try:
        for f, path in zip(chosen, paths, strict=True):
            fl = fluids[f] if fluids[f] is not None else _fluid_for(cache, f, show, meshed)
            counts = f"{len(fl['particles']):,} particles"
            if fl["mode"] == "surface":
                counts += f"  ·  {len(fl['faces']):,} triangles"
            counts += f"  ·  r = {radius_m * 1000:g} mm"
            labels = {
                "title": str(name),
                "time": f"frame {f}   t = {manifest.frame_time(f):.3f} s",
                "counts": counts,
                "wetness": wetness,
            }
            tiles = scene_colliders.tiles(f, *framed)
            fig = _render(cam, size, fl, tiles, radius_m, labels, speed_max)
            _save_supersampled(fig, path, size)
            bar.advance(frame=f, path=str(path))
    except BaseException:
        bar.close(ok=False)
        raise
    bar.close()
    return paths
