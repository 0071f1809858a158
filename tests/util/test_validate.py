"""The shared value validator: what each kind accepts, and the messages."""

import math

import pytest

from catamap.util.validate import Spec, check_value


class _Err(ValueError):
    def __init__(self, source, key, message):
        super().__init__(f"{source}: {key}: {message}")


def _check(value, spec):
    return check_value("f.yaml", "a.b", value, spec, _Err)


def test_numbers_are_normalised():
    assert _check(3, Spec("float")) == 3.0 and isinstance(_check(3, Spec("float")), float)
    assert _check(4.0, Spec("int")) == 4 and isinstance(_check(4.0, Spec("int")), int)
    assert _check([1, 2], Spec("float", 2)) == (1.0, 2.0)
    assert _check(True, Spec("bool")) is True
    assert _check("x", Spec("str")) == "x"


@pytest.mark.parametrize("value, spec, message", [
    (True, Spec("float"), "expected a number, got True"),
    ("1", Spec("float"), "expected a number, got '1'"),
    (1.5, Spec("int"), "expected a whole number, got 1.5"),
    (math.inf, Spec("float"), "expected a finite number, got inf"),
    (0, Spec("float", None, 0.0, 1.0, False, True), "expected a value > 0.0, got 0.0"),
    (2, Spec("float", None, 0.0, 1.0), "expected a value <= 1.0, got 2.0"),
    ([1.0], Spec("float", 2), "expected a list of 2 float values, got [1.0]"),
    ([1.0, 9.0], Spec("float", 2, 0.0, 5.0), "a.b[1]: expected a value <= 5.0, got 9.0"),
    (1, Spec("bool"), "expected true or false, got 1"),
    (1, Spec("str"), "expected a string, got 1"),
    ("1", Spec("finite"), "expected a finite number, got '1'"),
    (math.nan, Spec("finite"), "expected a finite number, got nan"),
    (0, Spec("finite", lo=0, lo_inclusive=False), "expected a value > 0, got 0"),
    (-1, Spec("finite", lo=0), "expected a value >= 0, got -1"),
    (2, Spec("finite", lo=0, hi=1), "expected a value from 0 to 1, got 2"),
    (1.0, Spec("whole", lo=0), "expected a whole number >= 0, got 1.0"),
    (-2, Spec("whole", lo=0), "expected a whole number >= 0, got -2"),
])
def test_messages(value, spec, message):
    with pytest.raises(_Err) as ei:
        _check(value, spec)
    assert str(ei.value).startswith("f.yaml: a.b")
    assert str(ei.value).endswith(message)
