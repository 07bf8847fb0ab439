"""The Examples sections of the public entry points run and print what they say."""

from __future__ import annotations

import doctest
import importlib

import pytest


@pytest.mark.parametrize("module, name", [("rewrite.audio.segmenter", "segment"), ("rewrite.subject.build", "build")])
def test_the_example_runs(module, name):
    function = getattr(importlib.import_module(module), name)
    (test,) = doctest.DocTestFinder().find(function, name, globs={})
    assert test.examples, f"{module}.{name} has no example"
    runner = doctest.DocTestRunner()
    runner.run(test)
    assert runner.summarize(verbose=False).failed == 0
