"""Procedural textures: varied, non-repeating detail so feature trackers see a real-looking scene."""

from __future__ import annotations

import cv2
import numpy as np


def fractal_noise(rng: np.random.Generator, h: int, w: int, octaves: int = 6, base: int = 4) -> np.ndarray:
    """Sum of upsampled random grids, in [0, 1]: blotchy at large scale, grainy at small scale."""
    out = np.zeros((h, w), np.float32)
    amp, total = 1.0, 0.0
    for o in range(octaves):
        cells = base * 2**o
        grid = rng.random((max(2, cells * h // max(h, w)), max(2, cells * w // max(h, w)))).astype(np.float32)
        out += amp * cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
        total += amp
        amp *= 0.55
    out /= total
    return np.clip((out - out.mean()) / (out.std() * 4 + 1e-6) + 0.5, 0, 1)


def _tint(gray: np.ndarray, color_a, color_b) -> np.ndarray:
    a, b = np.array(color_a, np.float32), np.array(color_b, np.float32)
    return (a + gray[..., None] * (b - a)).clip(0, 255).astype(np.uint8)


def _scatter_shapes(rng: np.random.Generator, img: np.ndarray, count: int, max_size: int) -> None:
    h, w = img.shape[:2]
    for _ in range(count):
        color = tuple(int(c) for c in rng.integers(0, 256, 3))
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        size = int(rng.integers(3, max_size))
        kind = rng.integers(0, 3)
        if kind == 0:
            cv2.circle(img, (x, y), size, color, -1, cv2.LINE_AA)
        elif kind == 1:
            cv2.rectangle(img, (x, y), (x + size, y + int(rng.integers(3, max_size))), color, -1)
        else:
            cv2.line(img, (x, y), (x + int(rng.integers(-max_size, max_size)), y + int(rng.integers(-max_size, max_size))),
                     color, int(rng.integers(1, 4)), cv2.LINE_AA)


def wood_floor(rng, h: int, w: int) -> np.ndarray:
    grain = fractal_noise(rng, h, w, octaves=7, base=2)
    img = _tint(grain, (95, 62, 38), (170, 120, 80))
    plank = max(8, h // 14)
    for y in range(0, h, plank):
        cv2.line(img, (0, y), (w, y), (50, 32, 20), 2)
        for x in rng.integers(0, w, 2):
            cv2.line(img, (int(x), y), (int(x), y + plank), (55, 35, 22), 2)
    return img


def painted_wall(rng, h: int, w: int, posters: int = 6) -> np.ndarray:
    img = _tint(fractal_noise(rng, h, w, octaves=6, base=3), (175, 170, 160), (225, 220, 210))
    for _ in range(posters):
        ph, pw = int(rng.integers(h // 8, h // 3)), int(rng.integers(w // 10, w // 4))
        y, x = int(rng.integers(0, h - ph)), int(rng.integers(0, w - pw))
        poster = _tint(fractal_noise(rng, ph, pw, octaves=5, base=3), rng.integers(0, 120, 3), rng.integers(120, 256, 3))
        _scatter_shapes(rng, poster, 40, max(6, min(ph, pw) // 5))
        img[y:y + ph, x:x + pw] = poster
        cv2.rectangle(img, (x, y), (x + pw, y + ph), (40, 40, 40), 3)
    return img


def plain_wall(h: int, w: int) -> np.ndarray:
    """Deliberately textureless (the hard 'textureless wall' stretch)."""
    return np.full((h, w, 3), 200, np.uint8)


def table_top(rng, h: int, w: int) -> np.ndarray:
    img = _tint(fractal_noise(rng, h, w, octaves=7, base=3), (120, 110, 95), (200, 190, 170))
    _scatter_shapes(rng, img, 120, max(8, min(h, w) // 25))  # stains, crumbs, pen marks
    return cv2.GaussianBlur(img, (3, 3), 0)


def cloth(rng, h: int, w: int, color) -> np.ndarray:
    """A garment-like patch: base colour, a weave pattern (stripes or plaid), wrinkles and a print."""
    color = np.array(color, np.float32)
    shade = fractal_noise(rng, h, w, octaves=5, base=3)
    img = (color[None, None] * (0.6 + 0.6 * shade[..., None])).clip(0, 255)
    period = int(rng.integers(10, 30))
    yy, xx = np.mgrid[0:h, 0:w]
    stripes = ((yy // period) % 2).astype(np.float32)
    if rng.random() < 0.5:
        stripes = np.maximum(stripes, ((xx // period) % 2).astype(np.float32))
    img *= (0.8 + 0.2 * stripes)[..., None]
    img = img.clip(0, 255).astype(np.uint8)
    _scatter_shapes(rng, img, 30, max(6, min(h, w) // 10))  # printed motif
    cv2.rectangle(img, (0, 0), (w - 1, h - 1), tuple(int(c * 0.4) for c in color), 4)  # hem
    return img


def box_face(rng, h: int, w: int) -> np.ndarray:
    img = _tint(fractal_noise(rng, h, w, octaves=5, base=2), rng.integers(20, 120, 3), rng.integers(130, 256, 3))
    _scatter_shapes(rng, img, 25, max(5, min(h, w) // 6))
    return img


def aruco_tag(dictionary: str, tag_id: int, cell_px: int = 16, margin_cells: int = 1) -> np.ndarray:
    """RGB image of an ArUco marker with a white margin of `margin_cells` cells."""
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    cells = d.markerSize + 2
    marker = cv2.aruco.generateImageMarker(d, tag_id, cells * cell_px)
    padded = cv2.copyMakeBorder(marker, *(4 * [margin_cells * cell_px]), cv2.BORDER_CONSTANT, value=255)
    return cv2.cvtColor(padded, cv2.COLOR_GRAY2RGB)


def tag_padding_ratio(dictionary: str, margin_cells: int = 1) -> float:
    """Full textured width / black-square width for `aruco_tag`."""
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    cells = d.markerSize + 2
    return (cells + 2 * margin_cells) / cells
