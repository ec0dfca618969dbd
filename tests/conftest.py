"""Shared fixtures: the smoke-profile procedural worlds (rendered once per test session) and tiny model configs."""

from __future__ import annotations

import contextlib
import os

import pytest
import torch

# Deterministic, single-process-friendly defaults for every test.
# One thread: the tiny test models gain nothing from two, and two threads per process thrash when the machine
# is shared (e.g. pytest beside a notebook run). METACOMP_TEST_THREADS overrides it.
torch.set_num_threads(int(os.environ.get("METACOMP_TEST_THREADS", "1")))

#: A model small enough for unit tests (a few thousand parameters), same architecture as the profiles'.
TINY_MODEL = {"layers": 18, "width": 0.0625, "pose_layers": 18, "pose_width": 0.0625, "norm": "group"}


@contextlib.contextmanager
def one_thread():
    """One torch thread inside the block, whatever METACOMP_TEST_THREADS says: float results that are compared
    with a single-threaded child process (torchrun ranks, a killed run) depend on the thread count."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(old)


@pytest.fixture(scope="session")
def smoke_worlds(tmp_path_factory):
    """The three procedural worlds at the smoke profile's sizes (vkitti2, kitti, void), in their real layouts."""
    from data_prep.worlds import generate_all
    from metacomp_lite.study.profiles import get_profile

    out = tmp_path_factory.mktemp("worlds")
    spec = {k: v for k, v in get_profile("smoke")["data"].items() if k in ("vkitti2", "kitti", "void")}
    generate_all(out, spec, seed=0)
    return out


@pytest.fixture(scope="module")
def videos(smoke_worlds):
    """The smoke world's kitti-like val videos, read into memory (the online tests' videos)."""
    from metacomp_lite.method.data import load_sequences
    from fixtures import ListSequence

    seqs = load_sequences("kitti", smoke_worlds / "kitti", split="val")
    return [ListSequence(s.name, [s[i] for i in range(len(s))]) for s in seqs]
