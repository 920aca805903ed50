"""MPPI expert: noise statistics, planning shaping, episode bookkeeping, and a short tracking run."""

from __future__ import annotations

import numpy as np
import pytest

from tenet.errors import TenetError
from tenet.experts import make_expert
from tenet.experts.mppi import MPPIConfig, MPPIExpert
from tenet.suites import get_suite

SMALL = dict(samples=32, horizon=15, iterations=1)  # ~1 CPU-s for 40 cheetah steps


def _run(target: float, steps: int = 40, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    env = get_suite("cheetah-vel").make_goal_env(target, "train", seed)
    expert = MPPIExpert.for_suite("cheetah-vel", seed=seed, **SMALL)
    obs, _ = env.reset()
    vel, acts = [], []
    for _ in range(steps):
        a = expert.act(obs, env)
        acts.append(a)
        obs, _, _, _, info = env.step(a)
        vel.append(info["x_velocity"])
    return np.array(vel), np.array(acts)


@pytest.mark.parametrize("target", [0.3, 1.0])
def test_short_mppi_run_tracks_the_target(target):
    # From rest the cheetah reaches its gait within ~20 steps (1 s).  Measured with these small
    # settings at 1.0 m/s: mean over the last 15 of 40 steps 0.82-0.90 (seeds 0-2); the gait makes
    # the per-step velocity oscillate by ~0.15 m/s.  A 0.35 m/s band passes those and fails a
    # planner that ignores the target (0.3 vs 1.0 are 0.7 apart) or does not move.
    vel, acts = _run(target)
    assert acts.shape == (40, 6) and np.all(np.abs(acts) <= 1.0)
    assert abs(vel[-15:].mean() - target) < 0.35, vel[-15:].mean()


def test_noise_is_ar1_with_the_configured_std():
    ex = MPPIExpert(MPPIConfig(samples=4000, horizon=12, sigma=0.3, rho=0.6, seed=1))
    eps = ex.noise(3)  # (N, H, nu)
    assert eps.shape == (4000, 12, 3)
    assert eps.std() == pytest.approx(0.3, rel=0.03)  # stationary: every step has std sigma
    assert eps[:, -1].std() == pytest.approx(0.3, rel=0.05)
    lag1 = np.corrcoef(eps[:, 5, 0], eps[:, 6, 0])[0, 1]
    lag3 = np.corrcoef(eps[:, 5, 0], eps[:, 8, 0])[0, 1]
    assert lag1 == pytest.approx(0.6, abs=0.05) and lag3 == pytest.approx(0.6**3, abs=0.05)


def test_planning_penalises_a_flipped_cheetah():
    env = get_suite("cheetah-dir").make_env("dir+1", "train", 0)
    env.reset()
    ex = MPPIExpert.for_suite("cheetah-dir")
    raw = env.unwrapped
    q0 = raw.data.qpos.copy()
    steps = np.arange(1, 6)[:, None] * 0.05 * 2.0  # 2 m/s forward for 5 steps
    upright = np.tile(q0, (5, 1))
    upright[:, 0] += steps[:, 0]
    flipped = upright.copy()
    flipped[:, 2] = 2.5  # pitch 2.5 rad: on its back
    actions = np.zeros((2, 5, 6))
    ret = ex.score(raw, q0, np.stack([upright, flipped]), actions)
    assert ret[0] == pytest.approx(5 * 2.0)  # d * v summed, no control cost
    assert ret[1] == pytest.approx(ret[0] - 5 * 2.0 * (2.5 - 1.0))


def test_planning_counts_every_step_after_an_ant_fall():
    env = get_suite("ant-dir").make_env("dir-000.0deg", "train", 0)
    env.reset()
    ex = MPPIExpert.for_suite("ant-dir")
    raw = env.unwrapped
    q0 = raw.data.qpos.copy()
    q = np.tile(q0, (1, 4, 1))  # standing still: reward 1 (survive) per step
    q[0, 1, 2] = 0.1  # falls at step 1, "recovers" at step 2: still counted as fallen
    ret = ex.score(raw, q0, q, np.zeros((1, 4, 8)))
    assert ret[0] == pytest.approx(1.0 - 3 * 5.0)


def test_plan_resets_at_a_new_episode_and_runs_are_deterministic():
    _, a1 = _run(1.0, steps=3, seed=4)
    _, a2 = _run(1.0, steps=3, seed=4)
    np.testing.assert_array_equal(a1, a2)
    env = get_suite("cheetah-vel").make_env("vel-1.2", "train", 0)
    ex = MPPIExpert.for_suite("cheetah-vel", **SMALL)
    obs, _ = env.reset()
    for _ in range(3):
        obs, *_ = env.step(ex.act(obs, env))
    assert np.abs(ex.plan).sum() > 0
    obs, _ = env.reset()
    ex._bind(env.unwrapped)  # what act() does first
    assert np.abs(ex.plan).sum() == 0


def test_bad_settings_are_one_line_errors():
    with pytest.raises(TenetError, match="no MPPI settings"):
        MPPIExpert.for_suite("mt10")
    with pytest.raises(TenetError, match="rho"):
        MPPIExpert(MPPIConfig(rho=1.0))
    with pytest.raises(TenetError, match="samples"):
        MPPIExpert(MPPIConfig(samples=1))


def test_suite_expert_is_mppi_with_suite_settings():
    assert isinstance(make_expert(get_suite("ant-dir"), "dir-043.2deg"), MPPIExpert)
    assert make_expert(get_suite("cheetah-dir"), "dir-1").config.samples == 96


def test_fewer_iterations_once_the_warm_start_is_good(monkeypatch):
    from tenet.experts import mppi

    calls = []
    real = mppi.rollout.rollout

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(mppi.rollout, "rollout", counting)
    env = get_suite("cheetah-vel").make_env("vel-1.2", "train", 0)
    ex = MPPIExpert.for_suite("cheetah-vel", samples=8, horizon=4, iterations=3, warm_iterations=1, cold_steps=2)
    obs, _ = env.reset()
    per_step = []
    for _ in range(4):
        before = len(calls)
        obs, *_ = env.step(ex.act(obs, env))
        per_step.append(len(calls) - before)
    assert per_step == [3, 3, 1, 1]
    env.reset()  # a new episode starts cold again
    before = len(calls)
    ex.act(obs, env)
    assert len(calls) - before == 3


def test_coarser_planning_model_leaves_the_env_exact():
    env = get_suite("ant-dir").make_env("dir-000.0deg", "train", 0)
    obs, _ = env.reset()
    raw = env.unwrapped
    ex = MPPIExpert.for_suite("ant-dir", samples=4, horizon=3, plan_substeps=2, plan_integrator="euler")
    a = ex.act(obs, env)
    assert a.shape == (8,) and np.all(np.abs(a) <= 1.0)
    assert ex._model is not raw.model and ex._fs == 2
    assert ex._model.opt.timestep == pytest.approx(raw.dt / 2)  # a plan still spans H * 0.05 s
    assert ex._model.opt.integrator == 0 and raw.model.opt.integrator == 1  # Euler plans, RK4 runs
    assert raw.model.opt.timestep == 0.01 and ex._states.shape[1] == 3 * 2
    same = MPPIExpert.for_suite("cheetah-vel", samples=4, horizon=3)
    cheetah = get_suite("cheetah-vel").make_env("vel-1.2", "train", 0)
    o, _ = cheetah.reset()
    same.act(o, cheetah)
    assert same._model is cheetah.unwrapped.model  # defaults: the env's own model, no copy
    with pytest.raises(TenetError, match="plan_integrator"):
        MPPIExpert(MPPIConfig(plan_integrator="verlet"))
    with pytest.raises(TenetError, match="warm_iterations"):
        MPPIExpert(MPPIConfig(warm_iterations=-1))


def test_benchmark_command_reports_cost_and_quality(capsys):
    from tenet.cli.mppi import _main

    assert _main(["--suite", "cheetah-vel", "--goal", "1.0", "--steps", "3", "--set", "samples=8",
                  "--set", "horizon=4", "--set", "sigma=0.3"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("cheetah-vel goal 1 {'samples': 8, 'horizon': 4, 'sigma': 0.3}: ") and "3 steps" in out
    with pytest.raises(TenetError, match="unknown MPPI setting"):
        _main(["--suite", "ant-dir", "--goal", "0", "--set", "temperature=3"])


def test_held_out_quality_command(tmp_path, capsys):
    import json

    from tenet.cli.mppi import _main

    out = tmp_path / "q.json"
    assert _main(["--suite", "cheetah-dir", "--held-out", "1", "--steps", "3", "--set", "samples=4",
                  "--set", "horizon=2", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "cheetah-dir dir+1: return" in text and "held-out mean return" in text
    table = json.loads(out.read_text())
    assert sorted(table["per_task"]) == ["dir+1", "dir-1"] and table["episodes"] == 1
    with pytest.raises(TenetError, match="either --goal"):
        _main(["--suite", "cheetah-dir"])


def test_smooth_penalty_charges_action_changes_only():
    env = get_suite("cheetah-vel").make_goal_env(1.0, "train", 0)
    env.reset()
    raw = env.unwrapped
    qpos0 = raw.data.qpos.copy()
    qpos = np.broadcast_to(qpos0, (2, 5, qpos0.size)).copy()  # same states for both samples
    smooth = np.full((1, 5, 6), 0.5)
    jitter = np.where(np.arange(5)[None, :, None] % 2 == 0, 0.5, -0.5) * np.ones((1, 5, 6))
    actions = np.concatenate([smooth, jitter])
    plain, charged = MPPIExpert(MPPIConfig(samples=2)), MPPIExpert(MPPIConfig(samples=2, smooth_penalty=0.1))
    for ex in (plain, charged):
        ex._bind(raw)  # a new episode: last executed action = 0
    r0, r1 = plain.score(raw, qpos0, qpos, actions), charged.score(raw, qpos0, qpos, actions)
    # from the last action 0: the smooth one changes once by 0.5, the jittery one by 0.5 then 4 x 1.0
    np.testing.assert_allclose(r0 - r1, [0.1 * 6 * 0.25, 0.1 * 6 * (0.25 + 4 * 1.0)], rtol=1e-12)


def _feedback_prior(obs: np.ndarray) -> np.ndarray:
    """A state-dependent prior (so its rollout is closed-loop), deterministic."""
    return np.tanh(0.5 * obs[2:8] - 0.3 * obs[11:17])


def test_prior_plan_is_the_policy_rolled_out_in_the_real_dynamics():
    env = get_suite("cheetah-vel").make_env("vel-1.2", "train", 3)
    obs, _ = env.reset()
    ex = MPPIExpert.for_suite("cheetah-vel", prior=_feedback_prior, samples=4, horizon=6)
    ex._bind(env.unwrapped)
    import mujoco

    mujoco.mj_getState(env.unwrapped.model, env.unwrapped.data, ex._s0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    plan = ex.prior_plan(env.unwrapped, obs)
    o = obs
    for h in range(6):  # the env stepped by the same policy: same actions, so the same observations
        a = _feedback_prior(o)
        np.testing.assert_allclose(plan[h], a, atol=1e-9)
        o, *_ = env.step(a)


def test_guided_label_is_the_prior_plus_the_planner_improvement():
    env = get_suite("cheetah-vel").make_env("vel-1.2", "train", 0)
    obs, _ = env.reset()
    quiet = MPPIExpert.for_suite("cheetah-vel", prior=_feedback_prior, samples=8, horizon=5, sigma=1e-9)
    np.testing.assert_allclose(quiet.act(obs, env), _feedback_prior(obs), atol=1e-6)  # nothing to improve
    # No plan memory: after other states, the same state gives the same label again.
    guided = MPPIExpert.for_suite("cheetah-vel", prior=_feedback_prior, samples=16, horizon=5, seed=1)
    first = guided.act(obs, env)
    assert not np.allclose(first, _feedback_prior(obs), atol=1e-3)  # the planner did move it
    for _ in range(3):
        obs2, *_ = env.step(first)
        guided.act(obs2, env)
    env.reset()
    guided.rng = np.random.default_rng(1)
    np.testing.assert_allclose(guided.act(obs, env), first, atol=1e-12)
    with pytest.raises(TenetError, match="prior_iterations"):
        MPPIExpert(MPPIConfig(prior_iterations=0))
