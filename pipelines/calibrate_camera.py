#!/usr/bin/env python3
"""Calibrate the excavation camera from photos of a flat board and write it into the rig.

    calibrate_camera.py PHOTOS/ --board chessboard:COLSxROWS:SQUAREmm --rig RIG.json [--k3]
    calibrate_camera.py PHOTOS/ --board charuco:COLSxROWS:SQUAREmm:MARKERmm[:DICT] --rig RIG.json

PHOTOS/ holds a dozen or more photos of the board taken with the camera, lens and zoom
that take the layer photos (the board tilted in several directions, filling the picture
from corner to corner).  A chessboard is given by its *inner* corners (a board of 10 x 7
squares has 9 x 6) and its square size; a ChArUco board by its squares, square and marker
sizes (and the ArUco dictionary, default DICT_4X4_50).

The intrinsics (fx, fy, cx, cy), the lens distortion (k1, k2, p1, p2; k3 only with
--k3) and the calibration's image size are written into RIG.json in place, atomically,
the markers and everything else kept, with a ``calibration`` record (board, photos
used, reprojection error).  Prints one line: the photos used and the RMS reprojection
error in px.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from granmri.cli import InputError, run_cli  # noqa: E402


def parse(argv):
    ap = argparse.ArgumentParser(prog="calibrate_camera.py", description=__doc__.splitlines()[1])
    ap.add_argument("photos", help="folder of board photos (.jpg, .png, .tif, .bmp)")
    ap.add_argument("--board", required=True,
                    help="chessboard:COLSxROWS:SQUAREmm (inner corners) or charuco:COLSxROWS:SQUAREmm:MARKERmm[:DICT]")
    ap.add_argument("--rig", required=True, help="rig JSON to write the camera into (in place)")
    ap.add_argument("--k3", action="store_true", help="fit the sixth-order radial term k3 too (default: k3 = 0)")
    ap.add_argument("--min-photos", type=int, default=5, help="fewest photos with the board found (default 5)")
    ap.add_argument("--dry-run", action="store_true", help="print the result, do not write the rig")
    a = ap.parse_args(argv)
    if a.min_photos < 3:
        raise InputError(f"--min-photos must be at least 3, got {a.min_photos}")
    return a


def main(argv):
    args = parse(argv)
    from granmri.excavation import apply_calibration, calibrate_camera, load_rig, parse_board, save_rig

    board = parse_board(args.board)
    rig_path = Path(args.rig)
    rig = load_rig(rig_path)  # refuse a bad rig before the work
    cal = calibrate_camera(args.photos, board, fix_k3=not args.k3, min_photos=args.min_photos)
    new = apply_calibration(rig, cal)
    if not args.dry_run:
        save_rig(new, rig_path)
    fx, fy, cx, cy = cal.camera
    k1, k2, p1, p2, k3 = cal.distortion
    worst = max(cal.per_photo_px, key=cal.per_photo_px.get)
    print(f"calibrate_camera.py: {len(cal.per_photo_px)} of {len(cal.per_photo_px) + len(cal.rejected)} photos "
          f"({cal.n_corners} corners), reprojection RMS {cal.rms_px:.3f} px (worst {Path(worst).name} "
          f"{cal.per_photo_px[worst]:.3f} px); {cal.image_size[0]}x{cal.image_size[1]} px, f = {fx:.1f}, {fy:.1f} px, "
          f"c = {cx:.1f}, {cy:.1f} px, k1 = {k1:.4f}, k2 = {k2:.4f}, p1 = {p1:.5f}, p2 = {p2:.5f}, k3 = {k3:.4f}"
          f"{'' if args.k3 else ' (fixed)'} -> {'(dry run, not written)' if args.dry_run else rig_path}")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, prog="calibrate_camera.py"))
