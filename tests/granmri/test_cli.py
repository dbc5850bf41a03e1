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


def test_numba_wrapped_interrupt_is_an_interrupt(capsys):
    """numba reports Ctrl-C inside a kernel as SystemError(...) with the
    KeyboardInterrupt as its context; run_cli must print one line and return 130
    (it printed a screen of SystemError and exited 1)."""
    def main(argv):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise SystemError("CPUDispatcher(<function f>) returned a result with an exception set")

    assert run_cli(main, [], prog="p") == 130
    assert capsys.readouterr().err.strip() == "p: interrupted"

    def other(argv):
        raise SystemError("a real bug")

    with pytest.raises(SystemError):  # not an interrupt: a bug keeps its traceback
        run_cli(other, [], prog="p")


def test_output_folder_staged_and_swapped(tmp_path):
    from granmri.cli import MARKER, output_folder

    out = tmp_path / "out"
    with output_folder(out, note="first") as tmp:
        (tmp / "a.txt").write_text("1")
        assert not out.exists()  # nothing at the target while the run works
    assert (out / "a.txt").read_text() == "1" and (out / MARKER).read_text() == "first\n"
    with pytest.raises(RuntimeError):
        with output_folder(out) as tmp:
            (tmp / "b.txt").write_text("2")
            raise RuntimeError("fails half-way")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "a.txt"]  # the previous output is kept
    with output_folder(out) as tmp:
        (tmp / "c.txt").write_text("3")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "c.txt"]  # replaced as a whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no temporary folder left


def test_check_output_refusals(tmp_path):
    from granmri.cli import check_output

    (tmp_path / "f").write_text("x")
    with pytest.raises(InputError, match="is a file"):
        check_output(tmp_path / "f")
    with pytest.raises(InputError, match="is a file, not a folder"):
        check_output(tmp_path / "f" / "sub")
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "data.csv").write_text("x")
    with pytest.raises(InputError, match="not written by a granmri program"):
        check_output(tmp_path / "d")
    with pytest.raises(InputError, match="holds the input"):
        check_output(tmp_path / "e", inputs=[tmp_path / "e" / "scan.nii"])
    (tmp_path / "empty").mkdir()
    assert check_output(tmp_path / "empty") == tmp_path / "empty"
