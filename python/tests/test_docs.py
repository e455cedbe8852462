"""The docstrings' examples run and print what they say."""

import doctest

import fibernet


def test_the_docstring_examples_hold():
    res = doctest.testmod(fibernet, extraglobs={"fibernet": fibernet}, optionflags=doctest.ELLIPSIS)
    assert res.attempted >= 8, res
    assert res.failed == 0, res


def test_every_public_function_has_units_and_an_example():
    for name in ("run", "build", "export", "relax", "sweep", "read"):
        doc = getattr(fibernet, name).__doc__
        assert ">>>" in doc, name
    for name in ("run", "build", "relax", "sweep"):
        assert "lattice spacings" in getattr(fibernet, name).__doc__, name
