"""Training forward on real LeRobotDataset batches: loss terms, gradients, padding, bad input."""

import pytest
import torch

from lerobot_depth_wm.common.errors import BatchError

RGB, DEPTH = "observation.images.rgb", "observation.images.depth"


def train_steps(policy, batch: dict, n: int) -> float:
    """The loss after `n` AdamW steps (lr 1e-3) on `batch`."""
    opt = torch.optim.AdamW(policy.get_optim_params(), lr=1e-3)
    for _ in range(n):
        opt.zero_grad()
        loss, _ = policy.forward(batch)
        loss.backward()
        opt.step()
    return loss.item()


def test_forward_logs_every_term_and_trains(tiny_rgbd, policy_kit):
    kit = policy_kit(tiny_rgbd)
    policy = kit.policy.train()
    batch = kit.batch([0, 3, 5, 20])
    assert batch[RGB].shape == (4, 4, 3, 32, 32) and batch[DEPTH].shape == (4, 4, 3, 32, 32)
    loss, logs = policy.forward(batch)
    assert set(logs) == {"pred_loss", "sigreg_loss", "depth_loss", "latent_std", "effective_rank", "episode_share",
                         "sigreg_floor"}
    assert all(isinstance(v, float) for v in logs.values())
    cfg = policy.config
    expected = logs["pred_loss"] + cfg.sigreg_weight * logs["sigreg_loss"] + cfg.depth_weight * logs["depth_loss"]
    assert loss.item() == pytest.approx(expected, rel=1e-5)
    assert int(policy.train_step) == 1
    assert train_steps(policy, batch, 8) < loss.item()


def test_depth_branch_gets_no_gradient_and_rgb_branch_does(tiny_rgbd, policy_kit):
    kit = policy_kit(tiny_rgbd, sigreg_weight=0.0)
    policy = kit.policy.train()
    batch = kit.batch()
    rgb = batch[RGB].clone().requires_grad_()
    depth = batch[DEPTH].clone().requires_grad_()
    loss, _ = policy.forward({**batch, RGB: rgb, DEPTH: depth})
    loss.backward()
    assert depth.grad is None  # stop-gradient teacher
    assert rgb.grad is not None and rgb.grad.abs().sum() > 0
    # The depth term alone moves the encoder through the RGB path only.
    policy.zero_grad()
    rgb2 = batch[RGB].clone().requires_grad_()
    z = policy.model.encode(rgb2)
    with torch.no_grad():
        zd = policy.model.encode(depth.detach(), update_stats=False)
    from lerobot_depth_wm.losses import depth_alignment_loss

    depth_alignment_loss(z, zd).backward()
    assert rgb2.grad.abs().sum() > 0


def test_depth_alignment_is_one_minus_cosine_over_real_frames_and_teaches_rgb_only():
    from lerobot_depth_wm.losses import depth_alignment_loss

    d = torch.tensor([1.0, 0.0, 0.0])
    z_depth = torch.stack([d, d, d, d])[None].requires_grad_()  # (1, 4, 3)
    z_rgb = torch.tensor([[[3.0, 0, 0], [0, 2.0, 0], [-1.0, 0, 0], [1.0, 1.0, 0]]], requires_grad=True)
    per_frame = torch.tensor([0.0, 1.0, 2.0, 1 - 2**-0.5])  # same direction, orthogonal, opposite, 45 degrees
    assert depth_alignment_loss(z_rgb, z_depth).item() == pytest.approx(per_frame.mean().item(), abs=1e-6)
    mask = torch.tensor([[True, True, False, True]])  # the opposite frame is padding
    loss = depth_alignment_loss(z_rgb, z_depth, mask)
    assert loss.item() == pytest.approx(per_frame[[0, 1, 3]].mean().item(), abs=1e-6)
    loss.backward()
    assert z_depth.grad is None  # the teacher side is detached inside the loss, whatever the caller did
    assert z_rgb.grad[0, 2].abs().sum() == 0 and z_rgb.grad[0, 1].abs().sum() > 0  # padding gets no gradient


def test_prediction_loss_is_masked_mse_with_gradient_into_the_targets():
    from lerobot_depth_wm.losses import prediction_loss

    pred = torch.zeros(1, 3, 2, requires_grad=True)
    target = torch.tensor([[[1.0, 1.0], [2.0, 0.0], [9.0, 9.0]]], requires_grad=True)
    mask = torch.tensor([[True, True, False]])
    loss = prediction_loss(pred, target, mask)
    assert loss.item() == pytest.approx((1 + 1 + 4 + 0) / 4)
    loss.backward()
    # No stop-gradient (LeWM): the encoder is trained through the targets too, equal and opposite to the prediction.
    torch.testing.assert_close(target.grad, -pred.grad)
    assert target.grad[0, :2].abs().sum() > 0 and target.grad[0, 2].abs().sum() == 0


def test_vanilla_trains_without_a_depth_key(tiny_rgb, policy_kit):
    kit = policy_kit(tiny_rgb, replinear_rank=0)
    batch = kit.batch()
    assert DEPTH not in batch
    loss, logs = kit.policy.train().forward(batch)
    assert "depth_loss" not in logs and torch.isfinite(loss)


def test_padded_frames_never_train(tiny_rgbd, policy_kit):
    kit = policy_kit(tiny_rgbd, predictor_dropout=0.0)
    policy = kit.policy.train()
    with torch.no_grad():  # AdaLN-zero starts blind to actions: give the modulation weights, as training would
        for block in policy.model.predictor.blocks:
            block.adaLN_modulation[-1].weight.normal_(std=0.05)
    batch = kit.batch([4, 5, 6, 7])  # full clips; the masks below are what a clip at an episode start gets
    pad = torch.zeros(4, 4, dtype=torch.bool)
    pad[0, 0] = True  # the first frame of clip 0 lies before its episode start
    action_pad = torch.zeros(4, 3, dtype=torch.bool)
    action_pad[0, 0] = True
    action_pad[1, 0] = True  # clip 1: real frames, but its first action block is padding (pads are a prefix)
    # (a padded input is seen by every later position through causal attention, so neither clip predicts)
    padded = {**batch, f"{RGB}_is_pad": pad, f"{DEPTH}_is_pad": pad, "action_is_pad": action_pad}
    torch.manual_seed(0)
    loss_a, logs_a = policy.forward(padded)
    policy.train_step.zero_()
    garbage = {k: v.clone() if torch.is_tensor(v) else v for k, v in padded.items()}
    garbage[RGB][0, 0] = torch.rand_like(garbage[RGB][0, 0])
    garbage[DEPTH][0, 0] = torch.rand_like(garbage[DEPTH][0, 0])
    garbage["action"][0, 0] = 5.0
    garbage["action"][1, 0] = 5.0
    torch.manual_seed(0)
    loss_b, logs_b = policy.forward(garbage)
    torch.testing.assert_close(loss_b, loss_a)  # garbage in padded frames / actions changes nothing
    assert logs_a == pytest.approx(logs_b)
    unmasked = {**garbage, f"{RGB}_is_pad": torch.zeros_like(pad), f"{DEPTH}_is_pad": torch.zeros_like(pad),
                "action_is_pad": torch.zeros_like(action_pad)}
    policy.train_step.zero_()
    loss_c, _ = policy.forward(unmasked)
    assert abs(loss_c.item() - loss_a.item()) > 1e-3  # ... while it would if it were not masked


def test_bad_inputs_raise_batch_errors(tiny_rgbd, policy_kit):
    kit = policy_kit(tiny_rgbd)
    policy = kit.policy.train()
    batch = kit.batch()
    no_depth = {k: v for k, v in batch.items() if k != DEPTH}
    with pytest.raises(BatchError, match=r"observation.images.depth.*--policy.depth_weight=0"):
        policy.forward(no_depth)
    small = {**batch, RGB: batch[RGB][..., :16, :16]}
    with pytest.raises(BatchError, match=r"\(4, 4, 3, 16, 16\).*image_size=32.*--policy.image_size=16"):
        policy.forward(small)
    wrong_action = {**batch, "action": torch.zeros(4, 3, 5)}
    with pytest.raises(BatchError, match=r"`action` has dimension 5.*action_dim=3"):
        policy.forward(wrong_action)
    raw_depth = {**batch, DEPTH: batch[DEPTH][:, :, :1]}
    with pytest.raises(BatchError, match="preprocessor"):
        policy.forward(raw_depth)
    policy.forward(batch)
    policy.forward(batch)
    nan = {**batch, "action": batch["action"].clone()}
    nan["action"][1, 0, 0] = float("nan")
    params_before = [p.detach().clone() for p in policy.parameters()]
    with pytest.raises(BatchError, match=r"NaN/inf at training step 3 in `action` \(batch rows \[1\]; episode_index \[0\], index \[1\]\)"):
        policy.forward(nan)
    assert int(policy.train_step) == 2  # the failed step is not counted
    assert all(torch.equal(a, b) for a, b in zip(params_before, policy.parameters(), strict=True))
    inf = {**batch, RGB: batch[RGB].clone()}
    inf[RGB][0, 0, 0, 0, 0] = float("inf")
    with pytest.raises(BatchError, match=r"observation.images.rgb"):
        policy.forward(inf)


def test_all_frames_of_a_clip_are_encoded_in_one_call(tiny_rgbd, policy_kit):
    kit = policy_kit(tiny_rgbd)
    policy = kit.policy.train()
    calls = []
    handle = policy.model.encoder.register_forward_hook(lambda m, args, out: calls.append(args[0].shape[0]))
    policy.forward(kit.batch())
    handle.remove()
    assert calls == [4 * 4, 4 * 4]  # one batched call for the RGB clips, one for the depth teacher


def test_bf16_autocast_forward_keeps_sigreg_in_float32(tiny_rgbd, policy_kit):
    kit = policy_kit(tiny_rgbd)
    policy = kit.policy.train()
    batch = kit.batch()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        loss, logs = policy.forward(batch)
        z = policy.model.encode(batch[RGB])
        assert z.dtype == torch.bfloat16  # the encoder runs in bf16 under autocast
        assert policy.sigreg(z).dtype == torch.float32
    assert torch.isfinite(loss) and loss.dtype == torch.float32
    loss.backward()


def test_use_state_conditions_the_predictor(tiny_rgbd, policy_kit):
    kit = policy_kit(tiny_rgbd, use_state=True, predictor_dropout=0.0)
    policy = kit.policy.train()
    assert policy.model.state_encoder is not None
    with torch.no_grad():  # AdaLN-zero: conditioning only acts once the modulation is non-zero (after training)
        for name, p in policy.named_parameters():
            if "adaLN_modulation" in name:
                p.normal_(std=0.05)
    batch = kit.batch()
    loss, _ = policy.forward(batch)
    policy.train_step.zero_()
    moved = {**batch, "observation.state": batch["observation.state"] + 1.0}
    loss_moved, _ = policy.forward(moved)
    assert loss.item() != pytest.approx(loss_moved.item(), abs=1e-7)
    z = torch.zeros(1, 2, 32)
    with pytest.raises(BatchError, match="use_state"):
        policy.rollout(z, torch.zeros(1, 2, 3), horizon=1)


def test_logged_rank_and_share_tell_isotropic_from_collapsed_batches(tiny_rgb, policy_kit):
    from lerobot_depth_wm.model.latent_stats import between_episode_share, effective_rank

    torch.manual_seed(0)
    iso = torch.randn(512, 16)
    collapsed = torch.randn(512, 1) * torch.randn(1, 16) + 1e-4 * torch.randn(512, 16)  # one direction
    assert effective_rank(iso) > 14 and effective_rank(collapsed) < 1.01
    episodes = torch.arange(512) // 64  # 8 episodes
    assert between_episode_share(iso, episodes) < 0.05  # isotropic noise: the episode explains ~nothing
    per_episode = torch.randn(8, 16)[episodes] + 0.01 * torch.randn(512, 16)  # one point per episode
    assert between_episode_share(per_episode, episodes) > 0.99
    # the policy logs these very statistics of the batch's latents (eval/spread.py reports the same)
    kit = policy_kit(tiny_rgb)
    policy = kit.policy.train()
    batch = kit.batch(indices=(5, 6, 20, 21))  # clips of both episodes, none reaching before its start
    _, logs = policy.forward(batch)
    with torch.no_grad():
        z = policy.model.encode(batch[RGB]).flatten(0, 1)  # (B*T, D): no padding in this batch
    frames_episode = batch["episode_index"].repeat_interleave(batch[RGB].shape[1])
    assert logs["effective_rank"] == pytest.approx(effective_rank(z), rel=1e-3)
    assert logs["episode_share"] == pytest.approx(between_episode_share(z, frames_episode), rel=1e-3, abs=1e-6)
    assert logs["sigreg_floor"] == pytest.approx(policy.sigreg.gaussian_floor())


def test_sigreg_floor_is_the_statistic_of_gaussian_batches_at_any_batch_size():
    from lerobot_depth_wm.losses import SIGReg

    sigreg = SIGReg(num_projections=512, num_knots=17, t_max=3.0, seed=0)
    assert sigreg.gaussian_floor() == pytest.approx(1.0525, abs=1e-3)  # method.md: ~1.05 at B = 128
    assert sigreg.collapsed_value(128) == pytest.approx(51.46, abs=0.05)  # method.md: ~51.5 all-zero
    torch.manual_seed(0)
    for n in (8, 128):
        mean = sum(float(sigreg(torch.randn(n, 4, 32), step=k)) for k in range(40)) / 40
        assert mean == pytest.approx(sigreg.gaussian_floor(), rel=0.05), n
        assert float(sigreg(torch.zeros(n, 4, 32))) == pytest.approx(sigreg.collapsed_value(n), rel=1e-4)


def test_grayscale_teacher_trains_without_depth_and_is_the_frames_luma(tiny_rgb, policy_kit):
    from lerobot_depth_wm.model.teacher_view import grayscale_view

    kit = policy_kit(tiny_rgb, depth_weight=0.1, aux_teacher="grayscale", sigreg_weight=0.0)
    policy = kit.policy.train()
    batch = kit.batch()
    assert DEPTH not in batch
    rgb = batch[RGB].clone().requires_grad_()
    loss, logs = policy.forward({**batch, RGB: rgb})
    assert set(logs) == {"pred_loss", "sigreg_loss", "grayscale_loss", "latent_std", "effective_rank",
                         "episode_share", "sigreg_floor"}
    assert logs["grayscale_loss"] > 0
    assert loss.item() == pytest.approx(logs["pred_loss"] + 0.1 * logs["grayscale_loss"], rel=1e-5)
    loss.backward()
    assert rgb.grad.abs().sum() > 0  # the student (RGB) path trains; the teacher view is detached
    view = grayscale_view(torch.tensor([1.0, 0.0, 0.5]).view(3, 1, 1))
    torch.testing.assert_close(view.flatten(), torch.full((3,), 0.299 + 0.5 * 0.114))
    assert not grayscale_view(rgb).requires_grad


def test_bf16_teacher_gives_the_float32_teachers_loss_within_bf16_rounding(tiny_rgbd, policy_kit):
    from lerobot_depth_wm.model.teacher import teacher_pass_dtype

    torch.manual_seed(0)  # the size of the rounding effect depends on the weights: fix them
    kit = policy_kit(tiny_rgbd, teacher_dtype="float32")
    policy = kit.policy.train()
    batch = kit.batch([0, 3, 5, 20])
    cpu = torch.device("cpu")
    assert teacher_pass_dtype("float32", cpu) is None and teacher_pass_dtype("bfloat16", cpu) is torch.bfloat16
    last_mlp = []  # outputs of the encoder's last linear layer: RGB, teacher, RGB, teacher
    handle = policy.model.encoder.blocks[-1].mlp.fc2.register_forward_hook(lambda m, args, out: last_mlp.append(out))
    _, exact = policy.forward(batch)
    policy.config.teacher_dtype = "bfloat16"
    loss, fast = policy.forward(batch)
    handle.remove()
    assert [t.dtype for t in last_mlp] == [torch.float32, torch.float32, torch.float32, torch.bfloat16]
    assert last_mlp[3].is_inference() and not last_mlp[2].is_inference()  # no autograd graph for the teacher
    # The student path is unchanged (no dropout in the encoder); the teacher differs by bf16 rounding only,
    # which the projector's BatchNorm amplifies on near-identical frames (up to ~2 % at random init here).
    assert fast["depth_loss"] != exact["depth_loss"]
    assert fast["depth_loss"] == pytest.approx(exact["depth_loss"], rel=2e-2)
    loss.backward()  # the teacher latents leave inference mode: the loss can be differentiated
    assert all(p.grad is not None for p in policy.model.encoder.parameters())


def test_the_motion_objective_regresses_the_action_block_between_frames(tiny_rgb, policy_kit):
    """The supervised ceiling: MSE of MotionHead(z_i, z_i+1) against block i, over real pairs only."""
    from lerobot_depth_wm.common.errors import ConfigError
    from lerobot_depth_wm.configuration_depth_lewm import DepthLewmConfig

    kit = policy_kit(tiny_rgb, objective="motion", replinear_rank=0)
    policy = kit.policy.train()
    batch = kit.batch([0, 5, 9, 20])  # clip 0 starts an episode: its first frames are padding
    loss, logs = policy.forward(batch)
    assert {"motion_loss", "effective_rank"} <= set(logs) and not {"pred_loss", "sigreg_loss"} & set(logs)
    with torch.no_grad():  # the loss by hand: real pairs of consecutive frames against their action block
        z = policy.model.encode(batch[RGB])
        blocks = policy.model.action_blocks(batch["action"])
        frame = ~batch[f"{RGB}_is_pad"]
        action = ~batch["action_is_pad"].view(4, 3, -1).any(-1)
        valid = frame[:, :3] & frame[:, 1:] & action
        err = (policy.model.motion_head(z[:, :3], z[:, 1:]) - blocks).pow(2).mean(-1)
    assert not valid[0].all() and valid[1:].all()
    # the forward's batch statistics (train mode) differ from a second encode only by BatchNorm's running update
    assert loss.item() == pytest.approx(err[valid].mean().item(), rel=0.05)
    loss.backward()
    assert policy.model.encoder.patch_embed.weight.grad.abs().sum() > 0  # the encoder learns ego-motion
    assert all(p.grad is None for p in policy.model.predictor.parameters())  # no world-model loss at all
    assert train_steps(policy, batch, 10) < loss.item()
    with pytest.raises(ConfigError, match="objective='motion'.*depth_weight=0"):
        DepthLewmConfig(device="cpu", objective="motion")  # the paper's depth_weight 0.1
    with pytest.raises(ConfigError, match="`objective` must be one of"):
        DepthLewmConfig(device="cpu", objective="contrastive")
