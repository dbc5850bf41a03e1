#!/usr/bin/env python3
"""Fingerprints of what the programs write, to show that a refactoring changes no result.

    python3 run.py bench benchmarks/fingerprints.py [--out FILE.json] [--against FILE.json]

Runs, through the command-line programs (so it does not depend on the library's
layout): the demo; a 40-realization ensemble of closed_h10 and of open_y066; the
excavation pipeline on the reference dataset ``excavation_closed_h10``; and the narrow
band of every shipped scene.  Prints one SHA-256 per output: of the data arrays and
coordinates of each ``field.nc``, of each CSV, and of each JSON/Markdown summary with
run times, the output folder and the checkout's path removed.  ``--against`` compares with an earlier run
and exits 1 on any difference.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

_TIME_KEY = re.compile(r"(time|seconds|elapsed|_s$|duration|version)", re.I)
_TIME_TEXT = re.compile(r"\d+(\.\d+)?\s*(s|seconds|min)\b")


def _scrub(o, out):
    if isinstance(o, dict):
        return {k: _scrub(v, out) for k, v in o.items() if not _TIME_KEY.search(k)}
    if isinstance(o, list):
        return [_scrub(v, out) for v in o]
    if isinstance(o, str):
        return o.replace(str(out), "OUT").replace(str(ROOT), "ROOT")
    return o


def _hash_bytes(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()[:16]


def fingerprint_file(p: Path, out: Path) -> str:
    """The hash of one output file, with run times, the output folder and the checkout's path removed."""
    if p.suffix == ".nc":
        import xarray as xr

        h = hashlib.sha256()
        with xr.open_dataset(p, engine="scipy") as ds:
            for name in sorted(list(ds.coords) + list(ds.data_vars)):
                h.update(name.encode())
                h.update(ds[name].values.tobytes())
        return h.hexdigest()[:16]
    if p.suffix == ".json":
        return _hash_bytes(json.dumps(_scrub(json.loads(p.read_text()), out), sort_keys=True).encode())
    if p.suffix in (".md", ".txt"):
        text = p.read_text().replace(str(out), "OUT").replace(str(ROOT), "ROOT")
        return _hash_bytes(_TIME_TEXT.sub("T", text).encode())
    return _hash_bytes(p.read_bytes().replace(str(out).encode(), b"OUT").replace(str(ROOT).encode(), b"ROOT"))


def _run(args, **kw):
    r = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, **kw)
    if r.returncode:
        raise SystemExit(f"fingerprints: {' '.join(args)} failed:\n{r.stderr[-2000:]}")


def collect(work: Path) -> dict:
    from model import list_scenes

    jobs = {"demo": ["pipelines/demo.py", "-o", str(work / "demo")]}
    for name in ("closed_h10", "open_y066"):
        jobs[f"ensemble_{name}"] = ["pipelines/simulate.py", name, "--method", "ensemble", "-n", "40",
                                    "--seed", "3", "-o", str(work / f"ensemble_{name}")]
    ref = ROOT / "data_synthetic" / "reference" / "excavation_closed_h10"
    jobs["excavation"] = ["pipelines/analyze_excavation.py", str(ref / "photos"), str(ref / "layers.csv"),
                          "-q", "-o", str(work / "excavation")]
    for name in list_scenes():
        jobs[f"narrow_band_{name}"] = ["pipelines/simulate.py", name, "--method", "narrow-band",
                                       "-o", str(work / f"narrow_band_{name}")]
    prints = {}
    for key, args in jobs.items():
        print(f"fingerprints: {key}", file=sys.stderr, flush=True)
        _run(args)
        folder = work / key
        for p in sorted(folder.rglob("*")):
            if p.is_file() and p.suffix in (".nc", ".csv", ".json", ".md", ".gz"):
                prints[f"{key}/{p.relative_to(folder)}"] = fingerprint_file(p, folder)
    return prints


def main(argv=None):
    ap = argparse.ArgumentParser(prog="fingerprints.py", description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="write the fingerprints to this JSON file")
    ap.add_argument("--against", help="compare with the fingerprints in this JSON file")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="granmri-fp-") as tmp:
        prints = collect(Path(tmp))
    for k, v in prints.items():
        print(f"{v}  {k}")
    if a.out:
        Path(a.out).write_text(json.dumps(prints, indent=1, sort_keys=True) + "\n")
    if a.against:
        old = json.loads(Path(a.against).read_text())
        diff = sorted(k for k in set(old) | set(prints) if old.get(k) != prints.get(k))
        for k in diff:
            print(f"DIFFERENT  {k}: {old.get(k)} -> {prints.get(k)}")
        print(f"fingerprints: {len(prints)} outputs, {len(diff)} different from {a.against}")
        return 1 if diff else 0
    print(f"fingerprints: {len(prints)} outputs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
