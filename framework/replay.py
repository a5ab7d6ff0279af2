"""Read a depal recording back (stored inputs, config text, recorded items), re-run it, and diff
the items. Lengths are metres in the camera frame (OpenCV: x right, y down, z forward); the
diff reports millimetres and degrees."""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from framework.config import LoadedConfig, load_config, load_config_text
from framework.errors import CaptureError, DepalError
from framework.io import parse_camera
from framework.recording import CONFIG, ERRORS, META, RAW, RESULT, TIMELINE, VERSION
from framework.types import Capture, Item, Result


@dataclass(frozen=True)
class RecordedScene:
    """One capture of a recording: the rebuilt input, the items it gave (None when the run
    failed) and the error entries logged for it."""

    step: int
    capture: Capture
    items: tuple[Item, ...] | None
    errors: tuple[str, ...] = ()


@dataclass(frozen=True)
class Recording:
    """What a depal ``.rrd`` holds for replay."""

    path: str
    config_text: str
    versions: dict[str, str]
    scenes: tuple[RecordedScene, ...]


@dataclass(frozen=True)
class ItemChange:
    """A recorded item matched to a replayed one: how far it moved."""

    old: int
    new: int
    moved_mm: float
    turned_deg: float
    resized_mm: float
    kind_changed: bool

    @property
    def changed(self) -> bool:
        return self.moved_mm > 0.05 or self.turned_deg > 0.01 or self.resized_mm > 0.05 or self.kind_changed


@dataclass(frozen=True)
class ItemDiff:
    """Items of one scene: matched pairs, added (new only) and removed (recorded only)."""

    matched: tuple[ItemChange, ...] = ()
    added: tuple[int, ...] = ()
    removed: tuple[int, ...] = ()
    old: tuple[Item, ...] = ()
    new: tuple[Item, ...] = field(default=())

    @property
    def unchanged(self) -> bool:
        return not self.added and not self.removed and not any(m.changed for m in self.matched)


# -- reading ------------------------------------------------------------------------------------
def _rows(path: Path) -> Iterator[tuple[str, pa.RecordBatch]]:
    from rerun.chunk import RrdReader

    try:
        stream = RrdReader(path).stream()
    except (OSError, ValueError, RuntimeError) as exc:
        raise CaptureError(path, f"not a readable Rerun recording: {exc}") from None
    wanted = {f"/{p}" for p in (CONFIG, VERSION, META, RESULT, ERRORS, f"{RAW}/intensity", f"{RAW}/points",
                                 f"{RAW}/depth")}
    try:
        for chunk in stream:
            if chunk.entity_path in wanted:
                yield chunk.entity_path[1:], chunk.to_record_batch()
    except (OSError, ValueError, RuntimeError) as exc:
        raise CaptureError(path, f"recording is damaged: {exc}") from None


def _steps(batch: pa.RecordBatch) -> list[int]:
    if TIMELINE not in batch.schema.names:
        return [-1] * batch.num_rows
    return [int(v) for v in batch.column(TIMELINE).to_pylist()]


def _tensor(cell: Any) -> np.ndarray:
    """A ``Tensor:data`` cell (list of one struct) to a float32 array of its shape."""
    value = cell.values[0]
    shape = [int(s) for s in value["shape"].as_py()]
    buf = value["buffer"].value.values.to_numpy(zero_copy_only=False)
    return np.asarray(buf, dtype=np.float32).reshape(shape)


def _first(cell: Any) -> Any:
    vals = cell.as_py() if hasattr(cell, "as_py") else cell
    return vals[0] if isinstance(vals, list) and vals else vals


def items_from_result_json(text: str, path: Path, step: int) -> tuple[Item, ...]:
    """The items of a stored ``depal.result/1`` mapping, in pick order."""
    try:
        data = json.loads(text)
        return tuple(Item(kind=str(d["kind"]), pose=np.asarray(d["pose"], dtype=np.float64),
                          size=tuple(float(v) for v in d["size"]), score=float(d["score"]),
                          stages={str(k): str(v) for k, v in d.get("stages", {}).items()})
                     for d in data["items"])
    except (ValueError, KeyError, TypeError) as exc:
        raise CaptureError(path, f"scene step {step}: stored result is malformed: {exc}", RESULT) from None


def read_recording(path: str | Path) -> Recording:
    """Read the stored config, inputs and recorded items of every scene in a depal recording."""
    path = Path(path)
    if not path.is_file():
        raise CaptureError(path, "recording not found")
    config_text = None
    versions: dict[str, str] = {}
    per: dict[int, dict[str, Any]] = {}
    for entity, batch in _rows(path):
        names = batch.schema.names
        if entity == CONFIG:
            config_text = _first(batch.column("TextDocument:text")[0])
            continue
        if entity == VERSION:
            versions = {k: str(_first(batch.column(k)[0])) for k in ("depal", "rerun_sdk") if k in names}
            continue
        for row, step in enumerate(_steps(batch)):
            slot = per.setdefault(step, {"errors": []})
            if entity == META:
                slot["meta"] = {k: _first(batch.column(k)[row]) for k in names if k not in ("log_time", TIMELINE)
                                and not k.startswith("rerun.")}
            elif entity.startswith(RAW):
                slot[entity.rsplit("/", 1)[1]] = _tensor(batch.column("Tensor:data")[row])
            elif entity == RESULT:
                slot["result"] = _first(batch.column("json")[row])
            elif entity == ERRORS:
                slot["errors"].append(_first(batch.column("TextLog:text")[row]))
    if config_text is None:
        raise CaptureError(path, "holds no depal config text (not written by depal?)", CONFIG)
    scenes = []
    for step in sorted(s for s in per if s >= 0):
        slot = per[step]
        if "meta" not in slot or "intensity" not in slot or not ({"points", "depth"} & set(slot)):
            raise CaptureError(path, f"scene step {step}: stored inputs are incomplete", RAW)
        meta = slot["meta"]
        camera = parse_camera(json.loads(meta["camera"]), path, f"{META}.camera")
        points = slot["points"] if "points" in slot else camera.unproject_depth(slot["depth"])
        capture = Capture(intensity=slot["intensity"], points=points, camera=camera, name=str(meta["scene_name"]),
                          source=str(meta.get("source") or "") or None)
        items = None
        if "result" in slot:
            items = items_from_result_json(slot["result"], path, step)
        scenes.append(RecordedScene(step=step, capture=capture, items=items, errors=tuple(slot["errors"])))
    return Recording(path=str(path), config_text=config_text, versions=versions, scenes=tuple(scenes))


# -- diff ---------------------------------------------------------------------------------------
def rotation_change_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two item orientations (3x3), treating a half turn about the item's z (the
    ambiguity of a rectangle's +x) as no change."""
    rel = np.asarray(a)[:3, :3].T @ np.asarray(b)[:3, :3]
    angles = []
    for r in (rel, rel @ np.diag([-1.0, -1.0, 1.0])):
        sin = np.linalg.norm([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2.0
        angles.append(np.arctan2(sin, (np.trace(r) - 1.0) / 2.0))  # well conditioned near 0 and pi
    return float(np.degrees(min(angles)))


def diff_items(old: Iterable[Item], new: Iterable[Item], max_match_m: float = 0.1) -> ItemDiff:
    """Match recorded to replayed items greedily by nearest top-face centre (within
    ``max_match_m`` metres) and report what moved, appeared or vanished."""
    old_t, new_t = tuple(old), tuple(new)
    a = np.array([it.center for it in old_t]).reshape(-1, 3)
    b = np.array([it.center for it in new_t]).reshape(-1, 3)
    dist = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2) if a.size and b.size else np.zeros((len(a), len(b)))
    pairs = []
    used_a: set[int] = set()
    used_b: set[int] = set()
    for flat in np.argsort(dist, axis=None, kind="stable"):
        i, j = divmod(int(flat), dist.shape[1])
        if dist[i, j] > max_match_m:
            break
        if i in used_a or j in used_b:
            continue
        used_a.add(i)
        used_b.add(j)
        sa, sb = np.asarray(old_t[i].size), np.asarray(new_t[j].size)
        n = min(sa.size, sb.size)
        resized = float(np.abs(sa[:n] - sb[:n]).max() * 1000.0) if sa.size == sb.size else float("inf")
        pairs.append(ItemChange(old=i, new=j, moved_mm=float(dist[i, j] * 1000.0),
                                turned_deg=rotation_change_deg(old_t[i].pose, new_t[j].pose),
                                resized_mm=resized, kind_changed=old_t[i].kind != new_t[j].kind))
    pairs.sort(key=lambda p: p.old)
    return ItemDiff(matched=tuple(pairs), added=tuple(j for j in range(len(new_t)) if j not in used_b),
                    removed=tuple(i for i in range(len(old_t)) if i not in used_a), old=old_t, new=new_t)


def describe_diff(scene: str, diff: ItemDiff) -> str:
    """Human lines: one per changed, added or removed item; or that nothing changed."""
    def name(it: Item) -> str:
        c = it.center
        return (f"{it.kind} {'x'.join(f'{s * 1000:.0f}' for s in it.size)} mm at "
                f"({c[0]:+.3f}, {c[1]:+.3f}, {c[2]:.3f}) m")

    if diff.unchanged:
        return f"{scene}: {len(diff.new)} item(s), unchanged"
    lines = [f"{scene}: {len(diff.old)} recorded -> {len(diff.new)} replayed item(s)"]
    for m in diff.matched:
        if m.changed:
            extra = f", resized {m.resized_mm:.1f} mm" if m.resized_mm > 0.05 else ""
            kind = f", kind {diff.old[m.old].kind} -> {diff.new[m.new].kind}" if m.kind_changed else ""
            lines.append(f"  moved   #{m.old} -> #{m.new} {name(diff.new[m.new])}: {m.moved_mm:.1f} mm, "
                         f"{m.turned_deg:.2f} deg{extra}{kind}")
    lines += [f"  added   #{j} {name(diff.new[j])}" for j in diff.added]
    lines += [f"  removed #{i} {name(diff.old[i])}" for i in diff.removed]
    return "\n".join(lines)


# -- replay -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ReplayOutcome:
    """One replayed scene: the new result (None when it failed, then ``error``) and the diff."""

    scene: RecordedScene
    result: Result | None
    diff: ItemDiff | None
    error: str | None = None


def replay(recording: Recording, config: LoadedConfig | str | Path | None = None, pm: Any = None,
           record_to: str | Path | None = None, max_match_m: float = 0.1) -> list[ReplayOutcome]:
    """Re-run every recorded scene with the recorded config (or ``config``), optionally
    recording the replay to a new file, and diff items against the recorded ones."""
    from framework.engine import Engine
    from framework.recording import RerunRecorder

    if config is None:
        loaded = load_config_text(recording.config_text, f"{recording.path}:{CONFIG}")
    elif isinstance(config, LoadedConfig):
        loaded = config
    else:
        loaded = load_config(config)
    engine = Engine(loaded, pm=pm)
    recorder = RerunRecorder(record_to, loaded.config.recording) if record_to else None
    outcomes = []
    try:
        for index, scene in enumerate(recording.scenes):
            observers = [recorder] if recorder is not None else []
            try:
                result = engine.run(scene.capture, index=index, observers=observers)
            except DepalError as exc:
                outcomes.append(ReplayOutcome(scene=scene, result=None, diff=None, error=str(exc)))
                continue
            diff = diff_items(scene.items, result.items, max_match_m) if scene.items is not None else None
            outcomes.append(ReplayOutcome(scene=scene, result=result, diff=diff))
    finally:
        if recorder is not None:
            recorder.close()
    return outcomes
