"""The files walkerd ships beside its code, found with :mod:`importlib.resources`.

Package data of the wheel (``walkerd/data/``; in a checkout, symbolic links to the top-level
folders, so the tree keeps its layout and an editable install reads them in place):

- ``scenarios/``: the walker-sim scenarios (``s-shape.yaml``, the suites ``realistic/``,
  ``faults/``, ``slope/``);
- ``config/walkerd.yaml``: the default configuration (``/etc/walkerd/walkerd.yaml`` of the
  Debian package);
- ``systemd/``: ``walkerd.service``, ``80-can0.network``, ``walkerd.sysusers``.

And the firmware's C codec, package data of ``firmware_protocol`` (``firmware_protocol/c/``).

pip always unpacks a wheel onto the file system, so every function returns a real
:class:`~pathlib.Path`; a zip import (never made by pip) is refused with an error naming it.
"""

from __future__ import annotations

from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

SCENARIOS = "scenarios"
CONFIG = "config"
SYSTEMD = "systemd"

DEFAULT_SCENARIO = "s-shape.yaml"
"""The S-shape walk of the paper's Section V (``walkerd demo``'s scenario)."""
DEFAULT_CONFIG = "walkerd.yaml"
UNIT_FILES = ("walkerd.service", "80-can0.network", "walkerd.sysusers")
"""The systemd files: the service, the CAN link (systemd-networkd), the system user."""


def _on_disk(t: Traversable) -> Path:
    if not isinstance(t, Path):
        raise RuntimeError(f"walkerd's data is not on the file system ({t!r}): install with pip")
    return t


def data_dir() -> Path:
    """``walkerd/data/``: the shipped scenarios, configuration and systemd files."""
    return _on_disk(resources.files("walkerd") / "data")


def scenarios_dir() -> Path:
    """The shipped walker-sim scenarios (a suite per sub-folder)."""
    return data_dir() / SCENARIOS


def scenario(name: str = DEFAULT_SCENARIO) -> Path:
    """A shipped scenario by its path below ``scenarios/`` (``"realistic/nominal.yaml"``)."""
    return scenarios_dir() / name


def default_config() -> Path:
    """The shipped default configuration, ``config/walkerd.yaml``."""
    return data_dir() / CONFIG / DEFAULT_CONFIG


def unit_file(name: str) -> Path:
    """A shipped systemd file, one of :data:`UNIT_FILES`."""
    if name not in UNIT_FILES:
        raise ValueError(f"no shipped systemd file {name!r} (one of {', '.join(UNIT_FILES)})")
    return data_dir() / SYSTEMD / name


def c_sources_dir() -> Path:
    """The firmware's C codec (``walker.[ch]``, ``e2e.[ch]``, ``walker_protocol.h``, the test
    vectors): ``firmware_protocol/c/``."""
    return _on_disk(resources.files("firmware_protocol") / "c")
