"""The numeric command-line options, validated in one place: an argparse
``type=`` for each kind, built on :func:`catamap.util.validate.check_value`
so that an option's message reads like the calibration file's
(``argument --max-range-mm: expected a value > 0.0, got nan``).

Every bound is in :data:`OPTIONS`, by option name; commands ask for
``type=option("--robot-radius-mm")``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from catamap.util.limits import MAX_CIRCLES, MAX_RINGS, MAX_SUPERSAMPLE
from catamap.util.validate import Spec, check_value

# Why these bounds: each is a physical size a robot or a board can have
# (mm), with room; past them the option is a typo (a unit, a digit).
OPTIONS: dict[str, Spec] = {
    "--robot-radius-mm": Spec("float", None, 0.0, 5000.0, True, True),
    "--mm-per-px": Spec("float", None, 0.0, 1000.0, False, True),
    "--extent-mm": Spec("float", None, 0.0, 200000.0, False, True),
    "--spacing-mm": Spec("float", None, 0.0, 100000.0, True, True),
    "--max-range-mm": Spec("float", None, 0.0, 1e6, False, True),
    "--seed": Spec("int", None, 0, 2 ** 32 - 1, True, True),
    "--render-supersample": Spec("int", None, 1, MAX_SUPERSAMPLE, True, True),
    "--board-supersample": Spec("int", None, 1, 16, True, True),
    "--noise-scale": Spec("float", None, 0.0, 100.0, True, True),
    "--noise": Spec("float", None, 0.0, 255.0, True, True),
    "--blur": Spec("float", None, 0.0, 50.0, True, True),
    "--square-mm": Spec("float", None, 0.01, 1000.0, True, True),
    "--rim-radius-mm": Spec("float", None, 0.1, 1000.0, True, True),
    "--count": Spec("int", None, 1, 200, True, True),
    "--max-edge-px": Spec("float", None, 0.0, 100.0, False, True),
    "--top-below-pinhole-mm": Spec("float", None, 0.0, 10000.0, False, True),
    "--body-radius-mm": Spec("float", None, 0.0, 5000.0, False, True),
    "--center-offset-mm": Spec("float", None, -500.0, 500.0, True, True),
    "--line-width-mm": Spec("float", None, 0.0, 2000.0, False, True),
    "--thickness": Spec("int", None, 1, 20, True, True),
    "--port": Spec("int", None, 0, 65535, True, True),
    # angles in degrees: a turn either way is the most that means anything
    "--front-deg": Spec("float", None, -360.0, 360.0, True, True),
    "--heading-deg": Spec("float", None, -360.0, 360.0, True, True),
    # one radius of --radii-mm and --circles-mm
    "--radii-mm": Spec("float", None, 0.0, 50000.0, False, True),
    "--circles-mm": Spec("float", None, 0.0, 50000.0, False, True),
}
LIST_LIMITS = {"--radii-mm": MAX_RINGS, "--circles-mm": MAX_CIRCLES}


def _type_error(_source: str, _key: str, message: str) -> Exception:
    return argparse.ArgumentTypeError(message)


def check_option(name: str, value: object) -> int | float:
    """Validate one value of option ``name`` against :data:`OPTIONS`.

    Parameters
    ----------
    name : str
        The option, e.g. ``"--seed"``.
    value : str, int or float
        As typed (a string) or already parsed.

    Returns
    -------
    int or float, within the option's bounds

    Raises
    ------
    argparse.ArgumentTypeError
        With the calibration file's message style.
    """
    spec = OPTIONS[name]
    if isinstance(value, str):
        text = value.strip()
        try:
            value = int(text) if spec.kind == "int" else float(text)
        except ValueError:
            word = "a whole number" if spec.kind == "int" else "a number"
            raise argparse.ArgumentTypeError(f"expected {word}, got {text!r}") from None
    return check_value("", name, value, spec, _type_error)


def option(name: str) -> Callable[[str], int | float]:
    """The argparse ``type=`` of option ``name`` (see :func:`check_option`)."""

    def parse(text: str) -> int | float:
        return check_option(name, text)

    parse.__name__ = name.lstrip("-").replace("-", "_")
    return parse


def number_list(name: str, text: str, allow_empty: bool = True) -> list[float]:
    """A comma-separated list of option ``name``'s numbers, at most
    :data:`LIST_LIMITS` of them.

    Parameters
    ----------
    name : str
        The option (its bounds are those of one element).
    text : str
        As typed, e.g. ``"1000,2000"``.
    allow_empty : bool
        Whether ``""`` (no values) is allowed.

    Returns
    -------
    list of float
    """
    parts = [s for s in str(text).split(",") if s.strip()]
    limit = LIST_LIMITS[name]
    if len(parts) > limit:
        raise argparse.ArgumentTypeError(f"expected at most {limit} comma-separated values, got {len(parts)}")
    if not parts and not allow_empty:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}")
    return [float(check_option(name, p)) for p in parts]


def option_list(name: str, allow_empty: bool = True) -> Callable[[str], list[float]]:
    """The argparse ``type=`` of a comma-separated list (see :func:`number_list`)."""

    def parse(text: str) -> list[float]:
        return number_list(name, text, allow_empty)

    parse.__name__ = name.lstrip("-").replace("-", "_")
    return parse
