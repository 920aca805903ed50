"""tenet-train and tenet-eval end to end on tiny budgets, and their answers to bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from safetensors import safe_open

from tenet.cli.evaluate import main as eval_main
from tenet.cli.train import main as train_main

TINY = ["--suite", "mt10", "--tasks", "reach-v3,drawer-close-v3", "--episodes", "1", "--batch-per-task", "64",
        "--eval-every", "0", "--workers", "1", "--no-progress"]


def run(main, argv: list[str]) -> int:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    return int(exit_info.value.code or 0)


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    out = tmp_path_factory.mktemp("train") / "tiny.safetensors"
    assert run(train_main, [*TINY, "--steps", "80", "--out", str(out)]) == 0
    return out


def tensors(path) -> dict[str, np.ndarray]:
    with safe_open(str(path), framework="np") as f:
        return {k: f.get_tensor(k) for k in f.keys()}


def test_short_training_lowers_the_loss(tiny_ckpt):
    with safe_open(str(tiny_ckpt), framework="np") as f:
        config = json.loads(f.metadata()["tenet_config"])
    history = config["metrics"]["history"]
    assert history[0]["step"] == 0 and history[-1]["step"] == 79
    assert history[-1]["loss/mse"] < 0.5 * history[0]["loss/mse"]
    assert config["suite"] == "mt10" and config["encoder"] == "minilm"
    assert config["command"].startswith("tenet-train ")
    assert set(config["train_text_tasks"]) == {"reach-v3", "drawer-close-v3"}


def test_training_is_deterministic_for_a_seed(tiny_ckpt, tmp_path):
    again = tmp_path / "again.safetensors"
    assert run(train_main, [*TINY, "--steps", "80", "--out", str(again)]) == 0
    a, b = tensors(tiny_ckpt), tensors(again)
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_the_foreach_optimizer_gives_the_loops_bits(tiny_ckpt, tmp_path, monkeypatch):
    """fit() steps AdamW with foreach=True (fewer kernel calls); it must train exactly as the
    per-tensor loop would, so checkpoints made before the switch stay reproducible."""
    plain = torch.optim.AdamW
    monkeypatch.setattr(torch.optim, "AdamW", lambda *a, **k: plain(*a, **{**k, "foreach": False}))
    loop = tmp_path / "loop.safetensors"
    assert run(train_main, [*TINY, "--steps", "80", "--out", str(loop)]) == 0
    a, b = tensors(tiny_ckpt), tensors(loop)
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_evaluation_runs_and_writes_json(tiny_ckpt, tmp_path, capsys):
    out = tmp_path / "eval.json"
    argv = ["--checkpoint", str(tiny_ckpt), "--tasks", "reach-v3", "--episodes", "1", "--levels", "L0,L2",
            "--json", str(out)]
    assert run(eval_main, argv) == 0
    result = json.loads(out.read_text())
    assert set(result["per_task"]) == {"reach-v3"} and 0.0 <= result["mean_success"] <= 1.0
    assert set(result["levels"]) == {"L0", "L2"}
    assert result["settings"]["episodes"] == 1 and result["settings"]["suite"] == "mt10"
    assert "reach-v3" in capsys.readouterr().out  # the table


def test_free_form_instruction_on_one_task(tiny_ckpt, tmp_path):
    out = tmp_path / "one.json"
    argv = ["--checkpoint", str(tiny_ckpt), "--instruction", "please close that drawer", "--task",
            "drawer-close-v3", "--episodes", "1", "--json", str(out)]
    assert run(eval_main, argv) == 0
    assert list(json.loads(out.read_text())["per_task"]) == ["drawer-close-v3"]


def _spy_on_envs(monkeypatch) -> list[tuple[str, str]]:
    """(task, split) of every env the evaluation of mt10 builds."""
    from tenet.suites import get_suite

    suite, built = get_suite("mt10"), []
    real = suite.make_env

    def make_env(task, split, variation):
        built.append((task, split))
        return real(task, split, variation)

    monkeypatch.setattr(suite, "make_env", make_env)
    return built


def test_validation_uses_the_val_goals_and_the_training_sentences(tiny_ckpt, tmp_path, monkeypatch):
    """--split val --levels TRAIN: benchmark seed 2's goals with the sentences the checkpoint was
    trained on, episode e with sentence e mod n as at every level; no held-out sentence or test goal."""
    from tenet import evaluate as ev
    from tenet.checkpoint import load_checkpoint
    from tenet.suites import get_suite

    built, cells = _spy_on_envs(monkeypatch), []
    real_job = ev.run_job
    monkeypatch.setattr(ev, "run_job", lambda job: cells.append(job) or real_job(job))
    out = tmp_path / "val.json"
    argv = ["--checkpoint", str(tiny_ckpt), "--split", "val", "--levels", "TRAIN", "--episodes", "1",
            "--tasks", "reach-v3", "--json", str(out)]
    assert run(eval_main, argv) == 0
    result = json.loads(out.read_text())
    assert result["settings"]["split"] == "val" and result["settings"]["levels"] == ["TRAIN"]
    assert list(result["levels"]["TRAIN"]["per_task"]) == ["reach-v3"]
    assert built == [("reach-v3", "val")]
    ckpt = load_checkpoint(tiny_ckpt)
    trained = [t for t, task in zip(ckpt.train_texts, ckpt.train_text_tasks) if task == "reach-v3"]
    (cell,) = cells
    assert cell.split == "val" and cell.texts == trained and trained == get_suite("mt10").descriptions("reach-v3", "l0")


def test_validation_keeps_the_checkpoints_own_sentences_when_the_lists_grow(tiny_ckpt, tmp_path, monkeypatch):
    from tenet import evaluate as ev
    from tenet.suites import get_suite

    suite, cells = get_suite("mt10"), []
    real_descriptions, real_job = suite.descriptions, ev.run_job
    monkeypatch.setattr(suite, "descriptions", lambda task, level: [*real_descriptions(task, level), "a new sentence"])
    monkeypatch.setattr(ev, "run_job", lambda job: cells.append(job) or real_job(job))
    argv = ["--checkpoint", str(tiny_ckpt), "--split", "val", "--levels", "TRAIN,L0", "--episodes", "1",
            "--tasks", "reach-v3"]
    assert run(eval_main, argv) == 0
    train_cell, l0_cell = cells
    assert train_cell.texts == real_descriptions("reach-v3", "l0")
    assert l0_cell.texts[-1] == "a new sentence"


def test_free_form_instruction_on_the_val_split(tiny_ckpt, tmp_path, monkeypatch):
    built = _spy_on_envs(monkeypatch)
    out = tmp_path / "one-val.json"
    argv = ["--checkpoint", str(tiny_ckpt), "--instruction", "please close that drawer", "--task",
            "drawer-close-v3", "--split", "val", "--episodes", "1", "--json", str(out)]
    assert run(eval_main, argv) == 0
    assert json.loads(out.read_text())["settings"]["split"] == "val" and built == [("drawer-close-v3", "val")]


@pytest.mark.parametrize("split", ["train", "foo"])
def test_eval_splits_are_test_and_val_only(split, capsys):
    assert run(eval_main, ["--split", split]) == 2  # argparse's usage, then its one error line
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("tenet-eval: error: argument --split: invalid choice") and "Traceback" not in err[-1]


def test_a_library_call_with_split_train_is_refused(tiny_ckpt):
    from tenet.errors import TenetError
    from tenet.evaluate import EvalArgs, evaluate

    with pytest.raises(TenetError, match="^unknown evaluation split 'train' \\(choose from test, val, val-wide\\)$"):
        evaluate(EvalArgs(checkpoint=str(tiny_ckpt), split="train"))


@pytest.mark.parametrize(
    "main,argv,message",
    [
        (train_main, ["--suite", "mt99"], "unknown suite"),
        (train_main, ["--suite", "mt10", "--tasks", "fly-v3"], "unknown task"),
        (train_main, ["--suite", "mt10", "--encoder", "/no/such/encoder"], "does not exist"),
        (train_main, ["--suite", "mt10", "--out", "/no/such/dir/x.safetensors"], "does not exist"),
        (eval_main, ["--checkpoint", "/no/such.safetensors"], "does not exist"),
        (eval_main, ["--levels", "L7"], "unknown level"),
        (eval_main, ["--instruction", "x"], "go together"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(main, argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a default --out would create runs/ here
    assert run(main, argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "Traceback" not in err[0]


@pytest.mark.parametrize(
    "argv,message",
    [
        (["--instruction", "   ", "--task", "reach-v3"], "empty"),
        (["--instruction", "reach", "--task", "fly-v3"], "unknown task"),
        (["--suite", "nope"], "unknown suite"),
        (["--encoder", "/no/such/encoder"], "does not exist"),
        (["--suite", "ml1-pick-place", "--split", "val"], "suite ml1-pick-place has no 'val' split"),
    ],
)
def test_bad_eval_input_with_a_checkpoint(tiny_ckpt, argv, message, capsys):
    assert run(eval_main, ["--checkpoint", str(tiny_ckpt), "--episodes", "1", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_corrupt_checkpoint_through_the_real_entry_point(tmp_path):
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x00" * 64)
    proc = subprocess.run([sys.executable, "-m", "tenet.cli.evaluate", "--checkpoint", str(bad)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "corrupt" in proc.stderr


def test_parallel_evaluation_gives_the_same_numbers(tiny_ckpt, tmp_path):
    base = ["--checkpoint", str(tiny_ckpt), "--tasks", "reach-v3,drawer-close-v3", "--episodes", "2"]
    one, two = tmp_path / "one.json", tmp_path / "two.json"
    assert run(eval_main, [*base, "--json", str(one)]) == 0
    assert run(eval_main, [*base, "--workers", "2", "--json", str(two)]) == 0
    a, b = json.loads(one.read_text()), json.loads(two.read_text())
    assert a["levels"]["L0"]["detail"] == b["levels"]["L0"]["detail"]


# int8 vs torch: loose in closed loop. The 80-step tiny model drifts off the expert states int8 was
# calibrated on (0.36 measured with the v2 reach demos and 10 training sentences per task, 0.80 with
# 30, 1.01 with 60); on calibration states tests/test_int8.py bounds it by 0.1. The bit-exact match
# with the numpy reference (ref_tol 0) is the parity check; 1.5 (of the 2.0 two clipped actions can
# differ by) only catches an int8 policy that is not this one.
@pytest.mark.parametrize("precision,torch_tol,ref_tol", [("f32", 1e-5, 0.0), ("int8", 1.5, 0.0)])
def test_c_backend_drives_the_env_and_matches(tiny_ckpt, tmp_path, precision, torch_tol, ref_tol):
    out = tmp_path / f"c-{precision}.json"
    argv = ["--checkpoint", str(tiny_ckpt), "--tasks", "reach-v3", "--episodes", "1", "--backend", "c",
            "--precision", precision, "--json", str(out)]
    assert run(eval_main, argv) == 0
    result = json.loads(out.read_text())
    assert result["settings"]["backend"] == "c" and result["settings"]["precision"] == precision
    assert result["max_abs_action_delta_c_vs_torch"] <= torch_tol
    assert result["max_abs_action_delta_c_vs_reference"] <= ref_tol
    assert result["levels"]["L0"]["detail"]["reach-v3"]["mean_steps"] > 0


def test_int8_needs_the_c_backend(tiny_ckpt, capsys):
    assert run(eval_main, ["--checkpoint", str(tiny_ckpt), "--precision", "int8"]) == 2
    assert "needs --backend c" in capsys.readouterr().err


def test_beta_nll_changes_the_weighting_but_still_learns(tiny_ckpt, tmp_path):
    out = tmp_path / "beta.safetensors"
    assert run(train_main, [*TINY, "--steps", "80", "--beta-nll", "0.5", "--out", str(out)]) == 0
    with safe_open(str(out), framework="np") as f:
        history = json.loads(f.metadata()["tenet_config"])["metrics"]["history"]
    assert history[-1]["loss/mse"] < 0.5 * history[0]["loss/mse"]
    plain = tensors(tiny_ckpt)  # same seed and data, plain NLL
    assert not np.array_equal(plain["model.head.weight"], tensors(out)["model.head.weight"])


def test_head_form_ema_and_task_norm_through_the_entry_point(tmp_path):
    """--head/--ema/--task-loss-norm reach the checkpoint (config and train_args), which exports."""
    from tenet.codegen.instantiate import instantiate, load

    out = tmp_path / "forms.safetensors"
    argv = [*TINY, "--steps", "50", "--head", "lowrank", "--head-rank", "8", "--ema", "0.99",
            "--task-loss-norm", "running", "--out", str(out)]
    assert run(train_main, argv) == 0
    with safe_open(str(out), framework="np") as f:
        config = json.loads(f.metadata()["tenet_config"])
    assert config["hyper_config"]["head"] == "lowrank" and config["hyper_config"]["head_rank"] == 8
    assert config["train_args"]["ema"] == 0.99 and config["train_args"]["task_loss_norm"] == "running"
    assert set(config["metrics"]["task_loss_rmse"]) == {"reach-v3", "drawer-close-v3"}
    history = config["metrics"]["history"]
    assert history[-1]["loss/mse"] < history[0]["loss/mse"]
    ckpt = load(out)
    policy = instantiate(ckpt, ckpt.train_texts[0], embedding=ckpt.train_embeddings[0])
    assert np.array_equal(policy.flat, ckpt.instantiate(ckpt.train_embeddings[:1])[0])


def test_keep_freed_memory_is_harmless_and_says_whether_it_applied():
    import sys

    from tenet.cli import keep_freed_memory

    applied = keep_freed_memory()
    assert isinstance(applied, bool)
    if sys.platform.startswith("linux"):
        import platform

        assert applied == (platform.libc_ver()[0] == "glibc")


def test_train_help_renders_every_option_and_names_every_suite(capsys):
    from tenet.suites import SUITE_NAMES

    with pytest.raises(SystemExit) as exit_info:
        train_main(["--help"])
    assert exit_info.value.code == 0
    text = " ".join(capsys.readouterr().out.split()).replace("- ", "-")  # argparse wraps at hyphens
    assert "cosine decay to 1% after" in text  # a bare % in a help string used to garble it
    assert "option_strings" not in text
    for name in SUITE_NAMES:
        assert name in text


class _UnitEncoder:
    """Stand-in text encoder: a fixed unit vector per sentence (quick_eval only calls embed)."""

    def embed(self, texts, prog="tenet"):
        rng = np.random.default_rng(len(texts))
        z = rng.normal(size=(len(texts), 384)).astype(np.float32)
        return z / np.linalg.norm(z, axis=1, keepdims=True)


@pytest.mark.parametrize("suite_name, split, level", [("mt10", "val", "l0"), ("ml1-pick-place", "test", "l0_test")])
def test_quick_eval_watches_val_goals_with_training_sentences(monkeypatch, tmp_path, suite_name, split, level):
    """The progress evaluation of tenet-train --eval-every never looks at the test goals or the
    held-out sentences where the suite has a val split (MT10/MT50); elsewhere it stays on test."""
    from tenet import train
    from tenet.checkpoint import load_checkpoint, random_checkpoint
    from tenet.suites import get_suite

    suite = get_suite(suite_name)
    ckpt = load_checkpoint(random_checkpoint(tmp_path / "r.safetensors", suite=suite_name))
    task = suite.test_tasks[0]
    seen = []

    def fake_run_episodes(suite_, task_, policies, seed=0, split="test", **_):
        seen.append((task_, split, len(policies)))
        return [{"success": 1.0, "return": 0.0}] * len(policies)

    monkeypatch.setattr(train, "run_episodes", fake_run_episodes)
    monkeypatch.setattr(suite, "descriptions", lambda t, lv: [f"{t} {lv} {k}" for k in range(3)] if lv == level
                        else pytest.fail(f"quick eval read level {lv}"))
    assert train.quick_eval_split(suite) == (split, level)
    rate = train.quick_eval(ckpt.model, suite, _UnitEncoder(), ckpt.obs_mean, ckpt.obs_std, 2, 0, [task])
    assert rate == 1.0 and seen == [(task, split, 2)]


def test_a_sentence_set_scores_each_sentence_as_its_own_instruction(tiny_ckpt, tmp_path, capsys):
    """`--sentences`: a cell per sentence, with the numbers `--instruction` gives that sentence; a
    task's score is the mean of its sentences', the set's the mean over sentences."""
    own = {"drawer-close-v3": ["please close that drawer", "shut the drawer"], "reach-v3": ["touch the goal"]}
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(own))
    out = tmp_path / "set.json"
    assert run(eval_main, ["--checkpoint", str(tiny_ckpt), "--sentences", str(path), "--episodes", "2",
                           "--json", str(out)]) == 0
    table = capsys.readouterr().out
    result = json.loads(out.read_text())
    rows = result["sentences"]
    assert [(r["task"], r["sentence"]) for r in rows] == [(t, s) for t, texts in own.items() for s in texts]
    assert all(r["nearest_task"] in ("drawer-close-v3", "reach-v3") and 0 < r["nearest_cosine"] <= 1 for r in rows)
    for r in rows:
        one = tmp_path / "one.json"
        assert run(eval_main, ["--checkpoint", str(tiny_ckpt), "--instruction", r["sentence"], "--task", r["task"],
                               "--episodes", "2", "--json", str(one)]) == 0
        assert json.loads(one.read_text())["mean_success"] == r["score"]
        one.unlink()
    scores = [r["score"] for r in rows]
    assert result["per_task"]["drawer-close-v3"] == pytest.approx(np.mean(scores[:2]))
    assert result["mean_success"] == pytest.approx(np.mean(scores))
    assert result["settings"]["sentences"] == str(path) and "shut the drawer" in table


@pytest.mark.parametrize(
    "content,message",
    [
        ('{"drawer-close-v3": []}', "needs a non-empty list"),
        ('{"drawer-close-v3": ["ok", 3]}', "needs a non-empty list"),
        ('{"drawer-close-v3": ["   "]}', "empty"),
        ('{"fly-v3": ["fly"]}', "unknown task"),
        ('["close the drawer"]', "must map task names"),
        ('{"suite": "mt50", "tasks": {"reach-v3": ["reach"]}}', "suite 'mt50'"),
        ('{"reach-v3": ["reach"', "not UTF-8 JSON"),
        (b"\xff\xfe{}", "not UTF-8 JSON"),
    ],
)
def test_a_bad_sentence_set_is_one_line_and_exit_2(tiny_ckpt, tmp_path, capsys, content, message):
    path = tmp_path / "bad.json"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    out = tmp_path / "never.json"
    assert run(eval_main, ["--checkpoint", str(tiny_ckpt), "--sentences", str(path), "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and not out.exists()


def test_sentence_set_paths_and_combinations_are_checked(tiny_ckpt, tmp_path, capsys, monkeypatch):
    from tenet import sentence_sets

    big = tmp_path / "big.json"
    big.write_text('{"reach-v3": ["reach"]}')
    monkeypatch.setattr(sentence_sets, "MAX_BYTES", 8)
    cases = [(["--sentences", str(tmp_path)], "not a regular file"),
             (["--sentences", str(tmp_path / "none.json")], "no file"),
             (["--sentences", str(big)], "more than a sentence set's 8"),
             (["--sentences", "mt50-everyday-v", "--levels", "L1"], "not with --instruction, --tasks or --levels")]
    for argv, message in cases:
        assert run(eval_main, ["--checkpoint", str(tiny_ckpt), *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], (argv, err)
