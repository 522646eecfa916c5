"""Force tables read from CSV (:func:`walkerd.sim.force.parse_table`): whatever a logger or a
spreadsheet writes (a byte-order mark, any line ending, comment lines, blank lines, quoted
names and cells holding separators, ``#`` or line breaks, more columns, any order, commas,
semicolons or tabs, decimal commas with the latter two) reads back as the numbers written, to
the bit; a bad table is one short line naming the line where it is bad."""

from __future__ import annotations

import csv
import io
import re
import struct
from typing import NamedTuple

import pytest
from hypothesis import given
from hypothesis import strategies as st

from walkerd.sim.force import SHOW_CHARS, TableForce, parse_table

FINITE = st.floats(allow_nan=False, allow_infinity=False)
EOLS = ["\n", "\r\n", "\r"]
# Characters a quoted cell or a comment may hold: separators, quotes, line breaks, and the
# breaks str.splitlines knows but CSV does not (\f \v \x1c-\x1e \x85 \u2028 \u2029).
ODD = st.text(st.sampled_from(list('ab #,;\t"\n\r\f\v\x1c\x1d\x1e\x85\u2028\u2029 ')), max_size=12)


def quoted(cell: str) -> str:
    return '"' + cell.replace('"', '""') + '"'


def bits(xs: tuple[float, ...]) -> list[bytes]:
    return [struct.pack("<d", x) for x in xs]


def line_of(text: str, pos: int) -> int:
    """The line (from 1) of ``text[pos]``, lines ended by \\r\\n, \\r or \\n only."""
    return len(re.findall(r"\r\n|\r|\n", text.removeprefix("\ufeff")[:pos])) + 1


class Written(NamedTuple):
    """A table's text, its numbers, the line of each row, and the line of a bad row (or 0)."""

    text: str
    ts: tuple[float, ...]
    fs: tuple[float, ...]
    lines: tuple[int, ...]
    bad_line: int


@st.composite
def written(draw: st.DrawFn, bad: bool = False) -> Written:
    """A table written in one of the dialects the reader accepts (``bad``: with one row's F
    cell not a number)."""
    ts = tuple(sorted(set(draw(st.lists(FINITE, min_size=1, max_size=30)))))
    fs = tuple(draw(st.lists(FINITE, min_size=len(ts), max_size=len(ts))))
    eol = draw(st.sampled_from(EOLS))
    sep = draw(st.sampled_from([",", ";", "\t"]))
    decimal_comma = sep != "," and draw(st.booleans())
    order = draw(st.sampled_from([("t", "F"), ("F", "t"), ("t", "x", "F"), ("x", "F", "t")]))
    # The other column's name: anything, quoted (a line break in it, as Excel's Alt+Enter).
    other = draw(ODD.filter(lambda s: s.strip() not in ("t", "F")))
    names = {"t": "t", "F": "F", "x": quoted(other)}
    if draw(st.booleans()):
        names = {"t": quoted("t"), "F": quoted(" F "), "x": names["x"]}

    def number(v: float) -> str:
        s = repr(v).replace(".", ",") if decimal_comma else repr(v)
        return draw(st.sampled_from(["", " "])) + draw(st.sampled_from([s, quoted(s), s + " "]))

    head = sep.join(names[n] for n in order)
    out = [draw(st.sampled_from(["", "\ufeff"]))]
    out.append(draw(st.sampled_from(["", "# exported by the logger" + eol, eol])))
    out.append(head)
    bad_at = draw(st.integers(0, len(ts) - 1)) if bad else -1
    starts = []
    for i, (t, f) in enumerate(zip(ts, fs, strict=True)):
        out.append(eol)
        if draw(st.booleans()):
            note = draw(st.sampled_from(["", "   ", "\t", "# a note", "  # indented; x, y"]))
            odd = "#" + re.sub(r"[\r\n]", "", draw(ODD))  # a comment of odd characters
            out.append(draw(st.sampled_from([note, odd])) + eol)
        cells = {"t": number(t), "F": number(f), "x": quoted(draw(ODD))}
        if i == bad_at:
            cells["F"] = draw(st.sampled_from(["abc", "", "1.5.2", "x" * 1000, quoted("#")]))
        starts.append(len("".join(out)))
        out.append(sep.join(cells[n] for n in order))
    out.append(draw(st.sampled_from(["", eol, eol + eol])))
    text = "".join(out)
    lines = tuple(line_of(text, pos) for pos in starts)
    return Written(text, ts, fs, lines, lines[bad_at] if bad else 0)


@given(written())
def test_a_table_reads_back_as_written(w: Written) -> None:
    t, F = parse_table(w.text)
    assert (bits(t), bits(F)) == (bits(w.ts), bits(w.fs))


@given(written(bad=True))
def test_a_bad_cell_is_named_by_its_line(w: Written) -> None:
    """Whatever the dialect, the quoted line breaks and the comments before it."""
    with pytest.raises(ValueError) as err:
        parse_table(w.text)
    msg = str(err.value)
    assert f"line {w.bad_line}:" in msg and "\n" not in msg and len(msg) < 200, msg


@given(written())
def test_values_out_of_bounds_are_refused_naming_the_line(w: Written) -> None:
    """The bounds are inclusive; the first row beyond one is named."""
    t_range, F_range = (min(w.ts), max(w.ts)), (min(w.fs), max(w.fs))
    assert parse_table(w.text, t_range, F_range) == (w.ts, w.fs)
    if len(w.ts) > 1:  # the last time just out
        with pytest.raises(ValueError) as err:
            parse_table(w.text, (w.ts[0], w.ts[-2]), F_range)
        assert f"out of range (line {w.lines[-1]}): t {w.ts[-1]!r} s" in str(err.value)
    below = [f for f in w.fs if f < F_range[1]]
    if below:  # the largest forces just out
        with pytest.raises(ValueError) as err:
            parse_table(w.text, t_range, (F_range[0], max(below)))
        i = w.fs.index(F_range[1])
        assert f"out of range (line {w.lines[i]}): F {w.fs[i]!r} N" in str(err.value)


def test_bounds_name_the_line_and_the_value() -> None:
    with pytest.raises(ValueError) as err:
        parse_table("t,F\n0,1\n# note\n1,1e300\n", (0.0, 1e5), (-200.0, 200.0))
    assert str(err.value) == (
        "CSV force table out of range (line 4): F 1e+300 N, must be within [-200, 200] N"
    )
    with pytest.raises(ValueError, match=r"line 2\): t -1.0 s, must be within \[0, 100000\]"):
        parse_table("t,F\n-1,1\n", (0.0, 1e5), (-200.0, 200.0))
    assert parse_table("t,F\n0,-200\n1e5,200\n", (0.0, 1e5), (-200.0, 200.0)) == (
        (0.0, 1e5),
        (-200.0, 200.0),
    )


def test_a_csv_writer_s_table_reads_back() -> None:
    """What Python's csv module writes, in each dialect: quoting every cell with any line
    ending, or as needed with Excel's \r\n (Python 3.11's writer then quotes only a cell
    holding a character of the line ending: a bare \n with \r lines would be a line break)."""
    rows = [("t", "note\nline 2", "F"), ("0.5", "a, #b; c", "-1.25"), ("1", '"q"', "3")]
    for sep in [",", ";", "\t"]:
        for quoting, eols in [(csv.QUOTE_ALL, EOLS), (csv.QUOTE_MINIMAL, ["\r\n"])]:
            for eol in eols:
                buf = io.StringIO()
                csv.writer(buf, delimiter=sep, quoting=quoting, lineterminator=eol).writerows(rows)
                assert parse_table(buf.getvalue()) == ((0.5, 1.0), (-1.25, 3.0))


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ('t,F,note\n0,1,"step #1"\n1,2,x\n', ((0.0, 1.0), (1.0, 2.0))),  # '#' in a quoted cell
        ("t,F,# steps\n0,1,3\n1,2,4\n", ((0.0, 1.0), (1.0, 2.0))),  # a column named '# ...'
        ('t,"F\n(N)",F\n0,9,1\n1,9,2\n', ((0.0, 1.0), (1.0, 2.0))),  # Alt+Enter in a name
        ('"t\r\nin s";t;F\r\n"a\r\nb";0;1\r\n;1;2\r\n', ((0.0, 1.0), (1.0, 2.0))),
        ("t,F\n# note\x85more\n0,1\n1,2\n", ((0.0, 1.0), (1.0, 2.0))),  # \x85 in a comment
        ("t,F\n  # indented comment, 1, 2\n0,1\n", ((0.0,), (1.0,))),
        ("t;F\n0,5;1,5\n1;-2,25e1\n", ((0.5, 1.0), (1.5, -22.5))),  # German Excel
        ("t\tF\n0,5\t1.5\n1\t2\n", ((0.5, 1.0), (1.5, 2.0))),  # tab, decimal comma or point
        ('t;F;"a,t,F,b"\n0;1;x\n', ((0.0,), (1.0,))),  # commas in a quoted name
        ("t,F,a;b;c;d\n0,1,x\n", ((0.0,), (1.0,))),  # more ';' than ',', but ',' names t, F
        ("\ufeffT_s,t,F\r\n0,0,0\r\n1,2,10\r\n", ((0.0, 2.0), (0.0, 10.0))),
    ],
)
def test_dialects_and_quoting(text: str, expected: tuple) -> None:
    assert parse_table(text) == expected


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("", "no header line"),
        ("# only a comment\n\n", "no header line"),
        ("a,b\n1,2\n", "line 1 was taken as the header, its cells ['a', 'b']"),
        ("# c\n\nTime;Force\n1;2\n", "line 3 was taken as the header, its cells ['Time', 'Force']"),
        ("t,F #\n0,1\n", "its cells ['t', 'F #']"),  # only whole lines are comments
        ("t F\n0 1\n", "its cells ['t F']"),
        ("t,F\n", "a header and no rows"),
        ("t,F\n0,1\n1,2,3\n", "line 3 has 3 cells"),
        ("t,F\n0,1\n1,abc\n", "line 3: t '1', F 'abc'"),
        ("t,F\n0,1\n\n1,\n", "line 4: t '1', F ''"),
        ("t,F\n0,1\n1,0,5\n", "line 3 has 3 cells"),  # no decimal comma with commas
        ("t;F\n0;1.234,5\n", "line 2: t '0', F '1.234,5'"),  # a thousands separator is not
        # float() alone takes these; a CSV number is ASCII digits, sign, point, exponent
        ("t,F\n0,1\n1,1_000\n", "line 3: t '1', F '1_000'"),
        ("t,F\n0,1\n\u0661,2\n", "line 3: t '\u0661', F '2'"),  # an Arabic-Indic digit
        ("t,F\n0,1\n1,\uff12\n", "line 3: t '1', F '\uff12'"),  # a full-width digit
        ("t,F\n0,1\n1,0x1p3\n", "line 3: t '1', F '0x1p3'"),
        ("t,F\n0,1\n1,nan\n", "non-finite values (line 3)"),
        ("t,F\n0,1\n1,-Infinity\n", "non-finite values (line 3)"),
        ("t,F\n0,1\n1,inf\n", "non-finite values (line 3): F 'inf' is not finite"),
        ("t,F\n0,1\n1,1e400\n", "non-finite values (line 3): F '1e400' is beyond any float"),
        ("t,F\n0,1\nNaN,1\n", "non-finite values (line 3): t 'NaN' is not finite"),
        ("t,F\n0,1\n0,2\n", "increase strictly (line 3"),
        ("t,F\n1,1\n0,2\n", "increase strictly (line 3"),
        ("t,F,t\n0,1,9\n1,2,8\n", "line 1: the header names column t 2 times"),
        ("F,t,F\n0,1,9\n", "line 1: the header names column F 2 times"),
        ('t,F\n0,"1\n1,2\n', "line 2: a quoted cell is not closed"),
        ('t,"F\n0,1\n', "line 1: a quoted cell is not closed"),
        ('t,F\n0,"1"x\n', "unreadable CSV: line 2:"),
        ("t,F\n0,1\n\f1,2\n2,x\n", "line 4: t '2', F 'x'"),  # \f ends no line
        ("t,F\n0,1\n1\u2028,2\n2,x\n", "line 4: t '2', F 'x'"),  # nor \u2028
    ],
)
def test_a_bad_table_is_one_line_naming_the_place(text: str, needle: str) -> None:
    with pytest.raises(ValueError) as err:
        parse_table(text)
    msg = str(err.value)
    assert needle in msg and "\n" not in msg, msg


@pytest.mark.parametrize("n", [131_073, 400_000])
def test_a_huge_cell_is_one_line_naming_its_line(n: int) -> None:
    """csv's field limit (131,072 characters) is a ValueError naming the line, not csv.Error."""
    for text, line in [
        ("t,F\n0,1\n1," + "9" * n + "\n", 3),
        ('t,F,note\n0,1,x\n# c\n1,2,"' + "a\n" * (n // 2 + 1) + '"\n', 4),
        ("t," + "F" * n + ",F\n0,1,2\n", 1),
    ]:
        with pytest.raises(ValueError) as err:
            parse_table(text)
        msg = str(err.value)
        assert type(err.value) is ValueError and "\n" not in msg, msg[:300]
        assert f"line {line}:" in msg and "131,072 characters" in msg, msg[:300]


def test_an_echoed_cell_is_cut_short() -> None:
    with pytest.raises(ValueError) as err:
        parse_table("t,F\n0,1\n1," + "x" * 100_000 + "\n")
    msg = str(err.value)
    assert repr("x" * SHOW_CHARS) + "..." in msg and len(msg) < 150, len(msg)
    with pytest.raises(ValueError) as err:
        parse_table(",".join(["name" * 50] * 100) + "\n")
    assert len(str(err.value)) < 800


def test_from_csv_reads_an_excel_utf8_file(tmp_path) -> None:
    """Excel's "CSV UTF-8" writes a byte-order mark and CRLF line endings."""
    path = tmp_path / "push.csv"
    path.write_bytes("\ufeffT_s,t,F\r\n0,0,0\r\n1,2,10\r\n".encode())
    table = TableForce.from_csv(path)
    assert (table.t, table.F, table.source) == ((0.0, 2.0), (0.0, 10.0), str(path))
    assert table(1.0) == 5.0
    assert table == TableForce((0.0, 2.0), (0.0, 10.0))  # the source is not compared
    assert hash(table) == hash(TableForce((0.0, 2.0), (0.0, 10.0)))


def test_from_csv_reads_a_german_excel_file(tmp_path) -> None:
    """Excel with a decimal comma writes "CSV (Trennzeichen-getrennt)" with semicolons."""
    path = tmp_path / "push.csv"
    path.write_bytes(b"Zeit;t;F\r\n0;0;0\r\n1;2,5;10,5\r\n")
    table = TableForce.from_csv(path, (0.0, 1e5), (-200.0, 200.0))
    assert (table.t, table.F) == ((0.0, 2.5), (0.0, 10.5))
