"""The shared input checks: one message form, the caller's exception class, no silent coercion."""
import math

import numpy as np
import pytest

from flexarm_ocp.core import validation as v
from flexarm_ocp.core.errors import ArmConfigError, FlexarmError, ModelInputError
from flexarm_ocp.planning import PlanInputError


@pytest.mark.parametrize("check, value, allowed", [
    (v.positive, 0, "must be a finite number > 0"),
    (v.positive, -1.5, "must be a finite number > 0"),
    (v.positive, math.nan, "must be a finite number > 0"),
    (v.positive, math.inf, "must be a finite number > 0"),
    (v.positive, True, "must be a finite number > 0"),
    (v.positive, "1", "must be a finite number > 0"),
    (v.nonnegative, -1e-300, "must be a finite number >= 0"),
    (v.nonnegative, math.nan, "must be a finite number >= 0"),
])
def test_number_checks_say_what_is_allowed(check, value, allowed):
    with pytest.raises(ModelInputError) as exc:
        check(value, "rtol")
    assert str(exc.value) == f"rtol = {value!r} is not allowed: {allowed}"


def test_numbers_that_pass_come_back_as_float():
    assert v.positive(3, "t") == 3.0 and type(v.positive(3, "t")) is float
    assert v.nonnegative(0, "t") == 0.0
    assert v.integer(np.int64(4), "n", 1) == 4 and type(v.integer(np.int64(4), "n", 1)) is int


@pytest.mark.parametrize("value, lo, hi, allowed", [
    (0, 1, None, "must be an integer >= 1"), (2.0, 1, None, "must be an integer >= 1"),
    (True, 0, None, "must be an integer >= 0"), (9, 1, 5, "must be an integer in [1, 5]")])
def test_integer_check(value, lo, hi, allowed):
    with pytest.raises(ModelInputError, match=r"^degree = .* is not allowed: " + allowed
                       .replace("[", r"\[").replace("]", r"\]") + "$"):
        v.integer(value, "degree", lo, hi)


def test_vector_counts_broadcasts_and_refuses_nan():
    assert v.vector(2.0, 3, "goal").tolist() == [2.0, 2.0, 2.0]
    with pytest.raises(ModelInputError, match=r"^angles has 1 values; the model needs 3$"):
        v.vector(2.0, 3, "angles", broadcast=False)
    with pytest.raises(PlanInputError, match=r"^goal has 2 values; the arm has 3 joints$"):
        v.vector([1, 2], 3, "goal", needs="the arm has {n} joints", error=PlanInputError)
    with pytest.raises(ModelInputError, match="values must be finite"):
        v.vector([1, math.inf], 2, "x0")
    assert v.vector([1, math.inf], 2, "limit", allow_inf=True)[1] == math.inf
    with pytest.raises(ModelInputError, match="must not be NaN"):
        v.vector([1, math.nan], 2, "limit", allow_inf=True)
    with pytest.raises(ModelInputError, match=r"^x = 'abc' is not allowed: must be numbers$"):
        v.vector("abc", 2, "x")


def test_one_of_and_callables():
    assert v.one_of("zoh", "hold", ("zoh", "linear")) == "zoh"
    with pytest.raises(ModelInputError, match=r"^hold = 'cubic' is not allowed: use one of zoh, "
                                              r"linear$"):
        v.one_of("cubic", "hold", ("zoh", "linear"))
    with pytest.raises(ModelInputError, match="unhashable|use one of"):
        v.one_of([1], "method", ("a",))
    assert v.callable_or_none(None, "controller", "controller(t, x)") is None
    with pytest.raises(ArmConfigError, match="must be callable as controller"):
        v.callable_or_none(3, "controller", "controller(t, x)", error=ArmConfigError)


def test_messages_are_one_line_and_errors_are_flexarm_errors():
    err = v.not_allowed("a\n   b", "x" * 500, "reason\n  on two lines")
    assert "\n" not in str(err) and len(str(err)) < 200
    assert isinstance(err, FlexarmError)
