"""PPO for the goal-conditioned locomotion experts (the policies experts/ppo.py serves at collection time).

PPO trains one policy for every goal of a suite with a random goal per episode.  Ant-Dir (heading
frame): "walk along +x of the heading frame" with a random heading (which is a random initial yaw
in that frame).  Cheetah-Vel (goal input): the target speed, uniform over the range of the
suite's targets, is an input beside the observation.  As in CleanRL's `ppo_continuous_action`
(orthogonal init, tanh 64-64 actor and critic, state-independent log-std, GAE, clipped objective,
running observation and return normalisation, linear lr decay); one difference: a 200-step
truncation bootstraps from the critic's value of the final state instead of counting as a
termination.  Actions are clipped to [-1, 1] before the env (which charges the control cost on
what it is given).  Cost and quality of the shipped expert: docs/results/locomotion.md.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from tenet.evaluate import run_episodes
from tenet.experts.ppo import HeadingPolicy, PPOExpert, frame_input_dim, goal_frame, normalise, suite_frame


@dataclass
class PPOConfig:
    total_steps: int = 1_000_000
    """env steps in all; 14 min on one core of the dev machine (mj_step is most of it). The shipped
    expert is a 1M-step run; a 3M-step run (45 min) scored lower on the training headings"""
    envs: int = 16
    """envs stepped in lock-step: 16 x 128 = 2048 steps per update, CleanRL's batch"""
    rollout_steps: int = 128
    hidden: int = 64
    """tanh 64-64, CleanRL's MuJoCo default; 256-256 stayed at ~0 return after 600K steps here"""
    lr: float = 3e-4
    epochs: int = 10
    minibatches: int = 32
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    max_grad_norm: float = 0.5
    seed: int = 0


class RunningMeanStd:
    """Running mean and variance over batches (parallel-variance update)."""

    def __init__(self, shape: tuple[int, ...]):
        self.mean = np.zeros(shape)
        self.var = np.ones(shape)
        self.count = 1e-4

    def update(self, x: np.ndarray) -> None:
        batch_mean, batch_var, n = x.mean(0), x.var(0), len(x)
        delta = batch_mean - self.mean
        total = self.count + n
        self.mean = self.mean + delta * n / total
        self.var = (self.var * self.count + batch_var * n + delta ** 2 * self.count * n / total) / total
        self.count = total


# -- training ----------------------------------------------------------------------------------------

class GoalFrameEnvs:
    """`n` envs of a suite stepped in lock-step, each with a random goal per episode; observations
    come in the goal frame (`goal_frame`): Ant-Dir's rotated so the task is always "walk along +x",
    Cheetah-Vel's with the target speed appended."""

    def __init__(self, suite, n: int, rng: np.random.Generator, max_steps: int):
        self.suite = suite
        self.envs = [suite.env_class() for _ in range(n)]
        self.rng = rng
        self.max_steps = max_steps
        self.frame = suite_frame(suite)
        self.goal = np.zeros(n)  # heading frame: radians; goal input: the suite's units
        self.t = np.zeros(n, np.int64)
        self.episode_return = np.zeros(n)
        self.finished: list[float] = []  # returns of finished episodes, in order

    def _frame(self, obs: np.ndarray) -> np.ndarray:
        return goal_frame(self.frame, obs, self.goal)

    def _reset(self, i: int) -> np.ndarray:
        if self.frame == "heading":
            self.goal[i] = self.rng.uniform(0.0, 2.0 * math.pi)
            self.envs[i].set_goal(math.degrees(self.goal[i]))
        else:
            self.goal[i] = self.suite.sample_training_goal(self.rng)
            self.envs[i].set_goal(self.goal[i])
        obs, _ = self.envs[i].reset(seed=int(self.rng.integers(1 << 31)))
        self.t[i] = 0
        self.episode_return[i] = 0.0
        return obs

    def reset(self) -> np.ndarray:
        return self._frame(np.stack([self._reset(i) for i in range(len(self.envs))]))

    def step(self, actions: np.ndarray):
        """-> next obs (reset where an episode ended), reward, terminated, truncated, and the final
        obs of truncated episodes (goal frame; rows of others are unused)."""
        n = len(self.envs)
        raw = np.zeros((n, self.envs[0].obs_dim))
        reward, term, trunc = np.zeros(n), np.zeros(n, bool), np.zeros(n, bool)
        ended: list[int] = []
        for i, env in enumerate(self.envs):
            raw[i], reward[i], term[i], _, _ = env.step(actions[i])
            self.t[i] += 1
            self.episode_return[i] += reward[i]
            trunc[i] = not term[i] and self.t[i] >= self.max_steps
            if term[i] or trunc[i]:
                ended.append(i)
        final = self._frame(raw)  # before the resets replace the rows; goal still the old one
        for i in ended:
            self.finished.append(float(self.episode_return[i]))
            raw[i] = self._reset(i)
        return self._frame(raw), reward, term, trunc, final


def _layer(n_in: int, n_out: int, std: float):
    """Orthogonal weights, zero bias (CleanRL): the actor head starts at std 0.01 so the first
    actions are near zero, the critic head at 1."""
    layer = torch.nn.Linear(n_in, n_out)
    torch.nn.init.orthogonal_(layer.weight, std)
    torch.nn.init.zeros_(layer.bias)
    return layer


def train_ppo(suite, config: PPOConfig, progress: bool = True, log=print) -> tuple[list[np.ndarray], RunningMeanStd, dict]:
    """Run PPO; -> actor weights (numpy, `_LAYERS` order), the observation statistics, a summary."""
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    c, nn = config, torch.nn
    obs_dim, act_dim = frame_input_dim(suite_frame(suite), suite.obs_dim), suite.act_dim
    root2 = math.sqrt(2.0)
    actor = nn.Sequential(_layer(obs_dim, c.hidden, root2), nn.Tanh(), _layer(c.hidden, c.hidden, root2),
                          nn.Tanh(), _layer(c.hidden, act_dim, 0.01))
    critic = nn.Sequential(_layer(obs_dim, c.hidden, root2), nn.Tanh(), _layer(c.hidden, c.hidden, root2),
                           nn.Tanh(), _layer(c.hidden, 1, 1.0))
    log_std = nn.Parameter(torch.zeros(act_dim))
    params = [*actor.parameters(), *critic.parameters(), log_std]
    opt = torch.optim.Adam(params, lr=c.lr, eps=1e-5)
    envs = GoalFrameEnvs(suite, c.envs, rng, suite.max_steps)
    obs_rms, ret_rms = RunningMeanStd((obs_dim,)), RunningMeanStd((1,))
    discounted = np.zeros(c.envs)
    obs = envs.reset()
    batch = c.envs * c.rollout_steps
    updates = max(1, c.total_steps // batch)

    def tensor(x):
        return torch.as_tensor(x, dtype=torch.float32)

    bar = tqdm(total=updates * batch, unit="step", disable=not progress, dynamic_ncols=True, desc=f"PPO {suite.name}")
    t0 = time.perf_counter()
    for update in range(updates):
        for group in opt.param_groups:
            group["lr"] = c.lr * (1.0 - update / updates)
        b_obs = np.zeros((c.rollout_steps, c.envs, obs_dim))
        b_act = np.zeros((c.rollout_steps, c.envs, act_dim))
        b_logp, b_val, b_rew, b_done = (np.zeros((c.rollout_steps, c.envs)) for _ in range(4))
        for t in range(c.rollout_steps):
            obs_rms.update(obs)
            x = tensor(normalise(obs, obs_rms.mean, obs_rms.var))
            with torch.no_grad():
                dist = torch.distributions.Normal(actor(x), log_std.exp())
                action = dist.sample()
                b_logp[t] = dist.log_prob(action).sum(-1).numpy()
                b_val[t] = critic(x)[:, 0].numpy()
            b_obs[t], b_act[t] = x.numpy(), action.numpy()
            obs, reward, term, trunc, final = envs.step(np.clip(action.numpy(), -1.0, 1.0))
            discounted = discounted * c.gamma + reward
            ret_rms.update(discounted[:, None])
            scale = math.sqrt(ret_rms.var[0] + 1e-8)
            b_rew[t] = reward / scale
            if trunc.any():  # bootstrap a time-limit end from the critic (value is in scaled units)
                with torch.no_grad():
                    v_final = critic(tensor(normalise(final[trunc], obs_rms.mean, obs_rms.var)))[:, 0].numpy()
                b_rew[t, trunc] += c.gamma * v_final
            b_done[t] = term | trunc
            discounted[b_done[t] > 0] = 0.0
        with torch.no_grad():
            next_val = critic(tensor(normalise(obs, obs_rms.mean, obs_rms.var)))[:, 0].numpy()
        adv = np.zeros_like(b_rew)
        last = np.zeros(c.envs)
        for t in reversed(range(c.rollout_steps)):  # GAE
            following = next_val if t == c.rollout_steps - 1 else b_val[t + 1]
            live = 1.0 - b_done[t]
            delta = b_rew[t] + c.gamma * following * live - b_val[t]
            last = delta + c.gamma * c.gae_lambda * live * last
            adv[t] = last
        flat_obs, flat_act = tensor(b_obs.reshape(batch, obs_dim)), tensor(b_act.reshape(batch, act_dim))
        flat_logp, flat_adv = tensor(b_logp.reshape(batch)), tensor(adv.reshape(batch))
        flat_ret = tensor((adv + b_val).reshape(batch))
        size = batch // c.minibatches
        for _ in range(c.epochs):
            order = torch.randperm(batch)
            for k in range(c.minibatches):
                idx = order[k * size:(k + 1) * size]
                dist = torch.distributions.Normal(actor(flat_obs[idx]), log_std.exp())
                ratio = (dist.log_prob(flat_act[idx]).sum(-1) - flat_logp[idx]).exp()
                a = flat_adv[idx]
                a = (a - a.mean()) / (a.std() + 1e-8)
                policy_loss = torch.max(-a * ratio, -a * ratio.clamp(1.0 - c.clip, 1.0 + c.clip)).mean()
                value_loss = 0.5 * ((critic(flat_obs[idx])[:, 0] - flat_ret[idx]) ** 2).mean()
                opt.zero_grad()
                (policy_loss + 0.5 * value_loss).backward()
                nn.utils.clip_grad_norm_(params, c.max_grad_norm)
                opt.step()
        bar.update(batch)
        recent = envs.finished[-100:]
        mean_recent = float(np.mean(recent)) if recent else float("nan")
        bar.set_postfix_str(f"return(100 eps) {mean_recent:.1f}, std {float(log_std.detach().exp().mean()):.3f}")
        if not progress and (update % 25 == 0 or update == updates - 1):
            log(f"step {(update + 1) * batch}: mean return of the last 100 episodes {mean_recent:.1f} "
                f"({time.perf_counter() - t0:.0f} s)")
    bar.close()
    weights = [p.detach().numpy().astype(np.float32) for layer in actor if isinstance(layer, nn.Linear)
               for p in (layer.weight, layer.bias)]
    summary = {"steps": updates * batch, "episodes": len(envs.finished),
               "train_return_last100": float(np.mean(envs.finished[-100:])) if envs.finished else None,
               "seconds": round(time.perf_counter() - t0, 1)}
    return weights, obs_rms, summary


def evaluate_expert_policy(suite, policy: HeadingPolicy, tasks: list[str], episodes: int = 1) -> dict[str, dict]:
    """The suite's summary per task (mean return; Cheetah-Vel's velocity error, Ant-Dir's heading)
    of the deterministic expert on the suite's own envs (train variations 0.., through tenet-eval's
    episode loop)."""
    out = {}
    for task in tasks:
        act = PPOExpert(policy, suite.goal(task)).act
        results = run_episodes(suite, task, [act] * episodes, split="train", **suite.rollout_options())
        out[task] = suite.summarize(results, task, suite.instructed(task))
    return out
