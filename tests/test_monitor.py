"""`depth-wm monitor`: online surprise over bag, robolog and dataset streams; calibrated events."""

import json

import numpy as np
import pytest
import torch
from conftest import TINY_MODEL, write_tiny_dataset
from eval_fixtures import RGB_KEY, contract_features, save_untrained_policy
from fixtures_convert import ROS_TOPICS, V, W_Z, write_bag, write_robolog

from dataset_conversion.sources.base import ReaderOptions
from lerobot_depth_wm.cli import main
from lerobot_depth_wm.monitor import SurpriseMonitor
from lerobot_depth_wm.monitor.cli import monitor_source
from lerobot_depth_wm.monitor.events import find_events
from lerobot_depth_wm.monitor.streams import open_stream

TELEPORT_AT, BRIGHTNESS_AT = 20, 40


@pytest.fixture(scope="module")
def untrained_policy(tmp_path_factory):
    root = tmp_path_factory.mktemp("monitor")
    ds = write_tiny_dataset(root / "ds", "local/ds", with_depth=False)
    return save_untrained_policy(ds.root, root / "policy", depth_weight=0.0, replinear_rank=0)


def train_tiny_policy(ds, out, steps: int = 600):
    """A tiny world model trained in-process on `ds` (seconds on a CPU), saved with its processors."""
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    from lerobot_depth_wm import DepthLewmConfig

    torch.manual_seed(0)
    cfg = DepthLewmConfig(**{**TINY_MODEL, "image_size": ds.image_size, "device": "cpu", "push_to_hub": False,
                             "depth_weight": 0.0, "replinear_rank": 0, "predictor_dropout": 0.0})
    meta = ds.load().meta
    policy = make_policy(cfg, ds_meta=meta)
    pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    data = ds.load(delta_timestamps=resolve_delta_timestamps(cfg, meta))
    items = [data[i] for i in range(len(data))]
    opt = torch.optim.AdamW(policy.parameters(), lr=2e-3)
    gen = torch.Generator().manual_seed(0)
    policy.train()
    for _ in range(steps):
        idx = torch.randperm(len(items), generator=gen)[:16]
        loss, _ = policy(pre(torch.utils.data.default_collate([items[i] for i in idx])))
        opt.zero_grad()
        loss.backward()
        opt.step()
    policy.eval()
    for part in (policy, pre, post):
        part.save_pretrained(out)
    return out


def write_perturbed_copy(clean_root, out_root, teleport_from: int):
    """The clean stream with frame TELEPORT_AT replaced by frame `teleport_from` and frame BRIGHTNESS_AT brightened."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    items = list(open_stream("dataset", str(clean_root)).frames)
    table = LeRobotDataset("local/stream", root=clean_root, video_backend="pyav").hf_dataset.with_format("numpy")
    ds = LeRobotDataset.create("local/perturbed", fps=10, features=contract_features(items[0].frame.shape[0], with_depth=False),
                               root=out_root, use_videos=True)
    for i, item in enumerate(items):
        frame = items[teleport_from].frame if i == TELEPORT_AT else item.frame
        if i == BRIGHTNESS_AT:
            frame = np.clip(frame.astype(np.int16) + 60, 0, 255).astype(np.uint8)
        row = table[i]
        ds.add_frame({RGB_KEY: frame, "observation.state": row["observation.state"], "action": row["action"],
                      "delta_pose": row["delta_pose"], "task": "drive"})
    ds.save_episode()
    ds.finalize()
    return out_root


def test_events_merge_nearby_flags():
    surprise = np.array([0, 5, 0, 6, 0, 0, 0, 0, 9, 0], dtype=float)
    flags = surprise > 1
    events = find_events(surprise, flags, np.arange(10) * 100, merge_gap=1)
    assert [(e.start_frame, e.end_frame, e.peak_frame, e.n_flagged) for e in events] == [(1, 3, 3, 2), (8, 8, 8, 1)]
    assert events[0].start_stamp_ns == 100 and events[0].peak_surprise == 6


@pytest.mark.slow
def test_monitor_flags_teleport_and_brightness_jump_and_nothing_on_a_clean_stream(tmp_path):
    train = write_tiny_dataset(tmp_path / "train", "local/train", n_episodes=4, n_frames=40, with_depth=False, seed=1)
    policy = train_tiny_policy(train, tmp_path / "policy")
    clean = write_tiny_dataset(tmp_path / "clean", "local/stream", n_episodes=1, n_frames=60, with_depth=False, seed=7)
    perturbed = write_perturbed_copy(clean.root, tmp_path / "perturbed", teleport_from=55)
    settings = dict(reference=str(train.root), percentile=99.0, scale=3.0, merge_gap=1, log=lambda *_: None)

    quiet = monitor_source(str(policy), str(clean.root), tmp_path / "out_clean", **settings)
    assert quiet["events"] == [] and quiet["n_flagged"] == 0
    assert quiet["calibration"]["on"] == "reference" and quiet["real_time_factor"] > 0

    found = monitor_source(str(policy), str(perturbed), tmp_path / "out", **settings)
    N = 3  # history_size: a bad frame also spoils the predictions whose history holds it
    # each event starts at the injected frame; its peak may be a later frame whose history holds the bad one
    assert [e["start_frame"] for e in found["events"]] == [TELEPORT_AT, BRIGHTNESS_AT]
    assert all(e["start_frame"] <= e["peak_frame"] <= e["end_frame"] <= e["start_frame"] + N for e in found["events"])
    rows = (tmp_path / "out" / "surprise.csv").read_text().splitlines()
    assert rows[0] == "stamp_ns,time_s,episode,frame,surprise,threshold,flag" and len(rows) == 61
    assert [int(r.split(",")[-1]) for r in rows[1:]].count(1) == found["n_flagged"]
    assert (tmp_path / "out" / "timeline.png").stat().st_size > 10_000


def test_monitor_reads_a_ros1_bag_frame_by_frame_with_its_actions(tmp_path, untrained_policy):
    bag = write_bag(tmp_path / "run.bag", "ros1", n=12)
    stream = open_stream("rosbag", str(bag), options=ReaderOptions(**ROS_TOPICS))
    items = list(stream.frames)
    assert items[0].action is None and len(items) == 11  # the converter's segment: the last frame has no t+1
    np.testing.assert_allclose(items[5].action, [V, 0.0, W_Z], atol=1e-2)  # odometry-derived, as convert does
    assert np.all(np.diff([i.stamp_ns for i in items]) > 0)
    code = main(["monitor", str(untrained_policy), str(bag), "--rgb-topic", "/cam/color", "--depth-topic", "/cam/depth",
                 "--odom-topic", "/odom", "--calibrate-seconds", "0.6", "--out", str(tmp_path / "out")])
    assert code == 0
    summary = json.loads((tmp_path / "out" / "events.json").read_text())
    assert summary["source_type"] == "rosbag" and summary["n_frames"] == 11
    assert summary["calibration"]["on"] == "stream start"


def test_monitor_reads_robolog_folders_and_restarts_at_each_episode(tmp_path, untrained_policy):
    logs = write_robolog(tmp_path / "logs", n_episodes=2, n=10)
    summary = monitor_source(str(untrained_policy), str(logs), tmp_path / "out", calibrate_seconds=0.5,
                             action_from="commands", log=lambda *_: None)
    assert summary["source_type"] == "robolog" and summary["n_frames"] == 18
    rows = [r.split(",") for r in (tmp_path / "out" / "surprise.csv").read_text().splitlines()[1:]]
    assert [r[2] for r in rows].count("ep00") == 9
    empty = [i for i, r in enumerate(rows) if r[4] == ""]  # no surprise until history_size latents are held
    assert empty == [0, 1, 2, 9, 10, 11]


def test_monitor_api_matches_the_offline_surprise(tiny_rgb, untrained_policy):
    """The incremental monitor computes exactly policy.surprise on the same clip."""
    from lerobot_depth_wm.eval.data import load_policy, parse_source

    model = load_policy(parse_source(f"m={untrained_policy}"), "cpu")
    items = list(open_stream("dataset", str(tiny_rgb.root), episodes=[1]).frames)
    assert len(items) == tiny_rgb.n_frames and items[0].action is None
    monitor = SurpriseMonitor(model)
    online = [monitor.step(i.frame, i.action) for i in items[:6]]
    assert online[:3] == [None, None, None]
    frames = torch.stack([torch.from_numpy(i.frame).permute(2, 0, 1) for i in items[1:5]]).float()[None] / 255
    actions = torch.from_numpy(model.normalize_actions(np.stack([i.action for i in items[2:5]])))[None]
    with torch.no_grad():
        offline = model.policy.surprise(frames, model.policy.action_blocks(actions))
    assert online[4] == pytest.approx(float(offline[0]), rel=1e-4)
    with pytest.raises(Exception, match="episodes"):
        open_stream("dataset", str(tiny_rgb.root), episodes=[7])


def _conditioned(model):
    """`model` with its zero-initialised AdaLN-zero modulation made non-zero, so actions move the prediction."""
    torch.manual_seed(0)
    with torch.no_grad():
        for name, p in model.policy.named_parameters():
            if "adaLN_modulation" in name:
                p.normal_(std=0.05)
    return model


def _surprises(monitor, items) -> list:
    return [monitor.step(i.frame, i.action) for i in items]


def test_the_monitor_step_as_one_graph_gives_the_eager_surprise(tiny_rgb, untrained_policy, monkeypatch):
    """SurpriseStep (what --compile compiles) computes the eager monitor's numbers; with no C++ compiler it
    warns and runs that graph eagerly."""
    from lerobot_depth_wm.deploy import compiled_step as deploy
    from lerobot_depth_wm.eval.data import load_policy, parse_source

    model = _conditioned(load_policy(parse_source(f"m={untrained_policy}"), "cpu"))
    items = list(open_stream("dataset", str(tiny_rgb.root)).frames)  # 2 episodes: the history restarts once
    monkeypatch.setattr(deploy, "cpp_compiler_problem", lambda: "InvalidCxxCompiler: none found")
    with pytest.warns(UserWarning, match="no C\\+\\+ compiler"):
        graph = SurpriseMonitor(model, compile=True, precision="fp32")
    assert graph.compiled_step.backend == "eager" and graph.compiled_step.precision == "fp32"
    expected, got = _surprises(SurpriseMonitor(model), items), _surprises(graph, items)
    assert [s is None for s in got] == [s is None for s in expected] and got.count(None) == 6
    values = [(g, e) for g, e in zip(got, expected) if e is not None]
    assert len({round(e, 6) for _, e in values}) > 10  # real, varying surprises
    assert all(g == pytest.approx(e, rel=1e-5, abs=1e-8) for g, e in values)


def test_monitor_compile_flags_need_compile_and_a_cpu(tmp_path, tiny_rgb, untrained_policy, capsys):
    for flags in (["--precision", "bf16"], ["--no-autotune"]):
        code = main(["monitor", str(untrained_policy), str(tiny_rgb.root), "--out", str(tmp_path / "o"), *flags])
        assert code == 1 and f"{flags[0]} sets how the monitor's step is compiled; add --compile" in capsys.readouterr().err
    with pytest.raises(Exception, match="compiles the monitor's step for the CPU"):
        SurpriseMonitor(str(untrained_policy), device="cuda", compile=True)
    assert not (tmp_path / "o").exists()


@pytest.mark.slow  # compiling takes ~35 s on 2 cores
@pytest.mark.skipif(__import__("lerobot_depth_wm.deploy.compiled_step").deploy.compiled_step.cpp_compiler_problem() is not None,
                    reason="inductor needs a C++ compiler")
def test_the_compiled_monitor_matches_the_eager_one_and_compiles_once(tiny_rgb, untrained_policy, monkeypatch):
    from torch._inductor import freezing

    from lerobot_depth_wm.eval.data import load_policy, parse_source

    compiles, freeze = [], freezing.freeze

    def counting_freeze(*args, **kwargs):  # the real freeze, once per graph inductor compiles
        compiles.append(1)
        return freeze(*args, **kwargs)

    monkeypatch.setattr(freezing, "freeze", counting_freeze)
    model = _conditioned(load_policy(parse_source(f"m={untrained_policy}"), "cpu"))
    items = list(open_stream("dataset", str(tiny_rgb.root)).frames)
    fast = SurpriseMonitor(model, compile=True, precision="fp32", max_autotune=False)
    assert fast.compiled_step.backend == "inductor" and len(compiles) == 1
    expected, got = _surprises(SurpriseMonitor(model), items), _surprises(fast, items)
    assert [s is None for s in got] == [s is None for s in expected]
    assert all(g == pytest.approx(e, rel=1e-4, abs=1e-7) for g, e in zip(got, expected) if e is not None)
    # camera frames (permuted H, W, 3 arrays), placeholders and full histories all ran the one compiled graph
    assert len(compiles) == 1


@pytest.mark.slow  # one AOTInductor compile of the tiny monitor step, ~20 s on 2 cores
@pytest.mark.skipif(__import__("lerobot_depth_wm.deploy.compiled_step").deploy.compiled_step.cpp_compiler_problem() is not None,
                    reason="inductor needs a C++ compiler")
def test_an_exported_monitor_package_loads_without_compiling_and_gives_the_eager_surprise(
    tiny_rgbd, tiny_rgb, policy_kit, tmp_path, monkeypatch
):
    from torch._inductor import cpp_builder

    from lerobot_depth_wm.deploy import compiled_step as deploy
    from lerobot_depth_wm.eval.data import load_policy, parse_source

    policy_kit(tiny_rgbd).save_trained_like(tmp_path / "ckpt")
    out = tmp_path / "out"
    assert main(["export", str(tmp_path / "ckpt"), str(out), "--aoti-monitor", "--no-autotune", "--precision", "fp32"]) == 0
    assert (out / "surprise_step.pt2").is_file() and not (out / "frame_step.pt2").exists()
    meta = json.loads((out / "surprise_step.json").read_text())
    assert list(meta["inputs"]) == ["image", "history", "action_blocks"] and meta["inputs"]["history"][1] == 3
    model = load_policy(parse_source(f"m={out}"), "cpu")

    def no_compiling(*args, **kwargs):
        raise AssertionError("the monitor compiled C++")

    with monkeypatch.context() as m:
        m.setattr(cpp_builder.CppBuilder, "build", no_compiling)
        fast = SurpriseMonitor(model, compile=True, precision="fp32")
    assert fast.compiled_step.backend == "aoti"
    items = list(open_stream("dataset", str(tiny_rgb.root)).frames)
    expected, got = _surprises(SurpriseMonitor(model), items), _surprises(fast, items)
    assert [s is None for s in got] == [s is None for s in expected]
    assert all(g == pytest.approx(e, rel=1e-4, abs=1e-7) for g, e in zip(got, expected) if e is not None)

    # A package of another precision is not used: the monitor says so and compiles (here: no compiler, so eager)
    monkeypatch.setattr(deploy, "cpp_compiler_problem", lambda: "InvalidCxxCompiler: none found")
    with pytest.warns(UserWarning, match=r"not using .*surprise_step.pt2: it is fp32, precision='bf16' asks for bf16"):
        other = SurpriseMonitor(model, compile=True, precision="bf16")
    assert other.compiled_step.backend == "eager" and other.compiled_step.precision == "bf16"

    # So is one whose output is off the float32 policy: the monitor compiles instead of running it or going eager
    from lerobot_depth_wm.deploy import aoti_export

    def off_by(path):
        def run(*args):
            latent, prediction = aoti_export.deployable_module(model.policy, "fp32", aoti_export.SurpriseStep)(*args)
            return latent, prediction + 0.05
        return run

    monkeypatch.setattr(aoti_export, "_load_package", off_by)
    with pytest.warns(UserWarning, match=r"SurpriseMonitor: not using .*surprise_step.pt2: .*differs from the float32 "
                                         r"policy by 0.05.*Compiling the step in this process"):
        SurpriseMonitor(model, compile=True, precision="fp32")
