# Adapted from MobileSAM's mobile_sam/modeling/tiny_vit_sam.py (Apache License 2.0; see LICENSE
# and NOTICE beside this file), itself adapted from TinyViT (Copyright (c) 2022 Microsoft), LeViT
# and Swin Transformer. Changes: inference only, no timm, feature-map size taken from the input.
"""TinyViT-5M image encoder of MobileSAM (``vit_t``), inference only, any input size.

The official checkpoint's parameter names are kept, so ``Sam(image_encoder=TinyViT(...))``
loads ``mobile_sam.pt`` strictly. Unlike the original, the token-grid size is read from the
input, not fixed at construction: a ``(B, 3, 1024, 1024)`` input gives the usual
``(B, 256, 64, 64)`` embedding, an unpadded ``(B, 3, 512, 1024)`` input (a 128 x 256 view
resized by 4) a ``(B, 256, 32, 64)`` one. Heights and widths must be multiples of 64 (the
encoder's total stride is 16; windows pad themselves).

Downsampling: two stride-2 convolutions (/4), then stage 0 (MBConv blocks, merge /2), stage 1
(window attention 7, merge /2), stage 2 (window attention 14, merge with stride 1), stage 3
(window attention 7); neck: 1x1 conv to 256 channels, LayerNorm2d, 3x3 conv, LayerNorm2d.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

Size = tuple[int, int]


class Conv2d_BN(nn.Sequential):  # noqa: N801  (upstream name; keeps checkpoint keys c.*, bn.*)
    """Convolution without bias followed by BatchNorm (keys ``c`` and ``bn``)."""

    def __init__(self, a: int, b: int, ks: int = 1, stride: int = 1, pad: int = 0,
                 groups: int = 1) -> None:
        """``a`` -> ``b`` channels, kernel ``ks``, ``stride``, padding ``pad``, ``groups``."""
        super().__init__()
        self.add_module("c", nn.Conv2d(a, b, ks, stride, pad, 1, groups, bias=False))
        self.add_module("bn", nn.BatchNorm2d(b))


class PatchEmbed(nn.Module):
    """(B, 3, H, W) -> (B, C, H/4, W/4): two stride-2 3x3 conv-BN with a GELU between."""

    def __init__(self, in_chans: int, embed_dim: int) -> None:
        """``in_chans`` -> ``embed_dim`` channels."""
        super().__init__()
        n = embed_dim
        self.seq = nn.Sequential(
            Conv2d_BN(in_chans, n // 2, 3, 2, 1), nn.GELU(), Conv2d_BN(n // 2, n, 3, 2, 1)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> (B, C, H/4, W/4)."""
        return self.seq(x)


class MBConv(nn.Module):
    """Inverted residual block: 1x1 expand, 3x3 depthwise, 1x1 project, residual, GELU."""

    def __init__(self, in_chans: int, out_chans: int, expand_ratio: float) -> None:
        """Channels in/out and the hidden expansion ratio."""
        super().__init__()
        hidden = int(in_chans * expand_ratio)
        self.conv1 = Conv2d_BN(in_chans, hidden, ks=1)
        self.act1 = nn.GELU()
        self.conv2 = Conv2d_BN(hidden, hidden, ks=3, stride=1, pad=1, groups=hidden)
        self.act2 = nn.GELU()
        self.conv3 = Conv2d_BN(hidden, out_chans, ks=1)
        self.act3 = nn.GELU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, C, H, W)."""
        y = self.act2(self.conv2(self.act1(self.conv1(x))))
        return self.act3(self.conv3(y) + x)


class PatchMerging(nn.Module):
    """Tokens or a feature map -> tokens at half resolution (stride 1 for the last stage)."""

    def __init__(self, dim: int, out_dim: int) -> None:
        """``dim`` -> ``out_dim`` channels; MobileSAM keeps stride 1 into 320/448/576 dims."""
        super().__init__()
        self.act = nn.GELU()
        self.conv1 = Conv2d_BN(dim, out_dim, 1, 1, 0)
        self.stride = 1 if out_dim in (320, 448, 576) else 2
        self.conv2 = Conv2d_BN(out_dim, out_dim, 3, self.stride, 1, groups=out_dim)
        self.conv3 = Conv2d_BN(out_dim, out_dim, 1, 1, 0)

    def forward(self, x: torch.Tensor, size: Size) -> tuple[torch.Tensor, Size]:
        """(B, L, C) tokens on an (H, W) grid, or (B, C, H, W) -> ((B, L', C'), (H', W'))."""
        if x.ndim == 3:
            H, W = size
            x = x.view(len(x), H, W, -1).permute(0, 3, 1, 2)
        x = self.act(self.conv1(x))
        x = self.act(self.conv2(x))
        x = self.conv3(x)
        out = (x.shape[2], x.shape[3])
        return x.flatten(2).transpose(1, 2), out


class ConvLayer(nn.Module):
    """Stage 0: MBConv blocks on the feature map, then a patch merge into tokens."""

    def __init__(self, dim: int, depth: int, out_dim: int, conv_expand_ratio: float) -> None:
        """``depth`` MBConv blocks of ``dim`` channels, merged into ``out_dim``."""
        super().__init__()
        self.blocks = nn.ModuleList(
            [MBConv(dim, dim, conv_expand_ratio) for _ in range(depth)]
        )
        self.downsample = PatchMerging(dim, out_dim)

    def forward(self, x: torch.Tensor, size: Size) -> tuple[torch.Tensor, Size]:
        """(B, C, H, W) -> ((B, L', C'), (H', W'))."""
        for blk in self.blocks:
            x = blk(x)
        return self.downsample(x, size)


class Mlp(nn.Module):
    """LayerNorm, Linear, GELU, Linear on (B, L, C) tokens."""

    def __init__(self, in_features: int, hidden_features: int) -> None:
        """``in_features`` -> ``hidden_features`` -> ``in_features``."""
        super().__init__()
        self.norm = nn.LayerNorm(in_features)
        self.fc1 = nn.Linear(in_features, hidden_features)
        self.fc2 = nn.Linear(hidden_features, in_features)
        self.act = nn.GELU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, L, C) -> (B, L, C)."""
        return self.fc2(self.act(self.fc1(self.norm(x))))


class Attention(nn.Module):
    """Multi-head self-attention in one window with LeViT's learned relative position bias."""

    def __init__(self, dim: int, key_dim: int, num_heads: int, resolution: Size) -> None:
        """``dim`` channels, ``num_heads`` heads of ``key_dim``, a ``resolution`` window."""
        super().__init__()
        self.num_heads = num_heads
        self.key_dim = key_dim
        self.dh = key_dim * num_heads  # attn_ratio 1: value dim = key dim
        self.norm = nn.LayerNorm(dim)
        self.qkv = nn.Linear(dim, self.dh * 3)
        self.proj = nn.Linear(self.dh, dim)
        points = list(itertools.product(range(resolution[0]), range(resolution[1])))
        offsets: dict[tuple[int, int], int] = {}
        idxs = []
        for p1 in points:
            for p2 in points:
                off = (abs(p1[0] - p2[0]), abs(p1[1] - p2[1]))
                idxs.append(offsets.setdefault(off, len(offsets)))
        self.attention_biases = nn.Parameter(torch.zeros(num_heads, len(offsets)))
        n = len(points)
        self.register_buffer("attention_bias_idxs", torch.tensor(idxs).view(n, n),
                             persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, N, C) window tokens -> (B, N, C); N = window area."""
        B, N, _ = x.shape
        qkv = self.qkv(self.norm(x)).view(B, N, self.num_heads, -1)
        q, k, v = qkv.split([self.key_dim, self.key_dim, self.key_dim], dim=3)
        q, k, v = q.transpose(1, 2), k.transpose(1, 2), v.transpose(1, 2)
        bias = self.attention_biases[:, self.attention_bias_idxs].to(q.dtype)
        # softmax(q k^T / sqrt(key_dim) + bias) v, as upstream, in one fused call
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=bias)
        return self.proj(out.transpose(1, 2).reshape(B, N, self.dh))


class TinyViTBlock(nn.Module):
    """Window attention (zero-padded windows, as upstream), 3x3 depthwise conv-BN, MLP."""

    def __init__(self, dim: int, num_heads: int, window_size: int, mlp_ratio: float,
                 local_conv_size: int = 3) -> None:
        """``dim`` channels, ``num_heads`` heads, square windows of ``window_size`` tokens."""
        super().__init__()
        self.window_size = window_size
        self.attn = Attention(dim, dim // num_heads, num_heads, (window_size, window_size))
        self.mlp = Mlp(dim, int(dim * mlp_ratio))
        pad = local_conv_size // 2
        self.local_conv = Conv2d_BN(dim, dim, ks=local_conv_size, stride=1, pad=pad, groups=dim)

    def forward(self, x: torch.Tensor, size: Size) -> torch.Tensor:
        """(B, L, C) tokens on an (H, W) grid -> (B, L, C)."""
        H, W = size
        B, L, C = x.shape
        ws = self.window_size
        res = x
        if H == ws and W == ws:
            x = self.attn(x)
        else:
            x = x.view(B, H, W, C)
            pad_b, pad_r = (ws - H % ws) % ws, (ws - W % ws) % ws
            if pad_b or pad_r:
                x = F.pad(x, (0, 0, 0, pad_r, 0, pad_b))
            pH, pW = H + pad_b, W + pad_r
            nH, nW = pH // ws, pW // ws
            x = x.view(B, nH, ws, nW, ws, C).transpose(2, 3).reshape(B * nH * nW, ws * ws, C)
            x = self.attn(x)
            x = x.view(B, nH, nW, ws, ws, C).transpose(2, 3).reshape(B, pH, pW, C)
            if pad_b or pad_r:
                x = x[:, :H, :W]
            x = x.reshape(B, L, C)
        x = res + x
        x = self.local_conv(x.transpose(1, 2).reshape(B, C, H, W))
        x = x.reshape(B, C, L).transpose(1, 2)
        return x + self.mlp(x)


class BasicLayer(nn.Module):
    """Stages 1-3: TinyViT blocks, then an optional patch merge."""

    def __init__(self, dim: int, depth: int, num_heads: int, window_size: int,
                 mlp_ratio: float, out_dim: int | None, local_conv_size: int = 3) -> None:
        """``depth`` blocks of ``dim`` channels; merged into ``out_dim`` unless it is None."""
        super().__init__()
        self.blocks = nn.ModuleList([
            TinyViTBlock(dim, num_heads, window_size, mlp_ratio, local_conv_size)
            for _ in range(depth)
        ])
        self.downsample = PatchMerging(dim, out_dim) if out_dim is not None else None

    def forward(self, x: torch.Tensor, size: Size) -> tuple[torch.Tensor, Size]:
        """(B, L, C) tokens on an (H, W) grid -> (tokens, grid) after the optional merge."""
        for blk in self.blocks:
            x = blk(x, size)
        if self.downsample is not None:
            return self.downsample(x, size)
        return x, size


class LayerNorm2d(nn.Module):
    """LayerNorm over the channel axis of a (B, C, H, W) map (SAM's neck)."""

    def __init__(self, num_channels: int, eps: float = 1e-6) -> None:
        """``num_channels`` learned scales and shifts."""
        super().__init__()
        self.weight = nn.Parameter(torch.ones(num_channels))
        self.bias = nn.Parameter(torch.zeros(num_channels))
        self.eps = eps

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, C, H, W)."""
        u = x.mean(1, keepdim=True)
        s = (x - u).pow(2).mean(1, keepdim=True)
        x = (x - u) / torch.sqrt(s + self.eps)
        return self.weight[:, None, None] * x + self.bias[:, None, None]


class TinyViT(nn.Module):
    """MobileSAM's image encoder: (B, 3, H, W) normalised image -> (B, 256, H/16, W/16)."""

    def __init__(
        self,
        img_size: int = 1024,
        in_chans: int = 3,
        num_classes: int = 1000,
        embed_dims: Sequence[int] = (64, 128, 160, 320),
        depths: Sequence[int] = (2, 2, 6, 2),
        num_heads: Sequence[int] = (2, 4, 5, 10),
        window_sizes: Sequence[int] = (7, 7, 14, 7),
        mlp_ratio: float = 4.0,
        mbconv_expand_ratio: float = 4.0,
        local_conv_size: int = 3,
    ) -> None:
        """MobileSAM ``vit_t`` defaults; ``img_size`` is the square input SAM pads to [px]."""
        super().__init__()
        self.img_size = img_size  # read by segment_anything's SamPredictor / ResizeLongestSide
        self.patch_embed = PatchEmbed(in_chans, embed_dims[0])
        self.layers = nn.ModuleList()
        n = len(depths)
        for i in range(n):
            out_dim = embed_dims[i + 1] if i < n - 1 else None
            if i == 0:
                assert out_dim is not None
                self.layers.append(ConvLayer(embed_dims[0], depths[0], out_dim,
                                             mbconv_expand_ratio))
            else:
                self.layers.append(BasicLayer(embed_dims[i], depths[i], num_heads[i],
                                              window_sizes[i], mlp_ratio, out_dim,
                                              local_conv_size))
        # classifier head of the distillation source: unused, kept for strict loading
        self.norm_head = nn.LayerNorm(embed_dims[-1])
        self.head = nn.Linear(embed_dims[-1], num_classes)
        self.neck = nn.Sequential(
            nn.Conv2d(embed_dims[-1], 256, kernel_size=1, bias=False),
            LayerNorm2d(256),
            nn.Conv2d(256, 256, kernel_size=3, padding=1, bias=False),
            LayerNorm2d(256),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) with H, W multiples of 64 -> (B, 256, H/16, W/16) embedding."""
        if x.shape[2] % 64 or x.shape[3] % 64:
            raise ValueError(f"TinyViT input must be a multiple of 64 px, got {tuple(x.shape)}")
        x = self.patch_embed(x)
        size: Size = (x.shape[2], x.shape[3])
        for layer in self.layers:
            x, size = layer(x, size)
        B, _, C = x.shape
        x = x.view(B, size[0], size[1], C).permute(0, 3, 1, 2)
        return self.neck(x)
