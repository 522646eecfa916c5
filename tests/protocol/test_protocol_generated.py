"""The committed generated files (C codec, Python value tables, reference page) equal what the
DBC gives."""

from __future__ import annotations

import pytest

from firmware_protocol import Protocol, ProtocolError, cgen, docgen, generate
from firmware_protocol.generate import DOC_PATH, VALUES_PATH

REGEN = "regenerate with `python -m firmware_protocol.generate`"


def test_doc_matches_dbc(proto: Protocol) -> None:
    assert DOC_PATH.read_text() == docgen.render(proto), REGEN


def test_values_match_dbc(proto: Protocol) -> None:
    assert VALUES_PATH.read_text() == generate.values_source(proto), REGEN


def test_values_drift_is_detected(proto: Protocol, tmp_path) -> None:
    """A new label changes the generated enums; a VAL_ table no enum names, or tables of one
    enum that disagree, stop the generator."""
    text = proto.path.read_text()
    dbc = tmp_path / "walker.dbc"
    dbc.write_text(text.replace('4 "INTERNAL_FAULT" ;', '4 "INTERNAL_FAULT" 5 "NEW_REASON" ;'))
    assert 'NEW_REASON = "NEW_REASON", 5' in generate.values_source(Protocol(dbc))
    dbc.write_text(
        text.replace("VAL_ 1793 node_id 1", 'VAL_ 1793 e2e_counter 0 "ZERO" ;\nVAL_ 1793 node_id 1')
    )
    with pytest.raises(ProtocolError, match="without a Python name"):
        generate.values_source(Protocol(dbc))
    dbc.write_text(
        text.replace('VAL_ 304 mode 0 "RELEASE" 1 "GUIDE"', 'VAL_ 304 mode 0 "RELEASE" 1 "GUIDING"')
    )
    with pytest.raises(ProtocolError, match="disagrees"):
        generate.values_source(Protocol(dbc))


def test_protocol_header_matches_dbc(proto: Protocol) -> None:
    path = cgen.C_DIR / "walker_protocol.h"
    assert path.read_text() == cgen.protocol_header(proto), REGEN


@pytest.mark.slow  # cantools generates the C sources again (a second or more)
def test_cantools_c_source_matches_dbc(proto: Protocol) -> None:
    committed = {name: (cgen.C_DIR / name).read_text() for name in ("walker.h", "walker.c")}
    made_by = cgen.cantools_version_of(committed["walker.h"])
    if made_by != cgen.installed_cantools():
        pytest.skip(
            f"committed C made by cantools {made_by}, installed {cgen.installed_cantools()}: "
            "text comparison skipped (the C vector test still checks the layouts); " + REGEN
        )
    assert committed == cgen.cantools_sources(proto.path), REGEN


@pytest.mark.slow  # cantools generates the C sources twice
def test_drift_is_detected(proto: Protocol, tmp_path) -> None:
    dbc = tmp_path / "walker.dbc"
    dbc.write_text(proto.path.read_text().replace("(0.01,0) [-200|200]", "(0.02,0) [-200|200]"))
    assert cgen.cantools_sources(dbc) != cgen.cantools_sources(proto.path)
    assert docgen.render(Protocol(dbc)) != docgen.render(proto)
