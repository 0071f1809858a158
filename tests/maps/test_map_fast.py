"""The map's branch-free helpers: the vectorisable atan2 is libm's to a few
ulp (the same float32 azimuths), in every quadrant and on the axes."""

import numba as nb
import numpy as np

from catamap.maps.distance_map import atan2_flat
from catamap.util.jit import jit


@jit
def _atan2_all(y, x, out):
    for i in nb.prange(y.size):
        out[i] = atan2_flat(y[i], x[i])


def test_atan2_flat_is_libm_within_3_ulp():
    rng = np.random.default_rng(0)
    y = rng.normal(size=200_000) * 3000.0
    x = rng.normal(size=200_000) * 3000.0
    y[:1000] = x[:1000] * np.tan(np.pi / 8) * (1 + 1e-12 * rng.normal(size=1000))   # the reduction's seam
    y[1000:2000] = x[1000:2000] * (1 + 1e-12 * rng.normal(size=1000))               # |y| = |x|
    y[2000:2004] = [0.0, -0.0, 0.0, -0.0]
    x[2000:2004] = [1.0, 1.0, -1.0, -1.0]
    x[2004:2006], y[2004:2006] = 0.0, [5.0, -5.0]
    out = np.empty_like(x)
    _atan2_all(y, x, out)
    ref = np.arctan2(y, x)
    assert (np.abs(out - ref) <= 3 * np.spacing(np.abs(ref))).all()
    np.testing.assert_array_equal(np.signbit(out[2000:2006]), np.signbit(ref[2000:2006]))
    assert (out.astype(np.float32) == ref.astype(np.float32)).mean() > 0.99999
