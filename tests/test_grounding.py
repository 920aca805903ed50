"""Grounded TeNet's pieces (tenet/grounding.py): losses against hand computation, the trajectory
encoder's shapes and masking, window sampling, option checks, and a short optimisation."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
import torch

from tenet.cli.options import build_parser, from_namespace
from tenet.data.store import Demos
from tenet.errors import TenetError
from tenet.grounding import (
    EpisodeIndex,
    GroundingHead,
    GroundingOptions,
    TrajectoryEncoder,
    check_grounding,
    contrastive_grounding,
    encoder_layers,
    grounding_loss,
    info_nce,
    mse_grounding,
    resolve_grounding,
    sample_windows,
)

A = [[1.0, 2.0, 0.0], [0.0, 1.0, -1.0], [3.0, 0.0, 1.0]]
B = [[1.0, 1.0, 1.0], [-1.0, 2.0, 0.0], [2.0, -1.0, 2.0]]


# ---- hand references (plain python math, independent of the module) -----------------------------

def _cos(u: list[float], v: list[float]) -> float:
    dot = sum(x * y for x, y in zip(u, v))
    return dot / (math.sqrt(sum(x * x for x in u)) * math.sqrt(sum(y * y for y in v)))


def _ce_rows(sim: list[list[float]], beta: float) -> float:
    """Mean over rows i of -log softmax(sim[i] / beta)[i]."""
    total = 0.0
    for i, row in enumerate(sim):
        total += -(row[i] / beta - math.log(sum(math.exp(s / beta) for s in row)))
    return total / len(sim)


def _hand_info_nce(a: list[list[float]], b: list[list[float]], beta: float) -> float:
    sim = [[_cos(x, y) for y in b] for x in a]
    sim_t = [[sim[j][i] for j in range(len(b))] for i in range(len(a))]
    return 0.5 * (_ce_rows(sim, beta) + _ce_rows(sim_t, beta))


def t(x) -> torch.Tensor:
    return torch.tensor(x, dtype=torch.float32)


# ---- losses --------------------------------------------------------------------------------------

def test_info_nce_identity_closed_form():
    # cos = 1 on the diagonal, 0 off it: each CE is log(1 + 2 exp(-1/beta)).
    beta = 0.5
    expected = math.log(1.0 + 2.0 * math.exp(-1.0 / beta))
    assert info_nce(torch.eye(3), torch.eye(3), beta).item() == pytest.approx(expected, rel=1e-5)


def test_info_nce_toy_by_hand():
    for beta in (0.1, 1.0):
        expected = _hand_info_nce(A, B, beta)
        assert info_nce(t(A), t(B), beta).item() == pytest.approx(expected, rel=1e-5)
    # symmetric in its arguments, and scale-invariant (cosine)
    assert info_nce(t(B), t(A), 0.3).item() == pytest.approx(_hand_info_nce(A, B, 0.3), rel=1e-5)
    assert info_nce(3.0 * t(A), 0.5 * t(B), 0.3).item() == pytest.approx(_hand_info_nce(A, B, 0.3), rel=1e-5)


def test_mse_toy_by_hand():
    # one window per task: mean_i ||A_i - B_i||^2 / 3
    expected = sum(sum((x - y) ** 2 for x, y in zip(a, b)) for a, b in zip(A, B)) / 3 / 3
    assert expected == pytest.approx((2 + 3 + 3) / 9)  # rows differ by (0,1,-1), (1,-1,-1), (1,1,-1)
    assert mse_grounding(t(A), t(B), torch.tensor([0, 1, 2])).item() == pytest.approx(expected, rel=1e-6)
    # windows paired with their owner's text: B's rows owned by tasks 2, 2, 0
    owner = [2, 2, 0]
    expected = sum(sum((x - y) ** 2 for x, y in zip(A[o], b)) for o, b in zip(owner, B)) / 3 / 3
    assert mse_grounding(t(A), t(B), torch.tensor(owner)).item() == pytest.approx(expected, rel=1e-6)


def test_mse_gradients_reach_both_sides():
    text, traj = t(A).requires_grad_(), t(B).requires_grad_()
    mse_grounding(text, traj, torch.tensor([0, 1, 2])).backward()
    assert text.grad.abs().sum() > 0 and traj.grad.abs().sum() > 0


def test_contrastive_toy_by_hand():
    beta = 0.2
    text = A
    # six windows, two per task; the task's trajectory embedding is their mean
    windows = [B[0], [0.0, 1.0, 3.0], B[1], [1.0, 0.0, 0.0], B[2], [0.0, -2.0, 1.0]]
    owner = [0, 0, 1, 1, 2, 2]
    means = [[(windows[2 * k][c] + windows[2 * k + 1][c]) / 2 for c in range(3)] for k in range(3)]
    pos = [[1.0, 2.0, 0.5], [0.5, 1.0, -1.0], [2.0, 0.0, 2.0]]
    expected_tt = _hand_info_nce(text, means, beta)
    expected_xx = _hand_info_nce(text, pos, beta)
    total, parts = contrastive_grounding(t(text), t(windows), torch.tensor(owner), beta, t(pos))
    assert total.item() == pytest.approx(expected_tt + expected_xx, rel=1e-5)
    assert parts["ground/text_traj"] == pytest.approx(expected_tt, rel=1e-5)
    assert parts["ground/text_text"] == pytest.approx(expected_xx, rel=1e-5)
    # no second description: the text-text positive is the description itself (paper eq. text-text)
    total, parts = contrastive_grounding(t(text), t(windows), torch.tensor(owner), beta)
    assert parts["ground/text_text"] == pytest.approx(_hand_info_nce(text, text, beta), rel=1e-5)
    # through the dispatcher: weighted by lambda, logs unweighted
    opts = GroundingOptions(grounding="contrastive", ground_weight=0.5, temperature=beta)
    loss, logs = grounding_loss(opts, t(text), t(windows), torch.tensor(owner), t(pos))
    assert loss.item() == pytest.approx(0.5 * (expected_tt + expected_xx), rel=1e-5)
    assert logs["ground/contrastive"] == pytest.approx(expected_tt + expected_xx, rel=1e-5)


def test_grounding_loss_dispatch():
    owner = torch.tensor([0, 1, 2])
    loss, logs = grounding_loss(GroundingOptions(), t(A), None, None)
    assert loss.item() == 0.0 and logs == {}
    loss, logs = grounding_loss(GroundingOptions(grounding="mse", ground_weight=0.1), t(A), t(B), owner)
    assert loss.item() == pytest.approx(0.1 * 8 / 9, rel=1e-6)
    assert logs == {"ground/mse": pytest.approx(8 / 9, rel=1e-6)}


# ---- trajectory encoder --------------------------------------------------------------------------

def _encoder(seed: int = 0) -> TrajectoryEncoder:
    torch.manual_seed(seed)
    return TrajectoryEncoder(obs_dim=5, act_dim=2, cond_dim=8, width=32, layers=2)


def _batch(b: int = 3, w: int = 6, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(b, w, 5, generator=g), torch.randn(b, w, 2, generator=g),
            torch.arange(w).repeat(b, 1) + 10, torch.ones(b, w, dtype=torch.bool))


def test_encoder_depth_follows_the_condition_unless_given():
    """--ground-layers 0 (the default) is 1 layer for a g(z) of <= 16 dims, 2 above; a given depth wins."""
    assert GroundingOptions().ground_layers == 0
    assert [encoder_layers(GroundingOptions(), c) for c in (8, 16, 17, 64)] == [1, 1, 2, 2]
    assert encoder_layers(GroundingOptions(ground_layers=3), 16) == 3
    assert resolve_grounding(GroundingOptions(grounding="mse"), 16) == GroundingOptions(grounding="mse", ground_layers=1)
    assert len(GroundingHead(5, 2, 16, GroundingOptions()).encoder.transformer.layers) == 1
    assert len(GroundingHead(5, 2, 64, GroundingOptions()).encoder.transformer.layers) == 2


def test_encoder_shapes_and_head():
    states, actions, steps, mask = _batch()
    assert _encoder()(states, actions, steps, mask).shape == (3, 8)
    head = GroundingHead(5, 2, 8, GroundingOptions(ground_width=32, ground_layers=1))
    out = head(states, actions, steps, mask)
    assert out.shape == (3, 8) and torch.isfinite(out).all()
    assert sum(p.numel() for p in head.parameters()) > 0
    # timesteps past the embedding table are clamped, not an index error
    assert torch.isfinite(head(states, actions, steps + 10_000, mask)).all()


@pytest.mark.parametrize("train", [True, False])
def test_padding_does_not_influence_output(train):
    enc = _encoder().train(train)
    states, actions, steps, mask = _batch()
    mask[1, 3:] = False  # an episode of 3 steps, left-aligned
    mask[2, 1:] = False  # an episode of 1 step
    with torch.set_grad_enabled(train):
        ref = enc(states, actions, steps, mask)
        s2, a2, t2 = states.clone(), actions.clone(), steps.clone()
        s2[~mask] = 1e3 * torch.randn(int((~mask).sum()), 5)
        a2[~mask] = -7.0
        t2[~mask] = 400
        changed = enc(s2, a2, t2, mask)
        # the same short episode as a window of exactly its length, with no padding at all
        short = enc(states[1:2, :3], actions[1:2, :3], steps[1:2, :3], mask[1:2, :3])
    assert torch.allclose(ref, changed, atol=1e-6, rtol=0)
    assert torch.allclose(ref[1:2], short, atol=1e-5, rtol=0)
    assert not torch.allclose(ref[0], ref[1])  # the valid steps do matter


def test_fully_masked_window_is_finite():
    enc = _encoder()
    states, actions, steps, mask = _batch()
    mask[0] = False
    out = enc(states, actions, steps, mask)
    assert torch.isfinite(out).all()
    out.sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in enc.parameters() if p.grad is not None)
    with torch.no_grad():
        assert torch.isfinite(enc.eval()(states, actions, steps, mask)).all()


# ---- episode index and windows -------------------------------------------------------------------

def _demos() -> tuple[Demos, dict[int, tuple[int, int]]]:
    """3 tasks (suite positions 0, 2, 3 of 4); obs[:, 0] = episode id, obs[:, 1] = step.
    Episodes: task a: lengths 12, 3; task b: 8; task c: 2, 10; task_names[1] has none."""
    names = ["a", "unused", "b", "c"]
    plan = [(0, 12), (0, 3), (2, 8), (3, 2), (3, 10)]
    obs, label, task, ep = [], [], [], []
    for e, (ti, n) in enumerate(plan):
        steps = np.arange(n)
        obs.append(np.stack([np.full(n, e), steps, np.full(n, ti), np.zeros(n)], 1))
        label.append(np.stack([steps / 100.0, np.full(n, e / 10.0)], 1))
        task.append(np.full(n, ti))
        ep.append(np.full(n, 100 + e))
    label_arr = np.concatenate(label).astype(np.float32)
    demos = Demos(obs=np.concatenate(obs).astype(np.float32), label=label_arr, action=label_arr + 5.0,
                  task_index=np.concatenate(task).astype(np.int64), episode_index=np.concatenate(ep).astype(np.int64),
                  task_names=names, success_rate={})
    return demos, {e: p for e, p in enumerate(plan)}


def test_episode_index():
    demos, plan = _demos()
    index = EpisodeIndex.build(demos, ["c", "a", "b"])
    assert index.start.tolist() == [0, 12, 15, 23, 25]
    assert index.length.tolist() == [12, 3, 8, 2, 10]
    assert index.task.tolist() == [1, 1, 2, 0, 0]
    assert index.count.tolist() == [2, 2, 1]
    # the rotation recipe repeats an episode id under another task: still two episodes
    rep = EpisodeIndex.from_arrays(np.array([0, 0, 1, 1]), np.array([7, 7, 7, 7]), [0, 1], ["x", "y"])
    assert rep.start.tolist() == [0, 2] and rep.task.tolist() == [0, 1]


def test_sample_windows():
    demos, plan = _demos()
    tasks = ["c", "a", "b"]
    index = EpisodeIndex.build(demos, tasks)
    rng = np.random.default_rng(0)
    task_ids = np.array([2, 0, 1])
    k, w = 4, 5
    seen_short = False
    for _ in range(30):
        win = sample_windows(index, demos.obs, demos.label, task_ids, k, w, rng)
        assert win.states.shape == (12, w, 4) and win.actions.shape == (12, w, 2)
        assert win.timesteps.shape == (12, w) and win.timesteps.dtype == torch.int64
        assert win.mask.shape == (12, w) and win.mask.dtype == torch.bool
        assert win.states.dtype == torch.float32 and win.actions.dtype == torch.float32
        assert win.owner.tolist() == [0] * k + [1] * k + [2] * k
        for i in range(12):
            m = win.mask[i].numpy()
            s = win.states[i].numpy()
            n = int(m.sum())
            assert m[:n].all() and not m[n:].any()  # valid steps first, padding after
            episode = int(s[0, 0])
            ti, length = plan[episode]
            assert demos.task_names[ti] == tasks[task_ids[win.owner[i]]]  # the window's own task
            assert (s[:n, 0] == episode).all()  # one episode
            assert (np.diff(s[:n, 1]) == 1).all()  # consecutive, in time order
            assert (win.timesteps[i, :n].numpy() == s[:n, 1]).all()  # timestep = step in the episode
            assert np.allclose(win.actions[i, :n].numpy(), s[:n, 1:2] / 100.0 * [1, 0] + [0, episode / 10.0])
            assert n == min(w, length)
            if length < w:
                seen_short = True
                assert s[0, 1] == 0  # a short episode is taken whole, left-aligned
                assert (win.states[i, n:] == 0).all() and (win.actions[i, n:] == 0).all()
                assert (win.timesteps[i, n:] == 0).all()
    assert seen_short
    # a task with no episode is refused in one line
    empty = EpisodeIndex.build(demos, ["a", "unused"])
    with pytest.raises(TenetError, match="no expert episode to ground unused"):
        sample_windows(empty, demos.obs, demos.label, [1], 2, w, rng)


# ---- options -------------------------------------------------------------------------------------

def test_options_flags():
    parser = build_parser(GroundingOptions, "tenet-train", "")
    opts = from_namespace(GroundingOptions, parser.parse_args(
        ["--grounding", "contrastive", "--ground-weight", "0.5", "--temperature", "0.05", "--ground-window", "10",
         "--ground-width", "64", "--ground-layers", "3", "--ground-windows", "2"]))
    assert opts == GroundingOptions("contrastive", 0.5, 0.05, 10, 64, 3, 2)
    assert from_namespace(GroundingOptions, parser.parse_args([])) == GroundingOptions()
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(["--grounding", "cosine"])
    assert exc.value.code == 2


@pytest.mark.parametrize("change, flag", [
    ({"grounding": "cosine"}, "--grounding"),
    ({"ground_window": 0}, "--ground-window"),
    ({"ground_width": -8}, "--ground-width"),
    ({"ground_width": 30}, "--ground-width"),
    ({"ground_layers": -1}, "--ground-layers"),
    ({"ground_layers": 1.5}, "--ground-layers"),
    ({"ground_windows": 0}, "--ground-windows"),
    ({"ground_weight": -0.1}, "--ground-weight"),
    ({"ground_weight": float("nan")}, "--ground-weight"),
    ({"temperature": 0.0}, "--temperature"),
    ({"temperature": float("inf")}, "--temperature"),
    ({"temperature": float("nan")}, "--temperature"),
])
def test_check_grounding_refuses(change, flag):
    with pytest.raises(TenetError) as exc:
        check_grounding(dataclasses.replace(GroundingOptions(), **change))
    message = str(exc.value)
    assert message.startswith(flag) and "\n" not in message


def test_check_grounding_accepts_defaults():
    check_grounding(GroundingOptions())
    check_grounding(GroundingOptions(grounding="mse", ground_weight=0.0))


# ---- a short optimisation ------------------------------------------------------------------------

@pytest.mark.parametrize("variant", ["mse", "contrastive"])
def test_short_optimisation_lowers_loss(variant):
    """3 tasks with distinct trajectories, random text vectors through a tiny linear g."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    n_tasks, episodes, length, obs_dim, act_dim, cond = 3, 2, 30, 4, 2, 8
    obs, label, task, ep = [], [], [], []
    for k in range(n_tasks):
        for e in range(episodes):
            steps = np.arange(length)[:, None]
            obs.append(np.sin(0.2 * (k + 1) * steps + np.arange(obs_dim) + e) + k)
            label.append(np.tanh(np.cos(0.3 * (k + 1) * steps + np.arange(act_dim)) * (k - 1)))
            task.append(np.full(length, k))
            ep.append(np.full(length, k * episodes + e))
    index = EpisodeIndex.from_arrays(np.concatenate(task), np.concatenate(ep), [0, 1, 2], ["t0", "t1", "t2"])
    states, actions = np.concatenate(obs).astype(np.float32), np.concatenate(label).astype(np.float32)
    z = torch.randn(n_tasks, 16)
    z_pos = z + 0.3 * torch.randn(n_tasks, 16)
    g = torch.nn.Linear(16, cond)
    opts = GroundingOptions(grounding=variant, ground_weight=1.0, ground_width=32, ground_layers=1, ground_window=8,
                            ground_windows=2)
    head = GroundingHead(obs_dim, act_dim, cond, opts)
    optim = torch.optim.Adam([*g.parameters(), *head.parameters()], lr=3e-3)
    task_ids = np.arange(n_tasks)
    values, aligned = [], []
    for _ in range(50):
        win = sample_windows(index, states, actions, task_ids, opts.ground_windows, opts.ground_window, rng)
        loss, logs = grounding_loss(opts, g(z), head.encode(win), win.owner, g(z_pos))
        optim.zero_grad()
        loss.backward()
        optim.step()
        values.append(logs[f"ground/{variant}"])
        aligned.append(logs.get("ground/text_traj", values[-1]))
    for series in (values, aligned):  # the total, and (contrastive) its text-trajectory part alone
        first, last = np.mean(series[:5]), np.mean(series[-5:])
        assert last < 0.7 * first, (first, last)


def test_a_short_grounded_run_lowers_both_losses_and_is_recorded(tmp_path, capsys):
    """tenet-train --grounding contrastive on two MT10 tasks: the BC loss and the grounding loss
    both fall over 200 steps; the checkpoint records the variant and tenet-eval prints it."""
    import json

    from tenet.checkpoint import load_checkpoint
    from tenet.cli.evaluate import main as eval_main
    from tenet.cli.train import main as train_main

    out = tmp_path / "g.safetensors"
    with pytest.raises(SystemExit) as code:
        train_main(["--suite", "mt10", "--tasks", "reach-v3,push-v3", "--episodes", "2", "--steps", "201",
                    "--eval-every", "0", "--no-progress", "--workers", "1", "--grounding", "contrastive",
                    "--ground-weight", "0.5", "--out", str(out)])
    assert code.value.code == 0
    ckpt = load_checkpoint(out)
    first, last = ckpt.metrics["history"][0], ckpt.metrics["history"][-1]
    assert last["loss/nll"] < first["loss/nll"] and last["ground/contrastive"] < first["ground/contrastive"]
    assert ckpt.config["train_args"]["grounding"] == "contrastive"
    assert ckpt.config["train_args"]["ground_layers"] == 2  # the default resolved for cond-dim 64, recorded
    assert not any(k.startswith("model.trajectory") for k in ckpt.model.state_dict())  # training only
    capsys.readouterr()
    with pytest.raises(SystemExit):
        eval_main(["--checkpoint", str(out), "--tasks", "reach-v3", "--episodes", "1", "--json", str(tmp_path / "e.json")])
    assert "grounding contrastive (weight 0.5, temperature 0.1)" in capsys.readouterr().err
    assert json.loads((tmp_path / "e.json").read_text())["settings"]["grounding"].startswith("contrastive")


def test_grounding_cost_recipe_times_every_variant():
    """The recipe behind the cost table in docs/results: one block of one step per variant."""
    done = subprocess.run([sys.executable, "-m", "tenet.recipes.grounding_cost", "--suite", "cheetah-vel",
                           "--quantity-dim", "0", "--tasks-per-step", "2", "--batch-per-task", "8", "--block", "1",
                           "--rounds", "1", "--widths", "64", "32"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = [[cell.strip() for cell in line.split("|")[1:-1]] for line in done.stdout.splitlines()
            if line.startswith("| ") and "ms per step" not in line]
    assert [(r[0], r[2]) for r in rows] == [("none", "–"), ("mse", "64"), ("contrastive", "64"), ("mse", "32"),
                                            ("contrastive", "32")]
    assert all(float(r[4]) > 0 for r in rows)
