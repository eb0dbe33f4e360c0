"""Physical properties of synthetic CY101 objects: each category a prototype, each object a draw from it.

The prototypes follow the real objects (empty soda cans, full food cans, pill bottles, boxes of pasta,
plastic containers filled with weights or with beans and rice) and group categories that look alike
(`LOOKALIKES`), so that vision cannot separate them and sound or weight must: can / cannedfood / tin /
metal are metal cylinders, bottle / medicine plastic bottles, pasta / noodle packages, cup /
eggcoloringcup cups, big / small stuffed animals, weight / tupperware identical plastic tubs. Object
names refine the draw where they say something physical (``cup_metal`` is metal, ``egg_wood`` wooden,
``tupperware_rice`` holds rice, ``ball_blue`` is blue).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

# name -> (f_lo Hz, f_hi Hz, T60_lo s, T60_hi s, onset gain dB, restitution): modal ranges per material,
# from the figures in shared/SYNTHESIS.md (plastic, metal, ceramic) and lower/shorter/weaker for the rest.
MATERIALS: dict[str, tuple[float, float, float, float, float, float]] = {
    "metal": (700.0, 6700.0, 0.031, 0.056, -30.0, 0.35),
    "plastic": (3100.0, 13900.0, 0.017, 0.040, -40.0, 0.45),
    "ceramic": (3000.0, 17000.0, 0.030, 0.200, -35.0, 0.30),
    "wood": (400.0, 3000.0, 0.010, 0.030, -38.0, 0.45),
    "cardboard": (200.0, 2000.0, 0.005, 0.015, -48.0, 0.15),
    "paper": (500.0, 4000.0, 0.005, 0.010, -50.0, 0.15),
    "styrofoam": (300.0, 2000.0, 0.003, 0.008, -56.0, 0.30),
    "fabric": (100.0, 800.0, 0.002, 0.005, -66.0, 0.05),
    "rubber": (200.0, 1500.0, 0.005, 0.015, -46.0, 0.75),
    "wicker": (500.0, 4000.0, 0.005, 0.015, -46.0, 0.25),
}

# name -> (N particles, sound_decay, system_decay, resonance Hz, pole radius r, gain): PhISEM presets, from
# the published maraca / cabasa / rocks figures and adapted to what the real containers hold.
CONTENTS: dict[str, tuple[float, float, float, float, float, float]] = {
    "pills": (25, 0.95, 0.999, 3200.0, 0.96, 1.0),
    "capsules": (40, 0.95, 0.998, 2400.0, 0.90, 0.7),
    "beans": (200, 0.96, 0.997, 2200.0, 0.80, 0.8),
    "rice": (1600, 0.98, 0.996, 9000.0, 0.843, 0.6),
    "ground": (1600, 0.90, 0.995, 5000.0, 0.50, 0.15),
    "marbles": (23, 0.98, 0.9965, 6460.0, 0.932, 1.6),
    "pasta": (120, 0.96, 0.997, 3000.0, 0.70, 1.0),
    "noodle": (30, 0.93, 0.996, 1500.0, 0.60, 0.6),
    "chips": (60, 0.95, 0.997, 5000.0, 0.90, 0.6),
    "tea": (500, 0.92, 0.996, 4000.0, 0.50, 0.25),
}

LIQUIDS = frozenset({"liquid"})
DENSE = frozenset({"food", "solid"})
"""Contents that fill the container: they damp its modes and do not rattle."""


@dataclass(frozen=True)
class Prototype:
    """A category's physical prototype; sizes in metres, mass in kg, stiffness in N/m."""

    shape: str
    width_m: float
    height_m: float
    colours: tuple[tuple[int, int, int], ...]
    texture: str
    mass_kg: float
    stiffness_n_per_m: float
    friction: float
    material: str
    contents: str | None = None
    fill: float = 0.0
    brittleness: float = 0.0


GREY = (150, 150, 155)
SILVER = (185, 185, 190)
CAN_COLOURS = ((200, 30, 30), (30, 60, 160), (200, 180, 40), SILVER, (40, 120, 60), (230, 120, 30))
BOTTLE_COLOURS = ((230, 235, 240), (200, 120, 40), (60, 150, 70), (240, 240, 230))
PACKAGE_COLOURS = ((220, 190, 60), (40, 80, 170), (200, 50, 40), (230, 220, 200))
CUP_COLOURS = ((40, 90, 200), (60, 170, 80), (240, 140, 40), (240, 120, 170), (240, 220, 60))
PLUSH_COLOURS = ((150, 110, 70), (235, 170, 190), (90, 160, 80), (220, 200, 170), (190, 150, 100))
TUB_COLOURS = ((225, 225, 215), (190, 210, 225), (230, 200, 180))

PROTOTYPES: dict[str, Prototype] = {
    "ball": Prototype(
        "sphere",
        0.075,
        0.075,
        ((220, 40, 40), (40, 90, 220), (240, 220, 40)),
        "plain",
        0.06,
        800.0,
        0.6,
        "rubber",
    ),
    "basket": Prototype(
        "basket",
        0.16,
        0.11,
        ((170, 130, 80), (60, 150, 70), (200, 170, 120)),
        "mesh",
        0.12,
        900.0,
        0.5,
        "wicker",
        brittleness=0.4,
    ),
    "bigstuffedanimal": Prototype("blob", 0.20, 0.22, PLUSH_COLOURS, "fur", 0.30, 150.0, 0.9, "fabric"),
    "bottle": Prototype(
        "bottle",
        0.065,
        0.20,
        BOTTLE_COLOURS,
        "label",
        0.40,
        2500.0,
        0.4,
        "plastic",
        "liquid",
        0.6,
        brittleness=0.6,
    ),
    "can": Prototype(
        "cylinder", 0.066, 0.12, CAN_COLOURS, "label", 0.020, 3000.0, 0.35, "metal", brittleness=0.8
    ),
    "cannedfood": Prototype(
        "cylinder", 0.074, 0.11, CAN_COLOURS, "label", 0.42, 40000.0, 0.35, "metal", "food", 0.95
    ),
    "cone": Prototype(
        "cone",
        0.11,
        0.16,
        ((240, 110, 30), (240, 240, 240), (240, 90, 40)),
        "stripes",
        0.10,
        1200.0,
        0.6,
        "plastic",
    ),
    "cup": Prototype("cup", 0.085, 0.10, CUP_COLOURS, "plain", 0.14, 5000.0, 0.45, "ceramic"),
    "egg": Prototype(
        "egg",
        0.055,
        0.075,
        ((235, 225, 200), (200, 170, 130), (250, 250, 245)),
        "speckle",
        0.03,
        1500.0,
        0.5,
        "styrofoam",
    ),
    "eggcoloringcup": Prototype(
        "cup", 0.065, 0.07, CUP_COLOURS, "plain", 0.015, 1500.0, 0.45, "plastic", brittleness=0.3
    ),
    "medicine": Prototype(
        "bottle", 0.055, 0.13, BOTTLE_COLOURS, "label", 0.09, 6000.0, 0.4, "plastic", "pills", 0.5
    ),
    "metal": Prototype(
        "cylinder", 0.08, 0.13, (SILVER, GREY, (160, 150, 120)), "brushed", 0.25, 30000.0, 0.3, "metal"
    ),
    "noodle": Prototype(
        "box",
        0.12,
        0.09,
        PACKAGE_COLOURS,
        "label",
        0.09,
        700.0,
        0.6,
        "cardboard",
        "noodle",
        0.7,
        brittleness=0.9,
    ),
    "pasta": Prototype(
        "box",
        0.10,
        0.13,
        PACKAGE_COLOURS,
        "label",
        0.45,
        1500.0,
        0.55,
        "cardboard",
        "pasta",
        0.7,
        brittleness=0.5,
    ),
    "pvc": Prototype(
        "pipe", 0.06, 0.09, ((235, 235, 235), (220, 220, 210)), "plain", 0.07, 20000.0, 0.4, "plastic"
    ),
    "smallstuffedanimal": Prototype("blob", 0.12, 0.13, PLUSH_COLOURS, "fur", 0.06, 200.0, 0.9, "fabric"),
    "timber": Prototype(
        "block", 0.09, 0.06, ((190, 150, 100), (170, 120, 70)), "grain", 0.15, 60000.0, 0.55, "wood"
    ),
    "tin": Prototype("cylinder", 0.09, 0.10, CAN_COLOURS, "label", 0.15, 8000.0, 0.35, "metal", "chips", 0.3),
    "tupperware": Prototype(
        "tub", 0.11, 0.09, TUB_COLOURS, "plain", 0.35, 4000.0, 0.45, "plastic", "beans", 0.6
    ),
    "weight": Prototype(
        "tub", 0.11, 0.09, TUB_COLOURS, "plain", 0.80, 30000.0, 0.45, "plastic", "solid", 0.9
    ),
}

LOOKALIKES = (
    ("can", "cannedfood", "tin", "metal"),
    ("bottle", "medicine"),
    ("pasta", "noodle"),
    ("cup", "eggcoloringcup"),
    ("bigstuffedanimal", "smallstuffedanimal"),
    ("weight", "tupperware"),
)

NAMED_COLOURS = {
    "blue": (40, 80, 210),
    "green": (50, 160, 70),
    "red": (210, 40, 40),
    "yellow": (240, 220, 50),
    "pink": (240, 140, 180),
    "orange": (240, 140, 40),
    "tan": (200, 170, 120),
    "purple": (140, 60, 170),
    "transparent": (215, 225, 230),
}
NAMED_MATERIALS = {
    "metal": "metal",
    "paper": "paper",
    "wood": "wood",
    "cardboard": "cardboard",
    "styrofoam": "styrofoam",
    "plastic": "plastic",
}
NAMED_CONTENTS = {
    "beans": "beans",
    "ground": "ground",
    "marbles": "marbles",
    "pasta": "pasta",
    "rice": "rice",
    "tea": "tea",
    "oil": "capsules",
    "extract": "capsules",
}


@dataclass(frozen=True)
class ObjectProps:
    """One synthetic object: what each modality can sense of it. SI units."""

    name: str
    category: str
    shape: str
    width_m: float
    height_m: float
    colour: tuple[int, int, int]
    texture: str
    texture_scale: float
    mass_kg: float
    stiffness_n_per_m: float
    friction: float
    restitution: float
    material: str
    contents: str | None
    fill: float
    brittleness: float
    modes_hz: tuple[float, ...]
    modes_t60_s: tuple[float, ...]
    modes_gain: tuple[float, ...]


def _lognormal(rng: np.random.Generator, mean: float, spread: float) -> float:
    return float(mean * np.exp(rng.normal(0.0, spread)))


def _named(name: str, table: dict) -> object | None:
    for word in name.split("_")[1:]:
        if word in table:
            return table[word]
    return None


def draw_modes(
    material: str, size_m: float, damping: float, rng: np.random.Generator, n_modes: int = 10
) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """Draw an object's resonances: frequencies scale with 1/size, filled containers ring shorter.

    Returns:
        Mode frequencies in Hz, T60s in seconds and linear gains, ``n_modes`` each.
    """
    f_lo, f_hi, t_lo, t_hi, gain_db, _ = MATERIALS[material]
    scale = 0.1 / max(size_m, 0.03)
    freqs = np.exp(rng.uniform(np.log(f_lo), np.log(f_hi), n_modes)) * scale**0.5
    freqs = freqs * (1.0 + rng.normal(0.0, 0.1, n_modes))
    freqs = np.clip(freqs, 60.0, 18000.0)
    t60 = rng.uniform(t_lo, t_hi, n_modes) * (1.0 + rng.normal(0.0, 0.1, n_modes)) * damping
    gains = 10.0 ** ((gain_db + rng.normal(0.0, 10.0, n_modes)) / 20.0)
    return tuple(np.sort(freqs)), tuple(np.abs(t60)), tuple(gains)


def draw_object(name: str, rng: np.random.Generator) -> ObjectProps:
    """Draw one object's properties from its category's prototype, refined by what its name says."""
    category = name.partition("_")[0]
    proto = PROTOTYPES[category]
    material = _named(name, NAMED_MATERIALS) or proto.material
    contents = _named(name, NAMED_CONTENTS) if proto.contents else None
    contents = contents or proto.contents
    if material != proto.material:  # a paper or metal cup is not as heavy or as stiff as a ceramic one
        proto = replace(
            proto,
            stiffness_n_per_m=proto.stiffness_n_per_m * (0.2 if material == "paper" else 2.0),
            mass_kg=proto.mass_kg * (0.3 if material in ("paper", "styrofoam") else 1.0),
        )
    colour = _named(name, NAMED_COLOURS) or proto.colours[int(rng.integers(len(proto.colours)))]
    colour = tuple(int(np.clip(c + rng.normal(0, 18), 0, 255)) for c in colour)
    width = _lognormal(rng, proto.width_m, 0.15)
    height = width if proto.shape == "sphere" else _lognormal(rng, proto.height_m, 0.15)
    fill = float(np.clip(proto.fill + rng.normal(0, 0.1), 0.0, 0.98)) if contents else 0.0
    damping = 0.25 if contents in DENSE else 1.0 - 0.5 * fill
    modes = draw_modes(material, max(width, height), damping, rng)
    restitution = MATERIALS[material][5] * (1.0 - 0.6 * fill) * float(np.exp(rng.normal(0, 0.15)))
    return ObjectProps(
        name=name,
        category=category,
        shape=proto.shape,
        width_m=width,
        height_m=height,
        colour=colour,
        texture=proto.texture,
        texture_scale=float(rng.uniform(0.6, 1.6)),
        mass_kg=_lognormal(rng, proto.mass_kg, 0.2),
        stiffness_n_per_m=_lognormal(rng, proto.stiffness_n_per_m, 0.35),
        friction=float(np.clip(proto.friction + rng.normal(0, 0.08), 0.1, 1.2)),
        restitution=float(np.clip(restitution, 0.02, 0.9)),
        material=material,
        contents=contents,
        fill=fill,
        brittleness=float(np.clip(proto.brittleness + rng.normal(0, 0.1), 0.0, 1.0)),
        modes_hz=modes[0],
        modes_t60_s=modes[1],
        modes_gain=modes[2],
    )
