"""Force tables read from CSV (:func:`walkerd.sim.force.parse_table`): whatever a logger or a
spreadsheet writes (a byte-order mark, any line ending, comments, blank lines, quoted names,
more columns, any order) reads back as the numbers written, to the bit; a bad table is one
clear line naming where it is bad."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from walkerd.sim.force import TableForce, parse_table

FINITE = st.floats(allow_nan=False, allow_infinity=False)


@st.composite
def written(draw: st.DrawFn) -> tuple[str, tuple[float, ...], tuple[float, ...]]:
    """A table written in one of the dialects the reader accepts, and its numbers."""
    ts = tuple(sorted(set(draw(st.lists(FINITE, min_size=1, max_size=30)))))
    fs = tuple(draw(st.lists(FINITE, min_size=len(ts), max_size=len(ts))))
    eol = draw(st.sampled_from(["\n", "\r\n", "\r"]))
    quote = draw(st.sampled_from(["", '"']))
    order = draw(st.sampled_from([("t", "F"), ("F", "t"), ("t", "x", "F")]))
    head = ",".join(f"{quote}{n}{quote}" for n in order)
    lines = [head + draw(st.sampled_from(["", " # s, N"]))]
    for t, f in zip(ts, fs, strict=True):
        cells = {"t": repr(t), "F": repr(f), "x": "7"}
        if draw(st.booleans()):
            lines.append(draw(st.sampled_from(["", "   ", "\t", "# a note"])))
        lines.append(", ".join(cells[n] for n in order))
    bom = draw(st.sampled_from(["", "\ufeff"]))
    lead = draw(st.sampled_from(["", "# exported by the logger" + eol, eol]))
    return bom + lead + eol.join(lines) + draw(st.sampled_from(["", eol, eol + eol])), ts, fs


@given(written())
def test_a_table_reads_back_as_written(w: tuple[str, tuple, tuple]) -> None:
    text, ts, fs = w
    assert parse_table(text) == (ts, fs)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("", "no header line"),
        ("# only a comment\n\n", "no header line"),
        ("a,b\n1,2\n", "columns t and F"),
        ("t;F\n1;2\n", "columns t and F"),
        ("t,F\n", "a header and no rows"),
        ("t,F\n0,1\n1,2,3\n", "line 3 has 3 cells"),
        ("t,F\n0,1\n1,abc\n", "line 3: t '1', F 'abc'"),
        ("t,F\n0,1\n\n1,\n", "line 4: t '1', F ''"),
        ("t,F\n0,1\n1,nan\n", "non-finite values (line 3)"),
        ("t,F\n0,1\n1,inf\n", "non-finite values (line 3)"),
        ("t,F\n0,1\n0,2\n", "increase strictly (line 3"),
        ("t,F\n1,1\n0,2\n", "increase strictly (line 3"),
    ],
)
def test_a_bad_table_is_one_line_naming_the_place(text: str, needle: str) -> None:
    with pytest.raises(ValueError) as err:
        parse_table(text)
    msg = str(err.value)
    assert needle in msg and "\n" not in msg


def test_from_csv_reads_an_excel_utf8_file(tmp_path) -> None:
    """Excel's "CSV UTF-8" writes a byte-order mark and CRLF line endings."""
    path = tmp_path / "push.csv"
    path.write_bytes("\ufeffT_s,t,F\r\n0,0,0\r\n1,2,10\r\n".encode())
    table = TableForce.from_csv(path)
    assert (table.t, table.F) == ((0.0, 2.0), (0.0, 10.0))
    assert table(1.0) == 5.0
