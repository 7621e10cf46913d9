"""Frame encoders: LeWM's ViT-Tiny trained from scratch, and a frozen DINOv2 reference.

Both take float RGB in [0, 1], (n, 3, H, W), normalise with ImageNet mean/std inside the model, and return
the CLS token of the last layer, (n, width). The projector maps `width` to the latent size.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from lerobot_depth_wm.common.errors import ConfigError
from lerobot_depth_wm.model.layers import Attention, Mlp, init_transformer_weights_

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class PixelNormalize(nn.Module):
    """(x - ImageNet mean) / ImageNet std per channel; buffers are not saved (they are constants)."""

    def __init__(self):
        super().__init__()
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, x: Tensor) -> Tensor:
        return (x - self.mean.to(x.dtype)) / self.std.to(x.dtype)


class ViTBlock(nn.Module):
    """Pre-norm transformer block: x + attn(LN(x)), then x + mlp(LN(x))."""

    def __init__(self, dim: int, num_heads: int, mlp_dim: int):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, num_heads, dim // num_heads, qkv_bias=True)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, mlp_dim)

    def forward(self, x: Tensor, num_queries: int | None = None) -> Tensor:
        """(B, L, dim) -> (B, Lq, dim): `num_queries` keeps only the first Lq tokens' outputs (all L still
        serve as keys and values), which is all the encoder's last block has to compute."""
        x = x[:, :num_queries] + self.attn(self.norm1(x), num_queries)
        return x + self.mlp(self.norm2(x))


class ViTEncoder(nn.Module):
    """ViT with a CLS token (ViT-Tiny/14 at the defaults: 256 patches + CLS, width 192, 12 x 3 heads).

    Args:
        image_size: Input side in pixels (must be divisible by `patch_size`).
        patch_size: Patch side.
        dim: Width (192).
        depth: Blocks (12).
        num_heads: Heads (3).
        mlp_dim: MLP width (768).
    """

    def __init__(self, image_size: int, patch_size: int, dim: int, depth: int, num_heads: int, mlp_dim: int):
        super().__init__()
        self.image_size = image_size
        self.out_dim = dim
        num_patches = (image_size // patch_size) ** 2
        self.pixel_norm = PixelNormalize()
        self.patch_embed = nn.Conv2d(3, dim, kernel_size=patch_size, stride=patch_size)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, num_patches + 1, dim))
        self.blocks = nn.ModuleList(ViTBlock(dim, num_heads, mlp_dim) for _ in range(depth))
        self.norm = nn.LayerNorm(dim, eps=1e-6)
        self.init_weights()

    def init_weights(self) -> None:
        init_transformer_weights_(self, self.pos_embed, self.cls_token)

    def embed_patches(self, images: Tensor) -> Tensor:
        """(n, 3, H, W) -> (n, P, dim): the patch convolution (kernel = stride = p) as one matmul over
        flattened patches, the same linear map; oneDNN's bf16 convolution is ~10x slower than this on CPU."""
        n, C, H, W = images.shape
        p = self.patch_embed.kernel_size[0]
        patches = images.view(n, C, H // p, p, W // p, p).permute(0, 2, 4, 1, 3, 5)  # (n, H/p, W/p, C, p, p)
        patches = patches.reshape(n, (H // p) * (W // p), C * p * p)  # (n, P, C p p), row-major patches
        return F.linear(patches, self.patch_embed.weight.flatten(1), self.patch_embed.bias)  # (n, P, dim)

    def forward(self, images: Tensor) -> Tensor:
        n = images.shape[0]
        x = self.embed_patches(self.pixel_norm(images))  # (n, P, dim)
        x = torch.cat([self.cls_token.expand(n, -1, -1).to(x.dtype), x], dim=1) + self.pos_embed.to(x.dtype)  # (n, 1+P, dim)
        for block in self.blocks[:-1]:
            x = block(x)
        x = self.blocks[-1](x, num_queries=1)  # (n, 1, dim): only the CLS token is read from the last block
        return self.norm(x[:, 0])  # (n, dim): CLS token of the last layer


class Dinov2Encoder(nn.Module):
    """Frozen pretrained DINOv2 (transformers `Dinov2Model`), CLS token of the last layer (layer-normed).

    The weights never train (`requires_grad=False`) and the module stays in eval mode; they are still saved
    with the policy so a checkpoint loads without the original folder being present.
    """

    def __init__(self, path: str, image_size: int, architecture: dict | None = None):
        """`architecture` (a saved policy's record of the backbone config) builds the backbone without
        reading `path`; its weights then come from the policy's own checkpoint."""
        super().__init__()
        try:
            from transformers import Dinov2Config, Dinov2Model
        except ImportError as err:  # pragma: no cover - depends on the environment
            raise ConfigError(
                "encoder_type='dinov2' needs `transformers`: pip install 'lerobot_policy_depth_wm[dinov2]'"
            ) from err
        if architecture is not None:
            self.backbone = Dinov2Model(Dinov2Config.from_dict(architecture))
        else:
            try:
                self.backbone = Dinov2Model.from_pretrained(path)
            except OSError as err:
                raise ConfigError(f"Cannot load DINOv2 from dinov2_path={path!r}: {err}") from err
        self.image_size = image_size
        self.out_dim = self.backbone.config.hidden_size
        self.pixel_norm = PixelNormalize()
        self.backbone.requires_grad_(False)
        self.backbone.eval()

    def train(self, mode: bool = True) -> Dinov2Encoder:
        super().train(mode)
        self.backbone.eval()  # frozen reference: no dropout, ever
        return self

    def forward(self, images: Tensor) -> Tensor:
        with torch.no_grad():
            out = self.backbone(pixel_values=self.pixel_norm(images))
        return out.last_hidden_state[:, 0]  # (n, hidden): CLS after the final LayerNorm
