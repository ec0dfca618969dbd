"""PoseNet: monodepth2's separate ResNet pose network (Godard et al., ICCV 2019), width-scalable.

Encoder: a ResNet-18/34 whose stem takes the two frames stacked (6 channels, 7x7 stride 2, norm, ReLU,
3x3 stride-2 max-pool), then ``layer1..layer4``; only the last feature map (512 ch @ 1/32 at width 1) is
used. Decoder: squeeze 1x1 512->256, ReLU, 3x3 256->256, ReLU, 3x3 256->256, ReLU, 1x1 256->6, spatial
mean, x0.01. No pretrained weights are ever downloaded.
"""

from __future__ import annotations

import torch
from torch import nn

from metacomp_lite.method.geometry import pose_vec_to_mat
from metacomp_lite.method.nets.depth_net import IMAGE_MEAN, IMAGE_STD
from metacomp_lite.method.nets.resnet import (
    BLOCKS_PER_STAGE,
    check_layers,
    check_norm,
    check_width,
    make_norm,
    make_stage,
    scaled,
    zero_init_residual_,
)

__all__ = ["PoseNet"]


class PoseNet(nn.Module):
    """Two consecutive frames -> relative pose ``T_t_to_s`` (s = t-1) and its 6-vector.

    The network's 6 outputs are read directly as the axis-angle/translation of ``T_t_to_s`` (mapping
    points of camera t into camera t-1); monodepth2 instead predicts the other direction and inverts it.
    With no pretrained weights the direction is only a parameterisation, so no inversion is done.

    Any H, W works without padding (strided convs round up; the head averages over space).

    Args:
        layers: ResNet depth, 18 (monodepth2) or 34.
        width: channel multiplier (stage widths 64/128/256/512 x width; decoder 256 x width).
        norm: ``"group"`` (default), ``"batch"`` (monodepth2's BatchNorm) or ``"none"``.
        pose_scale: the mean of the head is multiplied by this (monodepth2: 0.01), which keeps the initial
            motion small.
    """

    def __init__(self, *, layers: int = 18, width: float = 1.0, norm: str = "group", pose_scale: float = 0.01):
        super().__init__()
        layers = check_layers(layers)
        width = check_width(width)
        norm = check_norm(norm)
        self.layers, self.width, self.norm, self.pose_scale = layers, width, norm, float(pose_scale)
        c1, c2, c3, c4 = (scaled(c, width) for c in (64, 128, 256, 512))
        cd = scaled(256, width)
        self.conv1 = nn.Conv2d(6, c1, kernel_size=7, stride=2, padding=3, bias=norm == "none")
        self.bn1 = make_norm(norm, c1) if norm != "none" else nn.Identity()
        self.relu = nn.ReLU(inplace=False)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        n1, n2, n3, n4 = BLOCKS_PER_STAGE[layers]
        self.layer1 = make_stage(c1, c1, n1, stride=1, norm=norm)
        self.layer2 = make_stage(c1, c2, n2, stride=2, norm=norm)
        self.layer3 = make_stage(c2, c3, n3, stride=2, norm=norm)
        self.layer4 = make_stage(c3, c4, n4, stride=2, norm=norm)
        self.squeeze = nn.Conv2d(c4, cd, kernel_size=1)
        self.pose0 = nn.Conv2d(cd, cd, kernel_size=3, padding=1)
        self.pose1 = nn.Conv2d(cd, cd, kernel_size=3, padding=1)
        self.pose2 = nn.Conv2d(cd, 6, kernel_size=1)
        self._init_weights()

    @torch.no_grad()
    def _init_weights(self) -> None:
        # encoder: torchvision's ResNet init (Kaiming-normal fan-out, norms 1/0) + zero-init residuals;
        # decoder: PyTorch's default Conv2d init (as monodepth2's PoseDecoder)
        for name, m in self.named_modules():
            if isinstance(m, nn.Conv2d) and (name == "conv1" or name.startswith("layer")):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, (nn.GroupNorm, nn.BatchNorm2d)):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        for stage in (self.layer1, self.layer2, self.layer3, self.layer4):
            zero_init_residual_(stage)

    def forward(self, image_prev: torch.Tensor, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Estimate the relative pose of frame t with respect to frame t-1.

        Args:
            image_prev: ``(B, 3, H, W)`` frame t-1, RGB in [0, 1].
            image: ``(B, 3, H, W)`` frame t, RGB in [0, 1].

        Returns:
            ``(T_t_to_s, pose_vec)``: ``(B, 4, 4)`` rigid transform with ``X_{t-1} = T_t_to_s @ X_t``, and
            ``(B, 6)`` axis-angle (radians) then translation (metres).
        """
        if image_prev.dim() != 4 or image_prev.shape[1] != 3 or image_prev.shape != image.shape:
            raise ValueError(
                f"PoseNet expects two images (B,3,H,W) of equal shape, got {tuple(image_prev.shape)} "
                f"and {tuple(image.shape)}"
            )
        x = (torch.cat((image_prev, image), 1) - IMAGE_MEAN) / IMAGE_STD
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        x = self.relu(self.squeeze(x))
        x = self.relu(self.pose0(x))
        x = self.relu(self.pose1(x))
        pose_vec = self.pose_scale * self.pose2(x).mean(dim=(2, 3))
        return pose_vec_to_mat(pose_vec), pose_vec
