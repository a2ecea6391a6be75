"""What a report or an error message shows of a value stays bounded, whatever the value."""

import time

from omnisynth.core.reporting import shown


def test_shown_cuts_long_text_and_huge_integers_without_building_them():
    assert shown(870.6) == "870.6" and shown("abc") == "'abc'"
    assert len(shown("x" * 10**6)) == 60 and shown("x" * 10**6).count("...") == 1
    assert shown(10**400) == "1.00e+400" and shown(-3 * 10**5000) == "-3.00e+5000"
    start = time.perf_counter()  # str() of it would refuse (4300 digits) or take seconds
    assert shown(7 * 10**(10**6)) == "7.00e+1000000"
    assert time.perf_counter() - start < 0.5  # generous: the bound is on work, ~1 ms here


def test_shown_of_an_aliased_structure_is_bounded_in_work():
    """A YAML alias bomb: ten references to one list, nested 40 deep (10**40 leaves)."""
    value: list = [1]
    for _ in range(40):
        value = [value] * 10
    start = time.perf_counter()
    text = shown(value)
    assert len(text) <= 60 and time.perf_counter() - start < 0.5


def test_shown_survives_a_repr_that_raises():
    class Hostile:
        def __repr__(self) -> str:
            raise RuntimeError("no")

    assert shown(Hostile()).startswith("<Hostile")
