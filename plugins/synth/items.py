"""Geometry and appearance of each item category, built in the item's *build frame*: origin at
the centre of the top face (for a pack: the rectangle bounding the product outlines, in the
plane of the product tops; for a sack: its highest point), +z up, x and y as the layout spec
gives them. Metres. Each mesh triangle is tagged with a part (``meshes.PART_*``) and a
material; shrink-wrapped packs also get a film sheet and a map of where the film returns light.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from plugins.synth import meshes, textures
from plugins.synth.layouts import CATEGORY_KIND, ItemSpec, outline_m
from plugins.synth.meshes import PART_FILM, PART_SIDE, PART_TOP, Mesh
from plugins.synth.textures import Texture

PRINT_TEXEL_M = 0.0015
"""Texel size of printed surfaces."""
FILM_TEXEL_M = 0.002
"""Texel size of film patch maps."""


@dataclass(frozen=True)
class Material:
    """How a surface reflects.

    Attributes
    ----------
    albedo : diffuse reflectance in [0, 1] (used where ``texture`` is None).
    return_prob : chance of a depth return at normal incidence (transparent PET: low).
    specular : 0 (matte) .. 1 (mirror-like metal or film).
    texture : albedo map in the build frame, or None.
    """

    albedo: float
    return_prob: float = 1.0
    specular: float = 0.0
    texture: Texture | None = None


@dataclass(frozen=True)
class ItemModel:
    """One item ready to place.

    Attributes
    ----------
    category, kind : as in gt.json.
    mesh : opaque geometry, build frame; material indices into ``materials``.
    materials : the item's materials.
    outline_m : (x, y) extents of the top-face rectangle in the build frame.
    height_m : bottom to top face.
    film : film sheet (build frame, material ``film_material``) or None.
    film_returns : 0/1 map of where the film returns a measurement, or None.
    products : (P, 2) product centres in the build frame (empty for single items).
    pitch_m : (x, y) product centre spacing.
    """

    category: str
    kind: str
    mesh: Mesh
    materials: tuple[Material, ...]
    outline_m: tuple[float, float]
    height_m: float
    film: Mesh | None = None
    film_returns: Texture | None = None
    products: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    pitch_m: tuple[float, float] = (0.0, 0.0)


def _appearance_rng(spec: ItemSpec, rng: np.random.Generator) -> np.random.Generator:
    return np.random.default_rng(spec.appearance_seed) if spec.appearance_seed is not None else rng


def _carton_albedo(rng: np.random.Generator) -> float:
    return float(rng.uniform(0.7, 0.85) if rng.random() < 0.25 else rng.uniform(0.35, 0.55))


def build_case(spec: ItemSpec, rng: np.random.Generator) -> ItemModel:
    """A rigid plastic case with a flat, slightly overhanging lid."""
    ar = _appearance_rng(spec, rng)
    sx, sy, h = spec.size_m
    a = spec.albedo if spec.albedo is not None else float(ar.choice([0.06, 0.12, 0.2, 0.3, 0.45, 0.6]))
    lid_t = min(0.012, h / 4)
    img = textures.surface_noise(ar, (int(sy / PRINT_TEXEL_M), int(sx / PRINT_TEXEL_M)), a, 0.04, 20.0)
    if ar.random() < 0.4:  # a white sticker
        hh, ww = img.shape
        lw, lh = int(0.08 / PRINT_TEXEL_M), int(0.05 / PRINT_TEXEL_M)
        x0, y0 = int(ar.uniform(0, max(ww - lw, 1))), int(ar.uniform(0, max(hh - lh, 1)))
        img[y0:y0 + lh, x0:x0 + lw] = 0.85
    mats = (Material(a, 1.0, 0.15), Material(a, 1.0, 0.15, Texture(np.clip(img, 0.01, 0.98), PRINT_TEXEL_M)))
    lid = meshes.box(sx, sy, lid_t, 0.0, material=0, top_material=1)
    body = meshes.box(sx - 0.01, sy - 0.01, h - lid_t, -lid_t, top_part=PART_SIDE, material=0)
    return ItemModel("case", "box", meshes.concat([lid, body]), mats, (sx, sy), h)


def build_box(spec: ItemSpec, rng: np.random.Generator) -> ItemModel:
    """A single corrugated carton with a printed top (flap seam, tape, logos, text)."""
    ar = _appearance_rng(spec, rng)
    sx, sy, h = spec.size_m
    a = spec.albedo if spec.albedo is not None else _carton_albedo(ar)
    top = textures.carton_top(ar, sx, sy, PRINT_TEXEL_M, a)
    if sy > sx:  # the flaps meet along the longer side
        top = textures.carton_top(ar, sy, sx, PRINT_TEXEL_M, a).T.copy()
    mats = (Material(a * 0.92), Material(a, texture=Texture(top, PRINT_TEXEL_M)))
    return ItemModel(spec.category, "box", meshes.box(sx, sy, h, 0.0, material=0, top_material=1), mats, (sx, sy), h)


def _edge_dense(n: int) -> np.ndarray:
    """(n,) samples of [-1, 1], denser towards both ends (where a sack's side falls steeply)."""
    return np.sin(np.linspace(-np.pi / 2, np.pi / 2, n))


def build_grains(spec: ItemSpec, rng: np.random.Generator) -> ItemModel:
    """A filled sack lying flat: soft bulged top falling steeply to the seam at the bottom."""
    ar = _appearance_rng(spec, rng)
    sx, sy, h = spec.size_m
    s, t = _edge_dense(49), _edge_dense(35)
    f_s = np.clip(1.0 - np.abs(s) ** 8, 0.0, 1.0) ** 0.25
    f_t = np.clip(1.0 - np.abs(t) ** 8, 0.0, 1.0) ** 0.25
    shape = np.outer(f_t, f_s)
    bulge = np.outer(1.0 - 0.25 * t**2, 1.0 - 0.25 * s**2)  # softly domed towards the middle
    wrinkles = textures.gaussian_field(rng, shape.shape, 4.0) * 0.003
    zz = -h + h * shape * bulge + wrinkles * shape
    zz = zz - zz.max()
    a = spec.albedo if spec.albedo is not None else float(ar.uniform(0.7, 0.85) if ar.random() < 0.6
                                                          else ar.uniform(0.42, 0.55))
    img = textures.printed_top(ar, sx, sy, PRINT_TEXEL_M, a, int(ar.integers(1, 4)), int(ar.integers(2, 7)))
    mesh = meshes.heightfield(s * sx / 2, t * sy / 2, zz, PART_TOP, 0)
    return ItemModel("grains", "box", mesh, (Material(a, texture=Texture(img, PRINT_TEXEL_M)),), (sx, sy), h)


def _grid_centres(nx: int, ny: int, px: float, py: float, gap: float) -> np.ndarray:
    xs = (np.arange(nx) - (nx - 1) / 2.0) * (px + gap)
    ys = (np.arange(ny) - (ny - 1) / 2.0) * (py + gap)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def film_sheet(rng: np.random.Generator, outline: tuple[float, float], height: float, level_m: float,
               material: int) -> Mesh:
    """The shrink film over and around a pack: a sheet at ``level_m`` (below the product tops)
    with a gentle random sag, rounding down over the pack edge and falling to the bottom just
    outside the product outline.

    Parameters
    ----------
    outline : (x, y) product-outline extents, metres.
    height : pack height (the skirt ends there).
    level_m : z of the sheet inside the pack (negative: below the top plane).
    """
    ox, oy = outline[0] / 2.0, outline[1] / 2.0
    margin, edge_w = 0.006, 0.015
    drop = float(rng.uniform(0.005, 0.02))
    step = 0.006

    def axis(half: float) -> np.ndarray:
        inner = np.linspace(-half, half, max(int(2 * half / step), 2) + 1)
        return np.concatenate([[-half - margin, -half - margin / 2], inner, [half + margin / 2, half + margin]])

    xs, ys = axis(ox), axis(oy)
    gx, gy = np.meshgrid(xs, ys)
    e = np.minimum(ox - np.abs(gx), oy - np.abs(gy))  # signed distance inside the outline
    sag = textures.gaussian_field(rng, gx.shape, 6.0) * 0.0015
    inside = level_m + sag - drop * (1.0 - np.clip(e / edge_w, 0.0, 1.0)) ** 2
    outside = (level_m - drop) + (-height - (level_m - drop)) * np.clip(-e / margin, 0.0, 1.0)
    zz = np.where(e >= 0, inside, outside)
    return meshes.heightfield(xs, ys, zz, PART_FILM, material)


def _film(rng: np.random.Generator, spec: ItemSpec, outline: tuple[float, float], height: float,
          level_m: float, material: int) -> tuple[Mesh, Texture]:
    density = spec.film_density if spec.film_density is not None else float(rng.uniform(0.12, 0.5))
    shape = (int(np.ceil((outline[1] + 0.02) / FILM_TEXEL_M)), int(np.ceil((outline[0] + 0.02) / FILM_TEXEL_M)))
    corr = float(rng.uniform(4.0, 10.0))
    return film_sheet(rng, outline, height, level_m, material), Texture(
        textures.patch_mask(rng, shape, corr, density), FILM_TEXEL_M)


FILM = Material(0.55, 0.85, 0.6)


def build_packs(spec: ItemSpec, rng: np.random.Generator) -> ItemModel:
    """Carton products (milk, juice) with flat printed tops pressed together under film."""
    ar = _appearance_rng(spec, rng)
    nx, ny = spec.grid
    px, py, ph = spec.product_m
    centres = _grid_centres(nx, ny, px, py, spec.gap_m)
    ox, oy = outline_m(spec)
    a = spec.albedo if spec.albedo is not None else float(ar.uniform(0.3, 0.85))
    one = textures.printed_top(ar, px, py, PRINT_TEXEL_M, a, int(ar.integers(1, 3)), int(ar.integers(0, 3)))
    canvas = np.full((int(np.ceil(oy / PRINT_TEXEL_M)) + 2, int(np.ceil(ox / PRINT_TEXEL_M)) + 2), a, np.float32)
    hh, ww = canvas.shape
    for cx, cy in centres:
        u0 = int(round((cx - px / 2) / PRINT_TEXEL_M + ww / 2))
        v0 = int(round((cy - py / 2) / PRINT_TEXEL_M + hh / 2))
        ph_, pw_ = min(one.shape[0], hh - v0), min(one.shape[1], ww - u0)
        canvas[v0:v0 + ph_, u0:u0 + pw_] = one[:ph_, :pw_]
    mats = (Material(a * 0.9, 1.0, 0.2), Material(a, 1.0, 0.2, Texture(canvas, PRINT_TEXEL_M)), FILM)
    parts = [meshes.box(px, py, ph, 0.0, (cx, cy), material=0, top_material=1) for cx, cy in centres]
    film, returns = _film(rng, spec, (ox, oy), ph, -float(rng.uniform(0.002, 0.006)), 2)
    return ItemModel("packs", "shrink_wrap", meshes.concat(parts), mats, (ox, oy), ph, film, returns, centres,
                     (px + spec.gap_m, py + spec.gap_m))


def build_paper_rolls(spec: ItemSpec, rng: np.random.Generator) -> ItemModel:
    """Paper rolls with ring-shaped tops around a hollow cardboard core."""
    ar = _appearance_rng(spec, rng)
    nx, ny = spec.grid
    d, ph = spec.diameter_m, spec.height_m
    R, rc = d / 2.0, spec.core_diameter_m / 2.0
    centres = _grid_centres(nx, ny, d, d, spec.gap_m)
    a = spec.albedo if spec.albedo is not None else float(ar.uniform(0.75, 0.9))
    r = np.array([rc, rc, R - 0.004, R - 0.0012, R, R])
    z = np.array([-ph, -0.0008, 0.0, -0.0012, -0.004, -ph])
    part = np.array([PART_TOP, PART_TOP, PART_TOP, PART_TOP, PART_SIDE])
    mat = np.array([1, 0, 0, 0, 0])
    mats = (Material(a), Material(0.4), FILM)
    rolls = [meshes.lathe(r, z, part, mat, 40, (cx, cy), float(rng.uniform(0, 1))) for cx, cy in centres]
    ox, oy = outline_m(spec)
    film, returns = _film(rng, spec, (ox, oy), ph, -float(rng.uniform(0.003, 0.012)), 2)
    return ItemModel("paper_rolls", "shrink_wrap", meshes.concat(rolls), mats, (ox, oy), ph, film, returns,
                     centres, (d + spec.gap_m,) * 2)


def build_cylinders(spec: ItemSpec, rng: np.random.Generator) -> ItemModel:
    """Beverage cans: a recessed metal lid inside a raised rim (the top plane), necked body."""
    ar = _appearance_rng(spec, rng)
    nx, ny = spec.grid
    d, ph = spec.diameter_m, spec.height_m
    R = d / 2.0
    k = R / 0.033  # scale the standard 66 mm can profile
    r = np.array([0.0, 0.0245 * k, 0.0255 * k, 0.0265 * k, 0.0285 * k, 0.0288 * k, R, R])
    z = np.array([-0.0065, -0.0065, -0.003, 0.0, -0.0006, -0.0045, -0.016, -ph])
    part = np.array([PART_TOP] * 6 + [PART_SIDE])
    mat = np.array([0, 0, 0, 0, 0, 1, 2])
    lid = spec.albedo if spec.albedo is not None else float(ar.uniform(0.35, 0.55))
    mats = (Material(lid, 0.9, 0.6), Material(lid, 0.9, 0.5), Material(float(ar.uniform(0.1, 0.7)), 0.9, 0.4), FILM)
    cans = [meshes.lathe(r, z, part, mat, 36, (cx, cy), float(rng.uniform(0, 1))) for cx, cy in
            _grid_centres(nx, ny, d, d, spec.gap_m)]
    ox, oy = outline_m(spec)
    film, returns = _film(rng, spec, (ox, oy), ph, -float(rng.uniform(0.012, 0.025)), 3)
    return ItemModel("cylinders", "shrink_wrap", meshes.concat(cans), mats, (ox, oy), ph, film, returns,
                     _grid_centres(nx, ny, d, d, spec.gap_m), (d + spec.gap_m,) * 2)


def bottle_profile(d: float, height: float, cap_d: float, cap_h: float) -> tuple[np.ndarray, ...]:
    """Lathe profile of a PET bottle with its cap top at z = 0.

    Returns
    -------
    r, z : (K,) profile; part, material : (K - 1,) tags (materials: 0 cap, 1 neck, 2 shoulder, 3 body).
    """
    R, rc = d / 2.0, cap_d / 2.0
    rn = rc - 0.0015
    z_ring = -cap_h - 0.002
    z_neck = z_ring - 0.016
    hs = min(1.3 * (R - rn), 0.45 * height)
    ang = np.linspace(0.0, np.pi / 2, 9)[1:]
    sh_r = rn + (R - rn) * np.sin(ang)
    sh_z = z_neck - hs * (1.0 - np.cos(ang))
    r = np.concatenate([[0.0, rc - 0.0012, rc, rc, rc + 0.003, rc + 0.003, rn, rn], sh_r, [R]])
    z = np.concatenate([[0.0, 0.0, -0.0012, -cap_h, -cap_h - 0.0005, z_ring, z_ring - 0.001, z_neck], sh_z,
                        [-height]])
    mat = np.array([0, 0, 0, 1, 1, 1, 1] + [2] * 8 + [3])
    part = np.where(mat < 3, PART_TOP, PART_SIDE)
    return r, z, part, mat


def build_bottles(spec: ItemSpec, rng: np.random.Generator) -> ItemModel:
    """PET bottles: opaque caps (measured), shoulders (mostly measured), transparent bodies."""
    ar = _appearance_rng(spec, rng)
    nx, ny = spec.grid
    d, ph = spec.diameter_m, spec.height_m
    cap_h = float(ar.uniform(0.012, 0.02))
    r, z, part, mat = bottle_profile(d, ph, spec.cap_diameter_m, cap_h)
    cap = spec.albedo if spec.albedo is not None else float(ar.choice([0.85, 0.25, 0.3, 0.25, 0.06, 0.45, 0.6]))
    mats = (Material(cap, 1.0, 0.2), Material(0.35, 0.45, 0.5), Material(0.3, 0.6, 0.5), Material(0.25, 0.06, 0.6),
            FILM)
    centres = _grid_centres(nx, ny, d, d, spec.gap_m)
    bottles = [meshes.lathe(r, z, part, mat, 32, (cx, cy), float(rng.uniform(0, 1))) for cx, cy in centres]
    ox, oy = outline_m(spec)
    shoulder_top = -cap_h - 0.018
    level = shoulder_top - float(rng.uniform(0.3, 0.7)) * min(1.3 * (d / 2 - spec.cap_diameter_m / 2), 0.45 * ph)
    film, returns = _film(rng, spec, (ox, oy), ph, level, 4)
    return ItemModel("bottles", "shrink_wrap", meshes.concat(bottles), mats, (ox, oy), ph, film, returns, centres,
                     (d + spec.gap_m,) * 2)


def _mirrored(half: list[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    """A profile symmetric about a = 0 from its half running from the end (a < 0) inwards.

    Returns
    -------
    r, a : (2K,) radius and axial coordinate, metres, from a = -L/2 to +L/2.
    """
    r = [p[0] for p in half]
    a = [p[1] for p in half]
    return np.array(r + r[::-1]), np.array(a + [-x for x in a[::-1]])


def lying_profile(style: str, radius: float, length: float) -> tuple[np.ndarray, ...]:
    """Lathe profile of a cylinder along its own axis ``a`` (its outline reaches ``radius``).

    keg: dished ends inside chime rings, a body 4 mm slimmer than the two rolling rings at
    a = +-L/4; drum: recessed ends inside rolled lips, a body 6 mm slimmer than the two rolling
    hoops at a = +-L/6; paper_roll / film_roll: a plain roll with bevelled edges on a hollow core.

    Returns
    -------
    r, a : (K,) profile, metres; part, material : (K - 1,) segment tags (material 0 the mantle,
    1 the ends or core).
    """
    R, e = radius, length / 2.0
    if style == "keg":
        q = length / 4.0
        r, a = _mirrored([(0.0, -e + 0.03), (R - 0.03, -e + 0.02), (R - 0.012, -e + 0.004), (R - 0.006, -e),
                          (R - 0.006, -e + 0.035), (R - 0.004, -e + 0.045), (R - 0.004, -q - 0.02),
                          (R, -q - 0.008), (R, -q + 0.008), (R - 0.004, -q + 0.02)])
        end = 3  # segments of each end before the mantle starts
    elif style == "drum":
        q = length / 6.0
        r, a = _mirrored([(0.0, -e + 0.012), (R - 0.012, -e + 0.012), (R - 0.004, -e), (R - 0.002, -e + 0.006),
                          (R - 0.006, -e + 0.02), (R - 0.006, -q - 0.02), (R, -q - 0.006), (R, -q + 0.006),
                          (R - 0.006, -q + 0.02)])
        end = 2
    else:
        core = min(0.038, R / 2)
        r = np.array([core, core, R - 0.003, R, R, R - 0.003, core, core])
        a = np.array([0.0, -e, -e, -e + 0.003, e - 0.003, e, e, 0.0])
        part = np.array([PART_SIDE, PART_SIDE, PART_TOP, PART_TOP, PART_TOP, PART_SIDE, PART_SIDE])
        return r, a, part, np.array([1, 1, 0, 0, 0, 1, 1])
    n = r.size - 1
    part = np.full(n, PART_TOP)
    part[:end] = part[n - end:] = PART_SIDE
    material = np.where(part == PART_TOP, 0, 1)
    return r, a, part, material


def build_lying_cylinder(spec: ItemSpec, rng: np.random.Generator) -> ItemModel:
    """A keg, drum or big roll lying on its side: axis along x, its top line on the build
    frame's x axis (z = 0), the mantle tagged as the top face (seen from above it is the
    rectangle length x diameter)."""
    ar = _appearance_rng(spec, rng)
    style = spec.style or "drum"
    R, length = spec.diameter_m / 2.0, spec.length_m
    shape = (int(np.ceil(2 * R / PRINT_TEXEL_M)) + 2, int(np.ceil(length / PRINT_TEXEL_M)) + 2)
    if style == "keg":  # brushed stainless steel
        a = spec.albedo if spec.albedo is not None else float(ar.uniform(0.45, 0.6))
        mats = (Material(a, 0.9, 0.7, Texture(textures.surface_noise(ar, shape, a, 0.06, 12.0), PRINT_TEXEL_M)),
                Material(a * 0.9, 0.9, 0.6))
    elif style == "drum":  # painted steel
        a = spec.albedo if spec.albedo is not None else float(ar.choice([0.08, 0.2, 0.3, 0.45, 0.7]))
        mats = (Material(a, 1.0, 0.35, Texture(textures.surface_noise(ar, shape, a, 0.05, 20.0), PRINT_TEXEL_M)),
                Material(a * 0.9, 1.0, 0.3))
    elif style == "paper_roll":  # kraft or white paper with a printed wrapper
        a = spec.albedo if spec.albedo is not None else float(ar.uniform(0.45, 0.85))
        img = textures.printed_top(ar, length, 2 * R, PRINT_TEXEL_M, a, int(ar.integers(0, 2)), int(ar.integers(0, 3)))
        mats = (Material(a, texture=Texture(img, PRINT_TEXEL_M)), Material(0.4))
    else:  # many layers of stretch film: shiny, partly translucent
        a = spec.albedo if spec.albedo is not None else float(ar.uniform(0.45, 0.65))
        mats = (Material(a, 0.8, 0.6), Material(0.4))
    r, ax, part, mat = lying_profile(style, R, length)
    mesh = meshes.lathe(r, ax, part, mat, 72, (0.0, 0.0), float(rng.uniform(0, 1)))
    # lathe axis (z) -> build x; the side at lathe -x comes up to z = 0 (the top line)
    to_build = np.array([[0.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, -R], [0.0, 0.0, 0.0, 1.0]])
    return ItemModel("lying_cylinders", "box", mesh.transformed(to_build), mats, (length, 2 * R), 2 * R)


BUILDERS = {"case": build_case, "box": build_box, "boxes": build_box, "grains": build_grains,
            "packs": build_packs, "paper_rolls": build_paper_rolls, "cylinders": build_cylinders,
            "bottles": build_bottles, "lying_cylinders": build_lying_cylinder}
"""One builder per category (a ``boxes`` carton is built like a ``box``)."""


def build_item(spec: ItemSpec, rng: np.random.Generator) -> ItemModel:
    """The model of one item (a ``boxes`` spec must already be expanded to single cartons)."""
    model = BUILDERS[spec.category](spec, rng)
    if model.kind != CATEGORY_KIND[spec.category]:
        raise ValueError(f"builder of {spec.category!r} made kind {model.kind!r}")
    return model
