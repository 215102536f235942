"""Track files: one CSV reader for demonstrations and paths."""

import numpy as np
import pytest

from rabrl_jax.scenarios.tracks import read_track


def _read(tmp_path, text, encoding="utf-8"):
    p = tmp_path / "t.csv"
    p.write_bytes(text.encode(encoding))
    return read_track(p)


@pytest.mark.parametrize(
    "text",
    [
        "row,col\n9,19\n9,18\n",
        "\ufeffrow,col\n9,19\n9,18\n",  # Excel's UTF-8 byte-order mark
        "row,col\n9.0,19.0\n9,18\n",  # integral floats
        "col,row\n19,9\n18,9\n",  # any column order
        "ROW, COL ,stamp\n9,19,0.1\n\n9,18,0.2\n",  # case, spaces, extra columns, blank line
    ],
)
def test_the_same_cells_however_written(tmp_path, text):
    t = _read(tmp_path, text)
    assert t.units == "cells"
    np.testing.assert_array_equal(t.cells, [[9, 19], [9, 18]])


def test_poses_and_their_lines(tmp_path):
    t = _read(tmp_path, "y,x,yaw\n1.5,0.25,0\n\n2.5,0.75,1\n")
    assert t.units == "metres"
    np.testing.assert_array_equal(t.values, [[0.25, 1.5], [0.75, 2.5]])
    np.testing.assert_array_equal(t.lines, [2, 4])
    with pytest.raises(ValueError, match="metres, not cells"):
        t.cells


@pytest.mark.parametrize(
    "text, words",
    [
        ("row;col\n1;2\n", r"line 1: the header must name .* \(the separator must be a comma\)"),
        ("row,col\n1,2\n3\n", r"line 3: 1 value\(s\) '3' for the 2 columns"),
        ("row,col\n1,2\n3;4\n", "line 3: .*the separator must be a comma"),
        ("row,col\n1,2\n1.5,2\n", "line 3: cells must be integers"),
        ("x,y\n1,2\nnan,2\n", "line 3: NaN or inf"),
        ("row,col\n1,x\n", "line 2: non-numeric value"),
        ("a,b\n1,2\n", "row,col or x,y"),
        ("row,col\n", "no entries"),
        ("", "empty file"),
        # both pairs: which one was meant? (cells were taken, silently)
        ("x,y,row,col\n1,1,2,0\n", "line 1: the header names both row,col .cells. and x,y"),
        ("row,col,row\n1,2,3\n", "line 1: the header names column 'row' twice"),
        ("row,col\n1,2\n1,2.0\n", r"line 3: cell \(1, 2\) repeats line 2: a track of cells"),
        # 1e20 was cast to int64 and named as cell (-9223372036854775808, 0)
        ("row,col\n1e20,0\n1,0\n", "line 2: '1e20,0' is no cell of any map"),
    ],
)
def test_errors_name_the_file_and_line(tmp_path, text, words):
    with pytest.raises(ValueError, match=words) as e:
        _read(tmp_path, text)
    assert "t.csv" in str(e.value)


def test_not_utf8_and_missing(tmp_path):
    with pytest.raises(ValueError, match="not UTF-8"):
        _read(tmp_path, "row,col\n1,2\n\u00e9\n", encoding="latin-1")
    with pytest.raises(FileNotFoundError):
        read_track(tmp_path / "none.csv")
    (tmp_path / "drives").mkdir()
    with pytest.raises(ValueError, match="drives is a folder, not a track file"):
        read_track(tmp_path / "drives")
