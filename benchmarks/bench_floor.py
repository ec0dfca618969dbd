"""Benchmark "Floor" (docs/decisions.md, "DML step 2"): each step kind against the floor of the work it must do.

On the same synthetic inputs at the profile's sizes (a training batch of the profile's batch size; one frame for the
online steps), timed round-robin in one run, this measures the **parts**:

- ``coarse`` / ``depth`` / ``pose``: the forward and backward (to the parameters) of CoarseNet, DepthNet, PoseNet
  alone, on detached inputs (the backward of a scalar sum of the output);
- ``photometric``: the warp + SSIM photometric term forward and backward (to a depth map and a pose that require
  gradients), at the training batch and at one frame;
- ``adam``: one Adam step over the model's parameters;
- ``double_backward``: the extra cost of differentiating through an inner gradient: (create_graph gradient of
  L_{f+c}, then the gradient of <g, v>) minus one forward + backward of L_{f+c};
- ``inference``: CoarseNet then DepthNet under no_grad, one frame (``online.predict``);

and the **steps**: the L_f step (:func:`metacomp_lite.method.train.baseline_step`), the BML / DML meta steps second and
first order (the profile's inner rule and rate), and one adapted frame of
:func:`metacomp_lite.method.online.adapt_online` per mode (``lf``, ``bml``, ``dml``; its ``seconds`` column). A step's
**floor** is the sum of the parts it must run (``FLOORS``: e.g. an L_f step = coarse + depth + pose + photometric +
adam; a second-order DML step = two inner passes + the outer pass + the double backward + adam); its **overhead** = step
/ floor. Target: <= 1.3. Frames per second of each online mode (1 / its adapted-frame time) are printed too.

Run: ``python benchmarks/bench_floor.py --profile quick`` (CPU); ``--device cuda --height 352 --width 1216`` on a GPU.
"""

from __future__ import annotations

import copy
import sys
import time
from pathlib import Path
from typing import Any, Callable

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402

import bench_online  # noqa: E402
import common  # noqa: E402
from metacomp_lite.method import online  # noqa: E402
from metacomp_lite.method.data import pair_t  # noqa: E402
from metacomp_lite.method.losses import loss_fc, photometric_term  # noqa: E402
from metacomp_lite.method.meta import bml_step, dml_step, parameters_of  # noqa: E402
from metacomp_lite.method.train import baseline_step  # noqa: E402

NAME = "bench_floor"
TARGET_OVERHEAD = 1.3
#: step -> the parts its floor sums (a part may count several times: a meta step runs the model on two pairs)
FLOORS: dict[str, dict[str, float]] = {
    "lf_step": {"coarse": 1, "depth": 1, "pose": 1, "photometric": 1, "adam": 1},
    # inner pass on D_t (L_{f+c}: two photometric terms) + outer pass on D_{t+1} + Adam
    "bml_1st_step": {"coarse": 2, "depth": 2, "pose": 2, "photometric": 3, "adam": 1},
    "bml_2nd_step": {"coarse": 2, "depth": 2, "pose": 2, "photometric": 3, "adam": 1, "double_backward": 1},
    # step 1 (CoarseNet + PoseNet, L_c) + step 2 (CoarseNet + DepthNet, L_f, PoseNet reused) + outer + Adam
    "dml_1st_step": {"coarse": 3, "depth": 2, "pose": 2, "photometric": 3, "adam": 1},
    "dml_2nd_step": {"coarse": 3, "depth": 2, "pose": 2, "photometric": 3, "adam": 1, "double_backward": 1},
    # online, one frame: the pre-update prediction (inference) + one step (+ a second one for Eq. 7)
    "online_lf_frame": {"inference": 1, "coarse1": 1, "depth1": 1, "pose1": 1, "photometric1": 1, "adam": 1},
    "online_bml_frame": {"inference": 1, "coarse1": 1, "depth1": 1, "pose1": 1, "photometric1": 2, "adam": 1},
    "online_dml_frame": {"inference": 1, "coarse1": 2, "depth1": 1, "pose1": 1, "photometric1": 2, "adam": 2},
}


def _fb(fn: Callable[[], torch.Tensor]) -> Callable[[], None]:
    def run() -> None:
        fn().sum().backward()
    return run


def _parts(model: torch.nn.Module, batch: dict[str, Any], frame: dict[str, Any], prof: dict[str, Any],
           dev: torch.device) -> dict[str, Callable[[], Any]]:
    D = pair_t(batch)
    D1 = {k: v[:1] for k, v in D.items()}
    net = copy.deepcopy(model).train()
    with torch.no_grad():
        coarse, _ = net.forward_coarse(D["sparse"])
        T, _ = net.forward_pose(D["image_prev"], D["image"])

    def photometric(pair: dict[str, Any], depth0: torch.Tensor, T0: torch.Tensor) -> Callable[[], None]:
        def run() -> None:
            depth = depth0.detach().clone().requires_grad_(True)
            pose = T0.detach().clone().requires_grad_(True)
            photometric_term(depth, pair, pose).backward()
        return run

    depth_in = coarse.detach()
    parts = {
        "coarse": _fb(lambda: net.forward_coarse(D["sparse"])[0]),
        "depth": _fb(lambda: net.forward_depth(D["image"], depth_in, D["sparse"])),
        "pose": _fb(lambda: net.forward_pose(D["image_prev"], D["image"])[1]),
        "photometric": photometric(D, coarse, T),
        "coarse1": _fb(lambda: net.forward_coarse(D1["sparse"])[0]),
        "depth1": _fb(lambda: net.forward_depth(D1["image"], depth_in[:1], D1["sparse"])),
        "pose1": _fb(lambda: net.forward_pose(D1["image_prev"], D1["image"])[1]),
        "photometric1": photometric(D1, coarse[:1], T[:1]),
    }
    opt = torch.optim.Adam(net.parameters(), lr=1e-9, foreach=True)
    for p in net.parameters():
        p.grad = torch.zeros_like(p)
    parts["adam"] = opt.step

    params = {k: v.detach().clone().requires_grad_(True) for k, v in parameters_of(model).items()}
    vec = [torch.randn_like(p) for p in params.values()]

    def loss_in() -> torch.Tensor:
        from metacomp_lite.method.meta import forward_with  # noqa: PLC0415

        return loss_fc(forward_with(model, params, D), D, reduction="sum")

    def hvp() -> None:
        g = torch.autograd.grad(loss_in(), list(params.values()), create_graph=True, allow_unused=True)
        dot = sum((gi * v).sum() for gi, v in zip(g, vec) if gi is not None)
        torch.autograd.grad(dot, list(params.values()), allow_unused=True)

    def single() -> None:
        torch.autograd.grad(loss_in(), list(params.values()), allow_unused=True)

    parts["_hvp"], parts["_fb_in"] = hvp, single
    eval_net = copy.deepcopy(model).eval()
    cur = {k: (v.unsqueeze(0).to(dev) if torch.is_tensor(v) else v) for k, v in frame.items()}

    def inference() -> None:
        with torch.no_grad():
            online.predict(eval_net, cur)
    parts["inference"] = inference
    return parts


def _steps(model: torch.nn.Module, batch: dict[str, Any], prof: dict[str, Any]) -> dict[str, Callable[[], Any]]:
    fns: dict[str, Callable[[], Any]] = {}
    for name in ("lf_step", "bml_1st_step", "bml_2nd_step", "dml_1st_step", "dml_2nd_step"):
        net = copy.deepcopy(model)
        method = name.split("_")[0]
        hp = prof["train"][method]
        opt = torch.optim.Adam(net.parameters(), lr=float(hp["lr"]), foreach=True)
        if method == "lf":
            fns[name] = (lambda n=net, o=opt: baseline_step(n, o, batch))
        else:
            step = bml_step if method == "bml" else dml_step
            kw = {"alpha": float(hp["alpha"]), "first_order": "1st" in name, **common.inner_rule_kwargs(hp)}
            fns[name] = (lambda n=net, o=opt, s=step, k=kw: s(n, o, batch, **k))
    return fns


def run(*, profile: str = "quick", repeats: int = 3, warmup: int = 1, threads: int = 2, device: str = "cpu",
        seed: int = 0, height: int | None = None, width: int | None = None, batch: int | None = None,
        model_width: float | None = None, frames: int = 4) -> dict[str, Any]:
    """Measure the parts, the steps, their floors and overheads, and the online frames per second."""
    dev = common.setup(threads=threads, seed=seed, device=device)
    env = common.environment(dev)
    prof = common.load_profile(profile)
    sz = common.sizes(prof, height=height, width=width, batch=batch)
    model = common.bench_model(prof, seed=seed, model_width=model_width, device=dev)
    data = common.synthetic_batch(sz["batch"], sz["height"], sz["width"], seed=seed, device=dev)
    frame = common.synthetic_frame(sz["height"], sz["width"], seed=seed)
    seq = common.FrameSequence(frame, frames)
    lr = float(prof["online"]["lr"])

    def timed(fn: Callable[[], Any]) -> Callable[[], list[float]]:
        def once() -> list[float]:
            common.synchronize(dev)
            t0 = time.perf_counter()
            fn()
            common.synchronize(dev)
            return [time.perf_counter() - t0]
        return once

    def adapted(mode: str) -> Callable[[], list[float]]:
        def fn() -> list[float]:
            rows, _ = online.adapt_online(model, seq, mode, lr, preset="kitti", device=dev)
            return [float(r["seconds"]) for r in rows[1:]]
        return fn

    fns = {k: timed(f) for k, f in {**_parts(model, data, frame, prof, dev), **_steps(model, data, prof)}.items()}
    fns.update({f"online_{m}_frame": adapted(m) for m in ("lf", "bml", "dml")})
    samples = common.interleaved(fns, repeats=repeats, warmup=warmup, device=dev)
    med = {k: common.median(common.flat(v)) for k, v in samples.items()}
    med["double_backward"] = max(med.pop("_hvp") - med.pop("_fb_in"), 0.0)
    measurements = {k: common.quantity(v, "s") for k, v in sorted(med.items())}
    ratios: dict[str, float] = {}
    for step, parts in FLOORS.items():
        floor = sum(n * med[p] for p, n in parts.items())
        measurements[f"floor_{step}"] = common.quantity(floor, "s", what=" + ".join(
            f"{n:g} {p}" for p, n in parts.items()))
        ratios[f"overhead_{step}"] = med[step] / floor
    ratios["dml_2nd_over_lf_step"] = med["dml_2nd_step"] / med["lf_step"]
    ratios["dml_2nd_floor_over_lf_floor"] = (measurements["floor_dml_2nd_step"]["value"]
                                             / measurements["floor_lf_step"]["value"])
    ratios["online_dml_over_inference"] = med["online_dml_frame"] / med["inference"]
    ratios["online_dml_floor_over_inference"] = measurements["floor_online_dml_frame"]["value"] / med["inference"]
    fps = {m: 1.0 / med[f"online_{m}_frame"] for m in ("lf", "bml", "dml")}
    fps["inference"] = 1.0 / med["inference"]
    for m, v in fps.items():
        what = "online.predict, no_grad" if m == "inference" else f"adapt_online {m}, adapted frame"
        measurements[f"fps_{m}"] = common.quantity(v, "frames/s", what=f"{what}, {sz['height']}x{sz['width']}")
    settings = {"seed": seed, **sz, "frames": frames, "online_lr": lr,
                "model": common.model_config(prof, model_width=model_width)}
    notes = [f"overhead = step / floor, target <= {TARGET_OVERHEAD}; the floor of a step is the sum of the parts it "
             "must run (FLOORS); parts are medians over rounds"]
    res = common.result(NAME, env=env, profile=profile, settings=settings, measurements=measurements, ratios=ratios,
                        notes=notes)
    res["targets"] = {k: bool(v <= TARGET_OVERHEAD) for k, v in ratios.items() if k.startswith("overhead_")}
    res["fps"] = fps
    return res


# the same option as bench_online (``--online-frames``, frames per synthetic video), so run_all shares it
add_args = bench_online.add_args
options_from_args = bench_online.options_from_args


def main(argv: list[str] | None = None) -> int:
    """CLI: run the benchmark, write ``<out>/bench_floor.json``, print the table."""
    return common.cli_main(__doc__, run, argv, add_args=add_args, options_from_args=options_from_args)


if __name__ == "__main__":
    raise SystemExit(main())
