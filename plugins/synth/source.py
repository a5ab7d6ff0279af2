"""The ``synthetic`` scene source: random scenes from a named mix, or one exact layout file,
rendered by ray casting with a sensor model, with exact ground truth.

Scene ``index`` of a source with seed ``S`` draws everything from numpy Generators seeded by
``SeedSequence([S, index])``, so a scene does not depend on how many others are made. The
appearance of a scene (prints, colours, film patches) follows from its layout's ``seed``;
the sensor noise from (S, index). Metres; camera frame OpenCV; world = pallet frame.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import open3d as o3d
from pydantic import Field, field_validator

from framework.errors import CaptureError
from framework.hookspecs import hookimpl
from framework.registry import StageRegistry
from framework.stages import SCENE_SOURCE, Stage, StageParams
from framework.types import Capture, SyntheticScene
from plugins.synth.assemble import assemble
from plugins.synth.layouts import MIXES, Layout, get_mix, layout_to_yaml, load_layout, sample_layout
from plugins.synth.render import Caster, Render, render
from plugins.synth.sensor import SENSOR_PROFILES, measure
from plugins.synth.truth import ground_truth


class SyntheticSource(Stage):
    """Synthetic depalletizing captures (ray-cast scenes, sensor model) with exact ground truth."""

    kind: ClassVar[str] = SCENE_SOURCE
    name: ClassVar[str] = "synthetic"

    class Params(StageParams):
        mix: str = "table1"
        """Named recipe of random scenes (see ``depal synth --help``)."""
        sensor: str | None = None
        """Sensor profile for every scene, overriding the mix's or layout's choice."""
        layout_file: str | None = None
        """Render this exact layout YAML instead of random scenes."""
        scale: float = Field(default=1.0, gt=0.05, le=2.0)
        """Image size factor (tests use small images); intrinsics scale with it."""
        camera_distance_m: float | None = Field(default=None, ge=0.3, le=6.0)
        """Every scene's camera this high above the highest item top, overriding the layout's."""
        camera_tilt_deg: tuple[float, float] | None = None
        """Every scene's camera tilt about its own x and y axes (each within +-10 degrees)."""
        resolution_px: tuple[int, int] | None = None
        """Every scene's image [width, height] (the focal length scales with the width)."""
        occlusion_min_fraction: float = Field(default=0.005, ge=0.0, lt=1.0)
        """An item is ``occluded`` when more than this share of its top-face rectangle is hidden."""
        tight_tolerance_m: float = Field(default=0.004, gt=0.0, le=0.02)
        """Same-type packs whose product lattices continue within this distance are ``_tight``."""

        @field_validator("mix")
        @classmethod
        def _known_mix(cls, v: str) -> str:
            if v not in MIXES:
                raise ValueError(f"unknown mix {v!r}; available: {', '.join(MIXES)}")
            return v

        @field_validator("camera_tilt_deg")
        @classmethod
        def _small_tilt(cls, v: tuple[float, float] | None) -> tuple[float, float] | None:
            if v is not None and any(not abs(t) <= 10.0 for t in v):
                raise ValueError(f"each tilt must be within +-10 degrees, got {v[0]:g}, {v[1]:g}")
            return v

        @field_validator("resolution_px")
        @classmethod
        def _usable_size(cls, v: tuple[int, int] | None) -> tuple[int, int] | None:
            if v is not None and not (min(v) >= 16 and max(v) <= 20000):
                raise ValueError(f"width and height must be within 16..20000 pixels, got {v[0]}x{v[1]}")
            return v

        @field_validator("sensor")
        @classmethod
        def _known_sensor(cls, v: str | None) -> str | None:
            if v is not None and v not in SENSOR_PROFILES:
                raise ValueError(f"unknown sensor {v!r}; available: {', '.join(SENSOR_PROFILES)}")
            return v

    def __init__(self, params: StageParams | None = None, seed: int = 0) -> None:
        super().__init__(params, seed)
        self._layout = load_layout(self.params.layout_file) if self.params.layout_file else None

    def layout_for(self, index: int) -> Layout:
        """The layout of scene ``index`` (with the camera overrides of the params applied)."""
        if self._layout is not None:
            layout = self._layout
        else:
            rng = np.random.default_rng(np.random.SeedSequence([self.seed, index, 0]))
            layout = sample_layout(rng, get_mix(self.params.mix), self.params.sensor,
                                   name=f"{self.params.mix} #{index}")
        return self._with_camera_overrides(layout)

    def _with_camera_overrides(self, layout: Layout) -> Layout:
        p = self.params
        changes = {k: v for k, v in (("distance_m", p.camera_distance_m), ("tilt_deg", p.camera_tilt_deg),
                                     ("resolution_px", p.resolution_px)) if v is not None}
        if not changes:
            return layout
        camera = type(layout.camera).model_validate({**layout.camera.model_dump(), **changes})
        return layout.model_copy(update={"camera": camera})

    def generate(self, index: int) -> SyntheticScene:
        """Render scene ``index``."""
        if index < 0:
            raise CaptureError("<synthetic>", f"scene index must be >= 0, got {index}", "index")
        o3d.utility.random.seed(int(np.random.SeedSequence([self.seed, index, 3]).generate_state(1)[0] % 2**31))
        layout = self.layout_for(index)
        return render_layout(layout, np.random.SeedSequence([self.seed, index, 1]), self.params,
                             name=f"scene-{index:04d}")


def render_layout(layout: Layout, noise_seed: np.random.SeedSequence, params: SyntheticSource.Params,
                  name: str = "scene") -> SyntheticScene:
    """Render one layout: geometry from the layout (appearance from ``layout.seed``), sensor
    noise from ``noise_seed``."""
    appearance = np.random.default_rng(np.random.SeedSequence([layout.seed, 2]))
    geo = assemble(layout, appearance, params.scale, params.sensor)
    opaque, film = Caster(geo.opaque), Caster(geo.film)
    rendering = render(geo, opaque, film)
    gt = ground_truth(geo, rendering, params.occlusion_min_fraction, params.tight_tolerance_m)
    points, intensity = measure(geo.profile, np.random.default_rng(noise_seed), geo.camera, geo.world_from_camera,
                                rendering.surfaces, rendering.dirs, opaque.blocked)
    capture = Capture(intensity=intensity, points=points, camera=geo.camera, name=name, source="synthetic")
    return SyntheticScene(capture=capture, ground_truth=tuple(gt), sensor=geo.profile.name, layout=geo.layout,
                          layout_text=layout_to_yaml(geo.layout),
                          debug=debug_maps(rendering))


def debug_maps(rendering: Render) -> dict[str, np.ndarray]:
    """Noise-free per-pixel maps of a rendering: ``item`` (0 = none, i + 1 = ground-truth item
    i), ``part`` (``meshes.PART_*`` of the opaque hit), ``depth_clean`` (z of the opaque hit,
    inf = none) and ``film_depth`` (z of a film patch that returns light in front of it, else NaN)."""
    s = rendering.surfaces
    film = s.film_front & s.film_return
    return {"item": rendering.item, "part": rendering.part, "depth_clean": rendering.t.astype(np.float32),
            "film_depth": np.where(film, s.film_t, np.nan).astype(np.float32)}


@hookimpl
def depal_register_stages(registry: StageRegistry) -> None:
    registry.add(SyntheticSource)
