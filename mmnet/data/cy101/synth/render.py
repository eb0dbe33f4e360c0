"""Camera frames of a behavior: a fixed camera over the table, the object and the arm drawn per frame.

The object is drawn once per recording as a shaded, textured sprite (its shape, size, colour and
texture; the trial's lighting), then warped into each frame by its pose and deformation from the motion
timeline; the arm is drawn as links ending in a two-finger gripper. Frames carry camera noise and a
small per-trial camera offset, at 320x240 like CY101's.
"""

from __future__ import annotations

import cv2
import numpy as np

from mmnet.data.cy101.synth.motion import Motion
from mmnet.data.cy101.synth.objects import ObjectProps

WIDTH, HEIGHT = 320, 240
PX_PER_M = 700.0
TABLE_Y = 190
CENTRE_X = 150
SHOULDER = (345, -60)


def _shade(mask: np.ndarray, round_shape: bool) -> np.ndarray:
    h, w = mask.shape
    if not round_shape:
        return np.ones((h, w), np.float32)
    x = np.linspace(-1.0, 1.0, w, dtype=np.float32)
    return np.tile(0.55 + 0.45 * np.cos(x * 1.3) ** 2, (h, 1))


def _texture(kind: str, h: int, w: int, scale: float, rng: np.random.Generator) -> np.ndarray:
    """A multiplicative texture ``[h, w]`` around 1."""
    tex = np.ones((h, w), np.float32)
    period = max(int(6 * scale), 3)
    if kind == "label":
        top, bottom = int(h * rng.uniform(0.25, 0.4)), int(h * rng.uniform(0.6, 0.75))
        tex[top:bottom] *= rng.uniform(0.45, 1.5)
        for _ in range(3):
            y = int(rng.integers(top, max(bottom - 2, top + 1)))
            tex[y : y + 2] *= 0.5
    elif kind == "stripes":
        for y in range(int(h * 0.3), h, 4 * period):
            tex[y : y + period] = 1.6
    elif kind == "fur":
        tex *= 1.0 + 0.25 * cv2.GaussianBlur(rng.standard_normal((h, w)).astype(np.float32), (3, 3), 0)
    elif kind == "grain":
        yy = np.arange(h, dtype=np.float32)[:, None]
        tex *= 1.0 + 0.15 * np.sin(yy / period * 2 + 0.3 * rng.standard_normal((1, w)).cumsum(axis=1) / 4)
    elif kind == "mesh":
        tex[::period] *= 0.55
        tex[:, ::period] *= 0.55
    elif kind == "speckle":
        tex *= 1.0 - 0.35 * (rng.random((h, w)) < 0.04)
    elif kind == "brushed":
        tex *= 1.0 + 0.1 * rng.standard_normal((1, w)).astype(np.float32)
    return tex


def _mask(shape: str, w: int, h: int) -> np.ndarray:
    """Silhouette of a shape in a ``[h, w]`` uint8 mask."""
    m = np.zeros((h, w), np.uint8)
    e = max(h // 10, 2)  # height of the ellipse that a round top or bottom shows
    if shape in ("cylinder", "pipe", "tub"):
        cv2.rectangle(m, (0, e), (w - 1, h - e), 255, -1)
        cv2.ellipse(m, (w // 2, e), (w // 2, e), 0, 0, 360, 255, -1)
        cv2.ellipse(m, (w // 2, h - e), (w // 2, e), 0, 0, 360, 255, -1)
    elif shape == "bottle":
        cv2.rectangle(m, (0, int(0.35 * h)), (w - 1, h - 1), 255, -1)
        pts = np.array(
            [
                [0, int(0.35 * h)],
                [w - 1, int(0.35 * h)],
                [int(0.65 * w), int(0.15 * h)],
                [int(0.35 * w), int(0.15 * h)],
            ],
            np.int32,
        )
        cv2.fillPoly(m, [pts], 255)
        cv2.rectangle(m, (int(0.35 * w), 0), (int(0.65 * w), int(0.15 * h)), 255, -1)
    elif shape in ("box", "block"):
        cv2.rectangle(m, (0, 0), (w - 1, h - 1), 255, -1)
    elif shape in ("sphere", "egg"):
        cv2.ellipse(m, (w // 2, h // 2), (w // 2 - 1, h // 2 - 1), 0, 0, 360, 255, -1)
    elif shape == "cone":
        pts = np.array([[0, h - 1], [w - 1, h - 1], [int(0.6 * w), 0], [int(0.4 * w), 0]], np.int32)
        cv2.fillPoly(m, [pts], 255)
    elif shape in ("cup", "basket"):
        pts = np.array([[0, e], [w - 1, e], [int(0.85 * w), h - 1], [int(0.15 * w), h - 1]], np.int32)
        cv2.fillPoly(m, [pts], 255)
        cv2.ellipse(m, (w // 2, e), (w // 2, e), 0, 0, 360, 255, -1)
    elif shape == "blob":
        cv2.ellipse(m, (w // 2, int(0.68 * h)), (w // 2 - 1, int(0.32 * h)), 0, 0, 360, 255, -1)
        r = int(0.2 * h)
        cv2.circle(m, (w // 2, r + int(0.05 * h)), r, 255, -1)
        for dx in (-1, 1):
            cv2.circle(m, (w // 2 + dx * int(0.7 * r), int(0.08 * h)), max(r // 2, 1), 255, -1)
    else:
        raise ValueError(f"unknown shape {shape!r}")
    return m


def object_sprite(props: ObjectProps, light: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The object as a BGRA sprite ``[h, w, 4]`` uint8 at its size on the camera, lit for this trial."""
    w = max(int(props.width_m * PX_PER_M), 6)
    h = max(int(props.height_m * PX_PER_M), 6)
    mask = _mask(props.shape, w, h)
    shading = _shade(mask, props.shape not in ("box", "block"))
    texture = _texture(props.texture, h, w, props.texture_scale, rng)
    rgb = np.asarray(props.colour, np.float32)[None, None, :] * (shading * texture)[..., None]
    if props.shape in ("cylinder", "tub", "pipe", "cup", "basket"):
        e = max(h // 10, 2)
        top = np.zeros_like(mask)
        cv2.ellipse(top, (w // 2, e), (max(w // 2 - 2, 1), max(e - 1, 1)), 0, 0, 360, 255, -1)
        rim = 0.45 if props.shape in ("pipe", "cup", "basket") else 1.25  # open tops show a dark inside
        rgb[top > 0] *= rim
    if props.shape == "basket":
        cv2.ellipse(
            rgb,
            (w // 2, max(h // 10, 2)),
            (w // 2 - 2, int(0.5 * h)),
            0,
            180,
            360,
            tuple(float(c) * 0.7 for c in props.colour),
            2,
        )
    bgr = np.clip(rgb[..., ::-1] * light[None, None, ::-1], 0, 255).astype(np.uint8)
    return np.dstack([bgr, mask])


def _background(light: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    frame = np.empty((HEIGHT, WIDTH, 3), np.float32)
    frame[:TABLE_Y] = np.array([200, 205, 210], np.float32) * np.linspace(0.85, 1.0, TABLE_Y)[:, None, None]
    frame[TABLE_Y:] = np.array([110, 120, 135], np.float32)
    frame += rng.normal(0, 3, (1, WIDTH, 1)).astype(np.float32)
    return np.clip(frame * light[None, None, ::-1], 0, 255).astype(np.uint8)


def _composite(
    frame: np.ndarray,
    sprite: np.ndarray,
    base_px: tuple[float, float],
    squash: float,
    tilt: float,
) -> None:
    """Warp the sprite so that its bottom centre lands on ``base_px``, squashed and tilted, then blend."""
    h, w = sprite.shape[:2]
    sy = max(1.0 - squash, 0.3)
    sx = 1.0 + 0.4 * (1.0 - sy)
    c, s = np.cos(tilt), np.sin(tilt)
    # sprite (u, v) -> frame: scale about the bottom centre, rotate, translate
    a = np.array([[c * sx, -s * sy], [s * sx, c * sy]])
    offset = np.array(base_px) - a @ np.array([w / 2.0, float(h)])
    corners = a @ np.array([[0, w, w, 0], [0, 0, h, h]], float) + offset[:, None]
    x0, y0 = np.floor(corners.min(axis=1)).astype(int)
    x1, y1 = np.ceil(corners.max(axis=1)).astype(int)
    x0c, y0c, x1c, y1c = max(x0, 0), max(y0, 0), min(x1, WIDTH), min(y1, HEIGHT)
    if x1c <= x0c or y1c <= y0c:
        return
    matrix = np.hstack([a, (offset - np.array([x0c, y0c]))[:, None]])
    roi = cv2.warpAffine(
        sprite,
        matrix,
        (x1c - x0c, y1c - y0c),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(0, 0, 0, 0),
    )
    alpha = roi[..., 3:4].astype(np.float32) / 255.0
    region = frame[y0c:y1c, x0c:x1c]
    region[:] = (region * (1 - alpha) + roi[..., :3] * alpha).astype(np.uint8)


def _to_px(xz: np.ndarray, shift: np.ndarray) -> tuple[int, int]:
    return int(CENTRE_X + xz[0] * PX_PER_M + shift[0]), int(TABLE_Y - xz[1] * PX_PER_M + shift[1])


def _draw_arm(frame: np.ndarray, gripper_px: tuple[int, int], aperture_px: float, shift: np.ndarray) -> None:
    shoulder = (int(SHOULDER[0] + shift[0]), int(SHOULDER[1] + shift[1]))
    gx, gy = gripper_px
    elbow = (int((shoulder[0] + gx) / 2 + 40), int((shoulder[1] + gy) / 2 - 10))
    wrist = (gx, gy - 28)
    for p, q, width in ((shoulder, elbow, 22), (elbow, wrist, 16)):
        cv2.line(frame, p, q, (60, 60, 65), width, cv2.LINE_AA)
    cv2.rectangle(
        frame,
        (gx - int(aperture_px / 2) - 6, gy - 34),
        (gx + int(aperture_px / 2) + 6, gy - 24),
        (45, 45, 50),
        -1,
    )
    for side in (-1, 1):
        fx = gx + side * int(aperture_px / 2 + 3)
        cv2.line(frame, (fx, gy - 26), (fx, gy + 2), (30, 30, 35), 5)


def behavior_frames(
    motion: Motion, props: ObjectProps | None, frame_times_s: np.ndarray, rng: np.random.Generator
) -> list[np.ndarray]:
    """Render BGR uint8 frames ``[240, 320, 3]`` at ``frame_times_s``."""
    light = rng.uniform(0.85, 1.1) * rng.uniform(0.96, 1.04, 3)
    shift = rng.normal(0.0, 2.0, 2)
    background = _background(light, rng)
    sprite = object_sprite(props, light, rng) if props is not None else None
    noise_bank = rng.normal(0.0, 3.0, (3, HEIGHT, WIDTH, 3)).astype(np.float32)
    frames = []
    for i, time_s in enumerate(frame_times_s):
        k = int(np.clip(np.searchsorted(motion.t, time_s), 0, len(motion.t) - 1))
        frame = background.copy()
        if sprite is not None:
            x_px, y_px = _to_px(motion.obj[k], shift)
            squash = motion.squash[k] / max(props.height_m, 1e-3)
            _composite(frame, sprite, (x_px, y_px), squash, -motion.tilt[k])
        _draw_arm(frame, _to_px(motion.gripper[k], shift), motion.aperture[k] * PX_PER_M, shift)
        noisy = frame.astype(np.float32) + noise_bank[i % len(noise_bank)]
        frames.append(np.clip(noisy, 0, 255).astype(np.uint8))
    return frames
