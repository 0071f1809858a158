"""The one place that says how catamap's compiled kernels are built.

``error_model="numpy"`` drops the per-division zero checks that Python
semantics would add (the kernels test their denominators themselves);
fastmath is limited to flags that keep NaN and infinity semantics, since the
kernels return NaN for pixels without a ground point."""

import functools
import os

FASTMATH = {"contract", "arcp", "nsz", "afn"}

# NUMBA_DISABLE_JIT set (catamap.cli.entry's small trace): numba is not even
# imported, and the kernels run as the Python they are written in, as numba
# itself would run them with its JIT off
INTERPRETED = os.environ.get("NUMBA_DISABLE_JIT", "0").strip() not in ("", "0")


def _as_python(*args, **_options):
    """A decorator that leaves the function as it is (``@jit`` and ``@jit(...)``)."""
    if len(args) == 1 and callable(args[0]):
        return args[0]
    return lambda f: f


if INTERPRETED:
    jit = pjit = _as_python
    prange = range

    def get_num_threads() -> int:
        return 1

    def set_num_threads(n: int) -> None:
        pass
else:
    import numba as nb

    jit = functools.partial(nb.njit, cache=True, error_model="numpy", fastmath=FASTMATH)
    pjit = functools.partial(nb.njit, cache=True, error_model="numpy", fastmath=FASTMATH, parallel=True)
    prange = nb.prange
    get_num_threads, set_num_threads = nb.get_num_threads, nb.set_num_threads


from contextlib import contextmanager  # noqa: E402

# Below this many points a parallel kernel is slower than one thread: the
# start-up of the thread team costs ~0.1 ms on an idle machine and several
# milliseconds when the cores are busy (measured on this 2-core machine).
SERIAL_BELOW = 40_000


@contextmanager
def threads_for(n_items: int, serial_below: int = SERIAL_BELOW):
    """Run the compiled kernels inside on one thread when ``n_items`` is
    below ``serial_below`` (fitting loops call the trace thousands of times
    on a few thousand points), on the threads set outside otherwise (one
    where a worker process shares the machine)."""
    old = get_num_threads()
    want = 1 if n_items < serial_below else old
    if want != old:
        set_num_threads(want)
    try:
        yield
    finally:
        if want != old:
            set_num_threads(old)
