"""Running the command-line programs of pipelines/ as a user would: a fresh Python
process in the checkout, output captured."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run_program(name, *args, timeout=300, env=None):
    """Run ``pipelines/<name>`` with ``args`` (converted to str) from the checkout's root;
    returns the ``subprocess.CompletedProcess`` (text stdout and stderr)."""
    return subprocess.run([sys.executable, str(ROOT / "pipelines" / name), *map(str, args)], capture_output=True,
                          text=True, cwd=ROOT, timeout=timeout, env=env)
