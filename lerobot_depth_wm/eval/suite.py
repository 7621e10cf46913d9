"""The evaluation suite: every model on every dataset, one results.json, one report.md, the plots.

`evaluate(policies, datasets, out_dir, options)` is what `depth-wm eval`, `depth-wm compare` and the demo
call. Models are loaded one at a time; each encodes every frame of every dataset once (plus the two image
perturbations when surprise is asked for), the metrics then work on the cached latents.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from lerobot_depth_wm.common.blas_threads import single_blas_thread
from lerobot_depth_wm.common.errors import ConfigError
from lerobot_depth_wm.eval import geometry as geometry_mod
from lerobot_depth_wm.eval import plots, report
from lerobot_depth_wm.eval import spread as spread_mod
from lerobot_depth_wm.eval import rollout as rollout_mod
from lerobot_depth_wm.eval import surprise as surprise_mod
from lerobot_depth_wm.eval import vo_probe
from lerobot_depth_wm.eval.data import (
    DELTA_POSE_KEY,
    RGB_KEY,
    EncodedDataset,
    LatentCache,
    encode_dataset,
    load_dataset,
    load_policy,
    parse_source,
)
from lerobot_depth_wm.common.json_default import json_default
from lerobot_depth_wm.common.safe_write import writes_output

METRICS = ("vo", "surprise", "rollout", "geometry", "spread")  # spread (eval/spread.py) is always computed


@dataclass
class EvalOptions:
    """Everything that changes the numbers (all of it is recorded in results.json["settings"]).

    Args:
        metrics: subset of METRICS.
        probe_train: dataset name the VO probe is fit on (its training episodes); None = each dataset's own
            episode split.
        probe_test_fraction: fraction of episodes held out from the probe-training dataset.
        revision: default Hub revision for sources given without `@REVISION`.
        image_key: the RGB camera key of the datasets.
        device: "cuda" / "cpu"; None = cuda when available.
        batch_size: frames per encoder batch.
        cache_dir: latent cache folder; None = `<out_dir>/cache`; "" disables the disk cache.
        n_bootstrap: bootstrap resamples per interval.
        seed: seeds splits, subsampling and teleport targets.
        vo_gap: VO probe pairs are frames t and t+vo_gap (target: the delta_pose composed over vo_gap steps).
    """

    metrics: tuple[str, ...] = METRICS
    probe_train: str | None = None
    probe_test_fraction: float = vo_probe.DEFAULT_TEST_FRACTION
    revision: str | None = None
    image_key: str = RGB_KEY
    device: str | None = None
    batch_size: int = 64
    cache_dir: str | None = None
    n_bootstrap: int = 1000
    seed: int = 0
    surprise: surprise_mod.SurpriseSettings = field(default_factory=surprise_mod.SurpriseSettings)
    rollout: rollout_mod.RolloutSettings = field(default_factory=rollout_mod.RolloutSettings)
    geometry: geometry_mod.GeometrySettings = field(default_factory=geometry_mod.GeometrySettings)
    plots: bool = True
    vo_gap: int = vo_probe.DEFAULT_GAP

    def __post_init__(self):
        unknown = [m for m in self.metrics if m not in METRICS]
        if unknown or not self.metrics:
            raise ConfigError(f"--metrics: unknown {unknown or 'empty list'}; choose from {','.join(METRICS)}.")
        if int(self.vo_gap) < 1:
            raise ConfigError(f"--vo-gap {self.vo_gap}: the VO probe's frame gap must be >= 1.")


def _as_specs(items) -> list[str]:
    """Accept {name: location} or ["name=location", ...]."""
    if isinstance(items, dict):
        return [f"{k}={v}" for k, v in items.items()]
    return list(items)


def _vo_rows(splits: dict[str, vo_probe.ProbeSplit], options: EvalOptions, skipped: list[str], row: str) -> dict:
    """One probe row: {dataset: result} with the suite's splits (each dataset's own, or --probe-train's)."""
    out = {}
    fit_on = "" if options.probe_train is None else f" (probe-train {options.probe_train})"
    for d, result in vo_probe.probe_each(splits, options.probe_train, test_fraction=options.probe_test_fraction,
                                         seed=options.seed, gap=options.vo_gap,
                                         n_bootstrap=options.n_bootstrap).items():
        if isinstance(result, vo_probe.ProbeError):
            skipped.append(f"VO probe of {row} on {d}{fit_on}: {result}")
        else:
            out[d] = result.to_dict()
    return out


def _latent_splits(encoded: dict[str, EncodedDataset], key: str = "rgb") -> dict[str, vo_probe.ProbeSplit]:
    return {d: vo_probe.ProbeSplit(e.latents[key], e.delta_pose, e.episode_index, d)
            for d, e in encoded.items() if e.delta_pose is not None}


def _vo_for_model(encoded: dict[str, EncodedDataset], options: EvalOptions, skipped: list[str], model: str) -> dict:
    for d, e in encoded.items():
        if e.delta_pose is None:
            skipped.append(f"VO probe on {d} (no delta_pose feature)")
    return _vo_rows(_latent_splits(encoded), options, skipped, model)


def _vo_oracle(data: dict, options: EvalOptions, skipped: list[str]) -> dict:
    """The oracle row: observation.state pairs, as the pose of t+k in the frame of t (see eval/vo_probe.py)."""
    splits = {d: vo_probe.ProbeSplit(ds.state, ds.delta_pose, ds.episode_index, d, "relative_pose")
              for d, ds in data.items() if ds.delta_pose is not None and ds.state is not None}
    if options.probe_train is not None and options.probe_train not in splits:
        skipped.append(f"VO oracle row (--probe-train {options.probe_train} has no observation.state)")
        return {}
    skipped += [f"VO oracle row on {d} (no observation.state)" for d, ds in data.items()
                if ds.delta_pose is not None and ds.state is None]
    return _vo_rows(splits, options, skipped, "oracle")


def _small_frames(ds) -> np.ndarray:
    """(n, 3 S S) uint8: every frame of `ds` resized to S = RAW_PIXEL_SIZE px (one decode per frame)."""
    import torch
    import torch.nn.functional as F
    from tqdm import tqdm

    size, out = vo_probe.RAW_PIXEL_SIZE, []
    bar = tqdm(total=ds.n_frames, desc=f"raw pixels of {ds.name}", unit="frame")
    for _, frames in ds.iter_frames():
        x = F.interpolate(frames.float() / 255.0, size=(size, size), mode="bilinear", antialias=True, align_corners=False)
        out.append((x.flatten(1).clamp(0, 1) * 255).round().to(torch.uint8).numpy())  # (k, 3 S S) uint8
        bar.update(len(frames))
    bar.close()
    return np.concatenate(out)


def _vo_raw_pixels(data: dict, options: EvalOptions, skipped: list[str], frames: dict | None = None) -> dict:
    """The raw-pixel row: PCA of frames, fit on the probe-training episodes only; pairs and differences.

    `frames`: each dataset's `_small_frames`, when the caller already decoded them (else decoded here)."""
    have = {d: ds for d, ds in data.items() if ds.delta_pose is not None}
    frames = frames if frames is not None else {d: _small_frames(ds) for d, ds in have.items()}

    def pca_on(d):
        tr, _ = vo_probe.split_episodes(have[d].episode_index, options.probe_test_fraction, options.seed)
        return vo_probe.PixelPCA(frames[d][np.isin(have[d].episode_index, tr)], seed=options.seed)

    def split(d, pca):
        return vo_probe.ProbeSplit(pca.transform(frames[d]), have[d].delta_pose, have[d].episode_index, d, "concat_diff")

    fit_on = [options.probe_train] if options.probe_train is not None else list(have)
    out = {}
    for d in fit_on:
        try:
            pca = pca_on(d)
        except vo_probe.ProbeError as err:
            skipped.append(f"VO raw-pixel row on {d}: {err}")
            continue
        tested = list(have) if options.probe_train is not None else [d]
        out.update(_vo_rows({t: split(t, pca) for t in tested}, options, skipped, "raw pixels"))
    return out


@writes_output("out_dir", what="--out")  # one evaluation per --out at a time; full disk, signals: common/safe_write.py
@single_blas_thread  # 192-d linear algebra: OpenBLAS's threads only spin (common/blas_threads.py)
def evaluate(policies, datasets, out_dir, options: EvalOptions | None = None, *, overwrite: bool = False) -> dict:
    """Evaluate every policy on every dataset and write results.json, report.md and the PNG plots.

    Args:
        policies: {name: local folder or Hub repo id[@revision]} or ["name=location", ...].
        datasets: same form, LeRobotDatasets following the dataset contract.
        out_dir: output folder; files appear only when the whole evaluation succeeded.
        options: EvalOptions (defaults: all metrics, the paper's horizons 10 and 20).
        overwrite: replace an existing results.json in out_dir.
    Returns:
        the results dictionary written to results.json.
    """
    options = options or EvalOptions()
    out_dir = Path(out_dir)
    if (out_dir / "results.json").exists() and not overwrite:
        raise ConfigError(f"{out_dir / 'results.json'} exists. Choose another --out or pass --overwrite.")
    model_sources = [parse_source(s, options.revision, "--policy") for s in _as_specs(policies)]
    data_sources = [parse_source(s, options.revision, "--dataset") for s in _as_specs(datasets)]
    for what, srcs in (("--policy", model_sources), ("--dataset", data_sources)):
        names = [s.name for s in srcs]
        if not srcs or len(set(names)) != len(names):
            raise ConfigError(f"{what}: give at least one, with distinct names (got {names}).")
    if options.probe_train is not None and options.probe_train not in [s.name for s in data_sources]:
        raise ConfigError(
            f"--probe-train {options.probe_train!r} is not one of the --dataset names {[s.name for s in data_sources]}."
        )
    if "geometry" in options.metrics and len(data_sources) < 2:
        raise ConfigError("--metrics geometry compares domains: give at least two --dataset entries (or drop geometry).")
    cache_dir = out_dir / "cache" if options.cache_dir is None else (Path(options.cache_dir) if options.cache_dir else None)
    cache = LatentCache(cache_dir)

    start = time.time()
    data = {s.name: load_dataset(s, options.image_key) for s in data_sources}
    if options.probe_train is not None and data[options.probe_train].delta_pose is None:
        raise ConfigError(f"--probe-train {options.probe_train!r} has no delta_pose feature to fit the probe on.")
    no_pose = [d for d, ds in data.items() if ds.delta_pose is None]
    if "vo" in options.metrics and no_pose:  # said before any encoding: fail if nothing else can run
        note = f"--dataset {', '.join(no_pose)} has no `{DELTA_POSE_KEY}` feature, the VO probe's target"
        if len(no_pose) == len(data) and set(options.metrics) == {"vo"}:
            raise ConfigError(f"{note}; --metrics vo has nothing to evaluate. Convert with `depth-wm convert` "
                              "(which writes it) or choose other --metrics.")
        print(f"WARNING: {note}; the VO probe skips it (listed under Skipped in the report).", file=sys.stderr)
    variants = {}
    if "surprise" in options.metrics:
        s = options.surprise
        transforms = surprise_mod.image_perturbations(s)
        variants = {
            "brightness": (f"brightness{s.brightness_delta:g}", transforms["brightness"]),
            "color_swap": ("colorswap" + "".join(map(str, s.color_permutation)), transforms["color_swap"]),
        }

    metrics: dict[str, dict] = {m: {} for m in options.metrics if m != "spread"}  # latent_spread: below
    models_info: dict[str, dict] = {}
    skipped: list[str] = []
    raw_surprise: dict[str, dict] = {}
    rgb_latents: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    sanity: dict[str, dict] = {}  # VO probe sanity rows: {row: {dataset: result}}
    if "vo" in options.metrics:
        sanity["oracle"] = _vo_oracle(data, options, skipped)
        sanity["raw pixels"] = _vo_raw_pixels(data, options, skipped)
    untrained_of: dict[str, str] = {}  # architecture -> its untrained row
    for src in model_sources:
        model = load_policy(src, options.device)
        models_info[src.name] = model.describe()
        encoded = {
            d: encode_dataset(model, ds, cache, variants, options.batch_size) for d, ds in data.items()
        }
        for d, ds in data.items():
            if tuple(ds.describe()["image_shape"][:2]) != model.image_size:
                models_info[src.name].setdefault("notes", []).append(
                    f"{d} frames {ds.describe()['image_shape'][:2]} resized to {list(model.image_size)} (bilinear, antialiased)"
                )
        rgb_latents[src.name] = {d: (e.latents["rgb"], e.episode_index) for d, e in encoded.items()}
        if "vo" in options.metrics:
            metrics["vo"][src.name] = _vo_for_model(encoded, options, skipped, src.name)
            arch = model.architecture()
            if arch not in untrained_of:
                row = f"untrained ({src.name})"
                untrained_of[arch] = row
                twin = model.untrained(vo_probe.UNTRAINED_SEED, row)
                twin_enc = {d: encode_dataset(twin, ds, cache, None, options.batch_size) for d, ds in data.items()}
                sanity[row] = _vo_rows(_latent_splits(twin_enc), options, skipped, row)
                del twin, twin_enc
            models_info[src.name]["untrained_row"] = untrained_of[arch]
            sanity[src.name] = metrics["vo"][src.name]
            if models_info[src.name]["config"].get("encoder_type") == "dinov2":
                view = model.backbone_view()
                cls_enc = {d: encode_dataset(view, ds, cache, None, options.batch_size) for d, ds in data.items()}
                sanity[f"{src.name} (frozen CLS)"] = _vo_rows(_latent_splits(cls_enc), options, skipped, view.name)
                del view, cls_enc
        if "surprise" in options.metrics:
            metrics["surprise"][src.name], raw_surprise[src.name] = {}, {}
            for d, e in encoded.items():
                scores = surprise_mod.compute_surprise(e, model, options.surprise)
                raw_surprise[src.name][d] = scores
                metrics["surprise"][src.name][d] = surprise_mod.surprise_metrics(
                    scores, n_bootstrap=options.n_bootstrap, seed=options.seed
                )
        if "rollout" in options.metrics:
            metrics["rollout"][src.name] = {
                d: rollout_mod.evaluate_rollout(e, model, options.rollout, n_bootstrap=options.n_bootstrap)
                for d, e in encoded.items()
            }
        del model, encoded

    if "vo" in options.metrics:
        metrics["vo_sanity"] = sanity
    metrics["latent_spread"] = {  # cheap and always useful: how many directions each model's latents use
        m: {d: spread_mod.latent_spread(z, e) for d, (z, e) in per_ds.items()} for m, per_ds in rgb_latents.items()
    }
    pca: dict[str, dict[str, dict]] = {}
    if "geometry" in options.metrics:
        for m, per_ds in rgb_latents.items():
            metrics["geometry"][m] = {}
            for a, b in itertools.combinations(per_ds, 2):
                (za, ea), (zb, eb) = per_ds[a], per_ds[b]
                pair = f"{a} vs {b}"
                metrics["geometry"][m][pair] = geometry_mod.geometry_metrics(za, ea, zb, eb, options.geometry)
                pca.setdefault(pair, {})[m] = geometry_mod.pca_2d(za, zb, seed=options.seed)

    settings = {
        "metrics": list(options.metrics),
        "probe_train": options.probe_train,
        "probe_test_fraction": options.probe_test_fraction,
        "vo_lambdas": list(vo_probe.DEFAULT_LAMBDAS),
        "vo_gap": options.vo_gap,
        "vo_raw_pixels": {"size": vo_probe.RAW_PIXEL_SIZE, "components": vo_probe.RAW_PIXEL_COMPONENTS,
                          "max_fit_frames": vo_probe.RAW_PIXEL_MAX_FIT},
        "vo_untrained_seed": vo_probe.UNTRAINED_SEED,
        "surprise": options.surprise.to_dict(),
        "rollout": options.rollout.to_dict(),
        "geometry": options.geometry.to_dict(),
        "n_bootstrap": options.n_bootstrap,
        "confidence": 0.95,
        "seed": options.seed,
        "image_key": options.image_key,
        "batch_size": options.batch_size,
        "device": options.device or ("cuda" if _cuda() else "cpu"),
        "default_revision": options.revision,
    }
    results = {
        "settings": settings,
        "models": models_info,
        "datasets": {d: ds.describe() for d, ds in data.items()},
        "metrics": metrics,
        "skipped": skipped,
        "elapsed_s": round(time.time() - start, 2),
    }
    _write_outputs(out_dir, results, raw_surprise, pca, options)
    return results


def _cuda() -> bool:
    import torch

    return torch.cuda.is_available()


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text)


def _write_outputs(out_dir: Path, results: dict, raw_surprise, pca, options: EvalOptions) -> None:
    """Write everything into a staging folder, then move the files into out_dir (nothing half-written)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    stage = out_dir / f".partial-{os.getpid()}"
    for left in out_dir.glob(".partial-*"):  # this one, or a killed run's (evaluate holds out_dir's lock)
        shutil.rmtree(left, ignore_errors=True)
    stage.mkdir()
    try:
        written: list[str] = []
        m = results["metrics"]
        if options.plots:
            for pair, per_model in pca.items():
                a, b = pair.split(" vs ")
                geo = {model: m["geometry"][model][pair] for model in per_model}
                written.append(plots.plot_subspace(geo, pair, stage / f"geometry_subspace_{_slug(a)}_vs_{_slug(b)}.png").name)
                written.append(plots.plot_pca(per_model, geo, (a, b), stage / f"geometry_pca_{_slug(a)}_vs_{_slug(b)}.png").name)
            if "rollout" in m:
                written.append(plots.plot_rollout(m["rollout"], list(results["datasets"]), stage / "rollout.png").name)
            if raw_surprise:
                for d in results["datasets"]:
                    per_model = {model: per[d] for model, per in raw_surprise.items()}
                    written.append(plots.plot_surprise(per_model, d, stage / f"surprise_{_slug(d)}.png").name)
        results["plots"] = written
        (stage / "results.json").write_text(json.dumps(results, indent=2, default=json_default))
        (stage / "report.md").write_text(report.render_markdown(results, written))
        for f in stage.iterdir():
            os.replace(f, out_dir / f.name)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def options_from_dict(d: dict) -> EvalOptions:
    """EvalOptions from a plain mapping (compare configs): nested surprise / rollout / geometry sections."""
    d = dict(d)
    sub = {}
    for key, cls in (("surprise", surprise_mod.SurpriseSettings), ("rollout", rollout_mod.RolloutSettings),
                     ("geometry", geometry_mod.GeometrySettings)):
        if key in d:
            section = dict(d.pop(key))
            for tup in ("horizons", "color_permutation"):
                if tup in section:
                    section[tup] = tuple(section[tup])
            sub[key] = cls(**section)
    if "metrics" in d:
        d["metrics"] = tuple(d["metrics"])
    known = {f for f in EvalOptions.__dataclass_fields__}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ConfigError(f"Unknown evaluation option(s) {unknown}; known: {sorted(known)}.")
    return replace(EvalOptions(**d), **sub)


__all__ = ["EvalOptions", "evaluate", "options_from_dict", "METRICS"]
