"""MPPI expert for the locomotion suites: plans with the true simulator, batched in C.

No expert data can be downloaded here and goal-conditioned RL costs hours of CPU, so the expert
is a sampling planner that uses the env's own MuJoCo model.  Each control step:

1. copy the env's full physics state (`mj_getState(..., mjSTATE_FULLPHYSICS)`);
2. sample N action sequences of H control steps around the current plan, with AR(1) noise in
   time (eps_h = rho eps_{h-1} + sqrt(1 - rho^2) w_h, times sigma) so the samples are smooth gaits
   rather than white jitter; sample 0 is the plan itself;
3. roll them all out in one `mujoco.rollout.rollout` call (C, one thread, frame_skip physics steps
   per control step), score each with the task reward (`env.unwrapped.task_reward`, the env's own
   formula minus the tiny ant contact cost) plus planning-only shaping: a penalty on cheetah pitch
   beyond `max_pitch` (a flipped cheetah can still "run" on its back) and, for the ant, a fixed
   penalty on every step after the torso leaves the healthy band or tips over (the real episode
   would have terminated);
4. re-weight: w = softmax(beta (R - max R) / std R), plan = sum w A; repeat `iterations` times;
5. execute plan[0] (clipped to [-1, 1]) and shift the plan by one step (warm start).

The plan is reset whenever the env's MuJoCo time goes back to 0 (a new episode) or the env object
changes, so one expert serves consecutive episodes.

Policy-guided (`prior=` an obs -> action callable, tenet/recipes/guided.py): step 2 starts instead from the
prior's own closed-loop rollout in the planning model (`prior_plan`), with `prior_iterations`
rounds and no warm start.  The warm-started plan carries the past steps' random draws, so the
plain expert's action is a noisy function of the state (on Cheetah-Dir the state explains ~18% of
its variance, docs/notes/2026-12-cheetah.md); the guided label is a function of the state.

Settings per suite are the measured ones of DESIGN.md §4 (cost and quality per setting:
docs/notes/2026-12-mppi.md).  The cost is all in `rollout` (N x H x frame_skip x iterations
physics steps per control step).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout

from tenet.errors import TenetError
from tenet.suites import get_suite
from tenet.suites.locomotion.envs import ANT_HEALTHY_Z as _ANT_HEALTHY_Z

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS  # [time, qpos, qvel, act, plugin]
INTEGRATORS = {"euler": mujoco.mjtIntegrator.mjINT_EULER, "rk4": mujoco.mjtIntegrator.mjINT_RK4,
               "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}


@dataclass(frozen=True)
class MPPIConfig:
    samples: int = 64  # N sampled sequences per iteration
    horizon: int = 20  # H control steps (1 s of simulated time at dt = 0.05)
    iterations: int = 2  # re-sampling rounds per control step ...
    warm_iterations: int = 0  # ... and after the first `cold_steps` steps of an episode (0 = same)
    cold_steps: int = 25  # steps from rest during which the plan is still poor (the start-up gait)
    sigma: float = 0.35  # noise std in action units (actions live in [-1, 1])
    rho: float = 0.6  # AR(1) correlation between consecutive control steps
    beta: float = 5.0  # inverse temperature, in units of the batch's return std
    max_pitch: float = 1.0  # cheetah: |rooty| beyond this (rad) is penalised ...
    flip_penalty: float = 2.0  # ... by this much per step per radian
    min_up_z: float = 0.3  # ant: torso z-axis . world up below this counts as fallen
    fall_penalty: float = 5.0  # ant: reward of every step after a fall
    plan_substeps: int = 0  # physics steps per control step in the planner (0 = the env's frame_skip);
    # the planning model's timestep becomes dt / plan_substeps, so a plan still spans H * dt seconds
    plan_integrator: str = ""  # planner's integrator: "" = the env's, or euler / implicitfast / rk4
    smooth_penalty: float = 0.0  # planning-only cost per step on ||a_h - a_(h-1)||^2 (smoother, clonable
    # actions: a sampling planner's best sequences are otherwise close to bang-bang)
    prior_iterations: int = 1  # iterations per control step when guided by a policy prior
    seed: int = 0


# DESIGN.md §4: Cheetah-Vel N=64 H=20 x2 tracks within 0.1 m/s; Cheetah-Dir needs more samples
# (N=96) for ~1000-1370 returns; Ant-Dir N=32 H=12.  All three use 2 iterations only while the plan
# is cold (the first 25 steps from rest) and 1 afterwards: ~45% less CPU (measurements in the
# module docstring).  Ant-Dir plans with N=24 and 4 RK4 substeps per control step instead of 5:
# 7.0 CPU-s per episode instead of 11.5, mean return 627 vs 665 over four directions (idle, below).
# Rejected as too lossy (Dec 2026): Euler / implicitfast planning for the RK4 ant (4x cheaper,
# 308-458 or falls), 2-3 planning substeps (falls), H=15 cheetah / H=10 ant, cold_steps=0 with
# N=24 (2 of 4 fell).
SUITE_CONFIGS = {
    "cheetah-vel": MPPIConfig(warm_iterations=1),
    "cheetah-dir": MPPIConfig(samples=96, warm_iterations=1),
    "ant-dir": MPPIConfig(samples=24, horizon=12, warm_iterations=1, plan_substeps=4),
}


class MPPIExpert:
    """`act(obs, env)` -> planned action in [-1, 1], float64 (act_dim,); reads env's MuJoCo state."""

    def __init__(self, config: MPPIConfig = MPPIConfig(), prior: Callable[[np.ndarray], np.ndarray] | None = None):
        if config.samples < 2 or config.horizon < 1 or config.iterations < 1:
            raise TenetError("MPPI needs samples >= 2, horizon >= 1 and iterations >= 1")
        if not 0.0 <= config.rho < 1.0:
            raise TenetError(f"MPPI rho must be in [0, 1) (got {config.rho})")
        if config.prior_iterations < 1:
            raise TenetError("MPPI prior_iterations must be >= 1")
        if config.warm_iterations < 0 or config.cold_steps < 0:
            raise TenetError("MPPI warm_iterations and cold_steps must be >= 0")
        if config.plan_substeps < 0 or (config.plan_integrator and config.plan_integrator not in INTEGRATORS):
            raise TenetError(f"MPPI plan_substeps must be >= 0 and plan_integrator one of "
                             f"{', '.join(INTEGRATORS)} (got {config.plan_substeps}, {config.plan_integrator!r})")
        self.config = config
        self.prior = prior  # obs (obs_dim,) -> action: the nominal plan is its rollout (no plan memory)
        self.rng = np.random.default_rng(config.seed)
        self._env_id: int | None = None
        self._last_time = -1.0
        self.plan: np.ndarray | None = None  # (H, nu)
        self.steps = 0  # control steps planned in this episode

    @classmethod
    def for_suite(cls, suite_name: str, prior: Callable[[np.ndarray], np.ndarray] | None = None,
                  **overrides: Any) -> "MPPIExpert":
        """The expert with a suite's default settings, optionally overridden field by field."""
        try:
            config = SUITE_CONFIGS[suite_name]
        except KeyError:
            raise TenetError(f"no MPPI settings for suite {suite_name!r}") from None
        return cls(replace(config, **overrides), prior=prior)

    # -- episode bookkeeping ----------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the warm-start plan (called automatically at each new episode)."""
        self.plan = None

    def _bind(self, raw: Any) -> None:
        """(Re)allocate buffers for this env's model; detect a new episode."""
        m, d = raw.model, raw.data
        new_env = id(raw) != self._env_id
        if new_env:
            self._env_id = id(raw)
            self._model = self.planning_model(m, int(raw.frame_skip))
            self._data = [mujoco.MjData(self._model)]  # one MjData = rollouts on the calling thread
            self._scratch = mujoco.MjData(self._model)  # the prior's rollout
            self._fs = self.config.plan_substeps or int(raw.frame_skip)
            self._nstate = mujoco.mj_stateSize(m, STATE_SPEC)
            self._s0 = np.zeros(self._nstate)
            c = self.config
            self._states = np.zeros((c.samples, c.horizon * self._fs, self._nstate))
        if new_env or d.time < self._last_time or d.time == 0.0 or self.plan is None:
            self.plan = np.zeros((self.config.horizon, m.nu))
            self._last_action = np.zeros(m.nu)
            self.steps = 0
        self._last_time = float(d.time)

    def planning_model(self, m: Any, frame_skip: int) -> Any:
        """The env's model, or a copy with fewer, longer physics steps / another integrator.

        Closed-loop replanning every control step corrects a coarser planning model, and the cost
        is proportional to the physics steps simulated (measured: Ant-Dir's RK4 is 4 force
        evaluations per step).  The env itself always runs the exact model.
        """
        c = self.config
        if (c.plan_substeps in (0, frame_skip)) and not c.plan_integrator:
            return m
        pm = copy.copy(m)
        if c.plan_substeps:
            pm.opt.timestep = m.opt.timestep * frame_skip / c.plan_substeps
        if c.plan_integrator:
            pm.opt.integrator = INTEGRATORS[c.plan_integrator]
        return pm

    # -- planning ---------------------------------------------------------------------------------
    def noise(self, nu: int) -> np.ndarray:
        """AR(1)-correlated Gaussian noise, (N, H, nu), stationary std sigma."""
        c = self.config
        w = self.rng.standard_normal((c.samples, c.horizon, nu))
        eps = np.empty_like(w)
        eps[:, 0] = w[:, 0]
        k = np.sqrt(1.0 - c.rho**2)
        for h in range(1, c.horizon):
            eps[:, h] = c.rho * eps[:, h - 1] + k * w[:, h]
        return c.sigma * eps

    def score(self, raw: Any, qpos0: np.ndarray, qpos: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Planning return of each sample: task reward + shaping; qpos (N, H, nq) after each step."""
        c = self.config
        prev = np.concatenate([np.broadcast_to(qpos0, (qpos.shape[0], 1, qpos.shape[2])), qpos[:, :-1]], 1)
        r = raw.task_reward(raw.velocity(prev, qpos), actions)  # (N, H)
        if raw.kind == "cheetah":
            r = r - c.flip_penalty * np.maximum(np.abs(qpos[..., 2]) - c.max_pitch, 0.0)
        elif raw.kind == "ant":
            z = qpos[..., 2]
            quat = qpos[..., 3:7]  # (w, x, y, z)
            up_z = 1.0 - 2.0 * (quat[..., 1] ** 2 + quat[..., 2] ** 2)  # torso z-axis . world up
            lo, hi = _ANT_HEALTHY_Z
            bad = np.cumsum((z < lo) | (z > hi) | (up_z < c.min_up_z), axis=1) > 0
            r = np.where(bad, -c.fall_penalty, r)
        else:
            raise TenetError(f"MPPI does not know env kind {raw.kind!r}")
        if c.smooth_penalty > 0.0:
            prev_a = np.concatenate([np.broadcast_to(self._last_action, (actions.shape[0], 1, actions.shape[2])),
                                     actions[:, :-1]], 1)
            r = r - c.smooth_penalty * np.sum((actions - prev_a) ** 2, axis=2)
        return r.sum(axis=1)

    def act(self, obs: np.ndarray, env: Any) -> np.ndarray:
        raw = env.unwrapped
        self._bind(raw)
        c, m, fs = self.config, self._model, self._fs
        mujoco.mj_getState(raw.model, raw.data, self._s0, STATE_SPEC)
        qacc_warm = raw.data.qacc_warmstart.copy()[None]
        qpos0 = raw.data.qpos.copy()
        q = slice(1, 1 + m.nq)  # qpos inside a FULLPHYSICS state (after time)
        warm = self.steps >= c.cold_steps and c.warm_iterations > 0
        iterations = c.warm_iterations if warm else c.iterations
        if self.prior is not None:
            self.plan = self.prior_plan(raw, obs)
            iterations = c.prior_iterations
        for _ in range(iterations):
            actions = np.clip(self.plan[None] + self.noise(m.nu), -1.0, 1.0)  # (N, H, nu)
            actions[0] = self.plan
            ctrl = np.repeat(actions, fs, axis=1)  # (N, H * fs, nu): zero-order hold
            rollout.rollout(m, self._data, self._s0[None], ctrl, initial_warmstart=qacc_warm,
                            state=self._states)
            qpos = self._states[:, fs - 1::fs, q]  # (N, H, nq) after each control step
            ret = self.score(raw, qpos0, qpos, actions)
            z = c.beta * (ret - ret.max()) / (ret.std() + 1e-8)
            w = np.exp(z)
            w /= w.sum()
            self.plan = np.tensordot(w, actions, axes=1)  # (H, nu)
        action = np.clip(self.plan[0], -1.0, 1.0).copy()
        self._last_action = action
        self.plan = np.concatenate([self.plan[1:], self.plan[-1:]], axis=0)  # warm start
        self.steps += 1
        return action

    def prior_plan(self, raw: Any, obs: np.ndarray) -> np.ndarray:
        """The prior policy rolled out closed-loop for H steps in the planning model, from now.

        Why: a sampling planner's warm-started plan carries its past random draws, so its action is
        a noisy function of the state that an MLP cannot fit (Cheetah-Dir: the state explains ~18%
        of the label variance).  Starting every step from the policy's own rollout makes the label
        a function of the state: the policy's action plus the planner's improvement on it.
        """
        c, m, d = self.config, self._model, self._scratch
        mujoco.mj_setState(m, d, self._s0, STATE_SPEC)
        d.qacc_warmstart[:] = raw.data.qacc_warmstart
        plan = np.empty((c.horizon, m.nu))
        o = np.asarray(obs, np.float64)
        for h in range(c.horizon):
            plan[h] = np.clip(self.prior(o), -1.0, 1.0)
            d.ctrl[:] = plan[h]
            for _ in range(self._fs):
                mujoco.mj_step(m, d)
            o = raw.observation(d)
        return plan



def run_expert_episode(env: Any, expert: MPPIExpert, steps: int) -> dict[str, float]:
    """One noise-free expert episode on one core: CPU seconds, return, achieved velocity (last 20)."""
    obs, _ = env.reset()
    total, velocities, t, terminated, actions = 0.0, [], 0, False, []
    started = time.process_time()
    for t in range(1, steps + 1):
        actions.append(expert.act(obs, env))
        obs, reward, terminated, truncated, info = env.step(actions[-1])
        total += reward
        velocities.append(info.get("x_velocity", 0.0))
        if terminated or truncated:
            break
    return {"cpu_seconds": time.process_time() - started, "steps": t, "return": total,
            "fell": bool(terminated), "achieved_velocity": float(np.mean(velocities[-20:])),
            "action_jitter": float(np.abs(np.diff(np.array(actions), axis=0)).mean()) if t > 1 else 0.0}


def benchmark(suite_name: str, goal: float, steps: int = 200, variation: int = 0,
              **overrides: Any) -> dict[str, float]:
    """One expert episode at any goal (train variation `variation`)."""
    suite = get_suite(suite_name)
    env = suite.make_goal_env(goal, "train", variation)
    return run_expert_episode(env, MPPIExpert.for_suite(suite_name, **overrides), min(steps, suite.max_steps))


def held_out_quality(suite_name: str, episodes: int, steps: int = 200,
                     **overrides: Any) -> dict[str, dict[str, float]]:
    """The expert on the suite's held-out tasks and test variations, without DART noise: the
    ceiling a cloned policy is compared with (`episodes` per task)."""
    suite = get_suite(suite_name)
    out = {}
    for task in suite.test_tasks:
        env, runs = suite.make_env(task, "test", 0), []
        for k in range(episodes):
            env.set_variation(k % suite.n_variations(task, "test"))
            expert = MPPIExpert.for_suite(suite_name, **overrides)
            runs.append(run_expert_episode(env, expert, min(steps, suite.max_steps)))
        env.close()
        ret = np.array([r["return"] for r in runs])
        out[task] = {"goal": suite.goal(task), "mean_return": float(ret.mean()), "std_return": float(ret.std()),
                     "achieved_velocity": float(np.mean([r["achieved_velocity"] for r in runs])),
                     "falls": int(sum(r["fell"] for r in runs)),
                     "cpu_seconds_per_episode": float(np.mean([r["cpu_seconds"] for r in runs]))}
    return out
