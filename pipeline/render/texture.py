"""Procedural textures, evaluated at surface coordinates in metres.

Everything here is a pure function of the coordinates and a seed (hashing, not a stateful
random generator), so a texel has the same value whichever pixel, sample or view asks for it.
Colours are linear RGB in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.common.colour import srgb_to_linear

_M1 = np.uint64(0x9E3779B97F4A7C15)
_M2 = np.uint64(0xC2B2AE3D27D4EB4F)
_M3 = np.uint64(0x165667B19E3779F9)
_F1 = np.uint64(0xFF51AFD7ED558CCD)
_F2 = np.uint64(0xC4CEB9FE1A85EC53)


def hash01(i, j, seed: int, channel: int = 0) -> np.ndarray:
    """Uniform values in [0, 1) from integer lattice coordinates (a 64-bit finaliser hash)."""
    i = np.asarray(i, dtype=np.int64).view(np.uint64)
    j = np.asarray(j, dtype=np.int64).view(np.uint64)
    s = np.uint64((seed * 1_000_003 + channel * 7919) & 0xFFFFFFFFFFFFFFFF)
    with np.errstate(over="ignore"):
        h = i * _M1 ^ j * _M2 ^ s * _M3
        h ^= h >> np.uint64(33)
        h *= _F1
        h ^= h >> np.uint64(33)
        h *= _F2
        h ^= h >> np.uint64(33)
    return (h >> np.uint64(11)).astype(np.float64) / float(2**53)


def _lattice_box(i: np.ndarray, j: np.ndarray, pad: int):
    """The box of lattice points spanning ``i`` and ``j`` (integer arrays of one shape) widened by
    ``pad`` at the high ends: its low corner, its size and each ``(i, j)``'s index in it,
    flattened; ``None`` when the box has more points than ``i`` has elements (far floor seen near
    the horizon), where hashing each point is cheaper."""
    if i.size == 0 or j.size == 0:
        return None
    i_lo, j_lo = int(i.min()), int(j.min())
    ni, nj = int(i.max()) - i_lo + 1 + pad, int(j.max()) - j_lo + 1 + pad
    if ni * nj > i.size or max(i_lo + ni, j_lo + nj) > np.iinfo(np.int64).max:
        return None
    return (i_lo, j_lo), (ni, nj), (i - i_lo) * nj + (j - j_lo)


def _box_hashes(box, seed: int, channel: int) -> np.ndarray:
    """:func:`hash01` at every point of a :func:`_lattice_box` box, flattened."""
    (i_lo, j_lo), (ni, nj), _ = box
    return hash01(np.arange(i_lo, i_lo + ni)[:, None], np.arange(j_lo, j_lo + nj)[None, :], seed, channel).ravel()


def _lattice_table(i: np.ndarray, j: np.ndarray, pad: int, seed: int, channel: int):
    """:func:`hash01` at every lattice point of :func:`_lattice_box`'s box, flattened, with each
    ``(i, j)``'s index in it and the box's row length; ``None`` where the box is refused. The
    values are the hashes themselves: a texel is the same whichever way it is found."""
    box = _lattice_box(i, j, pad)
    if box is None:
        return None
    return _box_hashes(box, seed, channel), box[2], box[1][1]


def lattice_hashes(i, j, seed: int, channels) -> list[np.ndarray]:
    """:func:`hash01` of integer arrays ``i``, ``j`` (broadcast together) for each of ``channels``,
    hashing each lattice point of their span once where that is cheaper (a few floor tiles under
    many samples); the span and each point's place in it are found once for all the channels."""
    i, j = np.broadcast_arrays(np.asarray(i, dtype=np.int64), np.asarray(j, dtype=np.int64))
    box = _lattice_box(i, j, 0)
    if box is None:
        return [hash01(i, j, seed, c) for c in channels]
    return [_box_hashes(box, seed, c)[box[2]] for c in channels]


def lattice_hash01(i, j, seed: int, channel: int = 0) -> np.ndarray:
    """:func:`hash01` of integer arrays ``i``, ``j`` (broadcast together), by
    :func:`lattice_hashes`."""
    return lattice_hashes(i, j, seed, (channel,))[0]


def value_noise(u: np.ndarray, v: np.ndarray, scale: float, seed: int, channel: int = 0) -> np.ndarray:
    """Smooth lattice noise in [0, 1) with feature size ``scale`` (same units as ``u``, ``v``):
    the hashes of the four lattice points around ``(u, v) / scale``, interpolated with the
    smoothstep ``f^2 (3 - 2 f)`` of the fractions. Computed in place, in the formula's own order
    of operations (the same values as writing it out; about a third fewer passes over memory)."""
    x = np.divide(u, scale)
    y = np.divide(v, scale)
    i0 = np.floor(x)
    j0 = np.floor(y)
    fx = _smoothstep(np.subtract(x, i0, out=x))
    fy = _smoothstep(np.subtract(y, j0, out=y))
    i0 = i0.astype(np.int64)
    j0 = j0.astype(np.int64)
    found = _lattice_table(i0, j0, 1, seed, channel)
    if found is None:
        a = hash01(i0, j0, seed, channel)
        b = hash01(i0 + 1, j0, seed, channel)
        c = hash01(i0, j0 + 1, seed, channel)
        d = hash01(i0 + 1, j0 + 1, seed, channel)
    else:  # the same hashes, each lattice point's once
        table, idx, nj = found
        a = table[idx]
        c = table[np.add(idx, 1, out=idx)]
        d = table[np.add(idx, nj, out=idx)]
        b = table[np.subtract(idx, 1, out=idx)]
    # (a (1 - fx) + b fx) (1 - fy) + (c (1 - fx) + d fx) fy
    gx = np.subtract(1.0, fx)
    a *= gx
    b *= fx
    a += b
    c *= gx
    d *= fx
    c += d
    c *= fy
    a *= np.subtract(1.0, fy)
    a += c
    return a


def _smoothstep(f: np.ndarray) -> np.ndarray:
    """``f * f * (3 - 2 * f)``, evaluated in that order, overwriting ``f``."""
    g = f * f
    f *= 2.0
    np.subtract(3.0, f, out=f)
    f *= g
    return f


@dataclass(frozen=True)
class TileFloor:
    """Square floor tiles with grout lines, per-tile colour and a mottled glaze.

    Tile ``(i, j)`` covers ``[i s, (i + 1) s) x [j s, (j + 1) s)`` in world metres, ``s`` =
    ``tile_size_m``; grout of width ``grout_m`` is centred on the tile edges. Colours are given in
    sRGB (as a person would pick them) and converted to linear.
    """

    tile_size_m: float = 0.31
    grout_m: float = 0.006
    base_srgb: tuple[float, float, float] = (0.78, 0.72, 0.62)
    grout_srgb: tuple[float, float, float] = (0.40, 0.39, 0.37)
    tile_variation: float = 0.10
    mottle: float = 0.12
    mottle_scale_m: float = 0.02
    seed: int = 0

    def albedo(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        s = self.tile_size_m
        i = np.floor(u / s)
        j = np.floor(v / s)
        ii = i.astype(np.int64)
        jj = j.astype(np.int64)
        # the distance to the nearest tile edge, min(fu, s - fu, fv, s - fv) with fu = u - i s
        fu = u - np.multiply(i, s, out=i)
        fv = v - np.multiply(j, s, out=j)
        edge = np.minimum(fu, np.subtract(s, fu, out=i), out=i)
        np.minimum(edge, fv, out=edge)
        np.minimum(edge, np.subtract(s, fv, out=fv), out=edge)
        base = srgb_to_linear(self.base_srgb)
        *tints, lum = lattice_hashes(ii, jj, self.seed, (0, 1, 2, 3))
        lum = 1 + self.tile_variation * (2 * lum - 1)
        fine = value_noise(u, v, self.mottle_scale_m, self.seed, 11)
        fine += 0.5 * value_noise(u, v, self.mottle_scale_m / 2.7, self.seed, 12)
        # 1 + mottle (fine / 1.5 - 0.5), the glaze's factor on each channel
        fine /= 1.5
        fine -= 0.5
        fine *= self.mottle
        fine += 1
        tile = np.empty(u.shape + (3,))
        for c in range(3):
            # base lum tint (1 + mottle ...), in that order
            tint = tints[c]
            tint *= 2
            tint -= 1
            tint *= 0.25 * self.tile_variation
            tint += 1
            tint *= base[c] * lum
            tint *= fine
            tile[..., c] = tint
        in_grout = edge < self.grout_m / 2  # a few percent of the floor: its noise only there
        noise = value_noise(u[in_grout], v[in_grout], 0.004, self.seed, 13)
        tile[in_grout] = srgb_to_linear(self.grout_srgb) * (1 + 0.3 * (noise - 0.5))[..., None]
        return tile
