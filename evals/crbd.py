"""`rowpilot eval crbd DIR --out RESULTS [--split train|test]`: the image-space detector on CRBD.

Runs `vanishing.detect_image_pattern` over every image in DIR/Images (or those of one split of
DIR/split.tsv), writes RESULTS/<stem>.tmg in the dataset's result format (240 lines of the three
adjacent rows around the centre) and, where DIR/GT data/<stem>.crp exists, prints the image's CRDA
(our port of CRDA.m, evals/crda.py). Last line: `summary: images=<n> mean_crda=<x>`.
`--baseline` scores the shipped TMGEM results instead of running the detector; `--variant session1`
runs the first session's detector (test 0.7598, train 0.7965), `--variant session3` the third's
(test 0.8074, train 0.8234).

`--cv` (train images only) scores every detector choice in CV_CANDIDATES on every train image, then
k-fold cross-validates the choosing: each fold's images are scored with the candidate that has the
best mean on the other folds. Last line `summary: images=56 folds=5 cv_mean_crda=<x> chosen=<name>
train_mean_crda=<y>`: x estimates what choosing on train gives on images not chosen on, `chosen` is
the candidate with the best mean over all the train images, y its (optimistic) train mean.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from rowpilot.evals.crda import crda, load_matrix, write_tmg
from rowpilot.nodes.rows.vanishing import VanishingParams, _coarse, _profiles, _refined, detect_image_pattern

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")

# CRBD's pixel convention: createGTImage.m marks ground-truth position u at the 1-based pixel
# floor(u) + 1, i.e. the 0-based pixel j covers [j, j + 1) and its centre is j + 0.5. Our detector
# works in pixel-centre coordinates (pixel j at u = j), so a result is shifted by +0.5 px for the .tmg.
CRBD_PIXEL_ORIGIN_PX = 0.5

# selectable detectors: name -> (parameters, pixel origin added to the .tmg)
VARIANTS = {
    "default": (VanishingParams(), CRBD_PIXEL_ORIGIN_PX),
    # session 1's detector exactly as scored then (no pixel-origin correction, global polynomial)
    "session1": (VanishingParams(coarse_fft=False, refine="poly", refine_index=""), 0.0),
    # the third session's default (train 0.8234, test 0.8074), before `--cv` chose λ_c = 1e4
    "session3": (VanishingParams(track_lambda_c=1e3), CRBD_PIXEL_ORIGIN_PX),
}


# the choices the detector made on train (package README), each as the alternative it was chosen over;
# `--cv` cross-validates choosing among them. Only refinement fields: the coarse search is shared.
CV_CANDIDATES = {
    "default": {},
    "gcv-smoothing": {"track_smoothing": "gcv"},  # λ per image instead of the two tuned on train
    "exg-refine": {"refine_index": ""},  # the refinement on ExG, as the coarse search
    "lambda-c-1e2": {"track_lambda_c": 1e2},
    "lambda-c-1e3": {"track_lambda_c": 1e3},  # the third session's default (`--variant session3`)
    "poly-refine": {"refine": "poly"},  # one global cubic c(v), quadratic d(v)
}
# VanishingParams fields that `_coarse` reads; a candidate may not change them
COARSE_FIELDS = ("index", "smooth_px", "row_step", "spacing_min_px", "spacing_max_px", "spacing_top_min_px",
                 "vp_min_px", "vp_max_px", "vp_steps", "spacing_steps", "max_slope", "normalise_rows",
                 "coarse_fft")


def cross_validate(table: dict[str, dict[str, float]], folds: int) -> tuple[float, list[tuple[str, float]]]:
    """k-fold cross-validation of choosing the candidate with the best mean CRDA.

    table: image -> candidate -> CRDA (every image has every candidate). Folds interleave the images in
    sorted order (image i is in fold i mod k; k = the image count is leave-one-out). Returns the mean CRDA
    of every image under the candidate chosen without it, and per fold (chosen candidate, its mean there).
    """
    stems = sorted(table)
    if not 2 <= folds <= len(stems):
        raise ValueError(f"folds must be in 2..{len(stems)} (the images), found {folds}")
    names = list(table[stems[0]])
    held_scores, per_fold = [], []
    for k in range(folds):
        held = stems[k::folds]
        rest = [s for n, s in enumerate(stems) if n % folds != k]
        # ties go to the first candidate in table order (the default first)
        chosen = max(names, key=lambda c: (float(np.mean([table[s][c] for s in rest])), -names.index(c)))
        scores = [table[s][chosen] for s in held]
        held_scores += scores
        per_fold.append((chosen, float(np.mean(scores))))
    return float(np.mean(held_scores)), per_fold


def _score_candidates(job: tuple[Path, Path, dict[str, VanishingParams], float]) -> tuple[str, dict[str, float]]:
    """CRDA of each candidate on one image, the coarse search run once per distinct coarse setting."""
    path, gt_path, candidates, origin_px = job
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"{path}: not a readable image")
    gt = load_matrix(gt_path)
    coarse_cache: dict[tuple, tuple] = {}
    out = {}
    for name, params in candidates.items():
        key = tuple(getattr(params, f) for f in COARSE_FIELDS)
        if key not in coarse_cache:
            coarse_cache[key] = _coarse(_profiles(bgr, params), params)
        f = _profiles(bgr, dataclasses.replace(params, index=params.refine_index or params.index))
        out[name] = crda(_refined(f, coarse_cache[key], params).central_rows(bgr.shape[1]) + origin_px, gt)
    return path.stem, out


def _detect_one(job: tuple[Path, Path, VanishingParams, float, bool]):
    """(path, the (240, 3) result or None where the image is unreadable, detection seconds or None)."""
    path, directory, params, origin_px, baseline = job
    if baseline:
        return path, load_matrix(directory / "TMGEM results" / f"{path.stem}.tmg"), None
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        return path, None, None
    t0 = time.perf_counter()
    pattern = detect_image_pattern(bgr, params)
    return path, pattern.central_rows(bgr.shape[1]) + origin_px, time.perf_counter() - t0


def cv_main(directory: Path, base: VanishingParams, origin_px: float, folds: int, jobs: int) -> int:
    paths = images(directory, "train")
    missing = [p.stem for p in paths if not (directory / "GT data" / f"{p.stem}.crp").exists()]
    if not paths or missing:
        print(f"rowpilot eval crbd --cv: needs train images with ground truth; missing for {missing[:5]}",
              file=sys.stderr)
        return 2
    candidates = {n: dataclasses.replace(base, **o) for n, o in CV_CANDIDATES.items()}
    work = [(p, directory / "GT data" / f"{p.stem}.crp", candidates, origin_px) for p in paths]
    table = {}
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for stem, scores in pool.map(_score_candidates, work):
            table[stem] = scores
            print(stem, " ".join(f"{n}={x:.4f}" for n, x in scores.items()), flush=True)
    means = {n: float(np.mean([table[s][n] for s in table])) for n in candidates}
    for n, m in means.items():
        print(f"candidate {n}: train_mean_crda={m:.4f}")
    cv, per_fold = cross_validate(table, folds)
    for k, (chosen, m) in enumerate(per_fold):
        print(f"fold {k}: chosen={chosen} held_out_mean_crda={m:.4f}")
    chosen = max(means, key=lambda n: (means[n], -list(means).index(n)))
    print(f"summary: images={len(table)} folds={folds} cv_mean_crda={cv:.4f} chosen={chosen} "
          f"train_mean_crda={means[chosen]:.4f}")
    return 0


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
    ap.add_argument("--out", type=Path, help="folder for the <stem>.tmg results")
    ap.add_argument("--split", choices=("train", "test"), help="only the images of this split of split.tsv")
    ap.add_argument("--baseline", action="store_true", help="score DIR/TMGEM results instead of detecting")
    ap.add_argument("--variant", choices=sorted(VARIANTS), default="default",
                    help="detector variant (session1 / session3: earlier sessions' detectors, README figures)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="override a VanishingParams field (e.g. --set band_px=8)")
    ap.add_argument("--cv", action="store_true",
                    help="cross-validate choosing among CV_CANDIDATES on the train images (no --out needed)")
    ap.add_argument("--folds", type=int, default=5, help="--cv: folds (the image count = leave-one-out)")
    ap.add_argument("--jobs", type=int, default=1, help="images scored in parallel processes")
    args = ap.parse_args(argv)
    if args.cv and (args.split == "test" or args.baseline):
        print("rowpilot eval crbd: --cv chooses on the train images only (no --split test, no --baseline)",
              file=sys.stderr)
        return 2
    if not args.cv and args.out is None:
        print("rowpilot eval crbd: --out is required (except with --cv)", file=sys.stderr)
        return 2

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
    if args.cv:
        try:
            return cv_main(args.dir, params, origin_px, args.folds, max(args.jobs, 1))
        except (FileNotFoundError, ValueError) as e:
            print(f"rowpilot eval crbd: {e}", file=sys.stderr)
            return 2

    try:
        paths = images(args.dir, args.split)
    except (FileNotFoundError, ValueError) as e:
        print(f"rowpilot eval crbd: {e}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    scores, times = [], []
    jobs = [(path, args.dir, params, origin_px, args.baseline) for path in paths]
    with ProcessPoolExecutor(max_workers=max(args.jobs, 1)) as pool:
        for path, U, seconds in pool.map(_detect_one, jobs):
            if U is None:
                print(f"{path}: not a readable image, skipped", file=sys.stderr)
                continue
            if seconds is not None:
                times.append(seconds)
            write_tmg(args.out / f"{path.stem}.tmg", U)
            gt = args.dir / "GT data" / f"{path.stem}.crp"
            if gt.exists():
                score = crda(U, load_matrix(gt))
                scores.append(score)
                print(f"{path.stem} crda={score:.4f}", flush=True)
            else:
                print(f"{path.stem} written (no ground truth)", flush=True)
    if times:
        print(f"ms_per_image_median={1000 * float(np.median(times)):.1f}")
    mean = float(np.mean(scores)) if scores else float("nan")
    print(f"summary: images={len(paths)} mean_crda={mean:.4f}")
    return 0
