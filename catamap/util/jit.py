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


from contextlib import contextmanager  # noqa: E402

# Below this many points a parallel kernel is slower than one thread: the
# start-up of the thread team costs ~0.1 ms on an idle machine and several
# milliseconds when the cores are busy (measured on this 2-core machine).
SERIAL_BELOW = 40_000


@contextmanager
def threads_for(n_items: int):
    """Run the compiled kernels inside on one thread when ``n_items`` is
    small (fitting loops call the trace thousands of times on a few
    thousand points), on all threads otherwise."""
    old = nb.get_num_threads()
    want = 1 if n_items < SERIAL_BELOW else old
    if want != old:
        nb.set_num_threads(want)
    try:
        yield
    finally:
        if want != old:
            nb.set_num_threads(old)
