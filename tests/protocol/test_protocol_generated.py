"""The committed generated files (C codec, reference page) equal what the DBC gives."""

from __future__ import annotations

import pytest

from firmware_protocol import Protocol, cgen, docgen
from firmware_protocol.generate import DOC_PATH

REGEN = "regenerate with `python -m firmware_protocol.generate`"


def test_doc_matches_dbc(proto: Protocol) -> None:
    assert DOC_PATH.read_text() == docgen.render(proto), REGEN


def test_protocol_header_matches_dbc(proto: Protocol) -> None:
    path = cgen.C_DIR / "walker_protocol.h"
    assert path.read_text() == cgen.protocol_header(proto), REGEN


def test_cantools_c_source_matches_dbc(proto: Protocol) -> None:
    committed = {name: (cgen.C_DIR / name).read_text() for name in ("walker.h", "walker.c")}
    made_by = cgen.cantools_version_of(committed["walker.h"])
    if made_by != cgen.installed_cantools():
        pytest.skip(
            f"committed C made by cantools {made_by}, installed {cgen.installed_cantools()}: "
            "text comparison skipped (the C vector test still checks the layouts); " + REGEN
        )
    assert committed == cgen.cantools_sources(proto.path), REGEN


def test_drift_is_detected(proto: Protocol, tmp_path) -> None:
    dbc = tmp_path / "walker.dbc"
    dbc.write_text(proto.path.read_text().replace("(0.01,0) [-200|200]", "(0.02,0) [-200|200]"))
    assert cgen.cantools_sources(dbc) != cgen.cantools_sources(proto.path)
    assert docgen.render(Protocol(dbc)) != docgen.render(proto)
