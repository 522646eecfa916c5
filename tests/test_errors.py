"""Every error walkerd raises for bad input derives from the one base, and the tree in
walkerd/errors.py names each of them."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import walkerd
from walkerd import errors
from walkerd.errors import WalkerdError


def _exception_classes() -> dict[str, type[BaseException]]:
    found: dict[str, type[BaseException]] = {}
    for info in pkgutil.walk_packages(walkerd.__path__, "walkerd."):
        if info.name.endswith("__main__"):
            continue
        mod = importlib.import_module(info.name)
        for name, obj in inspect.getmembers(mod, inspect.isclass):
            if issubclass(obj, BaseException) and obj.__module__ == info.name:
                found[f"{info.name}.{name}"] = obj
    return found


def test_every_walkerd_exception_derives_from_walkerd_error() -> None:
    classes = _exception_classes()
    assert len(classes) >= 9, sorted(classes)  # the tree has nine below the base
    # (a stop, a KeyboardInterrupt as Ctrl-C's is, is no error: named in the docstring too)
    stray = [
        name
        for name, cls in classes.items()
        if not issubclass(cls, WalkerdError | KeyboardInterrupt)
    ]
    assert not stray, f"exceptions outside the WalkerdError tree: {stray}"


def test_the_tree_in_the_docstring_names_every_exception() -> None:
    doc = errors.__doc__ or ""
    missing = [
        name
        for name, cls in _exception_classes().items()
        if cls is not WalkerdError and f"{cls.__name__} " not in doc
    ]
    assert not missing, f"not in walkerd/errors.py's tree: {missing}"
