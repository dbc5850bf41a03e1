"""granmri.cli: the shared input checks and the one-line error of every program."""

import math

import pytest

from granmri.cli import InputError, require_positive, run_cli


@pytest.mark.parametrize("v", [0.0, -1.0, math.nan, math.inf, -math.inf])
def test_require_positive_refuses(v):
    with pytest.raises(InputError, match=rf"^--res must be a positive number of mm, got {v}$"):
        require_positive("--res", v)


def test_require_positive_passes_the_value_through():
    assert require_positive("--scale", 2.5, "a positive number") == 2.5
    assert require_positive("--dy", 1e-9) == 1e-9


def test_run_cli_one_line_and_status(capsys):
    def main(argv):
        require_positive("--dz", float(argv[0]))
        return 0

    assert run_cli(main, ["1"], prog="p") == 0
    assert run_cli(main, ["-2"], prog="p") == 2
    assert capsys.readouterr().err == "p: error: --dz must be a positive number of mm, got -2.0\n"
