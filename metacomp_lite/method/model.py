"""MetaCompModel: CoarseNet -> DepthNet, plus PoseNet (MetaComp, Sec. III-A, Fig. 2).

``forward(D)`` maps a pair ``D_t = {image_prev, image, sparse, K}`` to the final depth ``P_t``, the coarse
depth ``C_t`` and its confidence, and the relative pose ``T_{t->t-1}``. The parameters fall into three
groups named by their prefixes (``coarse_net.``, ``depth_net.``, ``pose_net.``), which the disentangled
meta-learning (DML) and the two-step online adaptation update separately.

``build_model(**config)`` builds the model from a flat JSON-able dict (defaults: ``DEFAULT_MODEL_CONFIG``);
``model.config`` gives that dict back, complete, so ``build_model(**model.config)`` rebuilds the same
architecture (it is saved beside checkpoints).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import torch
from torch import nn

from metacomp_lite.method.nets import CoarseNet, DepthNet, PoseNet

__all__ = ["DEFAULT_MODEL_CONFIG", "GROUPS", "MetaCompModel", "build_model"]

#: Every knob of the model, with its default (width 1 and ResNet-18 = the full-size networks; the CPU
#: profiles of ``metacomp_lite.study.profiles`` shrink ``width`` / ``pose_width``).
DEFAULT_MODEL_CONFIG: dict[str, Any] = {
    "use_coarse": True,  # False: the "(-)" rows of Table I (no CoarseNet; DepthNet gets the sparse depth)
    "coarse_channels": 2,  # NConv's num_channels
    "coarse_beta": 10.0,  # softplus sharpness of the NConv weights
    "coarse_eps": 1e-8,  # NConv denominator regulariser
    "coarse_init_noise": 1.0,  # U[0,1) noise amplitude on NConv's Poisson init
    "coarse_channels_last": False,  # speed only: NConv convolutions in channels-last layout (~2x on CPU)
    "layers": 18,  # DepthNet ResNet depth (18 or 34; Ma used 34)
    "width": 1.0,  # DepthNet channel multiplier
    "norm": "group",  # DepthNet norm: group | batch | none
    "depth_scale": 10.0,  # metres; DepthNet divides its depth input by this
    "output_gain": 100.0,  # DepthNet output = gain * final conv (Ma: 100)
    "eval_clamp": None,  # None: same output in train and eval; 0.9 reproduces Ma's eval-only clamp
    "init": "kaiming",  # DepthNet init: kaiming | ma
    "output": "linear",  # DepthNet output: linear (Ma: gain * y) | residual (coarse * exp(gain * y), y = 0 at init)
    "residual_gain": 0.1,  # log-depth gain of output="residual"
    "residual_floor": 0.5,  # metres; output="residual" corrects max(coarse, floor)
    "depth_input": "dense",  # DepthNet depth input: dense (coarse map) | dense+sparse | dense+confidence | dense+sparse+confidence
    "depth_encoding": "linear",  # DepthNet's depth channels: linear (d / depth_scale, Ma's) | log (log1p) | inverse
    "pose_layers": 18,  # PoseNet ResNet depth (monodepth2: 18)
    "pose_width": 1.0,  # PoseNet channel multiplier
    "pose_norm": None,  # PoseNet norm; None = same as "norm"
    "pose_scale": 0.01,  # PoseNet output scale (monodepth2: 0.01)
}

#: Parameter groups and their name prefixes.
GROUPS: dict[str, str] = {"coarse": "coarse_net.", "depth": "depth_net.", "pose": "pose_net."}

_PARTS = ("coarse", "depth", "pose")


def _check_pair(D: Mapping, keys: Iterable[str]) -> None:
    if not isinstance(D, Mapping):
        raise ValueError(f"MetaCompModel.forward expects a dict D, got {type(D).__name__}")
    missing = [k for k in keys if k not in D]
    if missing:
        raise ValueError(f"MetaCompModel.forward: D lacks {missing} (has {sorted(D)})")


class MetaCompModel(nn.Module):
    """The full MetaComp network: optional CoarseNet, DepthNet and PoseNet.

    Args:
        coarse_net: a :class:`~metacomp_lite.method.nets.CoarseNet` (must be ``None`` when ``use_coarse=False``).
        depth_net: a :class:`~metacomp_lite.method.nets.DepthNet`.
        pose_net: a :class:`~metacomp_lite.method.nets.PoseNet`.
        use_coarse: with ``False`` there is no CoarseNet (``coarse_net`` is ``None``, no ``coarse_net.*``
            parameters) and DepthNet receives the sparse depth itself.
    """

    def __init__(
        self,
        coarse_net: CoarseNet | None,
        depth_net: DepthNet,
        pose_net: PoseNet,
        *,
        use_coarse: bool = True,
    ) -> None:
        super().__init__()
        if use_coarse and coarse_net is None:
            raise ValueError("MetaCompModel: use_coarse=True needs a coarse_net")
        if not use_coarse and coarse_net is not None:
            raise ValueError("MetaCompModel: use_coarse=False takes coarse_net=None (no CoarseNet parameters)")
        self.use_coarse = bool(use_coarse)
        self.coarse_net = coarse_net
        self.depth_net = depth_net
        self.pose_net = pose_net

    # ------------------------------------------------------------------ parts
    def forward_coarse(self, sparse: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """CoarseNet alone.

        Args:
            sparse: ``(B,1,H,W)`` metres, 0 = none.

        Returns:
            ``(coarse, confidence)``, each ``(B,1,H,W)`` (metres; [0, 1]).
        """
        if self.coarse_net is None:
            raise ValueError("forward_coarse: this model has no CoarseNet (use_coarse=False)")
        return self.coarse_net(sparse)

    def forward_depth(self, image: torch.Tensor, depth_in: torch.Tensor,
                      sparse: torch.Tensor | None = None, confidence: torch.Tensor | None = None) -> torch.Tensor:
        """DepthNet alone.

        Args:
            image: ``(B,3,H,W)`` RGB in [0, 1].
            depth_in: ``(B,1,H,W)`` metres: the coarse depth (or the sparse depth when ``use_coarse=False``).
            sparse: ``(B,1,H,W)`` metres, the sparse input (used by the ``depth_input`` s with ``sparse`` only).
            confidence: ``(B,1,H,W)`` in [0, 1], CoarseNet's confidence (the ``depth_input`` s with ``confidence``
                only). None there: CoarseNet's confidence of ``sparse`` is computed here, without gradient
                (callers that pass a coarse map as an input: the online scoring, DML's second step).

        Returns:
            ``(B,1,H,W)`` final depth ``P_t`` in metres.
        """
        if confidence is None and "confidence" in self.depth_net.depth_input:
            with torch.no_grad():
                confidence = self.forward_coarse(sparse)[1]
        return self.depth_net(image, depth_in, sparse, confidence)

    def forward_pose(self, image_prev: torch.Tensor, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """PoseNet alone.

        Args:
            image_prev: ``(B,3,H,W)`` frame t-1 in [0, 1].
            image: ``(B,3,H,W)`` frame t in [0, 1].

        Returns:
            ``(T_t_to_s (B,4,4), pose_vec (B,6))``, ``X_{t-1} = T_t_to_s @ X_t``.
        """
        return self.pose_net(image_prev, image)

    def forward(self, D: Mapping[str, torch.Tensor], *, parts: Iterable[str] = _PARTS) -> dict[str, Any]:
        """Run the model on a pair ``D_t``.

        Args:
            D: dict with ``image_prev`` (B,3,H,W), ``image`` (B,3,H,W) in [0, 1] and ``sparse`` (B,1,H,W)
                metres (``K`` and other keys are ignored).
            parts: which outputs to compute, a subset of ``("coarse", "depth", "pose")``; ``"depth"``
                implies the coarse depth (when ``use_coarse``). Outputs not computed are ``None``. E.g.
                ``parts=("coarse", "pose")`` for DML's first inner step, through
                ``functional_call(model, params, (D,), {"parts": ("coarse", "pose")})``.

        Returns:
            dict ``{"depth": P_t (B,1,H,W) m, "coarse": C_t (B,1,H,W) m or None, "confidence": (B,1,H,W)
            in [0,1] or None, "T_t_to_s": (B,4,4), "pose_vec": (B,6)}`` (``coarse``/``confidence`` are
            ``None`` when ``use_coarse=False``).
        """
        parts = set(parts)
        unknown = parts - set(_PARTS)
        if unknown:
            raise ValueError(f"MetaCompModel.forward: unknown parts {sorted(unknown)}; allowed {_PARTS}")
        need = set()
        if parts & {"coarse", "depth"}:
            need.add("sparse")
        if "depth" in parts:
            need.add("image")
        if "pose" in parts:
            need |= {"image_prev", "image"}
        _check_pair(D, sorted(need))
        out: dict[str, Any] = {"depth": None, "coarse": None, "confidence": None, "T_t_to_s": None, "pose_vec": None}
        if self.use_coarse and parts & {"coarse", "depth"}:
            out["coarse"], out["confidence"] = self.forward_coarse(D["sparse"])
        if "depth" in parts:
            depth_in = out["coarse"] if self.use_coarse else D["sparse"]
            out["depth"] = self.forward_depth(D["image"], depth_in, D["sparse"], out["confidence"])
        if "pose" in parts:
            out["T_t_to_s"], out["pose_vec"] = self.forward_pose(D["image_prev"], D["image"])
        return out

    # ------------------------------------------------------------------ groups
    def group_of(self, name: str) -> str:
        """Group (``"coarse"``, ``"depth"`` or ``"pose"``) of a parameter or buffer name.

        Raises:
            ValueError: when the name has none of the prefixes ``coarse_net.``, ``depth_net.``, ``pose_net.``.
        """
        for group, prefix in GROUPS.items():
            if name.startswith(prefix):
                return group
        raise ValueError(f"group_of: {name!r} belongs to no group (prefixes {list(GROUPS.values())})")

    def param_groups(self) -> dict[str, list[str]]:
        """Parameter names per group: ``{"coarse": [...], "depth": [...], "pose": [...]}`` (in
        ``named_parameters`` order; ``"coarse"`` is empty when ``use_coarse=False``)."""
        groups: dict[str, list[str]] = {g: [] for g in GROUPS}
        for name, _ in self.named_parameters():
            groups[self.group_of(name)].append(name)
        return groups

    # ------------------------------------------------------------------ config
    @property
    def config(self) -> dict[str, Any]:
        """The complete flat config (``DEFAULT_MODEL_CONFIG``'s keys) that rebuilds this architecture."""
        d, p, c = self.depth_net, self.pose_net, self.coarse_net
        cfg = dict(DEFAULT_MODEL_CONFIG)
        cfg.update(
            use_coarse=self.use_coarse,
            layers=d.layers,
            width=d.width,
            norm=d.norm,
            depth_scale=d.depth_scale,
            output_gain=d.output_gain,
            eval_clamp=d.eval_clamp,
            init=d.init,
            output=d.output,
            residual_gain=d.residual_gain,
            residual_floor=d.residual_floor,
            depth_input=d.depth_input,
            depth_encoding=d.depth_encoding,
            pose_layers=p.layers,
            pose_width=p.width,
            pose_norm=p.norm,
            pose_scale=p.pose_scale,
        )
        if c is not None:
            cfg.update(
                coarse_channels=c.num_channels,
                coarse_beta=c.beta,
                coarse_eps=c.eps,
                coarse_init_noise=c.init_noise,
                coarse_channels_last=c.channels_last,
            )
        return cfg


def build_model(*, seed: int | None = None, **config: Any) -> MetaCompModel:
    """Build a :class:`MetaCompModel` from a flat config.

    Args:
        seed: if given, the weights are drawn under ``torch.manual_seed(seed)`` inside a forked RNG (the
            caller's global RNG state is left untouched); if ``None``, the current global RNG is used.
        **config: any keys of :data:`DEFAULT_MODEL_CONFIG` (the rest take their defaults).

    Returns:
        the model (in train mode), whose ``config`` holds every key.

    Raises:
        ValueError: on an unknown key or an invalid value.
    """
    unknown = sorted(set(config) - set(DEFAULT_MODEL_CONFIG))
    if unknown:
        raise ValueError(f"build_model: unknown config keys {unknown}; allowed {sorted(DEFAULT_MODEL_CONFIG)}")
    cfg = {**DEFAULT_MODEL_CONFIG, **config}
    pose_norm = cfg["norm"] if cfg["pose_norm"] is None else cfg["pose_norm"]

    def make() -> MetaCompModel:
        coarse = None
        if cfg["use_coarse"]:
            coarse = CoarseNet(
                cfg["coarse_channels"],
                beta=cfg["coarse_beta"],
                eps=cfg["coarse_eps"],
                init_noise=cfg["coarse_init_noise"],
                channels_last=bool(cfg["coarse_channels_last"]),
            )
        depth = DepthNet(
            layers=cfg["layers"],
            width=cfg["width"],
            norm=cfg["norm"],
            depth_scale=cfg["depth_scale"],
            output_gain=cfg["output_gain"],
            eval_clamp=cfg["eval_clamp"],
            init=cfg["init"],
            # a model without CoarseNet has no dense map to correct or to pair with the sparse one: Ma's network
            output=cfg["output"] if cfg["use_coarse"] else "linear",
            residual_gain=cfg["residual_gain"],
            residual_floor=cfg["residual_floor"],
            depth_input=cfg["depth_input"] if cfg["use_coarse"] else "dense",
            depth_encoding=cfg["depth_encoding"],
        )
        pose = PoseNet(layers=cfg["pose_layers"], width=cfg["pose_width"], norm=pose_norm, pose_scale=cfg["pose_scale"])
        return MetaCompModel(coarse, depth, pose, use_coarse=bool(cfg["use_coarse"]))

    if seed is None:
        return make()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        return make()
