"""walkerd.resources finds the shipped files through importlib.resources; in a checkout (an
editable install) they are the top-level folders' own files, read in place."""

from __future__ import annotations

import pytest

from walkerd import resources

from .artifacts import REPO


def test_the_shipped_files_are_the_checkouts() -> None:
    assert resources.scenario().read_bytes() == (REPO / "scenarios" / "s-shape.yaml").read_bytes()
    nominal = resources.scenario("realistic/nominal.yaml")
    assert nominal.samefile(REPO / "scenarios" / "realistic" / "nominal.yaml")
    assert resources.default_config().samefile(REPO / "config" / "walkerd.yaml")
    for name in resources.UNIT_FILES:
        assert resources.unit_file(name).samefile(REPO / "systemd" / name)
    assert resources.c_sources_dir().samefile(REPO / "firmware_protocol" / "c")
    shipped = sorted(p.name for p in resources.scenarios_dir().iterdir())
    assert shipped == sorted(p.name for p in (REPO / "scenarios").iterdir())


def test_an_unknown_unit_file_is_refused() -> None:
    with pytest.raises(ValueError, match=r"walkerd\.service"):
        resources.unit_file("other.service")
