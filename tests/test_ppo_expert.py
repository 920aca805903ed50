"""The goal-conditioned PPO experts (Ant-Dir's heading frame, Cheetah-Vel's and Cheetah-Dir's goal input): the file
format, the symmetry, the trainer's entry point, collection with them, and the shipped expert's quality.

Training runs a few hundred steps (the point is the entry point and the file, not the return); the
shipped expert is checked on one real 200-step episode.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from tenet.data import collect, naming, store
from tenet.errors import TenetError
from tenet.experts import expert_tag, make_expert
from tenet.experts.ppo import PPOExpert, load_expert, resolve_ppo_expert, save_expert, shipped_expert_path
from tenet.experts.ppo_train import GoalFrameEnvs, PPOConfig, train_ppo
from tenet.suites import get_suite
from tenet.suites.locomotion.symmetry import rotate_ant_observations


def random_expert(path, seed: int = 0, hidden: int = 16, suite: str = "ant-dir"):
    """Ant-Dir: a heading-frame file as written before frames existed (no "frame" key);
    Cheetah-Vel: a goal-input file (observation + target speed)."""
    rng = np.random.default_rng(seed)
    n_in, n_out, config = (27, 8, {"suite": suite}) if suite == "ant-dir" else (21, 6, {"suite": suite, "frame": "goal-input"})
    shapes = [(hidden, n_in), (hidden,), (hidden, hidden), (hidden,), (n_out, hidden), (n_out,)]
    weights = [rng.normal(0.0, 0.5, s) for s in shapes]
    save_expert(path, weights, rng.normal(0.0, 0.1, n_in), rng.uniform(0.5, 2.0, n_in), config)
    return path


def ant_states(n: int, seed: int = 0) -> np.ndarray:
    """Real ant observations after a random walk-off (not just the upright start)."""
    env = get_suite("ant-dir").make_env("dir-000.0deg", "train", 0)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset()
    out = []
    for _ in range(n):
        obs, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 8).astype(np.float32))
        out.append(obs)
        if term or trunc:
            obs, _ = env.reset()
    return np.asarray(out)


def test_expert_file_round_trips_and_is_heading_equivariant(tmp_path):
    policy = load_expert(random_expert(tmp_path / "e.safetensors"))
    assert policy.weights[0].shape == (16, 27) and len(policy.sha256) == 64
    obs = ant_states(30)
    east = PPOExpert(policy, 0.0)
    base = np.stack([east.act(o) for o in obs])
    assert base.shape == (30, 8) and np.all(np.abs(base) <= 1.0) and base.std() > 0.05
    for deg in (37.0, 190.0, 301.5):
        turned = PPOExpert(policy, deg)
        rotated = rotate_ant_observations(obs, math.radians(deg))
        np.testing.assert_allclose(np.stack([turned.act(o) for o in rotated]), base, atol=1e-5)
    # ... and a heading is not ignored: the same state asks for different actions per heading
    assert np.abs(PPOExpert(policy, 90.0).act(obs[5]) - base[5]).max() > 1e-3


def test_goal_input_expert_reads_the_target_speed(tmp_path):
    """Cheetah-Vel: the target speed is the actor's last input; another speed, another action."""
    suite = get_suite("cheetah-vel")
    path = random_expert(tmp_path / "cv.safetensors", suite="cheetah-vel")
    policy = load_expert(path)
    assert policy.frame == "goal-input" and policy.weights[0].shape == (16, suite.obs_dim + 1)
    env = suite.make_env(suite.train_tasks[0], "train", 0)
    obs, _ = env.reset()
    slow, fast = PPOExpert(policy, 0.5), PPOExpert(policy, 2.5)
    np.testing.assert_allclose(slow.act(obs), policy(np.append(obs, 0.5)[None])[0], atol=1e-6)
    assert np.abs(slow.act(obs) - fast.act(obs)).max() > 1e-3
    assert isinstance(make_expert(suite, suite.train_tasks[0], str(path)), PPOExpert)


def test_an_expert_file_for_another_suite_is_refused(tmp_path):
    ant, cheetah = random_expert(tmp_path / "a.safetensors"), random_expert(tmp_path / "c.safetensors", suite="cheetah-vel")
    with pytest.raises(TenetError, match="for ant-dir, not cheetah-vel"):
        expert_tag(get_suite("cheetah-vel"), str(ant))
    with pytest.raises(TenetError, match="for cheetah-vel, not ant-dir"):
        expert_tag(get_suite("ant-dir"), str(cheetah))
    unnamed = tmp_path / "u.safetensors"  # no suite recorded: the input size still has to fit
    policy = load_expert(ant)
    save_expert(unnamed, list(policy.weights), policy.obs_mean, policy.obs_var, {"frame": "goal-input"})
    with pytest.raises(TenetError, match="takes 27 inputs"):
        expert_tag(get_suite("cheetah-vel"), str(unnamed))


def test_load_expert_refuses_what_is_not_an_expert(tmp_path, random_ckpt):
    with pytest.raises(TenetError, match="does not exist"):
        load_expert(tmp_path / "missing.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x00" * 64)
    with pytest.raises(TenetError, match="not a TeNet PPO expert"):
        load_expert(junk)
    with pytest.raises(TenetError, match="not a TeNet PPO expert"):
        load_expert(random_ckpt)  # a TeNet checkpoint is safetensors too, but not an expert
    with pytest.raises(TenetError, match="not a file"):
        resolve_ppo_expert("ant-dir", str(tmp_path / "nope.safetensors"))


def test_train_ppo_returns_the_expert_layout_and_refuses_other_suites():
    """A tiny run: weights come back in the expert layout and the episodes are counted."""
    suite = get_suite("ant-dir")
    weights, obs_rms, summary = train_ppo(suite, PPOConfig(total_steps=256, envs=2, rollout_steps=64, epochs=1,
                                                           minibatches=2, hidden=8), progress=False)
    assert [w.shape for w in weights] == [(8, 27), (8,), (8, 8), (8,), (8, 8), (8,)]
    assert summary["steps"] == 256 and obs_rms.mean.shape == (27,) and np.all(obs_rms.var > 0)
    with pytest.raises(TenetError, match="locomotion suites"):
        train_ppo(get_suite("mt10"), PPOConfig(total_steps=128, envs=1, rollout_steps=128), progress=False)
    cheetah = get_suite("cheetah-vel")  # goal input: one more input column, the target speed
    weights, obs_rms, _ = train_ppo(cheetah, PPOConfig(total_steps=128, envs=2, rollout_steps=64, epochs=1,
                                                       minibatches=2, hidden=8), progress=False)
    assert weights[0].shape == (8, cheetah.obs_dim + 1) and weights[-1].shape == (cheetah.act_dim,)
    speeds = obs_rms.mean[-1]
    assert 0.075 <= speeds <= 3.0  # the sampled targets lie in the suite's range


def test_cheetah_dir_ppo_trains_on_its_two_directions_only():
    """Cheetah-Dir's goal input is the direction: every training episode runs forward or
    backward (there is no goal between them), both appear, and the actor takes obs + 1 inputs."""
    suite = get_suite("cheetah-dir")
    rng = np.random.default_rng(0)
    drawn = {suite.sample_training_goal(rng) for _ in range(64)}
    assert drawn == {1.0, -1.0}
    envs = GoalFrameEnvs(suite, 3, np.random.default_rng(1), 5)
    obs = envs.reset()
    assert obs.shape == (3, suite.obs_dim + 1) and set(obs[:, -1]) <= {1.0, -1.0}
    assert [env.direction for env in envs.envs] == [int(g) for g in obs[:, -1]]
    weights, _, summary = train_ppo(suite, PPOConfig(total_steps=128, envs=2, rollout_steps=64, epochs=1,
                                                     minibatches=2, hidden=8), progress=False)
    assert weights[0].shape == (8, suite.obs_dim + 1) and summary["steps"] == 128

def test_trainer_entry_point_writes_a_loadable_expert(tmp_path):
    out = tmp_path / "expert.safetensors"
    cmd = [sys.executable, "-m", "tenet.cli.ppo", "--steps", "256", "--envs", "2", "--rollout-steps", "64",
           "--out", str(out), "--no-progress"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "wrote" in done.stdout and "held-out tasks" in done.stdout
    policy = load_expert(out)
    assert policy.config["suite"] == "ant-dir" and policy.config["ppo"]["total_steps"] == 256
    scored = subprocess.run([sys.executable, "-m", "tenet.cli.ppo", "--evaluate", str(out), "--episodes", "1"],
                            capture_output=True, text=True, timeout=300)
    assert scored.returncode == 0, scored.stderr[-2000:]
    assert "training tasks (45): mean return" in scored.stdout and "held-out tasks (5)" in scored.stdout
    assert "heading_abs_error" in scored.stdout
    for argv, message in ((["--steps", "10", "--out", str(tmp_path / "x")], "--steps must be at least"),
                          (["--out", str(tmp_path / "no" / "x.safetensors")], "does not exist"),
                          ([], "--out is required")):
        bad = subprocess.run([sys.executable, "-m", "tenet.cli.ppo", *argv], capture_output=True, text=True,
                             timeout=120)
        assert bad.returncode == 2 and message in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "x").exists()


def test_collection_with_a_ppo_expert_is_tagged_and_labelled_by_it(tmp_path, monkeypatch):
    monkeypatch.setenv("TENET_CACHE", str(tmp_path / "cache"))
    suite = get_suite("ant-dir")
    monkeypatch.setattr(suite, "max_steps", 12)
    first, second = random_expert(tmp_path / "a.safetensors", 0), random_expert(tmp_path / "b.safetensors", 1)
    task = "dir-122.4deg" if "dir-122.4deg" in suite.train_tasks else suite.train_tasks[3]
    did = collect.collect(suite, 1, 0.0, 0, tasks=[task], progress=False, expert=str(first))
    tag = "xppo" + load_expert(first).sha256[:10]
    assert f"-{tag}-" in did
    demos = store.read_dataset(did, suite)
    expert = PPOExpert(load_expert(first), suite.goal(task))
    np.testing.assert_allclose(demos.label, np.stack([expert.act(o) for o in demos.obs]), atol=1e-6)
    minari = store.use_local_minari()
    metadata = minari.load_dataset(did).storage.metadata
    assert metadata["algorithm_name"] == tag[1:] and json.loads(metadata["description"])["expert"] == tag[1:]
    assert collect.collect(suite, 1, 0.0, 0, tasks=[task], progress=False, expert=str(second)) != did
    assert "-x" not in naming.dataset_id(suite, 1, 0.0, 0, [task])  # MPPI datasets keep their names


def test_an_expert_the_suite_lacks_is_refused_up_front(tmp_path):
    ant = random_expert(tmp_path / "a.safetensors")
    with pytest.raises(TenetError, match="for ant-dir, not cheetah-dir"):
        expert_tag(get_suite("cheetah-dir"), str(ant))
    with pytest.raises(TenetError, match="only the metaworld-scripted expert"):
        expert_tag(get_suite("mt10"), "ppo")
    assert expert_tag(get_suite("ant-dir"), "") == expert_tag(get_suite("ant-dir"), "mppi") == ""
    for argv in (["tenet-collect", "--suite", "cheetah-dir", "--expert", str(ant)],
                 ["tenet-train", "--suite", "mt10", "--expert", "ppo", "--out", str(tmp_path / "m.safetensors")]):
        done = subprocess.run(argv, capture_output=True, text=True, timeout=120)
        assert done.returncode == 2 and done.stderr.count("\n") == 1 and "expert" in done.stderr
    assert not (tmp_path / "m.safetensors").exists()


def test_shipped_expert_walks_where_it_is_told():
    """Five training headings, one real episode each: it stays up, moves along each heading and
    averages above the Ant-Dir target (measured 486; some headings are weaker, README says which)."""
    path = shipped_expert_path("ant-dir")
    if not path.is_file():
        pytest.skip("the shipped PPO expert is not in this install")
    suite = get_suite("ant-dir")
    policy = load_expert(path)
    returns = []
    for task in suite.train_tasks[::9]:
        expert = PPOExpert(policy, suite.goal(task))
        env = suite.make_env(task, "test", 0)
        obs, _ = env.reset()
        total, done, steps, start = 0.0, False, 0, None
        while not done:
            obs, reward, term, trunc, info = env.step(expert.act(obs))
            start = start or (info["x_position"], info["y_position"])
            total, done, steps = total + reward, term or trunc, steps + 1
        heading = math.radians(suite.goal(task))
        progress = ((info["x_position"] - start[0]) * math.cos(heading)
                    + (info["y_position"] - start[1]) * math.sin(heading))
        assert steps == 200, f"the shipped expert fell at {task}"
        assert progress > 5.0, f"at {task} it moved only {progress:.2f} m along the heading in 10 s"
        returns.append(total)
    assert np.mean(returns) > 400.0, returns


def test_shipped_cheetah_expert_runs_at_the_speed_it_is_told():
    """Three training speeds, one real episode each: the mean forward speed over the last 20
    steps (tenet-eval's measure) is within 0.15 m/s of the target (measured 0.080 mean over
    the 35 training targets, the worst near 3 m/s)."""
    path = shipped_expert_path("cheetah-vel")
    if not path.is_file():
        pytest.skip("the shipped Cheetah-Vel PPO expert is not in this install")
    suite = get_suite("cheetah-vel")
    policy = load_expert(path)
    for task in ("vel-0.3", "vel-1.5", "vel-2.475"):
        expert = PPOExpert(policy, suite.goal(task))
        env = suite.make_env(task, "test", 0)
        obs, _ = env.reset()
        speeds, done = [], False
        while not done:
            obs, _, term, trunc, info = env.step(expert.act(obs))
            speeds.append(info["x_velocity"])
            done = term or trunc
        assert len(speeds) == 200 and abs(np.mean(speeds[-20:]) - suite.goal(task)) < 0.15, (task, np.mean(speeds[-20:]))
