"""pipelines/simulate.py --method narrow-band: outputs, summary line, bad input."""

import json

import pandas as pd
import pytest

from tests.pipelines.programs import run_program


def run(*args):
    return run_program("simulate.py", *args)


def test_narrow_band_outputs(tmp_path):
    r = run("gedanken_reflection", "--method", "narrow-band", "--resolution", "0.5", "-o", tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("\n") == 1 and "strength" in r.stdout
    band = pd.read_csv(tmp_path / "band.csv")
    assert list(band.columns) == ["y", "z"]
    assert (band["y"].iloc[0], band["z"].iloc[0]) == (0.0, 10.0)
    info = json.loads((tmp_path / "band.json").read_text())
    # two legs at the critical angle and 45 - 2*10*tan(beta_c) mm along the interface; the
    # polished band at 0.5 mm is 2e-8 (relative) from it, the grid path alone 5e-5, so 1e-6
    # checks that the program reports the polished strength
    exact = 0.4020 * 45 + 20 * (0.6544 ** 2 - 0.4020 ** 2) ** 0.5
    assert info["strength"] == pytest.approx(exact, rel=1e-6)
    assert info["grid_strength"] >= info["strength"]
    assert (tmp_path / "band.png").stat().st_size > 10_000


@pytest.mark.parametrize("content, key", [
    ("name = 'x'\ncell = 'closed'\nwidth = 45\nheight = 40\nload = -2\n[materials.a]\nmu = 0.5\n[[layers]]\nmaterial = 'a'\n", "load"),
    ("name = 'x'\ncell = 'closed'\nwidth = 45\nheight = 40\n[materials.a]\nmu = 0.5\n[[layers]]\nmaterial = 'b'\n", "layers[0].material"),
    ("this is not toml = = \n", "TOML"),
])
def test_bad_scene_one_line_nonzero(tmp_path, content, key):
    f = tmp_path / "bad.toml"
    f.write_text(content)
    r = run(f, "--method", "narrow-band", "-o", tmp_path / "out")
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "bad.toml" in lines[0] and key in lines[0]
    assert "Traceback" not in r.stderr


def test_missing_scene_file(tmp_path):
    r = run(tmp_path / "nope.toml", "--method", "narrow-band", "-o", tmp_path)
    assert r.returncode != 0 and "nope.toml" in r.stderr and len(r.stderr.strip().splitlines()) == 1
