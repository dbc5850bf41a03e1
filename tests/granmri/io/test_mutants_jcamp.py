"""Tests killing the survivors of the mutation run of granmri/io/jcamp.py
(docs/mutation-testing.md, run of 2026-12-19): each checks a value the mutant changes."""

import pytest

from granmri.io.jcamp import JcampError, format_jcamp, parse_jcamp


def test_scalar_strings_and_words():
    """A scalar ``<string>`` record is its text; several strings, a string not closing
    the value, or words with a string after them stay the raw text."""
    d = parse_jcamp("##$A=<hello world>\n##$B=<a> <b>\n##$C=<a b\n##$D=ab <c>\n##$E=plain words\n##END=\n")
    assert d == {"A": "hello world", "B": "<a> <b>", "C": "<a b", "D": "ab <c>", "E": "plain words"}


def test_string_arrays_one_several_and_nested():
    """A 1-D char array with one string is that string; with several strings, the list;
    a (2, 3, 65) array of six strings nests as 2 x 3; strings that do not fill the outer
    dims stay a flat list."""
    d = parse_jcamp("##$ONE=( 65 )\n<x y>\n##$THREE=( 3 )\n<a> <b> <c>\n"
                    "##$NEST=( 2, 3, 65 )\n<a> <b> <c> <d> <e> <f>\n"
                    "##$TWO=( 2, 65 )\n<p> <q>\n##$FEW=( 2, 65 )\n<p>\n##$MORE=( 2, 65 )\n<p> <q> <r>\n")
    assert d["ONE"] == "x y"
    assert d["THREE"] == ["a", "b", "c"]
    assert d["NEST"] == [["a", "b", "c"], ["d", "e", "f"]]
    assert d["TWO"] == ["p", "q"]
    assert d["FEW"] == ["p"] and d["MORE"] == ["p", "q", "r"]


def test_long_values_tokenize_to_their_end():
    """A value longer than 256 characters is read to its end (60 strings of 5)."""
    words = [f"w{i:03d}" for i in range(60)]
    d = parse_jcamp("##$L=( 60, 65 )\n" + " ".join(f"<{w}>" for w in words) + "\n")
    assert d["L"] == words


def test_unterminated_string_and_record_without_equals_named():
    with pytest.raises(JcampError, match=r"f: A \(line 1\): unterminated <string>"):
        parse_jcamp("##$A=( 2, 65 )\n<abc <def\n", name="f")
    line = "##" + "A" * 100
    with pytest.raises(JcampError) as e:
        parse_jcamp(line + "\n", name="f")
    assert f"f: line 1: record without '=': {line[:60]!r}" == str(e.value)


def test_format_wraps_at_72_characters_greedily():
    """Numbers are written in lines of at most 72 characters, each as full as it can be:
    "10" and 35 ones fill exactly 72."""
    import numpy as np

    text = format_jcamp({"A": np.array([10] + [1] * 40)})
    lines = text.splitlines()
    i = lines.index("##$A=( 41 )")
    assert lines[i + 1] == "10" + " 1" * 35
    assert lines[i + 2] == " ".join(["1"] * 5)
    tens = format_jcamp({"B": np.full(100, 10)}).splitlines()
    j = tens.index("##$B=( 100 )")
    assert tens[j + 1:j + 5] == [" ".join(["10"] * 24)] * 4 and tens[j + 5] == " ".join(["10"] * 4)


def test_format_long_string_dims():
    """A string record's char-array size is at least 65 and one more than its length."""
    text = format_jcamp({"S": "x" * 100, "T": "short"}, strings=("S", "T"))
    assert "##$S=( 101 )\n<" + "x" * 100 + ">" in text
    assert "##$T=( 65 )\n<short>" in text
    assert parse_jcamp(text)["S"] == "x" * 100
