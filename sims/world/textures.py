"""Procedural, seamlessly tiling RGB textures for floors, walls and furniture.

Textures are (n, n, 3) uint8 arrays generated with numpy from an explicit Generator. They tile
(noise comes from FFT-filtered white noise, which is periodic), because the scene meshes use
world-scaled texture coordinates that wrap. Row 0 is the texture's v = 0 edge.
"""

from __future__ import annotations

import colorsys
from enum import Enum

import numpy as np


class TextureKind(Enum):
    """Families of generated textures."""

    WOOD = "wood"
    TILES = "tiles"
    CARPET = "carpet"
    PLASTER = "plaster"
    STRIPES = "stripes"
    BRICK = "brick"
    FABRIC = "fabric"


FLOOR_KINDS = (TextureKind.WOOD, TextureKind.TILES, TextureKind.CARPET)
WALL_KINDS = (TextureKind.PLASTER, TextureKind.STRIPES, TextureKind.BRICK, TextureKind.TILES)
FURNITURE_KINDS = (TextureKind.WOOD, TextureKind.FABRIC, TextureKind.STRIPES)


def _periodic_noise(rng: np.random.Generator, n: int, scale_px: tuple[float, float]) -> np.ndarray:
    """Smooth periodic noise in [0, 1]; `scale_px` = (rows, cols) correlation lengths in pixels."""
    white = rng.standard_normal((n, n))
    fy = np.fft.fftfreq(n)[:, None] * scale_px[0]
    fx = np.fft.fftfreq(n)[None, :] * scale_px[1]
    smooth = np.real(np.fft.ifft2(np.fft.fft2(white) * np.exp(-(fx**2 + fy**2) * 8.0)))
    lo, hi = smooth.min(), smooth.max()
    return (smooth - lo) / max(hi - lo, 1e-12)


def _random_colour(rng: np.random.Generator, sat: tuple[float, float], val: tuple[float, float],
                   hue: tuple[float, float] = (0.0, 1.0)) -> np.ndarray:
    """An RGB colour in [0, 1] from HSV ranges."""
    h = rng.uniform(*hue) % 1.0
    return np.array(colorsys.hsv_to_rgb(h, rng.uniform(*sat), rng.uniform(*val)))


def _shade(base: np.ndarray, field: np.ndarray, amount: float) -> np.ndarray:
    """Modulate a colour by a [0, 1] field: base * (1 - amount/2 + amount * field)."""
    return base[None, None, :] * (1.0 - amount / 2.0 + amount * field[..., None])


def _wood(rng: np.random.Generator, n: int) -> np.ndarray:
    base = _random_colour(rng, (0.35, 0.7), (0.45, 0.85), hue=(0.04, 0.12))
    planks = int(rng.choice([4, 8]))
    rows = np.arange(n) * planks // n
    plank_shade = 0.8 + 0.4 * rng.random(planks)
    grain = _periodic_noise(rng, n, (n / 2.0, n / 24.0))
    img = _shade(base, grain, 0.5) * plank_shade[rows][:, None, None]
    seam = (np.arange(n) % (n // planks)) == 0
    img[seam] *= 0.45
    # staggered end joints, one per plank, so the floor does not look like endless stripes
    for k in range(planks):
        col = int(rng.integers(n))
        img[rows == k, col] *= 0.5
    return img


def _tiles(rng: np.random.Generator, n: int) -> np.ndarray:
    base = _random_colour(rng, (0.0, 0.5), (0.5, 0.95))
    alt = _random_colour(rng, (0.0, 0.6), (0.3, 0.9))
    count = int(rng.choice([2, 4]))
    idx = np.arange(n) * count // n
    checker = rng.random() < 0.5
    tile_id = (idx[:, None] + idx[None, :]) % 2 if checker else np.zeros((n, n), dtype=int)
    jitter = 0.9 + 0.2 * rng.random((count, count))
    img = np.where(tile_id[..., None] == 1, alt[None, None, :], base[None, None, :])
    img = img * jitter[idx][:, idx][..., None]
    img = img * (0.92 + 0.16 * _periodic_noise(rng, n, (4.0, 4.0)))[..., None]
    grout = (np.arange(n) % (n // count)) < max(1, n // 64)
    img[grout, :] = 0.35
    img[:, grout] = 0.35
    return img


def _carpet(rng: np.random.Generator, n: int) -> np.ndarray:
    base = _random_colour(rng, (0.2, 0.8), (0.3, 0.8))
    coarse = _periodic_noise(rng, n, (n / 6.0, n / 6.0))
    fine = rng.random((n, n))
    return _shade(base, 0.6 * coarse + 0.4 * fine, 0.6)


def _plaster(rng: np.random.Generator, n: int) -> np.ndarray:
    base = _random_colour(rng, (0.05, 0.45), (0.7, 0.98))
    blotches = _periodic_noise(rng, n, (n / 4.0, n / 4.0))
    speckle = _periodic_noise(rng, n, (1.5, 1.5))
    # fine speckle matters: it is the only texture a camera close to a plain wall sees
    return _shade(base, 0.45 * blotches + 0.55 * speckle, 0.6)


def _stripes(rng: np.random.Generator, n: int) -> np.ndarray:
    a = _random_colour(rng, (0.1, 0.6), (0.55, 0.95))
    b = _random_colour(rng, (0.1, 0.7), (0.35, 0.85))
    period = int(rng.choice([8, 16, 32]))
    duty = rng.uniform(0.3, 0.7)
    cols = (np.arange(n) % period) < duty * period
    img = np.where(cols[None, :, None], a[None, None, :], b[None, None, :]).repeat(n, axis=0)
    return img * (0.9 + 0.2 * _periodic_noise(rng, n, (n / 8.0, n / 8.0)))[..., None]


def _brick(rng: np.random.Generator, n: int) -> np.ndarray:
    base = _random_colour(rng, (0.3, 0.75), (0.45, 0.8), hue=(-0.03, 0.08))
    rows_per = n // 8
    brick_w = n // 4
    r = np.arange(n)[:, None]
    c = np.arange(n)[None, :]
    course = r // rows_per
    shifted = (c + (course % 2) * (brick_w // 2)) % n
    brick_id = course * 8 + shifted // brick_w
    shade = 0.75 + 0.5 * rng.random(brick_id.max() + 1)
    img = base[None, None, :] * shade[brick_id][..., None]
    img = img * (0.85 + 0.3 * _periodic_noise(rng, n, (3.0, 3.0)))[..., None]
    mortar = ((r % rows_per) == 0) | ((shifted % brick_w) == 0)
    img[np.broadcast_to(mortar, (n, n))] = 0.8
    return img


def _fabric(rng: np.random.Generator, n: int) -> np.ndarray:
    base = _random_colour(rng, (0.3, 0.9), (0.3, 0.85))
    weave = ((np.arange(n)[:, None] // 2 + np.arange(n)[None, :] // 2) % 2).astype(float)
    return _shade(base, 0.5 * weave + 0.5 * _periodic_noise(rng, n, (n / 5.0, n / 5.0)), 0.5)


_GENERATORS = {
    TextureKind.WOOD: _wood,
    TextureKind.TILES: _tiles,
    TextureKind.CARPET: _carpet,
    TextureKind.PLASTER: _plaster,
    TextureKind.STRIPES: _stripes,
    TextureKind.BRICK: _brick,
    TextureKind.FABRIC: _fabric,
}


def make_texture(kind: TextureKind, rng: np.random.Generator, size: int = 128) -> np.ndarray:
    """A (size, size, 3) uint8 tiling texture of `kind`, drawn from `rng`."""
    if size < 16 or size & (size - 1):
        raise ValueError(f"size must be a power of two >= 16, got {size}")
    img = _GENERATORS[kind](rng, size)
    return np.clip(np.round(img * 255.0), 0, 255).astype(np.uint8)
