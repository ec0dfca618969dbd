"""The three networks of MetaComp: CoarseNet (stacked normalized convolutions), DepthNet (Ma et al.'s
sparse-to-dense net) and PoseNet (monodepth2's separate ResNet pose net), plus the NConv2d layer.

See docs/decisions.md for the choices the paper leaves open.
"""

from metacomp_lite.method.nets.depth_net import DepthNet
from metacomp_lite.method.nets.nconv import CoarseNet, NConv2d
from metacomp_lite.method.nets.pose_net import PoseNet

__all__ = ["NConv2d", "CoarseNet", "DepthNet", "PoseNet"]
