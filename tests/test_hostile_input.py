"""Issue #17 on the training side: nothing a user types or a file contains destroys data, hangs
silently or ends in a traceback.  Errors are one line on stderr and exit code 2, checked before
any work starts; killed runs leave no process and no temporary behind."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from tenet import evaluate
from tenet.checkpoint import load_checkpoint, random_checkpoint
from tenet.errors import TenetError
from tenet.paths import atomic_output, check_output_path, write_atomic
from tenet.text import load_encoder
from tenet.workers import remove_abandoned

TINY_TRAIN = ["--suite", "mt10", "--tasks", "reach-v3", "--episodes", "1", "--steps", "5", "--eval-every", "0",
              "--no-progress", "--workers", "1"]


def run_cli(module: str, *args: str, env: dict | None = None, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})})


def one_line_error(proc: subprocess.CompletedProcess, needle: str) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert needle in lines[0], lines[0]


# ---- outputs are checked before any work, and only regular files are ever replaced ----------------

def test_train_out_that_is_a_directory_fails_before_training(tmp_path):
    started = time.perf_counter()
    proc = run_cli("tenet.cli.train", *TINY_TRAIN, "--out", str(tmp_path), env={"TENET_CACHE": str(tmp_path / "c")})
    one_line_error(proc, "is a directory")
    assert not (tmp_path / "c" / "demos").exists()  # no demonstration was collected
    assert time.perf_counter() - started < 60


def test_eval_json_that_is_a_directory_fails_before_evaluating(tmp_path, random_ckpt):
    out = tmp_path / "results"
    out.mkdir()
    proc = run_cli("tenet.cli.evaluate", "--checkpoint", str(random_ckpt), "--episodes", "1", "--json", str(out))
    one_line_error(proc, "is a directory")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]  # no .results.<pid>.tmp


def test_eval_json_fifo_is_refused_and_left_alone(tmp_path, random_ckpt):
    fifo = tmp_path / "r.json"
    os.mkfifo(fifo)
    proc = run_cli("tenet.cli.evaluate", "--checkpoint", str(random_ckpt), "--episodes", "1", "--json", str(fifo))
    one_line_error(proc, "not a regular file")
    assert stat.S_ISFIFO(fifo.lstat().st_mode)


def test_output_paths_refuse_what_is_not_a_file(tmp_path):
    (tmp_path / "d").mkdir()
    os.mkfifo(tmp_path / "f")
    for bad, message in ((tmp_path / "d", "is a directory"), (f"{tmp_path}/x.json/", "names a directory"),
                         (tmp_path / "f", "not a regular file"), (tmp_path / "no" / "x", "does not exist")):
        with pytest.raises(TenetError, match=message):
            check_output_path(bad)
    if Path("/dev/null").exists():  # a character device: refused by stat, never replaced
        with pytest.raises(TenetError, match="not a regular file"):
            check_output_path("/dev/null")


def test_atomic_output_follows_the_umask_replaces_links_and_leaves_nothing_on_failure(tmp_path):
    old = os.umask(0o027)
    try:
        write_atomic(tmp_path / "new.txt", b"x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "new.txt").stat().st_mode) == 0o640
    target = tmp_path / "target.txt"
    target.write_text("keep")
    link = tmp_path / "link.txt"
    link.symlink_to(target)
    write_atomic(link, b"new")
    assert not link.is_symlink() and link.read_text() == "new" and target.read_text() == "keep"
    with pytest.raises(RuntimeError):
        with atomic_output(tmp_path / "half.txt") as tmp:
            tmp.write_text("partial")
            raise RuntimeError("interrupted")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.txt", "new.txt", "target.txt"]


# ---- a checkpoint's config is checked against its tensors before anything is allocated -----------

def _rewritten(src: Path, dst: Path, change) -> Path:
    with safe_open(str(src), framework="pt") as f:
        meta = f.metadata()
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    config = json.loads(meta["tenet_config"])
    change(config, tensors)
    save_file(tensors, str(dst), metadata={"tenet_config": json.dumps(config)})
    return dst


def _set(path: tuple, value):
    def change(config, tensors):
        node = config
        for key in path[:-1]:
            node = node[key]
        if value is KeyError:
            del node[path[-1]]
        else:
            node[path[-1]] = value
    return change


@pytest.mark.parametrize("path, value, message", [
    (("policy_spec", "hidden"), [100000], "do not match its config"),
    (("policy_spec", "hidden"), [-5], "positive integers"),
    (("policy_spec", "obs_dim"), 3.5, "positive integers"),
    (("hyper_config", "cond_dim"), 0, "positive integers"),
    (("hyper_config", "offset_scale"), "big", "finite numbers"),
    (("format_version",), "abc", "format_version"),
    (("train_texts",), KeyError, "train_texts"),
    (("train_text_tasks",), ["task-0"], "train_text_tasks"),
    (("hyper_config", "head_dtype"), "int4", "head_dtype"),
])
def test_malformed_checkpoint_config_is_one_line(random_ckpt, tmp_path, path, value, message):
    bad = _rewritten(random_ckpt, tmp_path / "bad.safetensors", _set(path, value))
    started = time.perf_counter()
    with pytest.raises(TenetError, match=message) as err:
        load_checkpoint(bad)
    assert "\n" not in str(err.value) and time.perf_counter() - started < 2.0


def test_huge_sizes_are_refused_before_allocating(random_ckpt, tmp_path):
    """A 39K-parameter file whose config claims a 100,000-wide layer: refused by the header check,
    in a fresh process whose peak memory stays far below what that layer would take (1.35 GB)."""
    bad = _rewritten(random_ckpt, tmp_path / "huge.safetensors", _set(("policy_spec", "hidden"), [100000]))
    # peak memory of this process image: VmHWM (ru_maxrss would include the forked pytest's pages)
    code = ("from tenet.checkpoint import load_checkpoint\nfrom tenet.errors import TenetError\n"
            f"try:\n    load_checkpoint({str(bad)!r})\nexcept TenetError as e:\n    print('refused', e)\n"
            "print([l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM')][0])")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    refused, peak_kb = proc.stdout.splitlines()
    assert refused.startswith("refused") and int(peak_kb) < 900_000, proc.stdout


def test_eval_of_a_malformed_checkpoint_is_exit_2(random_ckpt, tmp_path):
    bad = _rewritten(random_ckpt, tmp_path / "bad.safetensors", _set(("train_text_tasks",), []))
    one_line_error(run_cli("tenet.cli.evaluate", "--checkpoint", str(bad)), "train_text_tasks")


def test_checkpoint_that_is_a_directory_or_a_missing_name(tmp_path):
    with pytest.raises(TenetError, match="is a directory"):
        load_checkpoint(tmp_path)
    with pytest.raises(TenetError, match="shipped checkpoints: mt50"):
        load_checkpoint("mt10")


# ---- flags out of range are refused at once ------------------------------------------------------

@pytest.mark.parametrize("module, argv, message", [
    ("tenet.cli.collect", ["--suite", "mt10", "--workers", "0", "--tasks", "reach-v3"], "workers must be >= 1"),
    ("tenet.cli.train", [*TINY_TRAIN, "--threads", "0"], "--threads"),
    ("tenet.cli.train", [*TINY_TRAIN, "--lr", "-1"], "--lr must be a positive number"),
    ("tenet.cli.train", [*TINY_TRAIN, "--lr", "nan"], "--lr must be a positive number"),
    ("tenet.cli.train", [*TINY_TRAIN, "--cond-dim", "0"], "--cond-dim"),
    ("tenet.cli.train", [*TINY_TRAIN, "--text-noise", "-0.1"], "--text-noise must be >= 0"),
    ("tenet.cli.evaluate", ["--threads", "0"], "--threads must be positive"),
])
def test_out_of_range_flags_are_one_line(tmp_path, module, argv, message):
    proc = run_cli(module, *argv, env={"TENET_CACHE": str(tmp_path)})
    one_line_error(proc, message)
    assert not (tmp_path / "demos").exists()


def test_a_cache_that_is_a_file_is_one_line(tmp_path, random_ckpt):
    cache = tmp_path / "cache"
    cache.write_text("not a directory")
    proc = run_cli("tenet.cli.collect", "--suite", "mt10", "--tasks", "reach-v3", "--episodes", "1",
                   env={"TENET_CACHE": str(cache)})
    one_line_error(proc, "is not a directory")


# ---- long work: constant memory, and no silent minute ----------------------------------------------

def test_evaluation_holds_one_policy_per_sentence_not_per_episode(random_ckpt, monkeypatch):
    seen = {}

    def fake_run_episodes(suite, task, policies, **kwargs):
        seen["lazy"] = not isinstance(policies, (list, tuple))
        episodes = iter(policies)
        seen["first"] = [next(episodes), next(episodes)]
        return [{"success": False, "steps": 1, "return": 0.0}]

    monkeypatch.setattr(evaluate, "run_episodes", fake_run_episodes)
    ckpt = load_checkpoint(random_ckpt)
    job = evaluate.Job(level="L0", task="reach-v3", texts=["a", "b"], embeddings=ckpt.train_embeddings[:2],
                       episodes=10**9, seed=0, checkpoint=str(random_ckpt), suite="mt10")
    detail = evaluate.run_job(job)
    assert seen["lazy"] and len(seen["first"]) == 2 and detail["success"] == 0.0


# ---- collection faults -----------------------------------------------------------------------------

def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_collection_workers_die_with_a_killed_parent(tmp_path):
    """kill -9 of `tenet-collect --workers 2` while the MPPI expert runs: both workers end too."""
    proc = subprocess.Popen([sys.executable, "-m", "tenet.cli.collect", "--suite", "cheetah-dir", "--episodes", "3",
                             "--workers", "2", "--no-progress"], env={**os.environ, "TENET_CACHE": str(tmp_path)},
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        workers: list[int] = []
        while time.time() < deadline and len(workers) < 2:
            time.sleep(0.5)
            workers = [c for c in _children(proc.pid)
                       if b"multiprocessing" in Path(f"/proc/{c}/cmdline").read_bytes()]
        assert len(workers) >= 2, "the workers did not start"
        time.sleep(2.0)  # let them load and start planning
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.time() + 15
        while time.time() < deadline and any(Path(f"/proc/{w}").exists() for w in workers):
            time.sleep(0.2)
        alive = [w for w in workers if Path(f"/proc/{w}").exists()
                 and "Z" not in (Path(f"/proc/{w}/stat").read_text().rsplit(")", 1)[1].split()[0])]
        assert not alive, f"workers {alive} outlived their parent"
    finally:
        if proc.poll() is None:
            proc.kill()


def test_abandoned_temporaries_are_removed_and_live_ones_kept(tmp_path):
    dead = tmp_path / "minari-tmp-999999999-x1"
    dead.mkdir()
    mine = tmp_path / f"minari-tmp-{os.getpid()}-x2"
    mine.mkdir()
    old = tmp_path / "minari-tmp-abcdef"  # an older version's name, without a pid
    old.mkdir()
    os.utime(old, (time.time() - 7200, time.time() - 7200))
    removed = remove_abandoned(tmp_path, "minari-tmp-")
    assert sorted(p.name for p in removed) == [dead.name, old.name] and mine.is_dir()


def test_collection_cleans_up_after_a_killed_assembly_and_datasets_recover_their_env(tmp_path, monkeypatch):
    from tenet.data import collect, store

    monkeypatch.setenv("TENET_CACHE", str(tmp_path))
    stale = tmp_path / "minari-tmp-999999999-dead"
    stale.mkdir(parents=True)
    did = collect.collect("mt10", 1, 0.0, 0, tasks=["reach-v3"], progress=False)
    assert not stale.exists()
    env = store.use_local_minari().load_dataset(did).recover_environment()
    obs, _ = env.reset()
    assert obs.shape == (39,)
    env.close()


# ---- the embedding cache stores each text by itself -------------------------------------------------

def test_embedding_cache_is_one_file_per_text_and_never_rewrites_others(tmp_path, monkeypatch):
    monkeypatch.setenv("TENET_CACHE", str(tmp_path))
    encoder = load_encoder("minilm")
    encoder.embed(["open the drawer"])
    folder = next((tmp_path / "embeddings").iterdir())
    (first,) = folder.iterdir()
    before = first.stat()
    long_text = " ".join(["drawer"] * 5000)
    z = encoder.embed([long_text, "open the drawer"])
    files = sorted(folder.iterdir())
    assert len(files) == 2 and all(f.stat().st_size < 4096 for f in files)
    after = first.stat()
    assert (after.st_ino, after.st_mtime_ns) == (before.st_ino, before.st_mtime_ns)
    np.testing.assert_array_equal(z[1], encoder.embed(["open the drawer"])[0])
    assert torch.isfinite(torch.from_numpy(z)).all()


# ---- text that is not text, and text that would steer the terminal ---------------------------------

def test_instruction_that_is_not_utf8_is_one_line(random_ckpt):
    proc = subprocess.run([sys.executable.encode(), b"-m", b"tenet.cli.evaluate", b"--checkpoint",
                           str(random_ckpt).encode(), b"--task", b"reach-v3", b"--instruction", b"\xff\xfe"],
                          capture_output=True, text=True, timeout=120)
    one_line_error(proc, "not valid UTF-8")


def test_errors_and_warnings_escape_control_and_bidi_characters(capsys):
    from tenet.cli import printable, run_main, warn

    assert printable("a\x1b[31mb\u202ec\u2066d\udcff") == "a\\x1b[31mb\\u202ec\\u2066d\\udcff"
    assert printable("90° é\tok") == "90° é\tok"
    warn("tenet-x", "nearest \u202eevil")

    def body(argv):
        raise TenetError("checkpoint text \x1b]0;owned\x07 here")

    with pytest.raises(SystemExit) as code:
        run_main(body, "tenet-x", [])
    err = capsys.readouterr().err
    assert code.value.code == 2 and "\x1b" not in err and "\u202e" not in err and "\\x1b]0;owned\\x07" in err
