"""Rerun recording of every stage: an observer plugin on the ``depal_*`` stage hooks.

One explicit ``rr.RecordingStream`` per recorder (no global stream), one step of the ``scene``
timeline per capture, entity paths stage first (``inputs/``, ``segment/``, ``classify/``,
``group/<route>/``, ``pose/<route>/``, ``result``, ``errors``, ``timing/``). All 3D data is in
the camera frame (OpenCV RDF: x right, y down, z forward, metres); the root carries
``ViewCoordinates.RDF``. The camera's ``Pinhole`` at ``inputs/camera`` defines the named frame
``image`` (pixels) and every 2D entity declares ``CoordinateFrame("image")``, so overlays of
all stages line up over the intensity image and over the depth image in 3D.

The raw inputs are stored losslessly (``inputs/raw/intensity`` and ``inputs/raw/points`` or,
when the points are exactly the back-projection of their z values, ``inputs/raw/depth``) with
the config text, so :mod:`framework.replay` can rebuild the exact capture and re-run it.

The file is written under a temporary name and renamed when the recorder closes (after a
flush), so an ``.rrd`` at the final path is always complete, including after a stage error.
An existing file is never replaced.
"""

from __future__ import annotations

import json
import os
import tempfile
import uuid
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from framework import __version__
from framework.config import RecordingSpec
from framework.errors import DepalError, OutputExistsError
from framework.hookspecs import hookimpl
from framework.io import result_to_json
from framework.types import Capture, Classification, Grouping, Item, PoseFailure, Regions, Result

APPLICATION_ID = "depal"
RERUN_OFF = frozenset({"0", "off", "false", "no"})
"""Values of the env var ``RERUN`` that switch recording off (as the Rerun SDK reads it)."""
TIMELINE = "scene"
IMAGE_FRAME = "image"
"""Named transform frame of pixel coordinates, defined by the Pinhole at ``inputs/camera``."""

# entity paths (stage first)
CAMERA = "inputs/camera"
INTENSITY = "inputs/camera/intensity"
DEPTH = "inputs/camera/depth"
POINTS = "inputs/points"
CONFIG = "inputs/config"
VERSION = "inputs/version"
META = "inputs/meta"
RAW = "inputs/raw"
RESULT = "result"
ERRORS = "errors"
TIMING = "timing"

BASE_CLASSES: tuple[str, ...] = ("box", "product_top", "noise")
"""Classifier labels with a fixed class id (1, 2, 3) in the legend; others follow in order."""
CLASS_COLORS: dict[str, tuple[int, int, int]] = {
    "box": (230, 159, 0), "product_top": (86, 180, 233), "noise": (120, 120, 120)}
EXTRA_COLORS: tuple[tuple[int, int, int], ...] = (
    (0, 158, 115), (204, 121, 167), (240, 228, 66), (213, 94, 0), (0, 114, 178))
KEPT_COLOR = 0x33CC33FF
CUT_COLOR = 0xE6302BFF
PRUNED_COLOR = 0x80808060
AXIS_LENGTH_M = 0.08
"""Length of the drawn item axes (x red, y green, z blue)."""


# -- numeric helpers ----------------------------------------------------------------------------
def pack_rgba(rgb: np.ndarray) -> np.ndarray:
    """Pack (N, 3) uint8 RGB into (N,) uint32 0xRRGGBBAA (opaque): cheap for Rerun to log."""
    c = np.asarray(rgb, dtype=np.uint32)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | np.uint32(255)


def palette(n: int) -> np.ndarray:
    """(n,) uint32 packed distinct colours (golden-ratio hues), deterministic."""
    h = (np.arange(n) * 0.618033988749895) % 1.0
    k = (np.array([5.0, 3.0, 1.0])[None, :] + h[:, None] * 6.0) % 6.0
    rgb = 1.0 - 0.65 * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)
    return pack_rgba(np.round(rgb * 235 + 10).astype(np.uint8))


def to_uint8(image: np.ndarray) -> np.ndarray:
    """(H, W) float map to uint8 for display: 1st-99th percentile of finite values -> 0-255.

    NaN/inf become 0. Returns (H, W) uint8.
    """
    a = np.asarray(image, dtype=np.float32)
    finite = np.isfinite(a)
    if not finite.any():
        return np.zeros(a.shape, dtype=np.uint8)
    sample = a[finite][:: max(1, int(finite.sum()) // 200_000)]
    lo, hi = np.percentile(sample, [1.0, 99.0])
    scale = 255.0 / (hi - lo) if hi > lo else 0.0
    out = np.clip((np.where(finite, a, lo) - lo) * scale, 0, 255)
    return out.astype(np.uint8)


def quat_xyzw(rot: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) of rotation matrices.

    Parameters
    ----------
    rot : (N, 3, 3) proper rotations.

    Returns
    -------
    (N, 4) float64.
    """
    r = np.asarray(rot, dtype=np.float64).reshape(-1, 3, 3)
    m00, m11, m22 = r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]
    q = np.stack([
        np.sqrt(np.maximum(0.0, 1 + m00 - m11 - m22)),
        np.sqrt(np.maximum(0.0, 1 - m00 + m11 - m22)),
        np.sqrt(np.maximum(0.0, 1 - m00 - m11 + m22)),
        np.sqrt(np.maximum(0.0, 1 + m00 + m11 + m22)),
    ], axis=1) / 2.0
    q[:, 0] = np.copysign(q[:, 0], r[:, 2, 1] - r[:, 1, 2])
    q[:, 1] = np.copysign(q[:, 1], r[:, 0, 2] - r[:, 2, 0])
    q[:, 2] = np.copysign(q[:, 2], r[:, 1, 0] - r[:, 0, 1])
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def lookup(keys: np.ndarray, values: np.ndarray, query: np.ndarray, fill: Any = 0) -> np.ndarray:
    """Vectorised dict lookup: ``values[i]`` where ``keys[i] == query``, else ``fill``.

    Parameters
    ----------
    keys : (K,) integer ids; values : (K, ...) aligned with keys; query : (...) integer ids.
    """
    keys = np.asarray(keys).ravel()
    values = np.asarray(values)
    q = np.asarray(query)
    out = np.full(q.shape + values.shape[1:], fill, dtype=values.dtype if values.size else np.float64)
    if keys.size == 0:
        return out
    order = np.argsort(keys, kind="stable")
    pos = np.clip(np.searchsorted(keys[order], q), 0, keys.size - 1)
    hit = keys[order][pos] == q
    out[hit] = values[order][pos][hit]
    return out


def label_image(labels: np.ndarray, ids: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Per-pixel ``values`` of each pixel's region: (H, W) uint8 (uint16 when a value exceeds
    255) class / group image.

    ``labels`` is the (H, W) int32 region image, ``values[i]`` the uint16 value of region
    ``ids[i]``; pixels of no listed region get 0.
    """
    n = int(max(labels.max(initial=0), ids.max(initial=0))) + 1
    vals = np.asarray(values, dtype=np.int64)
    dtype = np.uint8 if vals.max(initial=0) < 256 else np.uint16
    lut = np.zeros(n, dtype=dtype)
    lut[np.asarray(ids, dtype=np.int64)] = vals.astype(dtype)
    return lut[np.clip(labels, 0, n - 1)]


def is_depth_exact(capture: Capture) -> bool:
    """True when ``points`` equal the back-projection of their own z values bit for bit, so
    storing the (H, W) depth is lossless (captures loaded from ``depth.npy``/``depth.png``)."""
    rebuilt = capture.camera.unproject_depth(capture.points[..., 2])
    return bool(np.array_equal(rebuilt, capture.points, equal_nan=True))


def exact_result_json(result: Result) -> dict[str, Any]:
    """The ``depal.result/1`` mapping with poses, sizes and scores at full float precision, so a
    replay can be compared with the recorded run bit for bit."""
    data = result_to_json(result)
    for entry, item in zip(data["items"], result.items, strict=True):
        entry["pose"] = np.asarray(item.pose, dtype=np.float64).tolist()
        entry["size"] = [float(v) for v in item.size]
        entry["score"] = float(item.score)
    return data


def in_view(image: np.ndarray, capture: Capture) -> np.ndarray:
    """A per-pixel map of ``capture`` placed in its whole view (0 outside a work-area crop), so
    every stage's image lines up with the logged inputs."""
    if capture.parent is None:
        return image
    out = np.zeros(capture.view.shape + image.shape[2:], dtype=image.dtype)
    (r0, c0), (h, w) = capture.origin, capture.shape
    out[r0:r0 + h, c0:c0 + w] = image
    return out


def view_uv(uv: np.ndarray, capture: Capture) -> np.ndarray:
    """(..., 2) pixel coordinates (u, v) of ``capture`` in its whole view."""
    r0, c0 = capture.origin
    return uv + np.array([c0, r0], dtype=np.float64) if (r0 or c0) else uv


# -- the single mapping from output types to archetypes ------------------------------------------
class _Renderer:
    """Turns one stage output into archetypes on ``rec``; knows nothing about the engine."""

    def __init__(self, rec: rr.RecordingStream, classes: Sequence[str]) -> None:
        self.rec = rec
        self.class_ids = {name: i + 1 for i, name in enumerate(classes)}
        self._framed: set[str] = set()
        self.regions: Regions | None = None

    def log2d(self, path: str, *archetypes: Any) -> None:
        """Log archetypes of an entity that lives in the image frame."""
        if path not in self._framed:
            self.rec.log(path, rr.CoordinateFrame(IMAGE_FRAME), static=True)
            self._framed.add(path)
        self.rec.log(path, *archetypes)

    def regions_out(self, out: Regions, capture: Capture, route: str | None) -> None:
        self.regions = out
        lab = out.labels
        seg = lab.astype(np.uint16) if lab.max(initial=0) < 65536 else (lab % 65535 + (lab > 0)).astype(np.uint16)
        self.log2d("segment/regions", rr.SegmentationImage(in_view(seg, capture)))
        if capture.parent is not None:  # the work area the stages saw (framework/work_area.py)
            (r0, c0), (h, w) = capture.origin, capture.shape
            self.log2d("segment/work_area", rr.Boxes2D(array=[[c0 - 0.5, r0 - 0.5, c0 + w - 0.5, r0 + h - 0.5]],
                                                       array_format=rr.Box2DFormat.XYXY, labels=["work area"],
                                                       colors=0xFFFF00FF))
        for key, arr in out.debug.items():
            a = np.asarray(arr)
            if a.ndim != 2 or a.shape != lab.shape:
                continue
            if a.dtype == np.bool_:
                self.log2d(f"segment/debug/{key}", rr.Image(in_view(a.astype(np.uint8) * np.uint8(255), capture)))
            elif np.issubdtype(a.dtype, np.number):
                self.log2d(f"segment/debug/{key}", rr.Image(in_view(to_uint8(a), capture)))
        self.rec.log("segment/stats", rr.AnyValues(regions=len(out),
                                                     area_m2_total=float(np.sum(out.area_m2))))

    def classification_out(self, out: Classification, capture: Capture, route: str | None) -> None:
        reg = out.regions
        self.regions = reg
        for lab in out.labels:
            if lab not in self.class_ids:
                self.class_ids[lab] = len(self.class_ids) + 1
        cls = np.array([self.class_ids[lab] for lab in out.labels], dtype=np.uint16)
        self.log2d("classify/classes", rr.SegmentationImage(in_view(label_image(reg.labels, reg.ids, cls), capture)))
        if len(reg):
            b = np.concatenate([view_uv(reg.bbox[:, :2], capture), view_uv(reg.bbox[:, 2:], capture)], axis=1)
            b = b.astype(np.float32)
            text = [f"{int(r)} {lab} {a * 1e4:.0f} cm2" for r, lab, a in zip(reg.ids, out.labels, reg.area_m2,
                                                                            strict=True)]
            self.log2d("classify/regions", rr.Boxes2D(array=b, array_format=rr.Box2DFormat.XYXY,
                                                      class_ids=cls, labels=text, show_labels=False))
        circle = out.details.get("circle")
        if circle is not None:
            c = np.asarray(circle, dtype=np.float64).reshape(-1, 3)
            ok = np.isfinite(c).all(axis=1) & (c[:, 2] > 0)
            names = [str(int(r)) for r in reg.ids[ok]] if c.shape[0] == len(reg) else None
            self.log2d("classify/circles", rr.Ellipses2D(centers=view_uv(c[ok, :2], capture),
                                                         half_sizes=c[ok][:, [2, 2]], labels=names,
                                                         colors=0xFFFFFFFF))
        values: dict[str, Any] = {"region_id": reg.ids.astype(np.int64), "area_m2": reg.area_m2,
                                  "label": list(out.labels)}
        for key, arr in out.details.items():
            a = np.asarray(arr)
            if key != "circle" and a.ndim == 1 and a.size == len(reg) and np.issubdtype(a.dtype, np.number):
                values[key] = a.astype(np.float64)
        counts = {lab: out.labels.count(lab) for lab in dict.fromkeys(out.labels)}
        self.rec.log("classify/regions_table", rr.AnyValues(**values))
        self.rec.log("classify/stats", rr.AnyValues(counts=json.dumps(counts)))

    def grouping_out(self, out: Grouping, capture: Capture, route: str | None) -> None:
        base = f"group/{route}"
        reg = self.regions
        dbg = out.debug
        if reg is not None and out.groups:
            gid = np.concatenate([np.full(len(g.region_ids), i + 1) for i, g in enumerate(out.groups)])
            rid = np.concatenate([np.asarray(g.region_ids, dtype=np.int64) for g in out.groups])
            self.log2d(f"{base}/members", rr.SegmentationImage(in_view(label_image(reg.labels, rid, gid), capture)))
        node_xyz, node_ids = self._nodes(dbg)
        if node_xyz is not None and node_xyz.shape[0]:
            ok = np.isfinite(node_xyz).all(axis=1)
            member = np.zeros(node_ids.size, dtype=np.int64)
            for i, g in enumerate(out.groups):
                member[np.isin(node_ids, g.region_ids)] = i + 1
            colors = palette(len(out.groups) + 1)[member]
            self.rec.log(f"{base}/nodes", rr.Points3D(node_xyz[ok], colors=colors[ok], radii=0.006,
                                                      labels=[str(int(r)) for r in node_ids[ok]]))
            front = ok & (node_xyz[:, 2] > 0)
            uv = view_uv(capture.camera.project(np.where(front[:, None], node_xyz, 1.0)), capture)
            strips3, strips2, colors_e, n_kept, n_cut = [], [], [], 0, 0
            for key, color in (("edges_kept", KEPT_COLOR), ("edges_cut", CUT_COLOR), ("edges_pruned", PRUNED_COLOR)):
                if key not in dbg:
                    continue
                e = np.asarray(dbg[key], dtype=np.int64).reshape(-1, 2)
                ia = lookup(node_ids, np.arange(node_ids.size), e[:, 0], fill=-1)
                ib = lookup(node_ids, np.arange(node_ids.size), e[:, 1], fill=-1)
                good = (ia >= 0) & (ib >= 0)
                good[good] &= front[ia[good]] & front[ib[good]]
                ia, ib = ia[good], ib[good]
                strips3.append(np.stack([node_xyz[ia], node_xyz[ib]], axis=1))
                strips2.append(np.stack([uv[ia], uv[ib]], axis=1))
                colors_e.append(np.full(ia.size, color, dtype=np.uint32))
                if key == "edges_kept":
                    n_kept = int(ia.size)
                elif key == "edges_cut":
                    n_cut = int(ia.size)
            if strips3:
                s3, s2, ce = np.concatenate(strips3), np.concatenate(strips2), np.concatenate(colors_e)
                self.rec.log(f"{base}/graph", rr.LineStrips3D(s3, colors=ce, radii=0.002))
                self.log2d(f"{base}/graph2d", rr.LineStrips2D(s2, colors=ce, radii=1.0))
            facts = {k: np.asarray(dbg[k], dtype=np.float64).ravel() for k in ("median_m", "tolerance_m")
                     if k in dbg}
            self.rec.log(f"{base}/stats", rr.AnyValues(groups=len(out.groups), edges_kept=n_kept,
                                                       edges_cut=n_cut, **facts))
            text = "; ".join(f"{k.removesuffix('_m')} " + ", ".join(f"{x * 1000:.1f}" for x in v[:12]) + " mm"
                             for k, v in facts.items())
            self.rec.log(f"{base}/log", rr.TextLog(
                f"{len(out.groups)} group(s); edges kept {n_kept} (green), cut {n_cut} (red)"
                + (f"; {text}" if text else ""), level=rr.TextLogLevel.INFO))
        else:
            self.rec.log(f"{base}/stats", rr.AnyValues(groups=len(out.groups)))

    def _nodes(self, dbg: Mapping[str, Any]) -> tuple[np.ndarray | None, np.ndarray]:
        """(N, 3) graph node positions and their (N,) region ids, from the debug data or, when a
        grouper gave edges but no nodes, from the region centroids."""
        reg = self.regions
        if "nodes" in dbg:
            xyz = np.asarray(dbg["nodes"], dtype=np.float64).reshape(-1, 3)
            if "node_ids" in dbg:
                ids = np.asarray(dbg["node_ids"], dtype=np.int64).ravel()
            elif reg is not None and reg.ids.size == xyz.shape[0]:
                ids = reg.ids.astype(np.int64)
            else:
                ids = np.arange(xyz.shape[0], dtype=np.int64)
            if ids.size == xyz.shape[0]:
                return xyz, ids
            return None, ids[:0]
        if reg is not None and ("edges_kept" in dbg or "edges_cut" in dbg):
            return reg.centroid, reg.ids.astype(np.int64)
        return None, np.zeros(0, dtype=np.int64)

    def pose_out(self, out: Sequence[Item | PoseFailure], capture: Capture, route: str | None) -> None:
        base = f"pose/{route}"
        items = [o for o in out if isinstance(o, Item)]
        fails = [o for o in out if isinstance(o, PoseFailure)]
        if items:
            poses = np.stack([np.asarray(it.pose, dtype=np.float64) for it in items])
            size = np.array([[it.size[0], it.size[1], it.size[2] if len(it.size) > 2 else 0.0]
                             for it in items])
            rot, top = poses[:, :3, :3], poses[:, :3, 3]
            centers = top - rot[:, :, 2] * (size[:, 2:3] / 2.0)
            labels = [f"{it.kind} {'x'.join(f'{s * 1000:.0f}' for s in it.size)} mm {it.score:.2f}" for it in items]
            colors = palette(len(items))
            self.rec.log(f"{base}/boxes", rr.Boxes3D(centers=centers, half_sizes=size / 2.0,
                                                     quaternions=quat_xyzw(rot), labels=labels, colors=colors))
            axes = np.concatenate([rot[:, :, k] * AXIS_LENGTH_M for k in range(3)])
            origins = np.tile(top, (3, 1))
            axis_colors = np.repeat(np.array([0xFF0000FF, 0x00FF00FF, 0x0000FFFF], dtype=np.uint32), len(items))
            self.rec.log(f"{base}/axes", rr.Arrows3D(origins=origins, vectors=axes, colors=axis_colors))
            corners = np.stack([it.top_corners() for it in items])
            front = (corners[..., 2] > 0).all(axis=1)
            if front.any():
                uv = view_uv(capture.camera.project(corners[front].reshape(-1, 3)), capture).reshape(-1, 4, 2)
                loops = np.concatenate([uv, uv[:, :1]], axis=1)
                self.log2d(f"{base}/outline", rr.LineStrips2D(loops, colors=colors[front], radii=1.5,
                                                              labels=[t for t, f in zip(labels, front, strict=True)
                                                                      if f]))
        for f in fails:
            self.rec.log(f"{base}/failures", rr.TextLog(
                f"regions {list(f.region_ids)[:12]}: {f.reason}", level=rr.TextLogLevel.WARN))
        self.rec.log(f"{base}/stats", rr.AnyValues(items=len(items), failures=len(fails)))


RENDERERS: dict[type, Callable[[_Renderer, Any, Capture, str | None], None]] = {
    Regions: _Renderer.regions_out,
    Classification: _Renderer.classification_out,
    Grouping: _Renderer.grouping_out,
    list: _Renderer.pose_out,
    tuple: _Renderer.pose_out,
}
"""The one place that maps a stage's output type to the archetypes that show it."""


def default_blueprint() -> rrb.Blueprint:
    """3D view of the camera frame, the image with every stage's overlays, timing and logs."""
    overlays = ["+ $origin/**", "+ /segment/**", "+ /classify/**", "+ /group/**", "+ /pose/**"]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="3D (camera frame)", origin="/",
                              contents=["+ /**", "- /inputs/raw/**", "- /segment/**", "- /classify/**",
                                        "- /group/*/members", "- /group/*/graph2d", "- /pose/*/outline"]),
            rrb.Vertical(
                rrb.Spatial2DView(name="image + overlays", origin=CAMERA, contents=overlays,
                                  spatial_information=rrb.SpatialInformation(target_frame=IMAGE_FRAME)),
                rrb.Horizontal(
                    rrb.TimeSeriesView(name="timing (ms)", origin=f"/{TIMING}"),
                    rrb.TextLogView(name="log", origin="/"),
                ),
                row_shares=[3, 1],
            ),
            column_shares=[1, 1],
        ),
        collapse_panels=False,
    )


# -- the observer ---------------------------------------------------------------------------------
class RerunRecorder:
    """Observer plugin that logs every stage of every run into one ``.rrd`` file.

    Use as a context manager and pass it to ``Engine.run(capture, index, observers=[rec])``;
    several runs go to consecutive steps of the ``scene`` timeline. ``close()`` flushes and
    renames the temporary file to ``path``. With ``enabled=False`` (or env ``RERUN=off``)
    nothing is built or written.
    """

    def __init__(self, path: str | Path, spec: RecordingSpec | None = None, enabled: bool = True) -> None:
        self.path = Path(path)
        self.spec = spec if spec is not None else RecordingSpec()
        if self.path.exists():
            raise OutputExistsError(self.path)
        # no stream at all when off: a disabled stream still warns on flush/disconnect at exit
        self._enabled = enabled and os.environ.get("RERUN", "").strip().lower() not in RERUN_OFF
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=str(uuid.uuid4())) if self._enabled else None
        self._tmp: Path | None = None
        self._step = -1
        self._config_text: str | None = None
        self._renderer: _Renderer | None = None
        self.closed = False
        if self._enabled:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
            os.close(fd)
            self._tmp = Path(tmp)
            self.rec.save(self._tmp, default_blueprint=default_blueprint())
            self.rec.log("/", rr.ViewCoordinates.RDF, static=True)
            self.rec.log(VERSION, rr.AnyValues(depal=__version__, rerun_sdk=rr.__version__), static=True)

    @property
    def enabled(self) -> bool:
        return self._enabled

    @property
    def steps(self) -> int:
        """Captures recorded so far."""
        return self._step + 1

    def __enter__(self) -> RerunRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> Path | None:
        """Flush and move the finished file to ``path``; returns it (None when disabled)."""
        if self.closed:
            return self.path if self._enabled else None
        self.closed = True
        if not self._enabled or self._tmp is None:
            return None
        try:
            self.rec.flush()
            self.rec.disconnect()
            if self.path.exists():
                raise OutputExistsError(self.path)
            from framework.io import default_file_mode

            os.chmod(self._tmp, default_file_mode())  # mkstemp makes 0600
            os.replace(self._tmp, self.path)
        except BaseException:
            self._tmp.unlink(missing_ok=True)
            raise
        return self.path

    def _time(self) -> None:
        self.rec.set_time(TIMELINE, sequence=self._step)

    # -- hooks -----------------------------------------------------------------------------------
    @hookimpl
    def depal_run_start(self, capture: Capture, context: Any) -> None:
        if not self._enabled:
            return
        if self.closed:
            raise DepalError(f"{self.path}: recording is closed; open a new recorder")
        text = context.config.text
        if self._config_text is None:
            self._config_text = text
            self.rec.log(CONFIG, rr.TextDocument(text), static=True)
            classes = list(BASE_CLASSES) + sorted(set(context.config.config.routes) - set(BASE_CLASSES))
            self._renderer = _Renderer(self.rec, classes)
            self._log_legend(classes)
        elif text != self._config_text:
            raise DepalError(f"{self.path}: a recording holds runs of one config; record this config "
                             "into another file")
        self._step += 1
        self._time()
        assert self._renderer is not None
        self._renderer.regions = None
        self._log_inputs(capture, context)

    def _log_legend(self, classes: Sequence[str]) -> None:
        infos = [rr.AnnotationInfo(id=0, label="none", color=(0, 0, 0, 0))]
        for i, name in enumerate(classes, start=1):
            color = CLASS_COLORS.get(name, EXTRA_COLORS[(i - 1) % len(EXTRA_COLORS)])
            infos.append(rr.AnnotationInfo(id=i, label=name, color=color))
        self.rec.log("classify", rr.AnnotationContext(infos), static=True)

    def _log_inputs(self, capture: Capture, context: Any) -> None:
        cam = capture.camera
        h, w = capture.shape
        self.rec.log(CAMERA, rr.Pinhole(focal_length=[cam.fx, cam.fy], principal_point=[cam.cx, cam.cy],
                                        resolution=[w, h], camera_xyz=rr.ViewCoordinates.RDF,
                                        child_frame=IMAGE_FRAME, image_plane_distance=0.5))
        r = self._renderer
        assert r is not None
        r.log2d(INTENSITY, rr.Image(np.clip(capture.intensity * 255.0 + 0.5, 0, 255).astype(np.uint8)))
        z = capture.points[..., 2]
        r.log2d(DEPTH, rr.DepthImage(np.where(capture.valid, z, 0.0).astype(np.float32), meter=1.0))
        s = self.spec.point_stride_px
        sub = capture.points[::s, ::s].reshape(-1, 3)
        grey = (capture.intensity[::s, ::s].ravel() * 255.0).clip(0, 255).astype(np.uint32)
        ok = np.isfinite(sub).all(axis=1)
        self.rec.log(POINTS, rr.Points3D(sub[ok], colors=(grey[ok] * 0x01010100) | 0xFF, radii=0.002))
        exact = is_depth_exact(capture)
        self.rec.log(f"{RAW}/intensity", rr.Tensor(np.ascontiguousarray(capture.intensity, dtype=np.float32),
                                                   dim_names=["height", "width"]))
        if exact:
            self.rec.log(f"{RAW}/depth", rr.Tensor(np.ascontiguousarray(z, dtype=np.float32),
                                                   dim_names=["height", "width"]))
        else:
            self.rec.log(f"{RAW}/points", rr.Tensor(np.ascontiguousarray(capture.points, dtype=np.float32),
                                                    dim_names=["height", "width", "xyz"]))
        self.rec.log(META, rr.AnyValues(scene_name=capture.name, index=int(context.index), source=capture.source or "",
                                        camera=json.dumps(cam.to_json()), geometry="depth" if exact else "points",
                                        seed=int(context.seed)))

    @hookimpl
    def depal_before_stage(self, stage: str, plugin: str, capture: Capture, context: Any,
                           route: str | None) -> None:
        if self._enabled:
            self._time()

    @hookimpl
    def depal_after_stage(self, stage: str, plugin: str, capture: Capture, context: Any, route: str | None,
                          output: Any, elapsed_ms: float) -> None:
        if not self._enabled or self._renderer is None:
            return
        self._time()
        render = RENDERERS.get(type(output))
        if render is None:
            render = next((fn for t, fn in RENDERERS.items() if isinstance(output, t)), None)
        if render is not None:
            try:
                render(self._renderer, output, capture, route)
            except Exception as exc:  # a debug view must never stop a production run
                self.rec.log(f"{stage}/render_error", rr.TextLog(
                    f"could not render {type(output).__name__} of plugin {plugin!r}: {type(exc).__name__}: {exc}",
                    level=rr.TextLogLevel.WARN))
        self.rec.log(f"{TIMING}/{stage}" + (f"/{route}" if route else ""), rr.Scalars(float(elapsed_ms)))

    @hookimpl
    def depal_on_stage_error(self, stage: str, plugin: str, capture: Capture, context: Any,
                             route: str | None, error: BaseException) -> None:
        if not self._enabled:
            return
        self._time()
        where = f"stage {stage}, plugin {plugin!r}" + (f", route {route!r}" if route else "")
        message = getattr(error, "detail", None) or f"{type(error).__name__}: {error}"
        self.rec.log(ERRORS, rr.TextLog(f"scene {capture.name}: {where}: {message}", level=rr.TextLogLevel.ERROR),
                     rr.AnyValues(stage=stage, plugin=plugin, route=route or "", message=str(message)))

    @hookimpl
    def depal_run_finish(self, capture: Capture, context: Any, result: Result) -> None:
        if not self._enabled:
            return
        self._time()
        self.rec.log(RESULT, rr.AnyValues(json=json.dumps(exact_result_json(result)), scene_name=result.scene,
                                          items=len(result.items), failures=len(result.failures)))
        self.rec.log(f"{TIMING}/total", rr.Scalars(float(result.timing_ms.get("total", 0.0))))
