"""Fit the coefficients of catamap.maps.distance_map's branch-free atan.

    python scripts/atan_coefficients.py [N_COEFFICIENTS]

atan(t) = t + t z Q(z) with z = t^2 on 0 <= t <= tan(pi/8), the range that
``atan2_flat`` reduces to.  Q is fitted by least squares on the error
relative to atan (weight z), at 400 Chebyshev nodes in 50-digit arithmetic
(mpmath, a development tool, not a dependency of catamap), then rounded to
float64.  Prints the coefficients and the float64 Horner evaluation's error
in ulp of atan over 20 000 points.
"""

import sys

import mpmath as mp
import numpy as np

mp.mp.dps = 50
Z_MAX = mp.tan(mp.pi / 8) ** 2


def q_exact(z):
    t = mp.sqrt(z)
    return (mp.atan(t) / t - 1) / z


def fit(n: int, nodes: int = 400) -> list[float]:
    zs = [Z_MAX * (1 - mp.cos(mp.pi * (k + 0.5) / nodes)) / 2 for k in range(nodes)]
    a = mp.matrix(nodes, n)
    b = mp.matrix(nodes, 1)
    for r, z in enumerate(zs):
        for c in range(n):
            a[r, c] = z ** (c + 1)
        b[r] = z * q_exact(z)
    q, r = mp.qr(a)
    coef = mp.lu_solve(r[:n, :n], (q.T * b)[:n, :])
    return [float(coef[i]) for i in range(n)]


def ulp_error(coef: list[float]) -> tuple[float, float]:
    t = np.linspace(0.0, float(mp.tan(mp.pi / 8)), 20001)[1:]
    truth = np.array([float(mp.atan(mp.mpf(float(v)))) for v in t])
    z = t * t
    q = coef[-1]
    for c in coef[-2::-1]:
        q = q * z + c
    err = np.abs(t + t * z * q - truth) / np.spacing(truth)
    return float(err.max()), float(err.mean())


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 11
    coef = fit(n)
    print("_ATAN_Q =", tuple(coef))
    worst, mean = ulp_error(coef)
    print(f"max / mean error: {worst:.2f} / {mean:.4f} ulp")
