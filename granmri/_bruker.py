"""Bruker ParaVision scan folders: 2dseq decoded with visu_pars (private; use granmri.io)."""

from __future__ import annotations

from pathlib import Path


def _pdata_dirs(p: Path):
    pd = p / "pdata"
    if not pd.is_dir():
        return []
    return sorted((d for d in pd.iterdir() if d.is_dir() and d.name.isdigit()), key=lambda d: int(d.name))


def is_paravision_dir(p) -> bool:
    """True if ``p`` looks like a ParaVision scan folder or a pdata/N folder."""
    p = Path(p)
    if (p / "2dseq").exists() or (p / "visu_pars").exists():
        return True
    return bool(_pdata_dirs(p)) or (p / "acqp").exists() or (p / "method").exists()
