"""The ``metacomp`` command as a researcher meets it: one resolver and one protocol with the notebooks,
errors as one line in command-line spelling, Ctrl-C that says how to resume, provenance in ``summary.json``.

The bad-input rows (failing data, corrupt checkpoints, pickles, read-only output) are in tests/test_robustness.py's
matrix; this file checks what the command resolves and prints. Everything is smoke-sized: a tiny model, a few
steps, 24x40 frames."""

from __future__ import annotations

import os
import re
import signal
from pathlib import Path

import pandas as pd
import pytest
import torch

from metacomp_lite.method import atomic, checkpoint
from metacomp_lite import cli
from metacomp_lite import experiments as X
from metacomp_lite.method import train as train_mod
from metacomp_lite.study.profiles import get_profile, profile_names

from conftest import TINY_MODEL

try:
    from fixtures import write_kitti_tree, write_vkitti2_tree
except ImportError:  # tests/ collected as a package
    from tests.fixtures import write_kitti_tree, write_vkitti2_tree

REPO = Path(__file__).resolve().parents[1]
DRIVE = "2011_09_26_drive_0001_sync"


def _plan(*argv: str) -> list[dict]:
    return cli.train_plan(cli.build_parser().parse_args(["train", *argv]))


def _adapt_plan(*argv: str) -> dict:
    return cli.adapt_plan(cli.build_parser().parse_args(["adapt", *argv]))


# ============================================================================= 1. train reads the train split
def test_train_on_kitti_defaults_to_the_train_split_and_help_says_so(capsys, tmp_path):
    (run,) = _plan("--method", "lf", "--data", f"kitti:{tmp_path}", "--out", str(tmp_path / "r"))
    # the default profile (quick) trains Table V's kitti-like source as the grid does: its LiDAR or a binomial 5 %
    assert run["data"] == {"kind": "kitti", "root": str(tmp_path),
                           "options": {"split": "train", "sparse_pattern": "mix", "sparse_density": 0.05}}
    (run,) = _plan("--method", "lf", "--data", f"kitti:{tmp_path}", "--out", str(tmp_path / "r"), "--profile", "paper")
    assert run["data"]["options"] == {"split": "train", "crop": [352, 1216]}  # the paper's: the LiDAR alone
    (run,) = _plan("--method", "lf", "--data", f"void:{tmp_path}", "--out", str(tmp_path / "r"))
    assert run["data"]["options"] == {"split": "train"}
    (run,) = _plan("--method", "lf", "--data", f"kitti:{tmp_path}", "--out", str(tmp_path / "r"),
                   "--option", "split=val")  # asked for explicitly: honoured
    assert run["data"]["options"]["split"] == "val"
    with pytest.raises(SystemExit):
        cli.main(["train", "--help"])
    assert "train* split" in re.sub(r"\s+", " ", capsys.readouterr().out)


def test_train_really_reads_the_train_drives(tmp_path, capsys):
    root = tmp_path / "kitti"  # a root with a train split only: reading the val split would fail
    write_kitti_tree(root, drives={"2011_09_26_drive_0001_sync": range(5, 10)}, split="train")
    run = tmp_path / "run"
    code = cli.main(["train", "--method", "lf", "--no-coarse", "--data", f"kitti:{root}", "--profile", "smoke",
                     "--out", str(run), "--steps", "1", "--device", "cpu", "--quiet"])
    assert code == 0, capsys.readouterr().err
    assert atomic.read_json(run / "config.json")["data"]["options"]["split"] == "train"


# ============================================================================= 2. one resolver
@pytest.mark.parametrize("profile", ["smoke", "quick", "full", "paper"])
@pytest.mark.parametrize("method,coarse", [("lf", True), ("lf", False), ("bml", True), ("dml", True)])
def test_cli_train_resolves_exactly_the_grids_run(tmp_path, profile, method, coarse):
    root = tmp_path / "vk"
    ctx = X.Context(profile=get_profile(profile), out=tmp_path / "grid", roots={"vkitti2": root})
    spec = X.run_spec(ctx, method=method, use_coarse=coarse, source="vkitti2", train_density=0.05, seed=3)
    argv = ["--method", method, "--data", f"vkitti2:{root}", "--profile", profile, "--out", str(tmp_path / "cli"),
            "--seed", "3"] + ([] if coarse else ["--no-coarse"])
    plan = _plan(*argv)
    strip = lambda kw: {k: v for k, v in kw.items() if k not in ("out_dir", "init_from", "device")}  # noqa: E731
    assert strip(plan[-1]) == strip(spec["kwargs"])
    if spec["init"] is None:
        assert len(plan) == 1 and plan[0]["init_from"] is None
        return
    # the warm start: the same L_f run (steps, keep_steps), and meta-training from the same step of it
    lf, meta = plan
    assert strip(lf) == strip(spec["init"]["kwargs"]) and lf["keep_steps"] == spec["init"]["kwargs"]["keep_steps"]
    assert Path(meta["init_from"]).relative_to(lf["out_dir"]) == \
        Path(spec["kwargs"]["init_from"]).relative_to(spec["init"]["out_dir"])
    if profile == "quick":  # 180 L_f steps, then 120 DML steps: meta-training makes 40 % of the 300 updates
        assert lf["steps"] == 300 and 180 in lf["keep_steps"] and meta["steps"] == 120
        assert meta["init_from"].endswith("checkpoints/step-0000180")
    # --from-scratch and --init-from opt out of the warm start
    # (the continued warm start, init_continue, goes with them: a final weights file has no optimiser state)
    assert meta["init_continue"] is True
    (alone,) = _plan(*argv, "--from-scratch")
    assert alone["init_from"] is None and strip(alone) == strip({k: v for k, v in meta.items() if k != "init_continue"})
    (given,) = _plan(*argv, "--init-from", str(tmp_path / "elsewhere"))
    assert given["init_from"] == str(tmp_path / "elsewhere") and "init_continue" not in given


def test_cli_dml_trains_its_lf_warm_start_then_dml_from_its_kept_step(tmp_path, capsys):
    root = tmp_path / "kitti"
    write_kitti_tree(root, drives={DRIVE: range(5, 11)}, split="train")
    out = tmp_path / "dml"
    argv = ["train", "--method", "dml", "--data", f"kitti:{root}", "--profile", "smoke", "--out", str(out),
            "--device", "cpu", "--quiet"]
    assert cli.main(argv) == 0, capsys.readouterr().err
    lf_cfg = atomic.read_json(out / "lf_warm_start" / "config.json")
    cfg = atomic.read_json(out / "config.json")
    smoke = get_profile("smoke")["train"]
    assert lf_cfg["method"] == "lf" and lf_cfg["steps"] == smoke["lf"]["steps"]
    assert cfg["method"] == "dml" and cfg["steps"] == smoke["dml"]["steps"]
    step = smoke["dml"]["init_step"]
    assert cfg["init_from"] == str(out / "lf_warm_start" / "checkpoints" / f"step-{step:07d}")
    assert (Path(cfg["init_from"]) / "model.safetensors").exists()  # kept by the L_f run's keep_steps
    assert (out / "final.json").exists()
    assert cli.main(argv) == 0  # again: both runs are found finished, nothing is trained
    assert len(pd.read_csv(out / "losses.csv")) == smoke["dml"]["steps"]


# ============================================================================= 3. the tables' protocols
def test_adapt_targets_read_the_videos_exactly_as_the_tables_do(tmp_path):
    for profile in ("smoke", "quick"):
        ctx = X.Context(profile=get_profile(profile), out=tmp_path,
                        roots={"kitti": tmp_path / "k", "kitti_real": tmp_path / "real", "vkitti2": tmp_path / "v"})
        cases = [("kitti", "kitti:" + str(tmp_path / "k"), {}), ("kitti_real", "kitti:" + str(tmp_path / "real"), {}),
                 ("vkitti2", "vkitti2:" + str(tmp_path / "v"), {"condition": "fog"}),
                 ("kitti", "kitti:" + str(tmp_path / "k"), {"test_density": 0.01})]
        for target, data, extra in cases:
            want, preset = X.target_spec(ctx, target, **extra)
            flags = [f"--{k.replace('_', '-')}={v}" for k, v in extra.items()]
            got = _adapt_plan("--checkpoint", "r", "--data", data, "--target", target, "--mode", "dml",
                              "--out", str(tmp_path / "e"), "--profile", profile, *flags)
            assert got["data"] == want and got["preset"] == preset, (profile, target)
            online = get_profile(profile)["online"]
            assert got["lr"] == online["lr"] and got["max_frames"] == online.get("max_frames")
    # Table I on the real frames: the 5 % of the paper, not the ~30 % dense every-second-ring input
    real = _adapt_plan("--checkpoint", "r", "--data", "kitti:data/kitti_snippet", "--target", "kitti_real",
                       "--mode", "dml", "--out", "e")
    assert real["data"]["options"]["resample_density"] == 0.05 and real["data"]["options"]["split"] == "val"
    with pytest.raises(cli.CLIError, match="reads kitti videos"):
        _adapt_plan("--checkpoint", "r", "--data", "vkitti2:x", "--target", "kitti_real", "--mode", "none",
                    "--out", "e")


def test_readme_command_line_follows_the_tables_protocols_and_lists_what_a_new_user_needs():
    readme = (REPO / "README.md").read_text()
    section = readme.split("## The command line", 1)[1].split("\n## ", 1)[0]
    real = [ln for ln in section.splitlines() if "metacomp adapt" in ln and "kitti_snippet" in ln]
    assert real and all("--target kitti_real" in ln for ln in real)  # Table I: thinned to 5 %
    assert ".venv/bin/metacomp" in section and "source .venv/bin/activate" in section and "make setup" in section
    for table in ("Table I", "Table II", "Table III", "Table IV", "Table V"):
        assert table in section, table
    for column in ("video", "frame", "index", "mae", "rmse", "imae", "irmse", "loss", "skipped", "seconds"):
        assert f"`{column}`" in section, column


# ============================================================================= 9. errors, hints, help, Ctrl-C
def test_errors_are_one_line_and_debug_adds_the_traceback(tmp_path, capsys):
    argv = ["train", "--method", "lf", "--data", f"kitti:{tmp_path / 'missing'}", "--profile", "smoke",
            "--out", str(tmp_path / "run"), "--device", "cpu"]
    assert cli.main(argv) == 1
    err = capsys.readouterr().err
    assert re.search(r"^error: .*missing: dataset root not found", err, re.M) and "Traceback" not in err
    assert cli.main(argv + ["--debug"]) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "error: " in err and "load_sequences" in err


def test_hints_are_spelled_as_command_line_flags():
    assert cli.cli_spelling("Pass check_max_255=False to accept it.") == \
        "Pass --option check_max_255=false to accept it."
    assert cli.cli_spelling('read with on_bad_frame="skip"') == "read with --option on_bad_frame=skip"
    assert cli.cli_spelling("use split='val_selection_cropped')") == "use --option split=val_selection_cropped)"
    assert cli.cli_spelling("This looks like a 'vkitti2' root: use load_sequences('vkitti2', ...).") == \
        "This looks like a 'vkitti2' root: use --data vkitti2:ROOT."
    assert cli.cli_spelling("choose another out_dir, or pass overwrite=True") == \
        "choose another --out, or pass --overwrite"


def test_a_layout_error_from_the_command_line_suggests_the_right_data_flag(tmp_path, capsys):
    write_vkitti2_tree(tmp_path / "v", conditions=("clone",), frames=range(3))
    assert cli.main(["train", "--method", "lf", "--data", f"kitti:{tmp_path / 'v'}", "--profile", "smoke",
                     "--out", str(tmp_path / "run"), "--device", "cpu"]) == 1
    err = capsys.readouterr().err
    assert "use --data vkitti2:ROOT" in err and "load_sequences(" not in err
    assert not (tmp_path / "run").exists()


def test_help_lists_the_profiles(capsys):
    for command in ("train", "adapt", "reproduce", "prepare"):
        with pytest.raises(SystemExit):
            cli.main([command, "--help"])
        out = re.sub(r"\s+", " ", capsys.readouterr().out)
        assert ", ".join(profile_names()) in out, command
    with pytest.raises(SystemExit):
        cli.main(["train", "--method", "lf", "--data", "kitti:x", "--out", "y", "--profile", "quik"])
    assert "invalid choice: 'quik'" in capsys.readouterr().err


def _sigint_at(step_to_stop: int):
    def on_step(step, info):  # noqa: ARG001
        if step == step_to_stop:
            os.kill(os.getpid(), signal.SIGINT)
    return on_step


def test_ctrl_c_finishes_and_checkpoints_the_step_and_the_same_command_resumes_bit_identically(tmp_path):
    root = tmp_path / "kitti"
    write_kitti_tree(root, drives={DRIVE: range(5, 11)}, split="train")
    kw = dict(method="lf", data={"kind": "kitti", "root": str(root), "options": {"split": "train"}},
              model_config={**TINY_MODEL, "use_coarse": False}, steps=4, batch_size=2, lr=1e-3, seed=0,
              progress=False, ckpt_every=10, device="cpu")
    whole = train_mod.train(out_dir=tmp_path / "whole", **kw)
    # the handler this process started with: default_int_handler from an interactive shell, SIG_IGN in a shell's
    # background job (which ignores SIGINT); train installs its own while it runs and must put this one back
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt) as err:
        train_mod.train(out_dir=tmp_path / "cut", on_step=_sigint_at(1), **kw)
    assert isinstance(err.value, train_mod.TrainingInterrupted) and err.value.step == 1
    assert "interrupted at step 1" in str(err.value) and "run the same command to resume" in str(err.value)
    assert checkpoint.latest_checkpoint(tmp_path / "cut").name == "step-0000001"  # between ckpt_every checkpoints
    assert signal.getsignal(signal.SIGINT) is before  # the handler is put back
    train_mod.train(out_dir=tmp_path / "cut", **kw)
    a, b = (checkpoint.load_weights(r / "model.safetensors") for r in (whole, tmp_path / "cut"))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert pd.read_csv(tmp_path / "cut" / "losses.csv")["step"].tolist() == [1, 2, 3, 4]


def test_ctrl_c_in_metacomp_train_says_where_it_stopped_and_how_to_resume(tmp_path, capsys, monkeypatch):
    root = tmp_path / "kitti"
    write_kitti_tree(root, drives={DRIVE: range(5, 11)}, split="train")
    real = train_mod.train
    monkeypatch.setattr(train_mod, "train", lambda **kw: real(on_step=_sigint_at(1), **kw))
    argv = ["train", "--method", "lf", "--no-coarse", "--data", f"kitti:{root}", "--profile", "smoke", "--out",
            str(tmp_path / "run"), "--steps", "3", "--device", "cpu", "--quiet"]
    assert cli.main(argv) == 130
    err = capsys.readouterr().err
    assert re.search(r"interrupted at step 1; run the same command to resume", err) and "Traceback" not in err
    monkeypatch.setattr(train_mod, "train", real)
    assert cli.main(argv) == 0
    assert pd.read_csv(tmp_path / "run" / "losses.csv")["step"].tolist() == [1, 2, 3]


# ============================================================================= 11. provenance of adapt
@pytest.fixture()
def tiny_run(tmp_path):
    root = tmp_path / "kitti"
    write_kitti_tree(root, drives={DRIVE: range(5, 10)}, split="train")
    write_kitti_tree(root, drives={"2011_09_26_drive_0002_sync": range(5, 9)}, split="val")
    run = train_mod.train(method="lf", data={"kind": "kitti", "root": str(root), "options": {"split": "train"}},
                          out_dir=tmp_path / "run", model_config={**TINY_MODEL, "use_coarse": True}, steps=1,
                          batch_size=2, progress=False, device="cpu")
    return run, root


def test_adapt_summary_records_checkpoint_data_mode_rate_commit_and_versions(tiny_run, tmp_path, capsys):
    run, root = tiny_run
    out = tmp_path / "eval"
    assert cli.main(["adapt", "--checkpoint", str(run), "--data", f"kitti:{root}/", "--target", "kitti",
                     "--mode", "lf", "--profile", "smoke", "--out", str(out), "--device", "cpu", "--quiet"]) == 0, \
        capsys.readouterr().err
    summary = atomic.read_json(out / "summary.json")
    prov = summary["provenance"]
    assert prov["checkpoint"]["path"] == str(run.resolve()) and prov["checkpoint"]["method"] == "lf"
    from metacomp_lite.method.utils import config_hash

    assert prov["checkpoint"]["config_hash"] == config_hash(atomic.read_json(run / "config.json"))
    assert prov["data"] == {"kind": "kitti", "root": str(root.resolve()), "options": {"split": "val"}}
    assert prov["target"] == "kitti" and prov["profile"] == "smoke"
    assert summary["settings"]["mode"] == "lf" and summary["settings"]["lr"] == get_profile("smoke")["online"]["lr"]
    assert re.fullmatch(r"[0-9a-f]{40}(\+dirty)?", prov["commit"])
    assert {"python", "torch", "numpy"} <= set(prov["versions"])
    # README lists every column adapt writes to frames.csv
    section = (REPO / "README.md").read_text().split("## The command line", 1)[1].split("\n## ", 1)[0]
    for column in pd.read_csv(out / "frames.csv").columns:
        assert f"`{column}`" in section, column


def test_adapt_scores_the_gated_depth_on_request_and_records_it(tiny_run, tmp_path, capsys):
    run, root = tiny_run
    outs = {}
    for output in ("depth", "gated"):
        outs[output] = tmp_path / output
        argv = ["adapt", "--checkpoint", str(run), "--data", f"kitti:{root}/", "--target", "kitti", "--mode", "none",
                "--profile", "smoke", "--out", str(outs[output]), "--device", "cpu", "--quiet", "--max-frames", "3"]
        assert cli.main(argv + ([] if output == "depth" else ["--output", output])) == 0, capsys.readouterr().err
    plain, gated = (pd.read_csv(outs[o] / "frames.csv") for o in ("depth", "gated"))
    assert "gate_alpha" not in plain and gated["gate_alpha"].between(0, 2).all()
    assert atomic.read_json(outs["gated"] / "summary.json")["settings"]["output"] == "gated"
    assert "output" not in atomic.read_json(outs["depth"] / "summary.json")["settings"]
    section = (REPO / "README.md").read_text().split("## The command line", 1)[1].split("\n## ", 1)[0]
    assert "`gate_alpha`" in section and "--output gated" in section


def test_reproduce_passes_parameters_to_the_notebooks_as_literals(monkeypatch):
    seen = {}

    def fake_reproduce(**kw):
        seen.update(kw)
        return {}
    monkeypatch.setattr("metacomp_lite.reproduce.reproduce", fake_reproduce)
    rc = cli.main(["reproduce", "--profile", "smoke", "--notebooks", "11_many_seeds",
                   "--parameter", "N_SEEDS=4", "--parameter", "FIGURES_NOTE=draft"])
    assert rc == 0
    assert seen["parameters"] == {"N_SEEDS": 4, "FIGURES_NOTE": "draft"}  # 4 an int, a non-literal a string
    assert seen["notebooks"] == ["11_many_seeds"]
    with pytest.raises(SystemExit, match="NAME=VALUE"):
        cli.main(["reproduce", "--profile", "smoke", "--parameter", "N_SEEDS"])
