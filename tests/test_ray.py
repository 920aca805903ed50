"""Collection and evaluation as Ray tasks (tenet/ray_backend.py): the pool's bytes and numbers, a
killed worker's job redone, and one-line refusals of a --ray that cannot run."""

from __future__ import annotations

import json
import os
import pickle
import socket
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from _helpers import unit

from tenet import ray_backend
from tenet.checkpoint import load_checkpoint
from tenet.data import collect, naming
from tenet.errors import TenetError
from tenet.evaluate import EvalArgs, Job, _ray_job, evaluate, run_job
from tenet.runtime import limit_threads
from tenet.suites import get_suite

TASKS = ["reach-v3", "drawer-close-v3"]  # short scripted episodes (tests/test_data.py uses them too)
BLOCK_RAY = "import sys; sys.modules['ray'] = None; "  # `import ray` raises ImportError, as without the extra


@pytest.fixture(scope="module")
def ray_session(tmp_path_factory):
    """One local Ray for the module; -> the TENET_CACHE its workers inherit (a temporary one)."""
    pytest.importorskip("ray")
    workers_cache = tmp_path_factory.mktemp("ray-workers-cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("TENET_CACHE", str(workers_cache))
        with ray_backend.session(ray_backend.LOCAL) as ray:
            mp.undo()  # the driver's tests set their own caches
            yield workers_cache
    assert not ray.is_initialized()  # session() shut it down


def test_ray_collection_writes_the_pools_bytes(ray_session, tmp_path, monkeypatch):
    s = get_suite("mt10")
    shards = {}
    for name, kwargs in (("pool", {"workers": 2}), ("ray", {"ray": ray_backend.LOCAL})):
        monkeypatch.setenv("TENET_CACHE", str(tmp_path / name))
        collect.collect(s, 2, 0.1, 5, tasks=TASKS, progress=False, **kwargs)  # DART: the per-task noise too
        folder = naming.shard_dir(s, 2, 0.1, 5)
        shards[name] = {p.name: p.read_bytes() for p in sorted(folder.iterdir())}
    assert list(shards["pool"]) == [f"{t}.npz" for t in sorted(TASKS)]
    assert shards["ray"] == shards["pool"]  # byte for byte, and no temporary left beside them


def test_ray_evaluation_gives_the_pools_results(ray_session, random_ckpt):
    base = dict(checkpoint=str(random_ckpt), tasks=",".join(TASKS), episodes=2)
    pool = evaluate(EvalArgs(**base, workers=2))
    on_ray = evaluate(EvalArgs(**base, ray=ray_backend.LOCAL))
    assert on_ray["settings"].pop("ray") == ray_backend.LOCAL
    for result in (pool, on_ray):
        result.pop("eval_seconds")
        result["settings"].pop("workers")
    assert on_ray == pool and set(pool["per_task"]) == set(TASKS)


def test_a_node_without_the_checkpoint_gets_its_bytes(ray_session, random_ckpt, tmp_path):
    limit_threads(1)  # run_job here as in a worker (evaluate() sets the same)
    ckpt = load_checkpoint(random_ckpt)
    job = Job(level="L0", task="reach-v3", texts=["reach the goal"], embeddings=unit(3)[None], episodes=1, seed=0,
              checkpoint=str(random_ckpt), suite="mt10")
    missing = replace(job, checkpoint=str(tmp_path / "only-on-the-driver.safetensors"))
    blob = ray_backend.put(random_ckpt.read_bytes())
    (detail,) = ray_backend.ordered(_ray_job, [(missing, 1, ckpt.sha256, blob)])
    assert detail == run_job(job)
    copy = ray_session / "checkpoints" / f"{ckpt.sha256}.safetensors"  # in the workers' cache
    assert copy.read_bytes() == random_ckpt.read_bytes()


def test_ray_and_pool_jobs_carry_the_split(random_ckpt):
    """`--split val` reaches the cells wherever they run: Ray's side of a job (called here, no Ray
    needed) and the pool's pickled copy roll out the val goals, not the test ones."""
    limit_threads(1)
    ckpt = load_checkpoint(random_ckpt)
    job = Job(level="TRAIN", task="reach-v3", texts=["reach the goal"], embeddings=unit(3)[None], episodes=1,
              seed=0, checkpoint=str(random_ckpt), suite="mt10", split="val")
    val = run_job(job)
    assert _ray_job(job, 1, ckpt.sha256, b"") == val == run_job(pickle.loads(pickle.dumps(job)))
    assert run_job(replace(job, split="test")) != val


def test_a_killed_worker_is_retried(ray_session, tmp_path):
    marker = tmp_path / "attempts"

    def dies_once(x: int) -> int:  # local, so Ray pickles it by value
        with open(marker, "a") as f:
            f.write(f"{x}\n")
        if marker.read_text().count(f"{x}\n") == 1:
            os._exit(1)  # the worker process dies mid-job, as under kill -9
        return 10 * x

    assert sorted(ray_backend.unordered(dies_once, [(1,), (2,)])) == [(0, 10), (1, 20)]
    assert sorted(marker.read_text().split()) == ["1", "1", "2", "2"]


def test_a_jobs_own_error_comes_back_as_itself(ray_session):
    def refuses() -> None:
        raise TenetError("one line")

    with pytest.raises(TenetError, match="^one line$"):
        list(ray_backend.ordered(refuses, [()]))


@pytest.mark.parametrize("address", ["127.0.0.1:6379", "ray://head.example:10001", "[::1]:6379", "h:1"])
def test_well_formed_addresses(address):
    assert ray_backend.parse_address(address)[1] in (6379, 10001, 1)


@pytest.mark.parametrize("address", ["", "head", "head:", ":6379", "head:port", "head:0", "head:70000",
                                     "http://head:6379", "ray://", "a b:1", "ray://ray://h:1"])
def test_malformed_addresses(address):
    with pytest.raises(TenetError, match="malformed"):
        ray_backend.parse_address(address)


def closed_port() -> int:
    """A local port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ckpt_file(tmp_path_factory):
    from tenet.checkpoint import random_checkpoint

    return random_checkpoint(tmp_path_factory.mktemp("ray-ckpt") / "tiny.safetensors")


COMMANDS = {
    "tenet-collect": ("from tenet.cli.collect import main; main()",
                      ["--suite", "mt10", "--episodes", "1", "--tasks", "reach-v3", "--no-progress"]),
    "tenet-eval": ("from tenet.cli.evaluate import main; main()", ["--tasks", "reach-v3", "--episodes", "1"]),
}


@pytest.mark.parametrize("prog", list(COMMANDS))
@pytest.mark.parametrize("case", ["not installed", "malformed", "unreachable"])
def test_a_ray_that_cannot_run_is_one_line_exit_2_nothing_written(prog, case, ckpt_file, tmp_path):
    code, argv = COMMANDS[prog]
    if prog == "tenet-eval":
        argv = [*argv, "--checkpoint", str(ckpt_file), "--json", str(tmp_path / "work" / "out.json")]
    address = {"not installed": [], "malformed": ["head-without-port"],
               "unreachable": [f"127.0.0.1:{closed_port()}"]}[case]
    if case != "not installed":
        pytest.importorskip("ray")  # where Ray is missing, every --ray ends in "not installed" first
    work, cache = tmp_path / "work", tmp_path / "cache"
    work.mkdir()
    env = dict(os.environ, TENET_CACHE=str(cache))
    prefix = BLOCK_RAY if case == "not installed" else ""
    proc = subprocess.run([sys.executable, "-c", prefix + code, *argv, "--ray", *address], cwd=work, env=env,
                          capture_output=True, text=True, timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith(f"{prog}: error: "), proc.stderr
    expected = {"not installed": "pip install -e '.[distributed]'", "malformed": "'head-without-port' is malformed",
                "unreachable": f"{address[-1] if address else ''} could not be reached within 3 s"}[case]
    assert expected in lines[0] and proc.stdout == ""
    assert list(work.iterdir()) == [] and not cache.exists()


def test_import_tenet_never_imports_ray():
    code = ("import sys, tenet, tenet.ray_backend, tenet.data.collect, tenet.evaluate, tenet.cli.collect, "
            "tenet.cli.evaluate, tenet.cli.train; print(json.dumps('ray' in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", "import json; " + code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and json.loads(proc.stdout) is False, proc.stderr


def test_without_ray_the_pool_still_collects(tmp_path, monkeypatch):
    """No extra installed: the default path never asks for Ray."""
    monkeypatch.setenv("TENET_CACHE", str(tmp_path))
    env = dict(os.environ)
    code = BLOCK_RAY + "from tenet.cli.collect import main; main()"
    proc = subprocess.run([sys.executable, "-c", code, "--suite", "mt10", "--episodes", "1", "--tasks", "reach-v3",
                           "--workers", "1", "--no-progress"], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert np.load(naming.shard_dir(get_suite("mt10"), 1, 0.0, 0) / "reach-v3.npz")["format"] == 1
