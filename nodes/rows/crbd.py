"""`rowpilot eval crbd DIR --out RESULTS [--split train|test]`: the image-space detector on CRBD.

Runs `vanishing.detect_image_pattern` over every image in DIR/Images (or those of one split of
DIR/split.tsv), writes RESULTS/<stem>.tmg in the dataset's result format (240 lines of the three
adjacent rows around the centre) and, where DIR/GT data/<stem>.crp exists, prints the image's CRDA
(our port of CRDA.m, `crda.py`). Last line: `summary: images=<n> mean_crda=<x>`.
`--baseline` scores the shipped TMGEM results instead of running the detector; `--variant session1`
runs the first session's detector (test 0.7598, train 0.7965).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from rowpilot.nodes.rows.crda import crda, load_matrix, write_tmg
from rowpilot.nodes.rows.vanishing import VanishingParams, detect_image_pattern

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")

# CRBD's pixel convention: createGTImage.m marks ground-truth position u at the 1-based pixel
# floor(u) + 1, i.e. the 0-based pixel j covers [j, j + 1) and its centre is j + 0.5. Our detector
# works in pixel-centre coordinates (pixel j at u = j), so a result is shifted by +0.5 px for the .tmg.
CRBD_PIXEL_ORIGIN_PX = 0.5

# selectable detectors: name -> (parameters, pixel origin added to the .tmg)
VARIANTS = {
    "default": (VanishingParams(), CRBD_PIXEL_ORIGIN_PX),
    # session 1's detector exactly as scored then (no pixel-origin correction, global polynomial)
    "session1": (VanishingParams(coarse_fft=False, refine="poly", track_passes=0,
                                             follow_passes=0, refine_index=""), 0.0),
}


def read_split(directory: Path) -> dict[str, str]:
    """stem -> split name from DIR/split.tsv (empty where the file is absent)."""
    path = directory / "split.tsv"
    if not path.exists():
        return {}
    out = {}
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        parts = line.split("\t")
        if len(parts) != 2:
            raise ValueError(f"{path}:{n}: expected 'stem<TAB>split', found {line!r}")
        out[parts[0].strip()] = parts[1].strip()
    return out


def images(directory: Path, split: str | None) -> list[Path]:
    folder = directory / "Images"
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no Images folder (expected the CRBD layout: Images/, GT data/)")
    found = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if split is not None:
        names = read_split(directory)
        if not names:
            raise FileNotFoundError(f"{directory / 'split.tsv'}: needed for --split {split}")
        found = [p for p in found if names.get(p.stem) == split]
    return found


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="rowpilot eval crbd", description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", type=Path, help="CRBD folder (with Images/, and GT data/ to score)")
    ap.add_argument("--out", type=Path, required=True, help="folder for the <stem>.tmg results")
    ap.add_argument("--split", choices=("train", "test"), help="only the images of this split of split.tsv")
    ap.add_argument("--baseline", action="store_true", help="score DIR/TMGEM results instead of detecting")
    ap.add_argument("--variant", choices=sorted(VARIANTS), default="default",
                    help="detector variant (session1: the first session's detector and figures)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="override a VanishingParams field (e.g. --set band_px=8)")
    args = ap.parse_args(argv)

    overrides = {}
    fields = VanishingParams.__dataclass_fields__
    for item in args.set:
        name, _, value = item.partition("=")
        if name not in fields:
            print(f"rowpilot eval crbd: --set {item}: no parameter {name!r}; expected one of {sorted(fields)}",
                  file=sys.stderr)
            return 2
        kind = type(getattr(VanishingParams(), name))
        overrides[name] = (value.lower() in ("1", "true", "yes")) if kind is bool else kind(value)
    base, origin_px = VARIANTS[args.variant]
    params = dataclasses.replace(base, **overrides)

    try:
        paths = images(args.dir, args.split)
    except (FileNotFoundError, ValueError) as e:
        print(f"rowpilot eval crbd: {e}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    scores, times = [], []
    for path in paths:
        if args.baseline:
            U = load_matrix(args.dir / "TMGEM results" / f"{path.stem}.tmg")
        else:
            bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if bgr is None:
                print(f"{path}: not a readable image, skipped", file=sys.stderr)
                continue
            t0 = time.perf_counter()
            pattern = detect_image_pattern(bgr, params)
            times.append(time.perf_counter() - t0)
            U = pattern.central_rows(bgr.shape[1]) + origin_px
        write_tmg(args.out / f"{path.stem}.tmg", U)
        gt = args.dir / "GT data" / f"{path.stem}.crp"
        if gt.exists():
            score = crda(U, load_matrix(gt))
            scores.append(score)
            print(f"{path.stem} crda={score:.4f}")
        else:
            print(f"{path.stem} written (no ground truth)")
    if times:
        print(f"ms_per_image_median={1000 * float(np.median(times)):.1f}")
    mean = float(np.mean(scores)) if scores else float("nan")
    print(f"summary: images={len(paths)} mean_crda={mean:.4f}")
    return 0
