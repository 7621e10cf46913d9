"""Does a VO probe fit on one set of episodes transfer to another? The fit-on x tested-on matrix of held-out skill.

The evaluation's VO probe (eval/vo_probe.py) is fit on some episodes and scored on others. This script fits it
on each dataset given (80 % of its episodes, the suite's split) and scores it on every dataset (the other 20 %
of its own, all episodes of the others), for the raw-pixel and oracle rows and for any exported models, at one
frame gap. Datasets that differ in one thing at a time tell what a probe's number depends on: e.g. the built-in
field scenes of one generator seed (one field: the same rows, plant gaps, soil and tree line in every episode)
at two episode lengths, and another seed's field at both lengths.

    python scripts/vo_transfer.py --dataset w3_long=outputs/study_cpu/data/field_val \
        --dataset w3_short=DIR --dataset w7_short=DIR --dataset w7_long=DIR [--policy NAME=EXPORT ...] \
        --vo-gap 5 --out docs/results/scaling/vo_transfer.json

Prints one matrix per row (raw pixels, oracle, each model) and writes them, with the datasets' descriptions,
as JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lerobot_depth_wm.common.json_default import json_default
from lerobot_depth_wm.eval import suite
from lerobot_depth_wm.eval.data import LatentCache, encode_dataset, load_dataset, load_policy, parse_source


def skill_matrix(rows: dict[str, dict]) -> dict[str, dict[str, float]]:
    """{fit_on: {tested_on: probe result}} -> {fit_on: {tested_on: held-out skill}}."""
    return {fit: {test: r["heldout_skill"]["value"] for test, r in tested.items()} for fit, tested in rows.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", action="append", required=True, metavar="NAME=ROOT",
                        help="a LeRobotDataset with delta_pose (repeat; at least 2)")
    parser.add_argument("--policy", action="append", default=[], metavar="NAME=EXPORT",
                        help="an exported model whose latents are probed too (repeat)")
    parser.add_argument("--vo-gap", type=int, default=5, help="frames t and t+gap form a pair (default 5)")
    parser.add_argument("--out", type=Path, help="write the matrices as JSON here")
    args = parser.parse_args()

    data = {}
    for spec in args.dataset:
        source = parse_source(spec, what="--dataset")
        data[source.name] = load_dataset(source)
    names = list(data)
    if len(names) < 2:
        parser.error("give at least 2 --dataset")
    skipped: list[str] = []
    options = {d: suite.EvalOptions(metrics=("vo",), probe_train=d, vo_gap=args.vo_gap) for d in names}
    rows = {"raw pixels": {}, "oracle": {}}
    small = {d: suite._small_frames(ds) for d, ds in data.items()}  # decoded once for every fit
    for d in names:
        rows["raw pixels"][d] = suite._vo_raw_pixels(data, options[d], skipped, small)
        rows["oracle"][d] = suite._vo_oracle(data, options[d], skipped)
    for spec in args.policy:
        source = parse_source(spec)
        model = load_policy(source)
        encoded = {d: encode_dataset(model, ds, LatentCache(None)) for d, ds in data.items()}
        rows[source.name] = {d: suite._vo_for_model(encoded, options[d], skipped, source.name) for d in names}

    matrices = {row: skill_matrix(fits) for row, fits in rows.items()}
    for row, matrix in matrices.items():
        print(f"\n{row}: held-out skill at gap {args.vo_gap} (rows: fit on 80 % of; columns: tested on)")
        print(" " * 12 + "".join(f"{t:>12s}" for t in names))
        for fit in names:
            print(f"{fit:>12s}" + "".join(f"{matrix[fit].get(t, float('nan')):12.3f}" for t in names))
    for line in skipped:
        print(f"skipped: {line}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        record = {"vo_gap": args.vo_gap, "datasets": {d: ds.describe() for d, ds in data.items()},
                  "heldout_skill": matrices, "skipped": skipped}
        args.out.write_text(json.dumps(record, indent=1, default=json_default) + "\n")


if __name__ == "__main__":
    main()
