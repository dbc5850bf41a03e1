"""granmri.report: atomic writing and the reading of configuration documents."""

import math

import pytest

from granmri.report import read_document, write_json, write_text


class DocError(ValueError):
    pass


def test_read_document_toml_and_json(tmp_path):
    write_text(tmp_path / "a.toml", 'name = "x"\n[materials.glass]\nmu = 0.402\n')
    assert read_document(tmp_path / "a.toml", "toml", DocError, "a scene") == {
        "name": "x", "materials": {"glass": {"mu": 0.402}}}
    write_json(tmp_path / "b.json", {"w": 45.0, "bad": math.nan})
    assert read_document(tmp_path / "b.json", "json", DocError, "a rig") == {"w": 45.0, "bad": None}


@pytest.mark.parametrize("fmt, text", [("toml", "x = ["), ("json", "{")])
def test_read_document_errors_name_the_file(tmp_path, fmt, text):
    p = tmp_path / f"bad.{fmt}"
    p.write_text(text)
    with pytest.raises(DocError, match=rf"bad\.{fmt}: not valid {fmt.upper()} \("):
        read_document(p, fmt, DocError, "anything")
    with pytest.raises(FileNotFoundError, match=r"nothing\.toml: the slider step"):
        read_document(tmp_path / "nothing.toml", fmt, DocError, "the slider step")
