"""Every ``Examples`` section in the package runs, as a doctest, and holds."""

from __future__ import annotations

import doctest
import importlib
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "plumecosim"
MODULES = sorted(
    ".".join(p.relative_to(PACKAGE.parent).with_suffix("").parts).removesuffix(".__init__")
    for p in PACKAGE.rglob("*.py")
    if p.name != "__main__.py"
)


def _doctests(module_name: str) -> list[doctest.DocTest]:
    module = importlib.import_module(module_name)
    return [t for t in doctest.DocTestFinder().find(module, module_name) if t.examples]


@pytest.mark.parametrize("module_name", MODULES)
def test_examples_hold(module_name: str) -> None:
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    for test in _doctests(module_name):
        runner.run(test)
    assert runner.failures == 0, (
        f"{module_name}: {runner.failures} failing example(s) (run with -s to see them)"
    )


def test_every_examples_section_has_examples() -> None:
    """A docstring with an ``Examples`` heading must hold ``>>>`` lines (so it is run above)."""
    empty = []
    for name in MODULES:
        module = importlib.import_module(name)
        for test in doctest.DocTestFinder().find(module, name):
            if test.docstring and "Examples\n" in test.docstring and not test.examples:
                empty.append(test.name)
    assert empty == []


def test_the_package_has_examples() -> None:
    assert sum(len(_doctests(name)) for name in MODULES) >= 13
