"""Hostile and malformed inputs against `depth-wm convert / export / push / pull / eval` and lerobot-train.

Every case asserts what docs/failure_behaviour.md promises: exit code 1, exactly one `ERROR: ...` line that
names the offending file, key or flag, no traceback, no complete-looking output, and every file that
existed before the command byte-identical afterwards (and nothing new next to it). The CLI runs
in-process (`lerobot_depth_wm.cli.main`, the code behind the `depth-wm` script) so the corpus stays cheap.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from fixtures_convert import ROS_TOPICS, T0_NS, write_bag, write_robolog, write_robolog_episode
from lerobot_depth_wm.cli import main as depth_wm

CONVERT = ["convert", "robolog"]
SIZE = ["--image-size", "32", "--no-progress", "--workers", "1"]


def tree(folder: Path) -> dict[str, str]:
    """{relative path: sha256} of every file under `folder` (folders too, as "dir")."""
    out = {}
    for p in sorted(folder.rglob("*")):
        out[str(p.relative_to(folder))] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
    return out


def run_failing(argv: list[str], where: Path, capfd, fragment: str | tuple[str, ...], *, code: int = 1) -> str:
    """Run the CLI on files under `where`; check the failure contract; return the ERROR line."""
    before = tree(where)
    try:
        rc = depth_wm(argv)
    except SystemExit as exit_:  # argparse
        rc = exit_.code
    err = capfd.readouterr().err
    assert rc == code, err
    assert "Traceback" not in err, err
    errors = [line for line in err.splitlines() if line.startswith("ERROR: ")]
    assert len(errors) == 1, err
    for part in (fragment,) if isinstance(fragment, str) else fragment:
        assert part in errors[0], errors[0]
    assert tree(where) == before, "files changed or appeared"
    return errors[0]


# ----------------------------------------------------------------------------------------------- convert
@pytest.fixture(scope="module")
def good_log(tmp_path_factory) -> Path:
    return write_robolog(tmp_path_factory.mktemp("logs") / "log", n_episodes=2, n=5)


@pytest.fixture
def log(good_log, tmp_path) -> Path:
    """A fresh copy of a valid 2-episode robolog folder (ep00, ep01), inside the case's own folder."""
    return Path(shutil.copytree(good_log, tmp_path / "log"))


def _frames_csv(log: Path, episode: str, edit) -> None:
    path = log / episode / "frames.csv"
    rows = path.read_text().splitlines()
    path.write_text("\n".join(edit(rows)) + "\n")


def _set_stamp(row: int, value: str):
    def edit(rows):
        parts = rows[row].split(",")
        rows[row] = ",".join([value, *parts[1:]])
        return rows
    return edit


def _single_episode(log: Path) -> Path:
    shutil.rmtree(log / "ep01")
    return log


def _odometry(log: Path, edit) -> None:
    path = log / "ep00" / "odometry.csv"
    path.write_text("\n".join(edit(path.read_text().splitlines())) + "\n")


def _meta(log: Path, **changes) -> None:
    path = log / "ep00" / "meta.json"
    meta = {**json.loads(path.read_text()), **changes}
    path.write_text(json.dumps({k: v for k, v in meta.items() if v is not None}))


def _truncate(path: Path, n: int = 20) -> None:
    path.write_bytes(path.read_bytes()[:n])


# (id, edit of the log folder, extra argv, fragment of the one ERROR line)
CONVERT_CASES = [
    # B1: every episode bad under --on-error skip-episode -> one line listing each skipped episode
    ("B1-all-episodes-skipped", lambda log: [_truncate(log / e / "rgb" / "0002.png") for e in ("ep00", "ep01")],
     ["--on-error", "skip-episode"], ("No train episode could be converted", "ep00: ", "ep01: ", "0002.png", "JPEG); ep01")),
    # B2: only the held-out validation episode is bad -> no empty split, nothing published
    ("B2-val-episode-bad", lambda log: _truncate(log / "ep01" / "rgb" / "0001.png"),
     ["--on-error", "skip-episode", "--val-episodes", "1"], "No val episode could be converted"),
    # B6: an output folder that cannot be written is found before any work
    ("B6-root-not-writable", None, ["--root", "/proc/depth-wm-test/out"],
     ("/proc: cannot write there", "--root /proc/depth-wm-test/out cannot be created")),
    # B7: the real stamp problem comes first, not "pass --fps"
    ("B7-non-increasing", lambda log: _frames_csv(_single_episode(log), "ep00", _set_stamp(3, str(T0_NS))),
     [], "strictly increasing at data row 3"),
    ("B7-duplicate", lambda log: _frames_csv(_single_episode(log), "ep00", _set_stamp(2, str(T0_NS))),
     [], "strictly increasing at data row 2"),
    ("B7-float-notation", lambda log: _frames_csv(_single_episode(log), "ep00", _set_stamp(1, "3e8")),
     [], "t_ns must be integer nanoseconds"),
    ("B7-fractional", lambda log: _frames_csv(_single_episode(log), "ep00", _set_stamp(1, f"{T0_NS}.5")),
     [], "t_ns must be integer nanoseconds"),
    # B8 / B9: argument errors before any work
    ("B8-val-nan", None, ["--val-episodes", "nan"], "--val-episodes nan"),
    ("B8-val-inf", None, ["--val-episodes", "inf"], "--val-episodes inf"),
    ("B9-val-negative", None, ["--val-episodes=-2"], "--val-episodes -2"),
    # minor ones
    ("path-traversal", lambda log: _frames_csv(log, "ep00", lambda r: [r[0], r[1].replace("rgb/0000.png", "../../../../etc/passwd"), *r[2:]]),
     [], "outside the episode folder"),
    ("repo-id-too-long", None, ["--repo-id", "me/" + "x" * 5000], ("--repo-id", "(5003 characters)")),
    ("repo-id-traversal", None, ["--repo-id", "../../etc/x"], "--repo-id"),
    ("repo-id-bad-chars-push", None, ["--repo-id", "a b/c?d", "--push-to-hub"], "--repo-id"),
    ("one-frame-episode", lambda log: _frames_csv(_single_episode(log), "ep00", lambda r: r[:2]), [], "has 1 frame"),
    ("one-frame-episode-with-fps", lambda log: _frames_csv(_single_episode(log), "ep00", lambda r: r[:2]),
     ["--fps", "10"], "has 1 frame"),
    ("root-is-empty-file", lambda log: (log.parent / "out").write_bytes(b""), [], "is a file, not a folder"),
    # well-handled ones (kept that way)
    ("truncated-rgb-png", lambda log: _truncate(log / "ep00" / "rgb" / "0001.png"), [], "0001.png: cannot read the RGB image"),
    ("truncated-depth-png", lambda log: _truncate(log / "ep00" / "depth" / "0001.png"), [], "0001.png: cannot read the depth PNG"),
    ("depth-8-bit", lambda log: cv2.imwrite(str(log / "ep00" / "depth" / "0000.png"), np.zeros((32, 40), np.uint8)),
     [], "depth PNG must be 16-bit"),
    ("depth-other-resolution", lambda log: cv2.imwrite(str(log / "ep00" / "depth" / "0000.png"), np.zeros((16, 20), np.uint16)),
     [], "depth is 20x16, expected 40x32"),
    ("rgb-other-resolution", lambda log: cv2.imwrite(str(log / "ep00" / "rgb" / "0000.png"), np.zeros((16, 20, 3), np.uint8)),
     [], "RGB is 20x16, meta.json says 40x32"),
    ("rgb-16-bit", lambda log: cv2.imwrite(str(log / "ep00" / "rgb" / "0000.png"), np.zeros((32, 40, 3), np.uint16)),
     [], "RGB images must be 8-bit"),
    ("missing-odometry", lambda log: (log / "ep00" / "odometry.csv").unlink(), [], "odometry.csv: missing"),
    ("odometry-zero-quaternion", lambda log: _odometry(log, lambda r: [r[0], r[1].rsplit(",", 4)[0] + ",0,0,0,0", *r[2:]]),
     [], "zero quaternion"),
    ("odometry-nan", lambda log: _odometry(log, lambda r: [r[0], r[1].rsplit(",", 1)[0] + ",nan", *r[2:]]), [], "not finite"),
    ("odometry-non-numeric", lambda log: _odometry(log, lambda r: [r[0], r[1].rsplit(",", 1)[0] + ",abc", *r[2:]]),
     [], "non-numeric"),
    ("odometry-empty", lambda log: _odometry(log, lambda r: r[:1]), [], "no odometry rows"),
    ("odometry-unsorted", lambda log: _odometry(log, lambda r: [r[0], r[2], r[1], *r[3:]]), [], "odometry.csv: stamps are not strictly increasing"),
    ("odometry-wrong-header", lambda log: _odometry(log, lambda r: ["t,x,y", *r[1:]]), [], "odometry.csv: header must be"),
    ("frames-outside-odometry", lambda log: _odometry(log, lambda r: [r[0], *r[-2:]]), [], "odometry time range"),
    ("meta-invalid-json", lambda log: (log / "ep00" / "meta.json").write_text("{fx: 1"), [], "meta.json: cannot read meta.json"),
    ("meta-missing-key", lambda log: _meta(log, fx=None), [], "missing keys ['fx']"),
    ("meta-bad-depth-unit", lambda log: _meta(log, depth_unit="cm"), [], "depth_unit must be 'mm' or 'm'"),
    ("T-base-camera-zero-quaternion", lambda log: _meta(log, T_base_camera=[0, 0, 0, 0, 0, 0, 0]), [], "T_base_camera"),
    ("frames-wrong-header", lambda log: _frames_csv(log, "ep00", lambda r: ["stamp,rgb,depth", *r[1:]]), [], "frames.csv: header must be"),
    ("frames-wrong-columns", lambda log: _frames_csv(log, "ep00", lambda r: [r[0], r[1] + ",extra", *r[2:]]), [], "has 4 columns"),
    ("frames-file-missing", lambda log: (log / "ep00" / "rgb" / "0003.png").unlink(), [], "rgb files listed are missing"),
    ("frames-empty", lambda log: _frames_csv(log, "ep00", lambda r: r[:1]), ["--fps", "10"], "the episode has no frames"),
    ("commands-wrong-header", lambda log: (log / "ep00" / "commands.csv").write_text("t,v\n1,2\n"), [], "commands.csv: header must be"),
    ("commands-requested-absent", lambda log: (log / "ep00" / "commands.csv").unlink(), ["--action-from", "commands"],
     "--action-from commands"),
    ("fps-above-source", None, ["--fps", "50"], "--fps 50 is higher than the source frame rate"),
    ("fps-zero", None, ["--fps", "0"], "--fps 0"),
    ("image-size-odd", None, ["--image-size", "33"], "--image-size 33"),
    ("image-size-tiny", None, ["--image-size", "16"], "--image-size 16"),
    ("val-all-episodes", None, ["--val-episodes", "2"], "leaving none for training"),
    ("val-fractional-count", None, ["--val-episodes", "1.5"], "whole number"),
    ("workers-zero", None, ["--workers", "0"], "--workers 0"),
    ("existing-complete-dataset", lambda log: ((log.parent / "out" / "meta").mkdir(parents=True),
                                               (log.parent / "out" / "meta" / "info.json").write_text("{}")),
     [], "a complete dataset already exists"),
    ("root-not-empty", lambda log: ((log.parent / "out").mkdir(), (log.parent / "out" / "notes.txt").write_text("mine")),
     [], "exists and is not empty"),
    ("root-under-a-file", lambda log: (log.parent / "afile").write_text("x"), ["--root", "{tmp}/afile/out"], "is a file"),
    ("input-missing", lambda log: shutil.rmtree(log), [], "INPUT does not exist"),
    ("input-without-episodes", lambda log: [shutil.rmtree(log / e) for e in ("ep00", "ep01")], [], "no robolog episodes found"),
    ("npy-depth-with-mm-unit", lambda log: (np.save(log / "ep00" / "depth" / "0000.npy", np.ones((32, 40), np.float32)),
                                            _frames_csv(log, "ep00", lambda r: [r[0], r[1].replace(".png", ".npy").replace("rgb/0000.npy", "rgb/0000.png"), *r[2:]])),
     [], ".npy depth is float metres but meta.json says depth_unit 'mm'"),
]


@pytest.mark.parametrize("case", CONVERT_CASES, ids=[c[0] for c in CONVERT_CASES])
def test_convert_refuses_hostile_robolog_inputs(case, log, tmp_path, capfd, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")  # B1 once reached the Hub; any request fails loudly
    name, edit, extra, fragment = case
    if edit is not None:
        edit(log)
    extra = [a.replace("{tmp}", str(tmp_path)) for a in extra]
    argv = [*CONVERT, str(log), "--repo-id", "local/x", "--root", str(tmp_path / "out"), *SIZE, *extra]
    run_failing(argv, tmp_path, capfd, fragment)
    assert not list(tmp_path.glob("out*/meta/info.json")) or name == "existing-complete-dataset"


def test_a_converted_dataset_keeps_no_empty_folders(good_log, tmp_path, capfd):
    assert depth_wm([*CONVERT, str(good_log), "--repo-id", "local/x", "--root", str(tmp_path / "out"), *SIZE]) == 0
    empty = [p for p in (tmp_path / "out").rglob("*") if p.is_dir() and not any(p.iterdir())]
    assert (tmp_path / "out" / "meta" / "info.json").is_file() and not empty


ROSBAG_CASES = [
    ("wrong-bag-topic", lambda bag: None, ["--rgb-topic", "/cam/rgb_typo"], "topic '/cam/rgb_typo' (rgb topic) is not in the bag. Topics"),
    ("truncated-bag", lambda bag: _truncate(bag, 300), [], "cannot open the bag"),
    ("unknown-topic-map", lambda bag: None, ["--topics", "no_such_robot"], "--topics no_such_robot: no such file or topic map"),
    ("not-a-bag", lambda bag: bag.write_text("hello"), [], "cannot open the bag"),
]


@pytest.mark.parametrize("case", ROSBAG_CASES, ids=[c[0] for c in ROSBAG_CASES])
def test_convert_refuses_hostile_bags(case, tmp_path, capfd):
    name, edit, extra, fragment = case
    bag = write_bag(tmp_path / "run.bag", "ros1", n=4)
    edit(bag)
    topics = {k: v for k, v in ROS_TOPICS.items() if f"--{k.replace('_', '-')}" not in extra}
    flags = [] if "--topics" in extra else [a for k, v in topics.items() for a in (f"--{k.replace('_', '-')}", v)]
    argv = ["convert", "rosbag", str(bag), "--repo-id", "local/x", "--root", str(tmp_path / "out"), *SIZE, *flags, *extra]
    run_failing(argv, tmp_path, capfd, fragment)


def test_convert_tartanground_without_trajectories(tmp_path, capfd):
    (tmp_path / "tg" / "ForestEnv").mkdir(parents=True)
    argv = ["convert", "tartanground", str(tmp_path / "tg"), "--repo-id", "local/x", "--root", str(tmp_path / "out"), *SIZE]
    run_failing(argv, tmp_path, capfd, str(tmp_path / "tg"))


# ----------------------------------------------------------------------------------------------- export / push / pull
@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """A lerobot-train-shaped output folder: checkpoints/000002/{pretrained_model, training_state}, last."""
    from conftest import write_tiny_dataset
    from eval_fixtures import save_untrained_policy

    base = tmp_path_factory.mktemp("train")
    dataset = write_tiny_dataset(base / "data", n_episodes=1, n_frames=8)
    run = base / "run"
    pretrained = save_untrained_policy(dataset.root, run / "checkpoints" / "000002" / "pretrained_model")
    (pretrained / "train_config.json").write_text(json.dumps({"steps": 2}))
    state = run / "checkpoints" / "000002" / "training_state"
    state.mkdir()
    torch.save({"step": 2}, state / "optimizer_state.pt")
    (state / "training_step.json").write_text('{"step": 2}')
    (run / "checkpoints" / "last").symlink_to("000002")
    return run


@pytest.fixture
def run(run_dir, tmp_path) -> Path:
    dst = tmp_path / "run"
    shutil.copytree(run_dir, dst, symlinks=True)
    return dst


def _pretrained(run: Path) -> Path:
    return run / "checkpoints" / "000002" / "pretrained_model"


def _weights(kind: str):
    def edit(run):
        w = _pretrained(run) / "model.safetensors"
        data = w.read_bytes()
        w.write_bytes({"truncated": data[: len(data) // 2], "zero-byte": b"", "garbled": b"\x07" * 64 + data[64:]}[kind])
    return edit


def _config(**changes):
    def edit(run):
        path = _pretrained(run) / "config.json"
        path.write_text(json.dumps({**json.loads(path.read_text()), **changes}))
    return edit


def _pickled(run):
    w = _pretrained(run) / "model.safetensors"
    torch.save({"w": torch.zeros(1)}, _pretrained(run) / "pytorch_model.bin")
    w.unlink()


def _previous_non_export(run):
    (run.parent / "mine").mkdir()
    (run.parent / "mine" / "thesis.tex").write_text("precious")


# (id, edit, argv with {run} {ck} {tmp}, fragment)
MODEL_CASES = [
    ("B3-export-into-run-dir", None, ["export", "{run}", "{run}", "--overwrite"], "is the input"),
    ("B4-export-onto-checkpoint", None, ["export", "{ck}", "{ck}", "--overwrite"], "is the input"),
    ("export-inside-the-input", None, ["export", "{run}", "{run}/merged"], "lies inside the input"),
    ("export-containing-the-input", None, ["export", "{ck}", "{tmp}", "--overwrite"], "contains the input"),
    ("export-into-another-run", lambda run: shutil.copytree(run, run.parent / "run2", symlinks=True),
     ["export", "{ck}", "{tmp}/run2/merged"], "lies inside the training run"),
    ("export-overwrite-non-export", _previous_non_export, ["export", "{ck}", "{tmp}/mine", "--overwrite"],
     "was not written by `depth-wm export`"),
    ("B5-export-truncated-weights", _weights("truncated"), ["export", "{ck}", "{tmp}/merged"], "truncated or not a safetensors file"),
    ("B5-export-zero-byte-weights", _weights("zero-byte"), ["export", "{ck}", "{tmp}/merged"], "model.safetensors: truncated"),
    ("B5-export-garbled-weights", _weights("garbled"), ["export", "{ck}", "{tmp}/merged"], "model.safetensors: truncated"),
    ("B5-push-truncated-weights", _weights("truncated"), ["push", "{ck}", "alice/wm"], "model.safetensors: truncated"),
    ("B5-push-garbled-weights", _weights("garbled"), ["push", "{run}", "alice/wm"], "model.safetensors: truncated"),
    ("export-pickled-weights", _pickled, ["export", "{ck}", "{tmp}/merged"], "pickled weights ['pytorch_model.bin']"),
    ("push-pickled-weights", _pickled, ["push", "{ck}", "alice/wm"], "pickled weights ['pytorch_model.bin']"),
    ("export-foreign-policy", _config(type="act"), ["export", "{ck}", "{tmp}/merged"], "policy type 'act', not 'depth_lewm'"),
    ("push-foreign-policy", _config(type="diffusion"), ["push", "{ck}", "alice/wm"], "policy type 'diffusion'"),
    ("export-config-invalid-json", lambda run: (_pretrained(run) / "config.json").write_text("{"), ["export", "{ck}", "{tmp}/merged"],
     "config.json is not valid JSON"),
    ("export-missing-checkpoint", None, ["export", "{tmp}/nothing", "{tmp}/merged"], "does not exist"),
    ("push-invalid-repo-id", None, ["push", "{ck}", "alice/a b?"], "Invalid Hub repo id"),
    ("push-repo-id-without-owner", None, ["push", "{ck}", "wm"], "OWNER/NAME"),
    ("push-missing-results", None, ["push", "{ck}", "alice/wm", "--results", "{tmp}/nope.json"], "--results"),
    ("push-results-invalid-json", lambda run: (run.parent / "r.json").write_text("{"),
     ["push", "{ck}", "alice/wm", "--results", "{tmp}/r.json"], "not valid JSON"),
    ("pull-into-training-run", None, ["pull", "alice/wm", "--out", "{run}/pulled"], "lies inside the training run"),
    ("push-offline", None, ["push", "{ck}", "alice/wm"], "and retry. Nothing was uploaded;"),
    ("pull-over-other-files", _previous_non_export, ["pull", "alice/wm", "--out", "{tmp}/mine"], "was not written by"),
    ("pull-invalid-repo-id", None, ["pull", "../../etc/x"], "Invalid Hub repo id"),
]


@pytest.mark.parametrize("case", MODEL_CASES, ids=[c[0] for c in MODEL_CASES])
def test_export_push_pull_refuse_hostile_inputs(case, run, tmp_path, capfd, monkeypatch):
    import huggingface_hub.constants as hf_constants

    monkeypatch.setattr(hf_constants, "HF_HUB_OFFLINE", True)  # nothing here may need the network
    name, edit, argv, fragment = case
    if edit is not None:
        edit(run)
    argv = [a.replace("{run}", str(run)).replace("{ck}", str(_pretrained(run))).replace("{tmp}", str(tmp_path)) for a in argv]
    run_failing(argv, tmp_path, capfd, fragment)


def test_export_overwrite_replaces_only_its_own_previous_export(run, tmp_path, capfd):
    out = tmp_path / "merged"
    assert depth_wm(["export", str(run), str(out)]) == 0
    first = tree(out)
    run_failing(["export", str(run), str(out)], tmp_path, capfd, "already exists")
    assert depth_wm(["export", str(run), str(out), "--overwrite"]) == 0
    assert tree(out).keys() == first.keys() and not list(tmp_path.glob(".merged.*"))


def test_export_after_an_interrupted_export_starts_clean(run, tmp_path):
    """kill -9 mid-export leaves only the hidden staging folder, which never loads and is rebuilt."""
    partial = tmp_path / ".merged.partial"
    partial.mkdir()
    (partial / "config.json").write_text('{"type": "depth_lewm"')  # half-written
    assert not (tmp_path / "merged").exists()
    assert depth_wm(["export", str(run), str(tmp_path / "merged")]) == 0
    assert not partial.exists() and (tmp_path / "merged" / ".depth-wm-output").is_file()


@pytest.mark.parametrize("kind", ["truncated", "zero-byte", "garbled"])
def test_from_pretrained_names_a_broken_weights_file(kind, run):
    from lerobot_depth_wm import DepthLewmPolicy
    from lerobot_depth_wm.common.errors import CheckpointError

    _weights(kind)(run)
    with pytest.raises(CheckpointError, match=r"model\.safetensors: truncated or not a safetensors file; re-download"):
        DepthLewmPolicy.from_pretrained(_pretrained(run))


# ----------------------------------------------------------------------------------------------- eval
@pytest.fixture(scope="module")
def no_pose(tmp_path_factory) -> tuple[Path, Path]:
    """A dataset without `delta_pose` (1 episode, 8 frames of 32 px) and an untrained policy for it."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from eval_fixtures import contract_features, save_untrained_policy

    base = tmp_path_factory.mktemp("nopose")
    features = {k: v for k, v in contract_features(32, with_depth=False).items() if k != "delta_pose"}
    features["observation.images.rgb"] = {**features["observation.images.rgb"], "dtype": "image"}
    ds = LeRobotDataset.create(repo_id="local/nopose", fps=10, features=features, root=base / "data", use_videos=False)
    for i in range(8):
        ds.add_frame({"observation.images.rgb": np.full((32, 32, 3), 10 * i, np.uint8),
                      "observation.state": np.zeros(7, np.float32), "action": np.full(3, 0.1 * i, np.float32),
                      "task": "t"})
    ds.save_episode()
    ds.finalize()
    return base / "data", save_untrained_policy(base / "data", base / "policy", depth_weight=0.0)


def test_eval_vo_on_a_dataset_without_delta_pose_fails_before_encoding(no_pose, tmp_path, capfd):
    data, policy = no_pose
    argv = ["eval", "--policy", f"wm={policy}", "--dataset", f"field={data}", "--metrics", "vo",
            "--out", str(tmp_path / "eval")]
    run_failing(argv, tmp_path, capfd, "--dataset field has no `delta_pose` feature")


def test_eval_vo_without_delta_pose_beside_another_metric_warns_loudly(no_pose, tmp_path, capfd):
    data, policy = no_pose
    argv = ["eval", "--policy", f"wm={policy}", "--dataset", f"field={data}", "--metrics", "vo,rollout",
            "--horizons", "1", "--out", str(tmp_path / "eval")]
    assert depth_wm(argv) == 0
    err = capfd.readouterr().err
    assert "WARNING: --dataset field has no `delta_pose` feature" in err and "Traceback" not in err
    results = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert any("no delta_pose" in s for s in results["skipped"]) and results["metrics"]["rollout"]["wm"]
    assert "no delta_pose" in (tmp_path / "eval" / "report.md").read_text()


# ----------------------------------------------------------------------------------------------- lerobot-train
@pytest.mark.parametrize("flag, fragment", [
    ("--policy.image_size=60", "`image_size` must be a multiple of `patch_size`: use 56 or 64. Got image_size=60"),
    ("--policy.replinear_rank=-1", "`replinear_rank` must be an integer >= 0 (0 = no branches). Got replinear_rank=-1"),
])
def test_lerobot_train_shows_the_configs_own_reason(flag, fragment, tmp_path, capfd, monkeypatch):
    """lerobot-train's entry point in-process (the `lerobot-train` script calls exactly this main)."""
    import sys

    from lerobot.scripts.lerobot_train import main as lerobot_train

    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setattr(sys, "argv", ["lerobot-train", "--policy.type=depth_lewm", "--policy.patch_size=8",
                                      "--policy.push_to_hub=false", "--dataset.repo_id=local/x",
                                      f"--output_dir={tmp_path / 'out'}", flag])
    with pytest.raises(SystemExit) as exit_:
        lerobot_train()
    err = capfd.readouterr().err
    assert exit_.value.code not in (0, None) and "Traceback" not in err
    assert fragment in err and "Couldn't instantiate" not in err, err
    assert not (tmp_path / "out").exists()
