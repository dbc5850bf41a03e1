"""Every program at the shell: Ctrl-C, bad options, ``-o`` naming a file, staged output.

Each program runs as a subprocess, as a user runs it.  The programs of one test run at
the same time (they mostly wait for imports and numba's cache), so the file stays fast.
"""

import re
import signal
import subprocess
import sys
import threading
import time

import pytest

from granmri.cli import MARKER
from tests.pipelines.programs import ROOT

REF_MRI = ROOT / "data_synthetic" / "reference" / "mri_open_y066"
REF_EXC = ROOT / "data_synthetic" / "reference" / "excavation_closed_h10"


class Running:
    """A program started with Popen whose stderr is read by a thread."""

    def __init__(self, name, args):
        self.name = name
        self.p = subprocess.Popen([sys.executable, str(ROOT / "pipelines" / name), *map(str, args)],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
        self.err = b""
        self.t = threading.Thread(target=self._read, daemon=True)
        self.t.start()

    def _read(self):
        while True:
            b = self.p.stderr.read1(4096)
            if not b:
                return
            self.err += b

    def wait_for(self, marker, timeout=180):
        t0 = time.monotonic()
        while marker.encode() not in self.err:
            if self.p.poll() is not None or time.monotonic() - t0 > timeout:
                return False
            time.sleep(0.05)
        return True

    def finish(self, timeout=60):
        rc = self.p.wait(timeout)
        self.t.join(5)
        return rc, self.err.decode(errors="replace")


def message_lines(err):
    """stderr without the progress bars (tqdm rewrites its line with \\r)."""
    return [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip() and "|" not in ln]


def old_output(folder):
    """A previous output folder of a granmri program, to be kept by an interrupted run."""
    folder.mkdir()
    (folder / MARKER).write_text("previous run\n")
    (folder / "old.txt").write_text("previous output\n")
    return folder


def test_sigint_one_line_130_previous_output_kept(tmp_path):
    """Ctrl-C while each program works: one line ``prog: interrupted``, exit 130, the
    previous output folder untouched and no temporary folder left beside it.
    Catches: numba's SystemError traceback, exit 1, waiting for worker threads,
    a half-written or emptied output folder."""
    jobs = {
        "simulate.py": (["open_y066", "--method", "ensemble", "-n", "5000", "--scale", "4"], "ensemble"),
        "make_synthetic.py": (["open_y066", "--mri", "--field", REF_MRI / "field.nc", "--scans", "20"], "%"),
        "analyze_mri.py": ([REF_MRI], "locating tracers"),
        "analyze_excavation.py": ([REF_EXC / "photos", REF_EXC / "layers.csv", "--workers", "1"], "rectifying"),
        "fit_report.py": ([REF_MRI / "field.nc", "open_y066", "-n", "5000", "--scale", "4"], "ensemble"),
        "demo.py": ([], "locating tracers"),
    }
    runs = {}
    for name, (args, marker) in jobs.items():
        out = old_output(tmp_path / name.replace(".py", ""))
        runs[name] = (Running(name, [*args, "-o", out]), marker, out)
    for name, (r, marker, out) in runs.items():
        started = r.wait_for(marker)
        r.p.send_signal(signal.SIGINT)
        rc, err = r.finish()
        assert started, f"{name} never showed {marker!r}: {err[-500:]}"
        assert rc == 130, f"{name}: exit {rc}: {err[-800:]}"
        assert message_lines(err) == [f"{name}: interrupted"], f"{name}: {message_lines(err)}"
        assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "old.txt"]), name
        assert (out / "old.txt").read_text() == "previous output\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(n.replace(".py", "") for n in jobs)


BAD = [  # (program, arguments without -o, what the one line must name)
    ("simulate.py", ["closed_h10", "--method", "ensemble", "-n", "0"], "-n"),
    ("simulate.py", ["closed_h10", "--method", "ensemble", "--grid", "0"], "--grid"),
    ("simulate.py", ["closed_h10", "--method", "ensemble", "--mesh-policy", "bogus"], "--mesh-policy"),
    ("simulate.py", ["closed_h10", "--method", "ensemble", "--workers", "0"], "--workers"),
    ("simulate.py", ["closed_h10", "--method", "narrow-band", "--checkpoint", "x.npz"], "--checkpoint"),
    ("make_synthetic.py", ["closed_h10", "--excavation", "--layers", "0"], "--layers"),
    ("make_synthetic.py", ["closed_h10", "--mri", "--scans", "1"], "--scans"),
    ("make_synthetic.py", ["open_y066", "--mri", "--z-range", "20", "10"], "--z-range"),
    ("make_synthetic.py", ["open_y066", "--mri", "--z-range", "10", "50"], "cell height"),
    ("make_synthetic.py", ["open_y066", "--mri", "--field", REF_EXC / "truth" / "field.nc"], "another cell"),
    ("analyze_mri.py", [REF_MRI, "--dy", "0"], "--dy"),
    ("analyze_mri.py", [REF_MRI, "--min-count", "0"], "--min-count"),
    ("analyze_excavation.py", [REF_EXC / "photos", REF_EXC / "layers.csv", "--workers", "0"], "--workers"),
    ("fit_report.py", [REF_MRI / "field.nc", "open_y066", "--calibrate", "sand"], "sand"),
    ("fit_report.py", [REF_MRI / "field.nc", "open_y066", "-n", "0"], "-n"),
    ("fit_report.py", [REF_MRI / "field.nc", "closed_h10"], "another cell"),
]


def test_bad_options_one_line_before_any_file(tmp_path):
    """Each bad option: exit 2, one line naming the option, no output folder created,
    nothing written (catches checks that run after the output folder exists, as
    ``-n 0`` or ``--calibrate sand`` did)."""
    runs = []
    for k, (name, args, what) in enumerate(BAD):
        out = tmp_path / f"out{k}"
        runs.append((name, args, what, out, Running(name, [*args, "-o", out])))
    for name, args, what, out, r in runs:
        rc, err = r.finish(timeout=120)
        lines = message_lines(err)
        assert rc == 2, f"{name} {args}: exit {rc}: {err[-600:]}"
        assert len(lines) == 1 and lines[0].startswith(f"{name}: error: ") and what in lines[0], (name, args, lines)
        assert "Traceback" not in err
        assert not out.exists(), (name, args)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


GOOD = [  # a valid command line of each program, without -o
    ("simulate.py", ["closed_h10", "--method", "narrow-band"]),
    ("make_synthetic.py", ["open_y066", "--mri", "--field", REF_MRI / "field.nc"]),
    ("analyze_mri.py", [REF_MRI]),
    ("analyze_excavation.py", [REF_EXC / "photos", REF_EXC / "layers.csv"]),
    ("fit_report.py", [REF_MRI / "field.nc", "open_y066", "--model", REF_MRI / "field.nc"]),
    ("demo.py", []),
]


def test_output_option_naming_a_file_or_a_foreign_folder(tmp_path):
    """``-o`` naming a file, or a folder with content no granmri program wrote, is a
    one-line error before any work (the run used to fail after the work with a raw
    ``[Errno 17] File exists``); the file and the folder are left as they were."""
    f = tmp_path / "a_file"
    f.write_text("keep me\n")
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine\n")
    t0 = time.monotonic()
    runs = [(name, what, Running(name, [*args, "-o", target]))
            for name, args in GOOD for target, what in ((f, "is a file"), (foreign, "not written by a granmri"))]
    for name, what, r in runs:
        rc, err = r.finish(timeout=120)
        lines = message_lines(err)
        assert rc == 2, (name, err[-600:])
        assert len(lines) == 1 and what in lines[0] and lines[0].startswith(f"{name}: error: -o "), lines
    assert time.monotonic() - t0 < 60  # refused before the work (the demo alone works for a minute)
    assert f.read_text() == "keep me\n" and (foreign / "notes.txt").read_text() == "mine\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "mine"]


MORE_BAD = [  # checked in parse(), before any file is read or written (in-process: cheap)
    ("simulate", ["s", "--method", "ensemble", "--scale", "0"], "--scale"),
    ("simulate", ["s", "--method", "ensemble", "--target-sem", "-1"], "--target-sem"),
    ("simulate", ["s", "--method", "narrow-band", "--resolution", "0"], "--resolution"),
    ("simulate", ["s", "--method", "narrow-band", "--csv"], "--csv"),
    ("make_synthetic", ["s", "--mri", "--fov-x", "0"], "--fov-x"),
    ("make_synthetic", ["s", "--mri", "--binarize", "2"], "--binarize"),
    ("make_synthetic", ["s", "--mri", "--compact", "--format", "nifti"], "--compact"),
    ("make_synthetic", ["s", "--excavation", "--scans", "5"], "--scans applies to --mri only"),
    ("make_synthetic", ["s", "--mri", "--field", "f.nc", "--realizations", "5"], "--realizations"),
    ("analyze_mri", ["d", "--search-range", "0"], "--search-range"),
    ("analyze_mri", ["d", "--diameter", "-1"], "--diameter"),
    ("analyze_mri", ["d", "--dz", "nan"], "--dz"),
    ("analyze_excavation", ["p", "l.csv", "--res", "0"], "--res"),
    ("analyze_excavation", ["p", "l.csv", "--dy", "-1"], "--dy"),
    ("fit_report", ["f.nc", "s", "--scale", "0"], "--scale"),
    ("fit_report", ["f.nc", "s", "--model", "m.nc", "-n", "10"], "-n applies only without --model"),
]


@pytest.mark.parametrize("name, args, what", MORE_BAD)
def test_more_bad_options_refused_while_parsing(tmp_path, monkeypatch, name, args, what):
    import importlib

    from granmri.cli import InputError

    monkeypatch.syspath_prepend(str(ROOT / "pipelines"))
    mod = importlib.import_module(name)
    with pytest.raises(InputError, match=re.escape(what)):
        mod.parse([*args, "-o", str(tmp_path / "out")])
    assert not (tmp_path / "out").exists()
