"""Drawing a sorting scene as the Kinect sees it from above (audio-visual robotic sorting, Sec. 6.3), with
OpenCV and numpy: a wooden table, the objects' soft shadows, the objects, the room's light and the sensor.

- Table: wood grain (warped rings, fine streaks, plank seams) in a random wood colour.
- Light: one direction (toward the light, in the image plane) and elevation per scene; it shades every
  object (Lambert and a specular highlight on a height field made from the object's silhouette), casts
  each object's shadow away from it (the object's silhouette, shifted by its height and blurred, darkens
  the table), and brightens the image toward it, with vignetting and a slight colour cast.
- Objects, each drawn centred in its box: a bowl is a disc with a rim and a darker, concave interior; a
  bottle is an amber body with a white cap, always the same size and colours (the renderer never reads a
  bottle's content or fill: every bottle looks the same); an apple a disc with a stem in a dimple; an
  orange a dimpled disc; a banana a crescent (the lune of two circles) with dark tips; a lemon an ellipse
  with pointed ends; a pear a small disc on a large one, with a stem.
- Sensor: a slight blur and Gaussian noise per pixel, quantised to 8 bits.

An object's look (`object_shape`: its tint, size, orientation and skin) comes from its own stream,
``(*seed, 2, id)`` (`object_rng`), the table, light and noise from ``(*seed, 1)``: the generator knows
every object's size before placing it, and an object looks the same whatever else is on the table. A
shape's `Shape.size` is the tight box of its pixels; the generator's boxes have exactly that size, so
each object fills its box and ``labels`` holds the exact pixels of each (objects never overlap in
generated scenes). About 75 ms a 640 x 480 scene on one core.
"""

from __future__ import annotations

import colorsys
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from mmnet.data.scenes.scene import Scene, SceneObject

Seed = int | Sequence[int]
"""A render seed: an int or a sequence of them (the generator's is ``(dataset seed, scene index)``)."""

BOWL_RGB = {
    "black": (44, 44, 50),
    "blue": (36, 82, 186),
    "green": (48, 146, 62),
    "red": (184, 32, 34),
    "white": (236, 236, 230),
    "yellow": (238, 204, 48),
}
FRUIT_RGB = {
    ("apple", "green"): (138, 188, 56),
    ("apple", "red"): (178, 26, 32),
    ("banana", "yellow"): (236, 206, 64),
    ("lemon", "yellow"): (242, 222, 56),
    ("orange", "orange"): (242, 134, 22),
    ("pear", "green"): (160, 190, 64),
    ("pear", "yellow"): (222, 200, 86),
}
BOTTLE_BODY_RGB = (122, 60, 20)
BOTTLE_CAP_RGB = (238, 238, 232)
STEM_RGB = (84, 56, 30)
BOTTLE_RADIUS = 24
CAP_RADIUS = 14
"""Every bottle's body and cap radius in pixels."""
HEIGHT_PX = {
    "bowl": 10.0,
    "bottle": 18.0,
    "apple": 8.0,
    "banana": 4.0,
    "lemon": 6.0,
    "orange": 8.0,
    "pear": 9.0,
}
"""How far each kind stands above the table, in pixels at the image's scale: its shadow's reach."""
GLOSS = {  # specular strength and exponent of each kind's surface
    "bowl": (0.25, 30.0),
    "bottle": (0.55, 60.0),
    "apple": (0.35, 30.0),
    "banana": (0.12, 12.0),
    "lemon": (0.2, 16.0),
    "orange": (0.15, 10.0),
    "pear": (0.2, 18.0),
}
TEXTURE = {"apple": 0.02, "banana": 0.02, "lemon": 0.035, "orange": 0.07, "pear": 0.03}
"""Each fruit's skin: the relative amplitude of its pores."""
AMBIENT = 0.45


def _seeds(seed: Seed) -> list[int]:
    return [seed] if isinstance(seed, int) else list(seed)


def object_rng(seed: Seed, object_id: int) -> np.random.Generator:
    """An object's own stream within a scene rendered with ``seed``."""
    return np.random.default_rng([*_seeds(seed), 2, object_id])


@dataclass(frozen=True)
class Light:
    """The scene's one light: ``direction`` ``(x, y)`` a unit vector in the image plane toward the light,
    ``elevation`` its angle above the table (rad)."""

    direction: tuple[float, float]
    elevation: float

    @property
    def vector(self) -> np.ndarray:
        """``[3]`` unit vector toward the light, ``(x right, y down, z up)``."""
        (x, y), e = self.direction, self.elevation
        return np.array([x * np.cos(e), y * np.cos(e), np.sin(e)], np.float32)

    def shadow_offset(self, height_px: float) -> tuple[int, int]:
        """Where the shadow of a point ``height_px`` above the table falls, relative to it (pixels)."""
        reach = height_px / np.tan(self.elevation)
        return round(-self.direction[0] * reach), round(-self.direction[1] * reach)


@dataclass(frozen=True)
class Shape:
    """An object's look, before light falls on it.

    Attributes:
        kind: in `KINDS`.
        rgb: its base colour (0-255), tinted per object (bottles: the cap's and body's are fixed).
        radius: px: the disc's (bowl, bottle body, apple, orange, the pear's large one), the lemon's long
            semi-axis, the banana's arc.
        width: px: the lemon's short semi-axis, the banana's thickness, the pear's small disc; 0 otherwise.
        angle: orientation in the image (rad): the lemon's and banana's axis, the pear's and apple's stem.
        texture: the seed of its skin's pores.
    """

    kind: str
    rgb: tuple[float, float, float]
    radius: float
    width: float = 0.0
    angle: float = 0.0
    texture: int = 0

    @cached_property
    def _drawn(self) -> tuple[dict[str, np.ndarray], tuple[float, float]]:
        """The parts cropped to the tight box of their union, and the shape's centre in that box."""
        canvas = int(2 * (self.radius + self.width) + 16)
        parts = _draw_parts(self, canvas)
        union = np.logical_or.reduce(list(parts.values()))
        ys, xs = np.flatnonzero(union.any(1)), np.flatnonzero(union.any(0))
        crop = np.s_[ys[0] : ys[-1] + 1, xs[0] : xs[-1] + 1]
        return {name: part[crop] for name, part in parts.items()}, (canvas / 2 - xs[0], canvas / 2 - ys[0])

    @property
    def parts(self) -> dict[str, np.ndarray]:
        """The shape's parts (``body``; a bottle's ``cap``, a pear's ``stem``), bool ``[h, w]`` each."""
        return self._drawn[0]

    @cached_property
    def mask(self) -> np.ndarray:
        """bool ``[h, w]``: the object's pixels in its tight box."""
        return np.logical_or.reduce(list(self.parts.values()))

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` of its tight box, in pixels."""
        h, w = self.mask.shape
        return w, h

    def coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        """``x, y`` float32 ``[h, w]`` of each pixel of the box relative to the shape's centre (pixels)."""
        (ox, oy), (h, w) = self._drawn[1], self.mask.shape
        y, x = np.indices((h, w), dtype=np.float32)
        return x - np.float32(ox), y - np.float32(oy)


def object_shape(kind: str, color: str | None, rng: np.random.Generator) -> Shape:
    """Draw an object's look from its stream (`object_rng`); bottles draw nothing: all look the same."""
    if kind == "bottle":
        return Shape("bottle", BOTTLE_BODY_RGB, BOTTLE_RADIUS)
    base = np.array(BOWL_RGB[color] if kind == "bowl" else FRUIT_RGB[kind, color], np.float64)
    tint = rng.uniform(0.9, 1.1) * (1 + rng.normal(0, 0.035, 3))
    rgb = tuple(float(v) for v in np.clip(base * tint, 0, 255))
    angle, texture = float(rng.uniform(0, 2 * np.pi)), int(rng.integers(2**31))
    sizes = {  # (radius, width) ranges in pixels
        "bowl": ((55, 70), (0, 0)),
        "apple": ((28, 32), (0, 0)),
        "orange": ((29, 34), (0, 0)),
        "lemon": ((30, 35), (21, 25)),
        "banana": ((52, 62), (22, 27)),
        "pear": ((25, 29), (16, 19)),
    }
    (r0, r1), (w0, w1) = sizes[kind]
    return Shape(kind, rgb, float(rng.uniform(r0, r1)), float(rng.uniform(w0, w1)), angle, texture)


def _draw_parts(shape: Shape, canvas: int) -> dict[str, np.ndarray]:
    """The parts of ``shape`` drawn centred on a ``canvas`` x ``canvas`` grid, bool each."""

    def new() -> np.ndarray:
        return np.zeros((canvas, canvas), np.uint8)

    c = np.array([canvas / 2, canvas / 2])
    u = np.array([np.cos(shape.angle), np.sin(shape.angle)])

    def disc(centre: np.ndarray, radius: float, into: np.ndarray | None = None, value: int = 1) -> np.ndarray:
        into = new() if into is None else into
        return cv2.circle(into, _point(centre), round(radius), value, -1, lineType=cv2.LINE_8)

    r, w = shape.radius, shape.width
    if shape.kind == "bottle":
        cap = disc(c, CAP_RADIUS)
        return {"body": disc(c, r).astype(bool) & ~cap.astype(bool), "cap": cap.astype(bool)}
    if shape.kind == "banana":
        return {"body": disc(c + w * u, r, disc(c, r), 0).astype(bool)}
    if shape.kind == "pear":
        apart = r + 0.35 * w
        body = disc(c + apart / 2 * u, w, disc(c - apart / 2 * u, r))
        tip = c + (apart / 2 + w) * u
        stem = cv2.line(new(), _point(tip - 2 * u), _point(tip + 6 * u), 1, 2, lineType=cv2.LINE_8)
        return {"body": body.astype(bool), "stem": stem.astype(bool) & ~body.astype(bool)}
    if shape.kind == "lemon":
        phi = np.linspace(0, 2 * np.pi, 96, endpoint=False)
        along = r * np.cos(phi) * (1 + 0.12 * np.abs(np.cos(phi)) ** 24)
        across = w * np.sin(phi)
        points = c + np.outer(along, u) + np.outer(across, [-u[1], u[0]])
        return {"body": cv2.fillPoly(new(), [np.round(points).astype(np.int32)], 1).astype(bool)}
    return {"body": disc(c, r).astype(bool)}


def _point(p: np.ndarray) -> tuple[int, int]:
    return round(float(p[0])), round(float(p[1]))


def _dome_normals(mask: np.ndarray, rounding: float | None = None) -> np.ndarray:
    """float32 ``[h, w, 3]`` unit normals of a surface rising from the edge of ``mask`` (bool ``[h, w]``)
    as a quarter circle of radius ``rounding`` (px; default: to the middle of the mask), flat above."""
    dt = cv2.distanceTransform(np.pad(mask, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    rounding = rounding or max(float(dt.max()), 1.0)
    t = np.minimum(dt / rounding, 1.0)
    z = rounding * np.sqrt(1 - (1 - t) ** 2)
    z = cv2.GaussianBlur(z, (0, 0), 1 + 0.2 * rounding)  # no crease along the medial axis
    gy, gx = np.gradient(z)
    return _unit(np.dstack([-gx, -gy, np.ones_like(z)]))


def _unit(v: np.ndarray) -> np.ndarray:
    return (v / np.linalg.norm(v, axis=-1, keepdims=True)).astype(np.float32)


def _lit(rgb: Sequence[float], normals: np.ndarray, light: Light, gloss: tuple[float, float]) -> np.ndarray:
    """float32 ``[h, w, 3]``: colour ``rgb`` (0-255) under ``light`` on a surface of ``normals``."""
    to_light = light.vector
    half = _unit(to_light + np.array([0, 0, 1], np.float32))
    diffuse = np.maximum(normals @ to_light, 0)
    strength, exponent = gloss
    specular = strength * np.maximum(normals @ half, 0) ** exponent
    shade = AMBIENT + (1 - AMBIENT) * diffuse
    return np.asarray(rgb, np.float32) * shade[..., None] + 255 * specular[..., None]


def paint(shape: Shape, light: Light) -> np.ndarray:
    """float32 ``[h, w, 3]`` RGB (0-255) of the object in its tight box (meaningful on `Shape.mask`)."""
    x, y = shape.coordinates()
    parts, gloss = shape.parts, GLOSS[shape.kind]
    if shape.kind == "bowl":
        return _paint_bowl(shape, x, y, light)
    if shape.kind == "bottle":
        body = _lit(shape.rgb, _dome_normals(shape.mask, 0.7 * BOTTLE_RADIUS), light, gloss)
        cap = _lit(BOTTLE_CAP_RGB, _dome_normals(parts["cap"], 3.0), light, (0.15, 12.0))
        rim = np.abs(np.hypot(x, y) - (CAP_RADIUS - 3)) < 0.7
        cap[rim] *= 0.85
        return np.where(parts["cap"][..., None], cap, _glint(body, x, y, light))
    rgb = _lit(shape.rgb, _dome_normals(shape.mask), light, gloss)
    rgb *= _pores(shape)[..., None]
    if shape.kind == "apple":
        stem_at = 0.12 * shape.radius * np.array([np.cos(shape.angle), np.sin(shape.angle)])
        d2 = (x - stem_at[0]) ** 2 + (y - stem_at[1]) ** 2
        rgb *= (1 - 0.35 * np.exp(-d2 / (2 * (0.22 * shape.radius) ** 2)))[..., None]
        rgb[d2 <= 2.5**2] = STEM_RGB
    elif shape.kind == "orange":
        rgb[x**2 + y**2 <= 2.0**2] *= 0.75
    elif shape.kind == "banana":
        rgb = _banana_tips(shape, x, y, rgb)
    elif shape.kind == "pear":
        rgb[parts["stem"]] = STEM_RGB
    return rgb


def _glint(body: np.ndarray, x: np.ndarray, y: np.ndarray, light: Light) -> np.ndarray:
    """The bottle's glossy shoulder: a white spot halfway between cap and edge, on the light's side."""
    at = (CAP_RADIUS + BOTTLE_RADIUS) / 2 * np.asarray(light.direction, np.float32)
    spot = 0.7 * np.exp(-((x - at[0]) ** 2 + (y - at[1]) ** 2) / (2 * 2.5**2))[..., None]
    return body * (1 - spot) + 255 * spot


def _pores(shape: Shape) -> np.ndarray:
    """float32 ``[h, w]`` around 1: the fruit's skin, from its texture seed."""
    noise = np.random.default_rng(shape.texture).standard_normal(shape.mask.shape, dtype=np.float32)
    noise = cv2.GaussianBlur(noise, (0, 0), 0.8)
    return 1 + TEXTURE[shape.kind] * noise / max(float(noise.std()), 1e-6)


def _paint_bowl(shape: Shape, x: np.ndarray, y: np.ndarray, light: Light) -> np.ndarray:
    """A glazed bowl from above: a rounded rim, then the concave inside, darker toward its bottom."""
    r = shape.radius
    rim = 0.13 * r
    inner = r - rim
    d = np.maximum(np.hypot(x, y), 1e-3)
    s = np.clip((d - (r - rim / 2)) / (rim / 2), -1, 1)  # across the rim, -1 (inside) to 1 (outside)
    rim_normals = np.dstack([s * x / d, s * y / d, np.sqrt(1 - s**2)])
    k = 0.9 * np.minimum(d / inner, 1) ** 1.5  # the inner wall steepens toward the rim and faces inward
    inside_normals = np.dstack([-k * x / d, -k * y / d, np.ones_like(d)])
    normals = _unit(np.where((d > inner)[..., None], rim_normals, inside_normals))
    rgb = _lit(shape.rgb, normals, light, GLOSS["bowl"])
    depth = np.where(d > inner, 1.0, 0.72 + 0.28 * np.minimum(d / inner, 1))
    return rgb * depth[..., None].astype(np.float32)


def _banana_tips(shape: Shape, x: np.ndarray, y: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    """Darken the banana's two ends: a green-brown stem at one, a dark brown point at the other."""
    u = np.array([np.cos(shape.angle), np.sin(shape.angle)])
    half_chord = np.sqrt(max(shape.radius**2 - (shape.width / 2) ** 2, 0.0))
    middle = shape.width / 2 * u
    for sign, reach, colour in ((1, 10.0, (112, 118, 52)), (-1, 6.0, (64, 44, 22))):
        tip = middle + sign * half_chord * np.array([-u[1], u[0]])
        near = np.clip(1 - np.hypot(x - tip[0], y - tip[1]) / reach, 0, 1)[..., None]
        rgb = rgb * (1 - near) + np.asarray(colour, np.float32) * near
    return rgb


def wood_table(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """float32 ``[height, width, 3]`` RGB (0-255): a table of wooden planks in a random wood colour.

    The planks run along a random direction, each a little lighter or darker than the next, with a seam
    between them; each plank's rings are wavy stripes along it, over fine fibres and a slow blotchiness.
    """
    hue, sat, val = rng.uniform(0.05, 0.11), rng.uniform(0.25, 0.5), rng.uniform(0.58, 0.82)
    base = np.array(colorsys.hsv_to_rgb(hue, sat, val), np.float32) * 255
    grain = rng.uniform(0, np.pi)
    y, x = np.indices((height, width), dtype=np.float32)
    across = -x * np.float32(np.sin(grain)) + y * np.float32(np.cos(grain))
    across -= across.min() - rng.uniform(0, 200)
    plank_width = rng.uniform(90, 170)
    plank = (across // plank_width).astype(np.int32)
    n_planks = int(plank.max()) + 1
    tone, phase = 1 + 0.05 * rng.standard_normal(n_planks), rng.uniform(0, 1, n_planks)
    warp = rng.uniform(0.3, 0.7) * _smooth_noise(rng, height, width, 3)
    rings = 0.5 + 0.5 * np.sin(2 * np.pi * (across / rng.uniform(14, 28) + warp + phase[plank]))
    knots = np.arange(0, across.max() + 2, 2)  # a fibre every 2 px across the grain
    fibres = np.interp(across, knots, rng.uniform(-1, 1, len(knots)))
    blotches = _smooth_noise(rng, height, width, 4)
    shade = tone[plank] * (1 - 0.1 * rings**2 + 0.03 * fibres + 0.035 * blotches)
    shade = np.where(across % plank_width < 1.5, 0.7, shade).astype(np.float32)  # the seams
    darker = np.array([0.96, 0.92, 0.88], np.float32)  # the rings are darker and a little redder
    return base * (1 - (1 - darker) * rings[..., None]) * shade[..., None]


def _smooth_noise(rng: np.random.Generator, height: int, width: int, cells: int) -> np.ndarray:
    """float32 ``[height, width]``: unit-variance noise that varies over about ``1/cells`` of the image."""
    coarse = rng.standard_normal((cells + 1, cells + 1)).astype(np.float32)
    return cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)


def draw_light(rng: np.random.Generator) -> Light:
    """A light from a random direction, 40-70 degrees above the table."""
    a = rng.uniform(0, 2 * np.pi)
    return Light((float(np.cos(a)), float(np.sin(a))), float(np.radians(rng.uniform(40, 70))))


def _placed(o: SceneObject, mask: np.ndarray) -> tuple[int, int]:
    """Top-left pixel of an object's tight box drawn centred in its box."""
    cx, cy = o.center
    h, w = mask.shape
    return round(cx - w / 2), round(cy - h / 2)


def _paste(dst: np.ndarray, src: np.ndarray, mask: np.ndarray, x0: int, y0: int) -> None:
    """``dst[mask]`` = ``src[mask]`` with the box's top-left at ``(x0, y0)``, clipped to ``dst``."""
    h, w = mask.shape
    ys, xs = slice(max(y0, 0), min(y0 + h, dst.shape[0])), slice(max(x0, 0), min(x0 + w, dst.shape[1]))
    if ys.start >= ys.stop or xs.start >= xs.stop:
        return
    inner = np.s_[ys.start - y0 : ys.stop - y0, xs.start - x0 : xs.stop - x0]
    region = dst[ys, xs]
    region[mask[inner]] = src[inner][mask[inner]]


def _lighting(rng: np.random.Generator, light: Light, height: int, width: int) -> np.ndarray:
    """float32 ``[height, width, 3]`` gain: brighter toward the light, vignetting, a slight colour cast."""
    y, x = np.indices((height, width), dtype=np.float32)
    half_diagonal = np.float32(np.hypot(width, height) / 2)
    x, y = (x - width / 2) / half_diagonal, (y - height / 2) / half_diagonal
    toward = x * np.float32(light.direction[0]) + y * np.float32(light.direction[1])
    brightness, slope, vignette = rng.uniform(0.92, 1.08), rng.uniform(0.08, 0.2), rng.uniform(0.15, 0.35)
    gain = brightness * (1 + slope * toward) * (1 - vignette * (x**2 + y**2))
    cast = (1 + rng.normal(0, 0.025, 3)).astype(np.float32)
    return gain[..., None].astype(np.float32) * cast


def render(scene: Scene, seed: Seed) -> tuple[np.ndarray, np.ndarray]:
    """Draw ``scene`` as the camera sees it.

    Each object is drawn centred in its box (clipped to the image), in the look its stream gives it
    (`object_shape` on `object_rng`); table, light and noise come from ``seed`` too.

    Returns:
        ``image`` uint8 ``[height, width, 3]`` RGB, and ``labels`` int32 ``[height, width]``: the id of
        the object drawn on each pixel, -1 for the table (shadows are table).
    """
    rng = np.random.default_rng([*_seeds(seed), 1])
    height, width = scene.height, scene.width
    light = draw_light(rng)
    image = wood_table(rng, height, width)
    sprites = []
    for o in scene.objects:
        shape = object_shape(o.kind, o.color, object_rng(seed, o.id))
        sprites.append((o, shape, *_placed(o, shape.mask)))
    shadow = np.zeros((height, width), np.float32)
    for o, shape, x0, y0 in sprites:
        dx, dy = light.shadow_offset(HEIGHT_PX[o.kind])
        _paste(shadow, np.ones(shape.mask.shape, np.float32), shape.mask, x0 + dx, y0 + dy)
    shadow = cv2.GaussianBlur(shadow, (0, 0), rng.uniform(3.0, 6.0))
    image *= (1 - rng.uniform(0.3, 0.5) * shadow)[..., None]
    labels = np.full((height, width), -1, np.int32)
    for o, shape, x0, y0 in sprites:
        _paste(image, paint(shape, light), shape.mask, x0, y0)
        _paste(labels, np.full(shape.mask.shape, o.id, np.int32), shape.mask, x0, y0)
    image *= _lighting(rng, light, height, width)
    image = cv2.GaussianBlur(image, (3, 3), rng.uniform(0.5, 0.9))
    image += rng.uniform(1.5, 3.5) * rng.standard_normal(image.shape, dtype=np.float32)
    return np.clip(np.round(image), 0, 255).astype(np.uint8), labels
