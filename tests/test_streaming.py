"""Clips never mix two episodes, map-style or streamed (local and from the Hub-protocol server), and
streaming runs of depth_lewm are checked before training.

The dataset labels every frame: RGB colour, depth and action encode (episode, frame), so each frame of a
clip can be traced back to where it came from after lossy video coding.
"""

import numpy as np
import pytest
import torch
from eval_fixtures import DEPTH_KEY, RGB_KEY, contract_features

pytest_plugins = ["hub_fixtures"]

N_EPISODES, N_FRAMES, SIZE, FPS = 3, 7, 32, 10
HISTORY, FRAMESKIP = 2, 2  # observation offsets -4, -2, 0; action offsets -4..-1


def _rgb_label(e: int, k: int) -> tuple[int, int]:
    return 20 + 70 * e, 10 + 30 * k  # red, green


def _depth_mm(e: int, k: int) -> float:
    return 300.0 + 400.0 * e + 50.0 * k


def _write_labelled(root, repo_id="local/labelled", n_frames=N_FRAMES, **create_kwargs):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset.create(
        repo_id, fps=FPS, features=contract_features(SIZE, depth_dtype="video"), root=root, use_videos=True,
        **create_kwargs,
    )
    for e in range(N_EPISODES):
        for k in range(n_frames):
            red, green = _rgb_label(e, k)
            rgb = np.zeros((SIZE, SIZE, 3), np.uint8)
            rgb[..., 0], rgb[..., 1], rgb[..., 2] = red, green, 128
            ds.add_frame({
                RGB_KEY: rgb,
                DEPTH_KEY: np.full((SIZE, SIZE, 1), _depth_mm(e, k), np.uint16),
                "observation.state": np.array([e, k, 0, 0, 0, 0, 1], np.float32),
                "action": np.array([e, k, 0], np.float32),
                "delta_pose": np.zeros(6, np.float32),
                "task": "drive",
            })
        ds.save_episode()
    ds.finalize()
    return root


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    return _write_labelled(tmp_path_factory.mktemp("streaming") / "labelled")


def _delta_timestamps(meta):
    from lerobot.datasets.factory import resolve_delta_timestamps

    from lerobot_depth_wm import DepthLewmConfig

    return resolve_delta_timestamps(DepthLewmConfig(device="cpu", history_size=HISTORY, frameskip=FRAMESKIP), meta)


def _check_clip(item) -> None:
    """Every real frame and action of the clip is the one its offset names, in the anchor's episode; padding
    is exactly the offsets before the episode start."""
    e, k = int(item["episode_index"]), int(item["frame_index"])
    offsets = [(i - HISTORY) * FRAMESKIP for i in range(HISTORY + 1)]
    expected_pad = torch.tensor([k + o < 0 for o in offsets])
    for key in (RGB_KEY, DEPTH_KEY, "observation.state"):
        assert torch.equal(item[f"{key}_is_pad"], expected_pad), (key, e, k)
    rgb = item[RGB_KEY].float() * (255 if item[RGB_KEY].dtype != torch.uint8 else 1)  # (T, 3, H, W) 0-255
    for t, o in enumerate(offsets):
        if expected_pad[t]:
            continue
        red, green = rgb[t, 0].mean().item(), rgb[t, 1].mean().item()
        assert (round((red - 20) / 70), round((green - 10) / 30)) == (e, k + o), (e, k, o, red, green)
        assert item[DEPTH_KEY][t].float().mean().item() == pytest.approx(_depth_mm(e, k + o), abs=5), (e, k, o)
        assert item["observation.state"][t, :2].tolist() == [e, k + o]
    action_offsets = range(-HISTORY * FRAMESKIP, 0)
    assert item["action_is_pad"].tolist() == [k + o < 0 for o in action_offsets]
    for m, o in enumerate(action_offsets):
        if k + o >= 0:
            assert item["action"][m, :2].tolist() == [e, k + o]


def test_no_map_style_clip_mixes_two_episodes(labelled):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata("local/labelled", root=labelled)
    ds = LeRobotDataset("local/labelled", root=labelled, delta_timestamps=_delta_timestamps(meta), video_backend="pyav")
    for i in range(len(ds)):
        _check_clip(ds[i])


def _stream(repo_id, root, delta_timestamps):
    from lerobot_depth_wm.train.streaming import PyAVStreamingDataset

    ds = PyAVStreamingDataset(repo_id, root=root, delta_timestamps=delta_timestamps, max_num_shards=1, return_uint8=True)
    return list(ds)


@pytest.mark.parametrize("source", ["local", "hub"])
def test_no_streamed_clip_mixes_two_episodes(labelled, source, request, monkeypatch, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    if source == "hub":
        hub = request.getfixturevalue("local_hub")
        import datasets.config

        from lerobot_depth_wm.hub.datasets import push_dataset

        # `datasets` (which streams the parquet files) keeps its own copies of the Hub settings.
        monkeypatch.setattr(datasets.config, "HF_ENDPOINT", hub.endpoint)
        monkeypatch.setattr(datasets.config, "HF_HUB_OFFLINE", False)
        monkeypatch.setattr(datasets.config, "HF_DATASETS_CACHE", tmp_path / "datasets_cache")

        push_dataset(labelled, "alice/labelled")
        repo_id, root = "alice/labelled", None
    else:
        repo_id, root = "local/labelled", labelled
    meta = LeRobotDatasetMetadata(repo_id, root=root)
    items = _stream(repo_id, root, _delta_timestamps(meta))
    anchors = sorted((int(it["episode_index"]), int(it["frame_index"])) for it in items)
    assert anchors == [(e, k) for e in range(N_EPISODES) for k in range(N_FRAMES)]  # every frame once
    for item in items:
        _check_clip(item)


def test_future_offsets_would_mix_episodes_when_streaming(labelled):
    """Why clips look back only: for an offset one frame past an episode's end LeRobot 0.6.1's streaming
    reader returns the NEXT episode's first frame, not marked as padding, and past the last episode it fails."""
    from lerobot.datasets.video_utils import FrameTimestampError

    from lerobot_depth_wm.train.streaming import PyAVStreamingDataset

    ds = PyAVStreamingDataset(
        "local/labelled", root=labelled, delta_timestamps={RGB_KEY: [0.0, 1 / FPS]}, max_num_shards=1, buffer_size=1,
        return_uint8=True,
    )
    items = []
    with pytest.raises(FrameTimestampError):  # the last frame of the last episode looks past the video's end
        for item in ds:  # in dataset order (one shard, a buffer of one)
            items.append(item)
    last = next(it for it in items if int(it["episode_index"]) == 0 and int(it["frame_index"]) == N_FRAMES - 1)
    assert not last[f"{RGB_KEY}_is_pad"][1]
    red = last[RGB_KEY][1, 0].float().mean().item()
    assert round((red - 20) / 70) == 1  # episode 1's first frame inside an episode-0 clip


def _train_config(root, **overrides):
    from lerobot.configs.default import DatasetConfig
    from lerobot.configs.train import TrainPipelineConfig

    from lerobot_depth_wm import DepthLewmConfig

    dataset = {"repo_id": "local/labelled", "root": str(root), "streaming": True, "video_backend": "pyav"}
    dataset.update(overrides.pop("dataset", {}))
    return TrainPipelineConfig(
        dataset=DatasetConfig(**dataset), policy=DepthLewmConfig(device="cpu", push_to_hub=False), **overrides
    )


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"num_workers": 0}, r"--num_workers >= 1 \(got --num_workers=0\)"),
        ({"dataset": {"episodes": [1]}}, r"--dataset.episodes=\[1\] is ignored"),
        ({"dataset": {"depth_output_unit": "m"}}, r"--dataset.depth_output_unit=m .* Leave both at mm"),
        ({"dataset": {"video_backend": "torchcodec"}}, r"Pass --dataset.video_backend=pyav"),
    ],
)
def test_streaming_settings_that_would_read_nothing_or_wrong_frames_are_refused(labelled, overrides, match):
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    from lerobot_depth_wm.common.errors import ConfigError
    from lerobot_depth_wm.train.streaming import check_streaming

    meta = LeRobotDatasetMetadata("local/labelled", root=labelled)
    check_streaming(_train_config(labelled, num_workers=1), meta)  # the recipe passes
    with pytest.raises(ConfigError, match=match):
        check_streaming(_train_config(labelled, **({"num_workers": 1} | overrides)), meta)


def test_videos_split_into_several_files_are_refused_when_streaming(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    from lerobot_depth_wm.common.errors import ConfigError
    from lerobot_depth_wm.train.streaming import check_streaming

    # A tiny file-size limit rolls every episode's video over into a file of its own, as LeRobot does with
    # large datasets: each file's clock restarts at 0 s.
    root = _write_labelled(tmp_path / "split", n_frames=4, video_files_size_in_mb=1e-6)
    meta = LeRobotDatasetMetadata("local/labelled", root=root)
    assert meta.episodes[1][f"videos/{RGB_KEY}/from_timestamp"] == 0.0
    with pytest.raises(ConfigError, match=r"split into several video files \(episode 1 starts at 0.000 s of its file"):
        check_streaming(_train_config(root, num_workers=1), meta)


def _lerobot_train(args: list[str], cwd) -> str:
    import os
    import subprocess
    import sys
    from pathlib import Path

    env = {**os.environ, "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
    train = str(Path(sys.executable).parent / "lerobot-train")
    proc = subprocess.run([train, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    return out


STREAM_FLAGS = [  # the streaming recipe of docs/training.md on the tiny model
    "--dataset.streaming=true", "--dataset.video_backend=pyav", "--num_workers=1", "--policy.image_size=32",
    "--policy.encoder_depth=2", "--policy.predictor_depth=1", "--policy.device=cpu", "--policy.push_to_hub=false",
    "--batch_size=4", "--steps=1", "--save_freq=1", "--log_freq=1",
]


@pytest.mark.slow
@pytest.mark.parametrize("source", ["local", "hub"])
def test_lerobot_train_streams_depth_lewm(labelled, source, request, tmp_path):
    import re
    from pathlib import Path

    from lerobot_depth_wm import DepthLewmPolicy

    config = f"--config_path={Path(__file__).parent.parent / 'configs' / 'depth_lewm_cpu.json'}"
    if source == "hub":
        request.getfixturevalue("local_hub")  # HF_ENDPOINT etc. for the subprocess
        from lerobot_depth_wm.hub.datasets import push_dataset

        push_dataset(labelled, "alice/labelled_train")
        dataset = ["--dataset.repo_id=alice/labelled_train"]
    else:
        dataset = ["--dataset.repo_id=local/labelled", f"--dataset.root={labelled}"]
    out = tmp_path / "run"
    log = _lerobot_train([config, *dataset, *STREAM_FLAGS, f"--output_dir={out}"], tmp_path)
    step = next(line for line in log.splitlines() if " step:1 " in line)
    terms = dict(re.findall(r"(\w+):(-?[\d.]+)\b", step.split("ot_train.py")[-1]))
    assert {"pred_loss", "sigreg_loss", "depth_loss"} <= set(terms) and float(terms["pred_loss"]) > 0
    policy = DepthLewmPolicy.from_pretrained(out / "checkpoints" / "000001" / "pretrained_model")
    assert int(policy.train_step) == 1


@pytest.mark.slow
def test_lerobot_train_streaming_with_zero_workers_stops_before_training_with_one_line(labelled, tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    args = [
        str(Path(sys.executable).parent / "lerobot-train"),
        f"--config_path={Path(__file__).parent.parent / 'configs' / 'depth_lewm_cpu.json'}",
        "--dataset.repo_id=local/labelled", f"--dataset.root={labelled}", *STREAM_FLAGS, "--num_workers=0",
        f"--output_dir={tmp_path / 'run'}",
    ]
    proc = subprocess.run(args, cwd=tmp_path, env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines()[-1].startswith("ERROR: --dataset.streaming=true needs --num_workers >= 1")
    assert "Traceback" not in proc.stderr and not (tmp_path / "run" / "checkpoints").exists()
