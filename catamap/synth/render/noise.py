"""Seeded value noise: smooth random fields on a 256 x 256 lattice, the
texture of the carpet, the walls and every other surface of a scene."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from catamap.util.jit import jit, pjit, prange


class ValueNoise:
    """Seeded value noise: smooth random fields on a 256 x 256 lattice.

    Parameters
    ----------
    rng : numpy.random.Generator
        Draws the lattice values (the scene's seed makes them repeatable).
    layers : int
        Independent lattices; a surface picks one by ``layer``.
    """

    def __init__(self, rng: np.random.Generator, layers: int = 8):
        self.tab = rng.uniform(-1.0, 1.0, size=(layers, 256, 256))

    def __call__(self, x: np.ndarray, y: np.ndarray, cell: float, layer: int = 0) -> np.ndarray:
        """Smooth noise in [-1, 1] at points (x, y), broadcast together.

        Parameters
        ----------
        x, y : array_like
            Coordinates, in the units of ``cell`` (mm or px).
        cell : float
            Lattice spacing.
        layer : int
            Which lattice.

        Returns
        -------
        ndarray of the broadcast shape, float64
        """
        shape, xf, yf = _flat(x, y)
        out = np.empty(xf.size)
        _value_noise_kernel(xf, yf, 1.0 / cell, self.tab[layer], out)
        return out.reshape(shape)

    def octaves(self, x: np.ndarray, y: np.ndarray, cells: Sequence[float], weights: Sequence[float],
                layers: Sequence[int]) -> np.ndarray:
        """A weighted sum of noise fields (one pass over the points).

        Parameters
        ----------
        x, y : array_like
            Coordinates, broadcast together.
        cells, weights, layers : sequences of the same length
            Lattice spacing, weight and lattice of each octave.

        Returns
        -------
        ndarray of the broadcast shape, float64
        """
        shape, xf, yf = _flat(x, y)
        out = np.zeros(xf.size)
        _octaves_kernel(xf, yf, 1.0 / np.asarray(cells, np.float64), np.asarray(weights, np.float64),
                        np.ascontiguousarray(self.tab[list(layers)]), out)
        return out.reshape(shape)


def _flat(x, y):
    """Broadcast shape and contiguous flat float64 copies of x and y."""
    x, y = np.broadcast_arrays(np.asarray(x, np.float64), np.asarray(y, np.float64))
    return x.shape, np.ascontiguousarray(x).ravel(), np.ascontiguousarray(y).ravel()


@jit(inline="always")
def _noise_at(x, y, inv_cell, tab):
    fx = x * inv_cell
    fy = y * inv_cell
    ix = math.floor(fx)
    iy = math.floor(fy)
    tx = fx - ix
    ty = fy - iy
    tx = tx * tx * (3.0 - 2.0 * tx)
    ty = ty * ty * (3.0 - 2.0 * ty)
    i0 = int(ix) & 255
    j0 = int(iy) & 255
    i1 = (i0 + 1) & 255
    j1 = (j0 + 1) & 255
    a = tab[j0, i0] + (tab[j0, i1] - tab[j0, i0]) * tx
    b = tab[j1, i0] + (tab[j1, i1] - tab[j1, i0]) * tx
    return a + (b - a) * ty


@pjit
def _octaves_kernel(x, y, inv_cells, weights, tabs, out):
    for i in prange(x.size):
        acc = 0.0
        for k in range(inv_cells.size):
            acc += weights[k] * _noise_at(x[i], y[i], inv_cells[k], tabs[k])
        out[i] = acc


def _value_noise_loop(x, y, inv_cell, tab, out):
    for i in prange(x.size):
        out[i] = _noise_at(x[i], y[i], inv_cell, tab)


# parallel for big arrays, serial for small ones (thread start-up dominates there)
_value_noise_par = pjit(_value_noise_loop)
_value_noise_ser = jit(_value_noise_loop)


def _value_noise_kernel(x, y, inv_cell, tab, out):
    (_value_noise_par if x.size > 200_000 else _value_noise_ser)(x, y, inv_cell, tab, out)

