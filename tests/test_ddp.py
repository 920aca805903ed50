"""tenet-train under torchrun (tenet/distributed.py): 2 processes train what 1 process trains, launched
by torchrun or by `tenet-train --nproc`."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from safetensors import safe_open

from tenet import distributed
from tenet.cli.train import main as train_main
from tenet.cli.train import without_nproc

TINY = ["--suite", "mt10", "--tasks", "reach-v3,drawer-close-v3", "--episodes", "1", "--batch-per-task", "64",
        "--eval-every", "0", "--workers", "1", "--no-progress", "--threads", "1"]
STEPS = ["--steps", "20", "--text-noise", "0.05"]  # text noise: the global-batch RNG must stay in step too


def run(argv: list[str]) -> int:
    with pytest.raises(SystemExit) as exit_info:
        train_main(argv)
    return int(exit_info.value.code or 0)


def tensors(path) -> dict[str, np.ndarray]:
    with safe_open(str(path), framework="np") as f:
        return {k: f.get_tensor(k) for k in f.keys()}


def torchrun(nproc: int, argv: list[str]) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", str(nproc), "--standalone",
           "-m", "tenet.cli.train", *argv]
    return launcher(cmd)


def tenet_train(argv: list[str], cwd=None) -> subprocess.CompletedProcess:
    """The console script's entry point in a fresh interpreter (tenet-train itself)."""
    return launcher([sys.executable, "-c", "from tenet.cli.train import main; main()", *argv], cwd)


def launcher(cmd: list[str], cwd=None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("WORLD_SIZE", "RANK", "LOCAL_RANK")}
    env["OMP_NUM_THREADS"] = "1"
    return subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=600)


GROUNDED = ["--grounding", "contrastive", "--ground-window", "10", "--ground-width", "64", "--ground-layers", "2",
            "--ground-windows", "2"]


QUANTITIES = ["--suite", "ml1-pick-place", "--tasks", "pick-place-goal-00,pick-place-goal-01", "--quantities", "on"]


@pytest.mark.parametrize("extra", [[], GROUNDED, QUANTITIES], ids=["plain", "grounded", "quantities"])
def test_two_processes_train_the_parameters_of_one(tmp_path, extra):
    one = tmp_path / "one.safetensors"
    assert run([*TINY, *STEPS, *extra, "--out", str(one)]) == 0  # also collects the demos into this test's cache
    two_dir = tmp_path / "two"
    two_dir.mkdir()
    two = two_dir / "two.safetensors"
    done = torchrun(2, [*TINY, *STEPS, *extra, "--out", str(two)])
    assert done.returncode == 0, done.stderr[-3000:]
    assert [p.name for p in two_dir.iterdir()] == ["two.safetensors"]  # rank 0 alone wrote, once
    assert done.stdout.count("wrote ") == 1 and "2 processes (gloo)" in done.stdout
    a, b = tensors(one), tensors(two)
    assert a.keys() == b.keys()
    worst = {k: float(np.abs(a[k].astype(np.float64) - b[k]).max()) for k in a}
    # the bound; on these CPUs the two are bit-identical (same reductions, tenet/distributed.py)
    assert max(worst.values()) <= 1e-5, {k: v for k, v in worst.items() if v > 1e-5}
    with safe_open(str(two), framework="np") as f:
        config = json.loads(f.metadata()["tenet_config"])
    assert config["command"].startswith("torchrun --nproc-per-node 2 -m tenet.cli.train ")
    with safe_open(str(one), framework="np") as f:
        single = json.loads(f.metadata()["tenet_config"])
    # the logged losses are the global batch's, as one process logs them
    np.testing.assert_allclose(config["metrics"]["final_mse"], single["metrics"]["final_mse"], rtol=1e-4)


def test_torchrun_with_more_processes_than_tasks_is_refused_once(tmp_path):
    out = tmp_path / "never" / "x.safetensors"
    done = torchrun(3, [*TINY, "--out", str(out)])
    # torchrun itself exits 1 after its ChildFailedError report; each rank exited 2, rank 0 said why
    assert done.returncode != 0 and "exitcode  : 2" in done.stderr
    assert done.stderr.count("tenet-train: error: torchrun started 3 processes but a step has only 2 tasks") == 1
    assert list(tmp_path.iterdir()) == []


def test_nproc_trains_what_torchrun_trains(tmp_path):
    one = tmp_path / "one.safetensors"
    assert run([*TINY, *STEPS, "--out", str(one)]) == 0
    two_dir = tmp_path / "two"
    two_dir.mkdir()
    two = two_dir / "two.safetensors"
    done = tenet_train(["--nproc", "2", *TINY, *STEPS, "--out", str(two)])
    assert done.returncode == 0, done.stderr[-3000:]
    assert [p.name for p in two_dir.iterdir()] == ["two.safetensors"]
    assert done.stdout.count("wrote ") == 1 and "2 processes (gloo)" in done.stdout
    a, b = tensors(one), tensors(two)
    assert a.keys() == b.keys()
    assert max(float(np.abs(a[k].astype(np.float64) - b[k]).max()) for k in a) <= 1e-5
    with safe_open(str(two), framework="np") as f:
        config = json.loads(f.metadata()["tenet_config"])
    # the ranks ran the torchrun route's command line: the checkpoint records that very command
    assert config["command"] == " ".join(["torchrun --nproc-per-node 2 -m tenet.cli.train", *TINY, *STEPS,
                                          "--out", str(two)])
    assert "nproc" not in config["train_args"]


@pytest.mark.parametrize("extra,message", [
    (["--nproc", "3"], "--nproc 3: a step has only 2 tasks to split: use at most 2 processes"),
    (["--nproc", "0"], "--nproc must be at least 1 (got 0)"),
    (["--nproc", "2", "--task-loss-norm", "running"], "--task-loss-norm running is not supported under torchrun or "
                                                      "--nproc"),
])
def test_a_bad_nproc_is_one_line_exit_2_before_any_process_starts(tmp_path, monkeypatch, extra, message):
    monkeypatch.setenv("TENET_CACHE", str(tmp_path / "cache"))
    done = tenet_train([*TINY, *extra], cwd=tmp_path)  # no --out: runs/ would appear here
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and message in lines[0], done.stderr
    assert list(tmp_path.iterdir()) == []


def test_nproc_under_torchrun_is_refused(as_rank, tmp_path, capsys):
    as_rank(0, 2)
    assert run([*TINY, "--nproc", "2", "--out", str(tmp_path / "never.safetensors")]) == 2
    assert "--nproc launches torchrun itself" in capsys.readouterr().err


@pytest.mark.parametrize("words,left", [
    (["--nproc", "2", "--suite", "mt10"], ["--suite", "mt10"]),
    (["--suite", "mt10", "--nproc=2", "--no-progress"], ["--suite", "mt10", "--no-progress"]),
    (["--npr", "2", "--tasks", "a,b"], ["--tasks", "a,b"]),  # an abbreviation argparse accepted
])
def test_the_ranks_get_the_command_line_less_nproc(words, left):
    assert without_nproc(words) == left


@pytest.fixture
def as_rank(monkeypatch):
    """Pretend torchrun started this process (checks run before the process group forms)."""
    def set_rank(rank: int, world: int) -> None:
        monkeypatch.setenv("WORLD_SIZE", str(world))
        monkeypatch.setenv("RANK", str(rank))
        monkeypatch.setenv("LOCAL_RANK", str(rank))
    return set_rank


@pytest.mark.parametrize("extra,message", [
    ([], "torchrun started 3 processes but a step has only 2 tasks"),
    (["--task-loss-norm", "running"], "--task-loss-norm running is not supported under torchrun"),
])
def test_refused_launches_say_one_line_and_write_nothing(as_rank, tmp_path, capsys, extra, message):
    as_rank(0, 3 if not extra else 2)
    out = tmp_path / "never.safetensors"
    assert run([*TINY, *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_other_ranks_exit_2_silently(as_rank, tmp_path, capsys):
    as_rank(1, 3)
    assert run([*TINY, "--out", str(tmp_path / "never.safetensors")]) == 2
    assert capsys.readouterr().err == ""


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU")
def test_device_cuda_without_a_gpu_is_refused(tmp_path, capsys):
    assert run([*TINY, "--device", "cuda", "--out", str(tmp_path / "never.safetensors")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sees no CUDA GPU" in err[0]


def test_a_single_process_is_not_distributed(monkeypatch):
    for var in ("WORLD_SIZE", "RANK", "LOCAL_RANK"):
        monkeypatch.delenv(var, raising=False)
    assert not distributed.launched() and distributed.setup("cpu") is None and distributed.current() is None
    assert distributed.env_rank() == 0 and distributed.env_world_size() == 1


@pytest.mark.parametrize("n,world", [(2, 2), (10, 3), (7, 4), (5, 5)])
def test_shares_cover_the_step_once_in_order(n, world):
    shares = [distributed.Group(r, world, r, "cpu").share(n) for r in range(world)]
    covered = [i for s in shares for i in range(n)[s]]
    assert covered == list(range(n)) and all(s.stop > s.start for s in shares)
