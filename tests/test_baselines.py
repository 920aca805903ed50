"""DT, Prompt-DT and Prompt-DT-HN (tenet/baselines/): sizes, masking, a short training run,
evaluation through the shared protocol, and the checkpoint's round trip and refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from tenet.baselines.checkpoint import META_KEY, load_baseline, random_baseline
from tenet.baselines.dt import PAPER_SIZES, SIZES, DTConfig, Prompt, param_count
from tenet.baselines.models import build
from tenet.baselines.prompt_dt_hn import HNConfig
from tenet.cli.baseline import main as baseline_main

MT10 = {"obs_dim": 39, "act_dim": 4, "max_ep_len": 500}
TINY_DATA = ["--suite", "mt10", "--tasks", "reach-v3,drawer-close-v3", "--episodes", "1", "--workers", "1",
             "--no-progress"]
TINY_MODEL = {"dt": ["--n-layer", "1", "--n-head", "2", "--n-embd", "32"],
              "prompt-dt": ["--n-layer", "1", "--n-head", "2", "--n-embd", "32"],
              "prompt-dt-hn": ["--n-layer", "1", "--n-head", "2", "--n-embd", "32", "--cond-dim", "8"]}
# the docstring tables of dt.py and prompt_dt_hn.py
EXPECTED = {("dt", "s"): 864_260, ("dt", "m"): 5_670_660, ("dt", "l"): 38_113_284,
            ("prompt-dt", "s"): 934_276, ("prompt-dt", "m"): 5_810_692, ("prompt-dt", "l"): 38_393_348}
HN_EXPECTED = 4_957_992


def run(argv: list[str]) -> int:
    with pytest.raises(SystemExit) as exit_info:
        baseline_main(argv)
    return int(exit_info.value.code or 0)


def dt_config(method: str, size: str, **extra) -> DTConfig:
    n_layer, n_head, n_embd = SIZES[size]
    prompt = {"prompt_steps": 5, "prompt_episodes": 1} if method == "prompt-dt" else {}
    return DTConfig(**MT10, n_layer=n_layer, n_head=n_head, n_embd=n_embd, **prompt, **extra)


def step_embedding_params(obs: int, act: int, max_ep_len: int, h: int) -> int:
    return max_ep_len * h + 2 * h + (obs + 1) * h + (act + 1) * h  # timestep table, R, s, a


@pytest.mark.parametrize("size", ["s", "m", "l"])
@pytest.mark.parametrize("method", ["dt", "prompt-dt"])
def test_parameter_counts_match_configs_and_the_paper(method, size):
    cfg = dt_config(method, size)
    with torch.device("meta"):  # shapes only: the 38M-parameter L costs nothing here
        model = build(method, cfg)
    h, layers = cfg.n_embd, cfg.n_layer
    gpt = h + layers * (12 * h * h + 13 * h) + 2 * h  # wte (vocab 1), blocks, ln_f; no position table
    steps = step_embedding_params(39, 4, 500, h) * (2 if method == "prompt-dt" else 1)
    assert param_count(model.gpt) == gpt
    assert param_count(model) == gpt + steps + 2 * h + (h * 4 + 4)  # + embed_ln + action head
    assert param_count(model) == EXPECTED[(method, size)]
    if method == "prompt-dt":  # the paper's Prompt-DT-S / M / L: 1M / 6M / 39M
        assert abs(param_count(model) / PAPER_SIZES[size] - 1) <= 0.15


def test_hn_size_is_the_papers_5m():
    cfg = HNConfig(**MT10)
    with torch.device("meta"):
        model = build("prompt-dt-hn", cfg)
    assert param_count(model) == HN_EXPECTED and abs(HN_EXPECTED / 5e6 - 1) <= 0.15
    assert param_count(model.hyper) == model.hyper.generator_param_count()
    assert tuple(model.hyper.head.weight.shape) == (43_652, 96)  # the dense head: policy parameters x cond_dim


def _batch(b: int, k: int, p: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    ctx = {"rtg": torch.randn(b, k, 1, generator=g), "obs": torch.randn(b, k, 39, generator=g),
           "act": torch.rand(b, k, 4, generator=g) * 2 - 1, "timesteps": torch.randint(0, 500, (b, k), generator=g)}
    prompt = Prompt(torch.randn(b, p, 1, generator=g), torch.randn(b, p, 39, generator=g),
                    torch.rand(b, p, 4, generator=g) * 2 - 1, torch.randint(0, 500, (b, p), generator=g),
                    torch.ones(b, p, dtype=torch.bool))
    return ctx, prompt


def _scrambled(ctx: dict, prompt: Prompt, pad: torch.Tensor, prompt_pad: torch.Tensor) -> tuple[dict, Prompt]:
    """The same batch with every padded step (context and prompt) set to other values."""
    out = {k: v.clone() for k, v in ctx.items()}
    out["rtg"][pad] = 77.0
    out["obs"][pad] = -1e3
    out["act"][pad] = 0.9
    out["timesteps"][pad] = 499
    p = Prompt(prompt.rtg.clone(), prompt.obs.clone(), prompt.act.clone(), prompt.timesteps.clone(), prompt.mask)
    p.rtg[prompt_pad], p.obs[prompt_pad], p.act[prompt_pad], p.timesteps[prompt_pad] = -5.0, 50.0, -0.3, 7
    return out, p


@pytest.mark.parametrize("method", ["dt", "prompt-dt"])
def test_short_context_at_episode_start_is_masked(method):
    """A context of 7 < K steps, left-padded to K (as in training) with a prompt whose first steps
    are padding too: the valid steps' actions ignore every padded value and equal those of the
    unpadded 7-step call a rollout makes."""
    torch.manual_seed(0)
    cfg = DTConfig(**MT10, n_layer=2, n_head=2, n_embd=16,
                   **({"prompt_steps": 5, "prompt_episodes": 1} if method == "prompt-dt" else {}))
    model = build(method, cfg).eval()
    k, valid_steps = cfg.context, 7
    ctx, prompt = _batch(2, k, 5)
    mask = torch.ones(2, k, dtype=torch.bool)
    mask[0, : k - valid_steps] = False  # sample 0: the 7th step of an episode; sample 1: a full context
    prompt.mask[0, :2] = False  # a prompt episode shorter than the prompt
    prompt = prompt if method == "prompt-dt" else None
    with torch.no_grad():
        out = model(**ctx, mask=mask, prompt=prompt)
        other_ctx, other_prompt = _scrambled(ctx, prompt or _batch(2, k, 5)[1], ~mask,
                                             ~(prompt.mask if prompt is not None else torch.ones(2, 5, dtype=bool)))
        again = model(**other_ctx, mask=mask, prompt=other_prompt if prompt is not None else None)
        one = None if prompt is None else Prompt(prompt.rtg[:1], prompt.obs[:1], prompt.act[:1],
                                                 prompt.timesteps[:1], prompt.mask[:1])
        short = model(**{key: v[:1, k - valid_steps:] for key, v in ctx.items()}, mask=None, prompt=one)
    assert out.shape == (2, k, 4) and torch.all(out.abs() <= 1)
    torch.testing.assert_close(again[0, k - valid_steps:], out[0, k - valid_steps:], rtol=0, atol=1e-6)
    torch.testing.assert_close(again[1], out[1], rtol=0, atol=1e-6)
    torch.testing.assert_close(short[0], out[0, k - valid_steps:], rtol=0, atol=1e-5)
    assert not torch.allclose(out[0, -1], out[1, -1])  # the inputs do matter


def test_hn_prompt_encoding_ignores_padded_prompt_steps():
    torch.manual_seed(0)
    model = build("prompt-dt-hn", HNConfig(**MT10, n_layer=1, n_embd=16, cond_dim=8, hidden=(16,))).eval()
    _, prompt = _batch(2, 1, 5)
    prompt.mask[0, :3] = False
    with torch.no_grad():
        theta = model(prompt)
        _, other = _scrambled({"rtg": torch.zeros(1), "obs": torch.zeros(1), "act": torch.zeros(1),
                               "timesteps": torch.zeros(1, dtype=torch.long)}, prompt, torch.zeros(1, dtype=bool),
                              ~prompt.mask)
        again = model(other)
    assert theta.shape == (2, model.spec.param_count)
    torch.testing.assert_close(again, theta, rtol=0, atol=1e-6)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Each method trained 80 steps on one demonstration of two MT10 tasks (tiny models)."""
    out = {}
    for method in ("dt", "prompt-dt", "prompt-dt-hn"):
        path = tmp_path_factory.mktemp("baseline") / f"{method}.safetensors"
        argv = ["train", "--method", method, *TINY_MODEL[method], *TINY_DATA, "--steps", "80", "--lr", "1e-3",
                "--log-every", "20", "--out", str(path)]
        assert run(argv) == 0
        out[method] = path
    return out


def config_of(path) -> dict:
    with safe_open(str(path), framework="np") as f:
        return json.loads(f.metadata()[META_KEY])


@pytest.mark.parametrize("method", ["dt", "prompt-dt", "prompt-dt-hn"])
def test_short_training_lowers_the_loss(trained, method):
    config = config_of(trained[method])
    history = config["metrics"]["history"]
    assert history[0]["step"] == 0 and history[-1]["step"] == 79
    assert history[-1]["loss/mse"] < 0.5 * history[0]["loss/mse"], history
    assert config["method"] == method and config["size"] == "custom" and config["suite"] == "mt10"
    assert config["command"].startswith("tenet-baseline train ")
    assert config["tasks"] == ["reach-v3", "drawer-close-v3"]
    assert config["metrics"]["dataset_id"].startswith("tenet/mt10-e1-")  # tenet-train's own dataset
    # returns-to-go from the stored rewards: the target is a real, positive Meta-World return
    assert all(v > 0 for v in config["target_return"].values()) and config["rtg_scale"] >= 1


def test_prompts_are_training_demonstration_steps(trained):
    """The checkpoint's prompts (what evaluation uses for a trained task) are steps of the training
    demos, in order: the last 5 steps of a demonstration (Prompt-DT's default)."""
    from tenet.baselines.train import demo_episodes
    from tenet.suites import get_suite

    baseline = load_baseline(trained["prompt-dt"])
    ep, _ = demo_episodes(get_suite("mt10"), baseline.tasks, 1, None, 0, "", 1, False)
    bank = baseline.prompts
    assert sorted(set(bank.task.tolist())) == [0, 1] and bank.mask.all()
    for m in range(len(bank.task)):
        e = ep.episodes_of(int(bank.task[m]))[0]
        last = slice(ep.start[e] + ep.length[e] - 5, ep.start[e] + ep.length[e])
        np.testing.assert_array_equal(bank.obs[m], ep.obs[last])
        np.testing.assert_array_equal(bank.rtg[m], ep.rtg[last])
        np.testing.assert_array_equal(bank.timestep[m], ep.timestep[last])


@pytest.mark.parametrize("method", ["dt", "prompt-dt", "prompt-dt-hn"])
def test_one_episode_through_the_shared_protocol(trained, method, tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert run(["eval", "--checkpoint", str(trained[method]), "--tasks", "reach-v3", "--episodes", "1",
                "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert set(result["per_task"]) == {"reach-v3"} and 0.0 <= result["mean_success"] <= 1.0
    assert 0 < result["detail"]["reach-v3"]["mean_steps"] <= 500
    settings = result["settings"]
    assert settings["split"] == "test" and settings["episodes"] == 1 and settings["method"] == method
    assert settings["target_return"]["reach-v3"] == config_of(trained[method])["target_return"]["reach-v3"]
    if method != "dt":
        assert settings["prompt"]["source"] == {"reach-v3": "checkpoint (training demonstrations)"}
    assert "reach-v3" in capsys.readouterr().out


def test_val_split_rolls_out_the_val_goals(trained, tmp_path, monkeypatch):
    """--split val (MT10/MT50) runs the validation variations, and says so in the JSON."""
    import tenet.baselines.evaluate as baseline_eval

    splits = []
    real = baseline_eval.run_episodes

    def recording(suite, task, policies, seed=0, split="test", **kw):
        splits.append(split)
        return real(suite, task, policies, seed=seed, split=split, **kw)

    monkeypatch.setattr(baseline_eval, "run_episodes", recording)
    out = tmp_path / "val.json"
    assert run(["eval", "--checkpoint", str(trained["dt"]), "--tasks", "reach-v3", "--episodes", "1", "--split", "val",
                "--workers", "1", "--json", str(out)]) == 0
    assert splits == ["val"] and json.loads(out.read_text())["settings"]["split"] == "val"
    assert run(["eval", "--checkpoint", str(trained["dt"]), "--suite", "ml1-pick-place", "--split", "val"]) == 2


def test_evaluation_uses_tenet_evaluate_run_episodes():
    import tenet.baselines.evaluate as baseline_eval
    import tenet.evaluate

    assert baseline_eval.run_episodes is tenet.evaluate.run_episodes


def test_return_to_go_drops_by_each_reward_and_context_stays_k(tmp_path):
    """The rollout's return-to-go starts at the target and loses every reward the env pays."""
    from tenet.baselines.evaluate import ContextPolicy, _TappedSuite
    from tenet.evaluate import run_episode
    from tenet.suites import get_suite

    baseline = load_baseline(random_baseline(tmp_path / "dt.safetensors", "dt", n_layer=1, n_head=1, n_embd=16,
                                             context=4))
    suite = _TappedSuite(get_suite("mt10"))
    env = suite.make_env("reach-v3", "test", 0)
    policy = ContextPolicy(baseline, 123.0)
    suite.tap.listener = policy.reward
    try:
        result = run_episode(env, policy, max_steps=6, seed=0)
    finally:
        env.close()
    assert result["steps"] == 6 and policy.step == 6 and len(policy.obs) == 4  # K = 4: the last 4 steps
    assert policy.next_rtg == pytest.approx(123.0 - result["return"])
    assert list(policy.t) == [2, 3, 4, 5]


def test_untrained_task_is_prompted_from_its_training_seed_demos(tmp_path):
    """ML1 Pick-Place's held-out goals: the prompt comes from demonstrations of that goal collected
    with the checkpoint's own settings (train split), not from the evaluated episode."""
    from tenet.suites import get_suite

    suite = get_suite("ml1-pick-place")
    train_task, test_task = suite.train_tasks[0], suite.test_tasks[0]
    ckpt = tmp_path / "ml1.safetensors"
    assert run(["train", "--method", "prompt-dt", *TINY_MODEL["prompt-dt"], "--suite", "ml1-pick-place", "--tasks",
                train_task, "--episodes", "1", "--workers", "1", "--no-progress", "--steps", "5",
                "--out", str(ckpt)]) == 0
    out = tmp_path / "ml1.json"
    assert run(["eval", "--checkpoint", str(ckpt), "--tasks", test_task, "--episodes", "1", "--no-progress",
                "--json", str(out)]) == 0
    settings = json.loads(out.read_text())["settings"]
    source = settings["prompt"]["source"][test_task]
    assert source.startswith("training-seed demonstrations of the task (tenet/ml1-pick-place-e1-dart")
    assert settings["target_return"][test_task] > 0  # the R_0 of that goal's own demonstration


# ---- checkpoints ------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["dt", "prompt-dt", "prompt-dt-hn"])
def test_checkpoint_round_trip(tmp_path, method):
    from tenet.baselines.checkpoint import save_baseline

    shape = {"n_layer": 1, "n_embd": 16} | ({"n_head": 2} if method != "prompt-dt-hn" else {"cond_dim": 8})
    path = random_baseline(tmp_path / "a.safetensors", method, tasks=("reach-v3", "push-v3"), **shape)
    a = load_baseline(path)
    assert a.method == method and a.tasks == ["reach-v3", "push-v3"] and a.size == "custom"
    assert not a.model.training and not any(p.requires_grad for p in a.model.parameters())
    save_baseline(tmp_path / "b.safetensors", a.model, method=a.method, size=a.size, suite=a.suite, tasks=a.tasks,
                  norm=a.norm, target_return=a.config["target_return"], prompts=a.prompts,
                  prompt_mode=a.config["prompt_mode"], command=a.command, metrics=a.metrics)
    assert (tmp_path / "b.safetensors").read_bytes() == path.read_bytes()  # nothing lost, nothing added
    b = load_baseline(tmp_path / "b.safetensors")
    for (ka, va), (kb, vb) in zip(a.model.state_dict().items(), b.model.state_dict().items()):
        assert ka == kb and torch.equal(va, vb)
    if method == "dt":
        assert a.prompts is None
    else:
        assert np.array_equal(a.prompts.obs, b.prompts.obs) and a.prompts.mask.dtype == np.bool_


def _rewrite(src, dst, config_edit=None, tensor_edit=None, meta_key=META_KEY):
    with safe_open(str(src), framework="pt") as f:
        config = json.loads(f.metadata()[META_KEY])
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    if config_edit:
        config_edit(config)
    if tensor_edit:
        tensor_edit(tensors)
    save_file(tensors, str(dst), metadata={meta_key: json.dumps(config)})
    return dst


@pytest.mark.parametrize("damage,message", [
    (lambda p, d: d.write_bytes(b"\x00" * 64), "corrupt"),
    (lambda p, d: d.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]), "corrupt"),
    (lambda p, d: _rewrite(p, d, config_edit=lambda c: c["model"].update(n_embd=32)), "do not match its config"),
    (lambda p, d: _rewrite(p, d, tensor_edit=lambda t: t.pop("prompt.obs")), "lacks prompt.obs"),
    (lambda p, d: _rewrite(p, d, tensor_edit=lambda t: t.update(extra=torch.zeros(1))), "unknown tensor extra"),
    (lambda p, d: _rewrite(p, d, config_edit=lambda c: c.update(method="gpt")), "bad config: method"),
    (lambda p, d: _rewrite(p, d, config_edit=lambda c: c.update(format_version=9)), "newer"),
    (lambda p, d: _rewrite(p, d, config_edit=lambda c: c["model"].update(n_layer=10**6)), "n_layer must be"),
    (lambda p, d: _rewrite(p, d, config_edit=lambda c: c.update(target_return={})), "target_return"),
    (lambda p, d: _rewrite(p, d, meta_key="other"), "no 'tenet_baseline' metadata"),
    (lambda p, d: _rewrite(p, d, tensor_edit=lambda t: t["prompt.task"].fill_(0)), "prompts do not cover"),
    (lambda p, d: _rewrite(p, d, tensor_edit=lambda t: t["model.embed.ret.bias"].fill_(float("nan"))), "non-finite"),
])
def test_damaged_checkpoints_are_refused_in_one_line(tmp_path, damage, message):
    from tenet.errors import TenetError

    good = random_baseline(tmp_path / "good.safetensors", "prompt-dt", n_layer=1, n_head=1, n_embd=16,
                           tasks=("reach-v3", "push-v3"))
    bad = tmp_path / "bad.safetensors"
    damage(good, bad)
    with pytest.raises(TenetError) as info:
        load_baseline(bad)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_tenet_checkpoint_is_refused_by_name(random_ckpt, tmp_path, capsys):
    assert run(["eval", "--checkpoint", str(random_ckpt), "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a TeNet checkpoint, not a baseline" in err[0]
    with pytest.raises(Exception) as info:  # and TeNet's loader refuses a baseline
        from tenet.checkpoint import load_checkpoint

        load_checkpoint(random_baseline(tmp_path / "b.safetensors", "dt", n_layer=1, n_head=1, n_embd=16))
    assert "not a TeNet checkpoint" in str(info.value)


def test_cuda_without_a_gpu_is_refused_before_any_data(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("torch.cuda.is_available", lambda: False)
    out = tmp_path / "never.safetensors"
    assert run(["train", "--device", "cuda", *TINY_DATA, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sees no CUDA GPU" in err[0] and "--device cpu" in err[0]
    assert list(tmp_path.iterdir()) == []  # no dataset, no runs/, no checkpoint


@pytest.mark.parametrize("argv,message", [
    (["train", "--method", "prompt-dt-hn", "--size", "m"], "one size"),
    (["train", "--steps", "0"], "--steps must be positive"),
    (["train", "--suite", "mt99"], "unknown suite"),
    (["train", "--tasks", "fly-v3"], "unknown task"),
    (["train", "--n-embd", "30", "--n-head", "4"], "not a multiple"),
    (["train", "--out", "/no/such/dir/x.safetensors"], "does not exist"),
    (["eval", "--checkpoint", "/no/such.safetensors"], "does not exist"),
    (["eval", "--checkpoint", "x", "--episodes", "0"], "must be positive"),
    ([], "give a command"),
])
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a default --out would create runs/ here
    assert run(argv) == 2
    err = [line for line in capsys.readouterr().err.strip().splitlines() if line.startswith("tenet-baseline: ")]
    assert len(err) == 1 and message in err[0] and "Traceback" not in err[0]
