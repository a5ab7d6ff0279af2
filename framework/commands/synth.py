"""``depal synth``: write synthetic capture directories with exact ground truth."""

from __future__ import annotations

import argparse
from pathlib import Path

from framework.errors import DepalError, OutputExistsError

SOURCE_PLUGIN = "synthetic"
"""The scene_source plugin the command uses."""


def _epilog() -> str:
    from plugins.synth.layouts import mixes_help
    from plugins.synth.sensor import SENSOR_PROFILES

    sensors = "\n".join(f"  {p.name:<17} {p.description}" for p in SENSOR_PROFILES.values())
    return (f"mixes (--mix):\n{mixes_help()}\n\nsensor profiles (--sensor):\n{sensors}\n\n"
            "Each scene directory holds capture.json, intensity.png, points.npy (FORMATS.md), gt.json,\n"
            "layout.yaml (the exact scene; render it again with --layout) and, with --preview, preview.png.\n"
            "Scene i uses a seed derived from (--seed, i): the same scene whatever --scenes is.")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("synth", help="write synthetic captures with exact ground truth",
                       description="Render synthetic depalletizing scenes (ray casting + sensor model) into "
                                   "capture directories DIR/scene-0000, ... with gt.json.",
                       epilog=_epilog(), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--scenes", type=int, metavar="N",
                   help="number of scenes (default: the mix's count; 1 with --layout)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed (default 0)")
    p.add_argument("--start", type=int, default=0, metavar="I", help="index of the first scene (default 0)")
    p.add_argument("--mix", default="table1", metavar="NAME", help="scene mix (default table1; see below)")
    p.add_argument("--sensor", metavar="PROFILE", help="sensor profile for every scene (default: the mix's)")
    p.add_argument("--layout", metavar="FILE.yaml", help="render this exact hand-written layout")
    p.add_argument("--scale", type=float, default=1.0, metavar="F",
                   help="image size factor, e.g. 0.25 for quick tests (default 1)")
    p.add_argument("--camera-distance", type=float, metavar="M",
                   help="every scene's camera M metres above the highest item top (e.g. 3.8: farther than the "
                        "sensor's range)")
    p.add_argument("--camera-tilt", metavar="X,Y", help="every scene's camera tilt in degrees about its x and y "
                                                       "axes (each within +-10), e.g. 6,-5")
    p.add_argument("--resolution", metavar="WxH", help="every scene's image size, e.g. 2064x1544 (the focal "
                                                       "length scales with the width)")
    p.add_argument("--intensity-bits", type=int, default=8, choices=(8, 10, 12, 16), metavar="B",
                   help="intensity depth: 8 (8-bit PNG, default), 16, or 10/12 (a 16-bit PNG holding "
                        "values up to 2^B - 1, as such sensors write)")
    p.add_argument("--preview", action="store_true", help="also write preview.png per scene")
    p.add_argument("--overwrite", action="store_true", help="replace existing scene directories' files")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


_FLAGS = {"layout_file": "layout", "camera_distance_m": "camera-distance", "camera_tilt_deg": "camera-tilt",
          "resolution_px": "resolution"}
"""Source params named by their command-line flag in error messages."""


def _pair(text: str, sep: str, kind: type, flag: str, form: str) -> tuple:
    """``"a<sep>b"`` as a pair of ``kind``; a DepalError naming ``flag`` otherwise."""
    parts = text.lower().split(sep)
    try:
        if len(parts) != 2:
            raise ValueError
        return kind(parts[0]), kind(parts[1])
    except ValueError:
        raise DepalError(f"{flag}: expected {form}, got {text!r}") from None


SCENE_FILES = ("capture.json", "intensity.png", "points.npy", "gt.json", "layout.yaml", "preview.png")
"""Files a scene directory may hold; any existing one blocks writing without --overwrite."""


def main(args: argparse.Namespace) -> int:
    import cv2
    from pydantic import ValidationError

    from framework.io import atomic_write, write_capture, write_gt
    from framework.plugin_manager import build_registry, get_plugin_manager
    from framework.progress import progress
    from framework.stages import SCENE_SOURCE
    from plugins.synth.layouts import get_mix
    from plugins.synth.preview import make_preview

    if args.scenes is not None and args.scenes < 1:
        raise DepalError(f"--scenes must be >= 1, got {args.scenes}")
    if args.seed < 0 or args.start < 0:
        raise DepalError("--seed and --start must be >= 0")
    mix = get_mix(args.mix)
    n = args.scenes if args.scenes is not None else (1 if args.layout else mix.scenes)
    reg = build_registry(get_plugin_manager()).get(SCENE_SOURCE, SOURCE_PLUGIN)
    overrides: dict[str, object] = {}
    if args.camera_distance is not None:
        overrides["camera_distance_m"] = args.camera_distance
    if args.camera_tilt is not None:
        overrides["camera_tilt_deg"] = _pair(args.camera_tilt, ",", float, "--camera-tilt", "X,Y in degrees")
    if args.resolution is not None:
        overrides["resolution_px"] = _pair(args.resolution, "x", int, "--resolution", "WxH, e.g. 2064x1544")
    try:
        params = reg.cls.Params(mix=args.mix, sensor=args.sensor, layout_file=args.layout, scale=args.scale,
                                **overrides)
    except ValidationError as exc:
        err = exc.errors()[0]
        flag = _FLAGS.get(str(err["loc"][0]), str(err["loc"][0]).replace("_", "-"))
        raise DepalError(f"--{flag}: {err['msg'].removeprefix('Value error, ')}") from None
    source = reg.cls(params, seed=args.seed)
    out = Path(args.out)
    dirs = [out / f"scene-{i:04d}" for i in range(args.start, args.start + n)]
    if not args.overwrite:
        for d in dirs:
            for f in SCENE_FILES:
                if (d / f).exists():
                    raise OutputExistsError(d / f)
    for i, d in progress(list(zip(range(args.start, args.start + n), dirs, strict=True)), label="synth",
                         enabled=not args.quiet):
        scene = source.generate(i)
        write_capture(d, scene.capture, sensor=scene.sensor, overwrite=args.overwrite,
                      intensity_bits=args.intensity_bits)
        write_gt(d / "gt.json", list(scene.ground_truth), overwrite=args.overwrite)
        text = scene.layout_text
        atomic_write(d / "layout.yaml", lambda p, t=text: p.write_text(t, encoding="utf-8"), overwrite=args.overwrite)
        if args.preview:
            img = make_preview(scene.capture, scene.ground_truth)

            def _png(p: Path, img=img) -> None:
                ok, buf = cv2.imencode(".png", img)
                if not ok:
                    raise DepalError(f"{p}: could not encode preview PNG")
                p.write_bytes(buf.tobytes())

            atomic_write(d / "preview.png", _png, overwrite=args.overwrite)
    if not args.quiet:
        print(f"wrote {n} scene(s) to {out}")
    return 0
