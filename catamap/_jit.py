"""The one place that says how catamap's compiled kernels are built.

``error_model="numpy"`` drops the per-division zero checks that Python
semantics would add (the kernels test their denominators themselves);
fastmath is limited to flags that keep NaN and infinity semantics, since the
kernels return NaN for pixels without a ground point."""

import functools

import numba as nb

FASTMATH = {"contract", "arcp", "nsz", "afn"}

jit = functools.partial(nb.njit, cache=True, error_model="numpy", fastmath=FASTMATH)
pjit = functools.partial(nb.njit, cache=True, error_model="numpy", fastmath=FASTMATH, parallel=True)
