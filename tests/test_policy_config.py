"""DepthLewmConfig: registration, the issue's field names and paper defaults, presets, validation."""

import json
from pathlib import Path

import pytest
import torch

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.optim import AdamWConfig

from lerobot_depth_wm import DepthLewmConfig
from lerobot_depth_wm.configuration_depth_lewm import LewmCosineSchedulerConfig
from lerobot_depth_wm.common.errors import ConfigError
from lerobot_depth_wm.common.precision import auto_dtype

REPO = Path(__file__).parent.parent

PAPER_DEFAULTS = {
    "image_size": 224, "patch_size": 14, "encoder_depth": 12, "encoder_heads": 3, "embed_dim": 192,
    "projector_hidden_dim": 2048, "predictor_depth": 6, "predictor_heads": 16, "predictor_head_dim": 64,
    "predictor_mlp_dim": 2048, "predictor_dropout": 0.1, "history_size": 3, "frameskip": 1,
    "sigreg_weight": 0.09, "sigreg_num_projections": 1024, "sigreg_knots": 17, "depth_weight": 0.1,
    "depth_cutoff_m": 1.0, "replinear_rank": 16, "rgb_key": "observation.images.rgb",
    "depth_key": "observation.images.depth", "use_state": False,
    "cem_samples": 300, "cem_elites": 30, "cem_horizon": 5,
}


def _fresh_pythons(*codes: str) -> list[str]:
    """The stdout of each snippet, each run in its own new interpreter (all at once: each spends ~10 s importing)."""
    import subprocess
    import sys

    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              cwd=REPO) for code in codes]
    outputs = []
    for proc in procs:
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err[-3000:]
        outputs.append(out.strip())
    return outputs


def test_cli_help_imports_neither_lerobot_nor_torch_and_each_entry_point_registers_the_policy():
    # `depth-wm --help` must answer at once: the package import and the dispatcher stay light.
    probe = "from lerobot.configs.policies import PreTrainedConfig; print('depth_lewm' in PreTrainedConfig.get_known_choices())"
    outputs = _fresh_pythons(
        "import sys, contextlib, io\n"
        "from lerobot_depth_wm.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "    main(['--help'])\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'lerobot', 'torch'}))",
        "import lerobot_policy_depth_wm\n" + probe,  # LeRobot's plugin scan
        "from lerobot_depth_wm import DepthLewmPolicy\n" + probe,
        "import lerobot_depth_wm\nlerobot_depth_wm.register()\n" + probe,
    )
    assert outputs == ["[]", "True", "True", "True"]


def test_registered_and_paper_defaults():
    assert PreTrainedConfig.get_choice_class("depth_lewm") is DepthLewmConfig
    cfg = DepthLewmConfig(device="cpu")
    assert cfg.type == "depth_lewm"
    assert {k: getattr(cfg, k) for k in PAPER_DEFAULTS} == PAPER_DEFAULTS
    assert cfg.normalization_mapping == {
        "VISUAL": NormalizationMode.IDENTITY, "STATE": NormalizationMode.MEAN_STD, "ACTION": NormalizationMode.MEAN_STD,
    }
    assert cfg.dtype == auto_dtype("cpu")  # "auto": bf16 where the CPU has it (tests/test_precision.py)


def test_optimizer_and_scheduler_presets_follow_lewm():
    cfg = DepthLewmConfig(device="cpu")
    opt = cfg.get_optimizer_preset()
    assert isinstance(opt, AdamWConfig) and opt.type == "lewm_adamw"
    assert (opt.lr, opt.weight_decay, opt.grad_clip_norm) == (5e-5, 1e-3, 1.0)
    sched_cfg = cfg.get_scheduler_preset()
    assert isinstance(sched_cfg, LewmCosineSchedulerConfig) and sched_cfg.type == "lewm_cosine"
    param = torch.nn.Parameter(torch.zeros(1))
    optimizer = opt.build([param])
    scheduler = sched_cfg.build(optimizer, num_training_steps=1000)  # warm-up = 1% = 10 steps
    lrs = []
    for _ in range(1000):
        lrs.append(optimizer.param_groups[0]["lr"])
        optimizer.step()
        scheduler.step()
    assert lrs[0] == pytest.approx(5e-6)  # 1/10 of the peak
    assert lrs[9] == pytest.approx(5e-5)  # warm-up done
    assert all(a >= b for a, b in zip(lrs[9:], lrs[10:]))  # cosine decay is monotone
    assert lrs[505] == pytest.approx(2.5e-5, rel=0.02)  # half-way through the decay
    assert lrs[-1] < 1e-8


def test_clips_end_at_the_sampled_frame_and_look_back_only():
    cfg = DepthLewmConfig(device="cpu", frameskip=2)
    assert cfg.observation_delta_indices == [-6, -4, -2, 0]
    assert cfg.action_delta_indices == [-6, -5, -4, -3, -2, -1]  # block i: frame -6 + 2i -> -4 + 2i
    assert cfg.reward_delta_indices is None
    assert not hasattr(cfg, "drop_n_last_frames")  # nothing lies past the sampled frame


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"image_size": 100}, "image_size=100"),
        ({"encoder_type": "resnet"}, "encoder_type='resnet'"),
        ({"encoder_type": "dinov2"}, "dinov2_path"),
        ({"cem_elites": 400}, "cem_elites=400"),
        ({"depth_unit": "cm"}, "depth_unit='cm'"),
        ({"aux_teacher": "blur"}, r"\('depth', 'grayscale'\). Got aux_teacher='blur'"),
        ({"depth_weight": -1.0}, "depth_weight=-1.0"),
        ({"replinear_rank": -2}, "replinear_rank=-2"),
        ({"history_size": 0}, "history_size=0"),
        ({"predictor_dropout": 1.5}, "predictor_dropout=1.5"),
    ],
)
def test_invalid_values_are_named(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        DepthLewmConfig(device="cpu", **kwargs)


def _features(size=32, depth=True, action_dim=3):
    inputs = {"observation.images.rgb": PolicyFeature(FeatureType.VISUAL, (3, size, size))}
    if depth:
        inputs["observation.images.depth"] = PolicyFeature(FeatureType.VISUAL, (1, size, size))
    return inputs, {"action": PolicyFeature(FeatureType.ACTION, (action_dim,))}


def test_validate_features_names_the_problem_and_fix():
    inputs, outputs = _features(depth=False)
    cfg = DepthLewmConfig(device="cpu", image_size=32, patch_size=8, input_features=inputs, output_features=outputs)
    with pytest.raises(ConfigError, match=r"observation.images.depth.*--policy.depth_weight=0"):
        cfg.validate_features()
    cfg.aux_teacher = "grayscale"
    cfg.validate_features()  # the grayscale control derives its teacher view from RGB
    cfg.aux_teacher, cfg.depth_weight = "depth", 0.0
    cfg.validate_features()  # the vanilla baseline needs no depth
    inputs, outputs = _features(size=48)
    cfg = DepthLewmConfig(device="cpu", image_size=32, patch_size=8, input_features=inputs, output_features=outputs)
    with pytest.raises(ConfigError, match=r"\(3, 48, 48\).*\(3, 32, 32\).*--policy.image_size=48"):
        cfg.validate_features()
    cfg = DepthLewmConfig(device="cpu", image_size=32, patch_size=8, rgb_key="observation.images.front",
                          input_features=_features()[0], output_features=outputs)
    with pytest.raises(ConfigError, match="observation.images.front"):
        cfg.validate_features()


@pytest.mark.parametrize("name", ["depth_lewm_paper", "vanilla_lewm_paper", "depth_lewm_cpu", "vanilla_lewm_cpu",
                                  "depth_lewm_cpu_study"])
def test_shipped_configs_parse(name):
    data = json.loads((REPO / "configs" / f"{name}.json").read_text())
    policy = dict(data["policy"])
    assert policy.pop("type") == "depth_lewm"
    cfg = DepthLewmConfig(**{**policy, "device": "cpu"})
    if name.startswith("vanilla"):
        assert cfg.depth_weight == 0 and cfg.replinear_rank == 0
    else:
        assert cfg.depth_weight == 0.1 and cfg.replinear_rank == 16
    if name.endswith("paper"):
        assert {k: getattr(cfg, k) for k in PAPER_DEFAULTS if k not in ("depth_weight", "replinear_rank")} == {
            k: v for k, v in PAPER_DEFAULTS.items() if k not in ("depth_weight", "replinear_rank")
        }


def test_fused_adamw_preset_makes_the_same_updates_as_lerobots_adamw():
    """The preset builds PyTorch's fused AdamW, and over a few steps it moves the parameters as LeRobot's default
    (foreach) AdamW with the same hyper-parameters does, to float32 rounding."""
    preset = DepthLewmConfig(device="cpu").get_optimizer_preset()
    generator = torch.Generator().manual_seed(0)
    init = [torch.randn(shape, generator=generator) for shape in ((64, 32), (32,), (7,))]
    grads = [[torch.randn(t.shape, generator=generator) for t in init] for _ in range(5)]
    lerobot_default = AdamWConfig(lr=preset.lr, betas=preset.betas, eps=preset.eps, weight_decay=preset.weight_decay)
    params = {}
    for name, cfg in (("fused", preset), ("default", lerobot_default)):
        params[name] = [torch.nn.Parameter(t.clone()) for t in init]
        optimizer = cfg.build(params[name])
        assert bool(optimizer.param_groups[0]["fused"]) is (name == "fused")  # None: foreach
        for step_grads in grads:
            for p, g in zip(params[name], step_grads, strict=True):
                p.grad = g.clone()
            optimizer.step()
    for fused, default, start in zip(params["fused"], params["default"], init, strict=True):
        assert not torch.equal(fused, start)  # it did move
        torch.testing.assert_close(fused, default, rtol=0, atol=1e-6)
