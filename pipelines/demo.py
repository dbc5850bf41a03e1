#!/usr/bin/env python3
"""The demo: the toolkit's main job on the embedded default data, written to out/demo/.

Currently: the narrow-band model on the paper's scenes, with a figure per scene and
a summary of the critical thickness and distance (closed form beside numerical).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from granmri.cli import run_cli  # noqa: E402


def narrow_band_demo(out: Path):
    from model.report import paper_figures

    paper_figures(out / "narrow_band")


def main(argv):
    ap = argparse.ArgumentParser(prog="demo.py")
    ap.add_argument("-o", "--out", default=str(ROOT / "out" / "demo"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    narrow_band_demo(out)
    print(f"demo.py: wrote {out}/")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, prog="demo.py"))
