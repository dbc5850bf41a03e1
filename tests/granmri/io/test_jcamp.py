"""Tests of the JCAMP-DX parameter parser (granmri.io.jcamp)."""

from pathlib import Path

import numpy as np
import pytest

from granmri.io.jcamp import JcampError, format_jcamp, parse_jcamp, read_jcamp

DATA = Path(__file__).resolve().parents[2] / "data" / "bruker_banana" / "good"

TEXT = """##TITLE=Parameter List
##JCAMPDX=4.24
$$ a comment line
##$Scalar=42
##$Real=-1.5e-3
##$Enum=littleEndian
##$Str=( 65 )
<hello world>
##$Strs=( 3, 65 )
<mm> <> <a b>
##$Arr=( 2, 3 )
1 2 3
4 5 6
$$ comment inside the file between records
##$Run=( 7 )
@3*(0.5) 1 @2*(-2) 9
##$Words=( 2 )
spatial spatial
##$Struct=( 2 )
(5, <FG_SLICE>, <>, 0, 2) (3, <FG_ECHO>, <echo>, 1, (2, 3))
##$Single=(1.5, <x>)
##$Empty=
##END=
##$After=1
"""


def test_parse_syntax():
    d = parse_jcamp(TEXT)
    assert d["TITLE"] == "Parameter List" and d["JCAMPDX"] == 4.24
    assert d["Scalar"] == 42 and isinstance(d["Scalar"], int)
    assert d["Real"] == -1.5e-3
    assert d["Enum"] == "littleEndian"
    assert d["Str"] == "hello world"
    assert d["Strs"] == ["mm", "", "a b"]
    assert np.array_equal(d["Arr"], [[1, 2, 3], [4, 5, 6]]) and d["Arr"].dtype.kind == "i"
    assert np.array_equal(d["Run"], [0.5, 0.5, 0.5, 1, -2, -2, 9])
    assert d["Words"] == ["spatial", "spatial"]
    assert d["Struct"] == [(5, "FG_SLICE", "", 0, 2), (3, "FG_ECHO", "echo", 1, (2, 3))]
    assert d["Single"] == (1.5, "x")
    assert d["Empty"] == ""
    assert "After" not in d  # ##END= ends the file


@pytest.mark.parametrize("bad, msg", [
    ("##$A=( 3 )\n1 2\n", "2 values, expected 3"),
    ("##$A=( 1 )\n(1, 2\n", "unbalanced"),
    ("##$A=( 1 )\n<open\n", "unterminated"),
    ("junk before\n##$A=1\n", "before the first"),
])
def test_parse_errors_name_key(bad, msg):
    with pytest.raises(JcampError, match=msg):
        parse_jcamp(bad, name="f.jdx")


def test_real_bruker_files_parse():
    vp = read_jcamp(DATA / "pdata" / "1" / "visu_pars")
    assert np.array_equal(vp["VisuCoreSize"], [80, 64])
    assert vp["VisuCoreWordType"] == "_16BIT_SGN_INT" and vp["VisuCoreByteOrder"] == "littleEndian"
    assert vp["VisuCorePosition"].shape == (5, 3) and vp["VisuCoreOrientation"].shape == (5, 9)
    assert vp["VisuFGOrderDesc"] == [(5, "FG_SLICE", "", 0, 2)]
    assert vp["VisuUid"].startswith("2.16.756")
    assert vp["VisuSubjectComment"] == "Various Fruits to Test File Structure and Work Flow"
    for name in ("acqp", "method", "pdata/1/reco", "pdata/1/d3proc"):
        assert len(read_jcamp(DATA / name)) > 5
    acqp = read_jcamp(DATA / "acqp")
    assert "ACQ_size" in acqp


def test_format_roundtrip():
    params = {"I": 3, "F": 0.1, "E": "FG_SLICE", "A": np.arange(6.0).reshape(2, 3) / 7,
              "W": ["mm", "mm"], "S": [(2, "FG_SLICE", "", 0, 2)], "T": "some text"}
    d = parse_jcamp(format_jcamp(params, strings=("T",)))
    assert d["I"] == 3 and d["F"] == 0.1 and d["E"] == "FG_SLICE" and d["T"] == "some text"
    assert np.array_equal(d["A"], params["A"])  # repr() keeps every bit
    assert d["W"] == ["mm", "mm"] and d["S"] == params["S"]


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=1, max_size=40),
       st.integers(-10**9, 10**9), st.sampled_from(["FG_SLICE", "littleEndian", "_16BIT_SGN_INT"]))
def test_format_parse_roundtrip_property(values, i, word):
    d = parse_jcamp(format_jcamp({"V": np.array(values), "I": i, "W": word}))
    assert np.array_equal(d["V"].astype(float), np.array(values)) and d["I"] == i and d["W"] == word
