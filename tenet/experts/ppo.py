"""PPO expert for Ant-Dir: one heading-frame policy, trained by RL, serves every direction.

Why: TeNet clones whatever expert it is given, and the MPPI planner's actions are a noisy
function of the state (they carry the planner's random draws), so cloned MPPI policies stand
rather than walk (README, "Why the MPPI expert did not clone").  A policy trained by RL is a smooth function of
the state, which is what behaviour cloning needs.  Goal-conditioned RL over 45 directions would
cost hours here, but the ant's dynamics and reward are invariant under a rotation about the
vertical (tenet/symmetry.py): the expert for heading theta is the heading-0 expert applied to the
observation rotated by -theta.  So PPO trains one policy on "walk along +x of the heading frame"
with a random heading per episode (which is a random initial yaw in that frame), and
`PPOExpert(theta)` serves any direction.

PPO as in CleanRL's `ppo_continuous_action` (orthogonal init, tanh 64-64 actor and critic,
state-independent log-std, GAE, clipped objective, running observation and return
normalisation, linear lr decay); one difference: a 200-step truncation bootstraps from the
critic's value of the final state instead of counting as a termination.  Actions are clipped to
[-1, 1] before the env (which charges the control cost on what it is given).

The expert file is safetensors (the actor's weights, the observation mean and variance) with a
JSON config in its metadata; loading never unpickles.  Inference is numpy.

    python -m tenet.experts.ppo --suite ant-dir --steps 1000000 --seed 2 --out ant-dir-expert.safetensors
    python -m tenet.experts.ppo --evaluate ppo      # the shipped expert, noise-free, per split

Measured (17 Dec 2026, one core): 1M steps in 840 s.  The shipped expert (seed 2) returns 494.1
noise-free over the 45 training headings (seed 0 at 3M steps: 381.5; seed 1 at 1M: 260.8), and
TeNet cloned from 20 DART episodes of it per direction scores 441.7 on the held-out headings.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tenet.errors import TenetError

FORMAT = "tenet-ppo-expert"
FORMAT_VERSION = 1
_META_KEY = "tenet_ppo_config"
OBS_CLIP = 10.0  # normalised observations are clipped to +-10 (CleanRL's NormalizeObservation wrapper)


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


def normalise(obs: np.ndarray, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
    return np.clip((obs - mean) / np.sqrt(var + 1e-8), -OBS_CLIP, OBS_CLIP)


# -- the expert at collection time (numpy) -----------------------------------------------------------

@dataclass(frozen=True)
class HeadingPolicy:
    """The trained actor: heading-frame observation -> mean action (tanh MLP), numpy only."""

    weights: tuple[np.ndarray, ...]  # W0 (h, obs), b0, W1 (h, h), b1, W2 (act, h), b2
    obs_mean: np.ndarray
    obs_var: np.ndarray
    config: dict
    sha256: str

    def __call__(self, heading_obs: np.ndarray) -> np.ndarray:
        x = normalise(np.atleast_2d(heading_obs), self.obs_mean, self.obs_var)
        w0, b0, w1, b1, w2, b2 = self.weights
        x = np.tanh(x @ w0.T + b0)
        x = np.tanh(x @ w1.T + b1)
        return np.clip(x @ w2.T + b2, -1.0, 1.0)


class PPOExpert:
    """Expert for one heading: rotates the observation into the heading frame, then acts."""

    def __init__(self, policy: HeadingPolicy, heading_deg: float):
        self.policy = policy
        self.heading = math.radians(float(heading_deg))

    def act(self, obs: np.ndarray, env: Any = None) -> np.ndarray:
        from tenet.symmetry import rotate_ant_observations

        frame = rotate_ant_observations(np.asarray(obs, np.float64)[None], -self.heading)
        return self.policy(frame)[0].astype(np.float32)


_LAYERS = ("w0", "b0", "w1", "b1", "w2", "b2")


def save_expert(path: str | Path, weights: list[np.ndarray], obs_mean: np.ndarray, obs_var: np.ndarray,
                config: dict) -> str:
    """Write the expert atomically; returns its sha256."""
    import os

    from safetensors.numpy import save_file

    tensors = {name: np.ascontiguousarray(w, np.float32) for name, w in zip(_LAYERS, weights)}
    tensors["obs_mean"] = np.asarray(obs_mean, np.float64)
    tensors["obs_var"] = np.asarray(obs_var, np.float64)
    meta = {_META_KEY: json.dumps({"format": FORMAT, "format_version": FORMAT_VERSION, **config}, sort_keys=True)}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")  # same directory: the rename is atomic
    try:
        save_file(tensors, str(tmp), metadata=meta)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return hashlib.sha256(path.read_bytes()).hexdigest()


def load_expert(path: str | Path) -> HeadingPolicy:
    """Read an expert file (safetensors, no pickle); a one-line TenetError if it is not one."""
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    path = Path(path)
    if not path.is_file():
        raise TenetError(f"PPO expert file {path} does not exist")
    try:
        from safetensors import safe_open

        with safe_open(str(path), framework="numpy") as fh:
            meta = fh.metadata() or {}
        tensors = load_file(str(path))
        config = json.loads(meta[_META_KEY])
    except (SafetensorError, OSError, KeyError, json.JSONDecodeError, ValueError) as exc:
        raise TenetError(f"{path} is not a TeNet PPO expert file ({type(exc).__name__})") from None
    if config.get("format") != FORMAT or config.get("format_version") != FORMAT_VERSION:
        raise TenetError(f"{path} is not a TeNet PPO expert file (format {config.get('format')!r})")
    missing = [k for k in (*_LAYERS, "obs_mean", "obs_var") if k not in tensors]
    if missing:
        raise TenetError(f"{path} lacks {', '.join(missing)}")
    w = tuple(tensors[k].astype(np.float64) for k in _LAYERS)
    (w0, b0, w1, b1, w2, b2), obs_dim = w, w[0].shape[1]
    chained = w0.shape[0] == len(b0) == w1.shape[1] and w1.shape[0] == len(b1) == w2.shape[1] and w2.shape[0] == len(b2)
    if not (chained and tensors["obs_mean"].shape == tensors["obs_var"].shape == (obs_dim,)):
        raise TenetError(f"{path}: inconsistent layer shapes")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    return HeadingPolicy(w, tensors["obs_mean"], tensors["obs_var"], config, digest)


def shipped_expert_path(suite_name: str) -> Path:
    """tenet/pretrained/<suite>-expert.safetensors: the PPO expert the shipped datasets use."""
    from importlib import resources

    return Path(str(resources.files("tenet.pretrained") / f"{suite_name}-expert.safetensors"))


def resolve_ppo_expert(suite_name: str, choice: str) -> Path:
    """--expert "ppo" -> the shipped expert file; anything else is a path to an expert file."""
    path = shipped_expert_path(suite_name) if choice == "ppo" else Path(choice)
    if not path.is_file():
        what = f"the shipped PPO expert for {suite_name}" if choice == "ppo" else f"expert {choice!r}"
        raise TenetError(f"{what} is not a file ({path}); use mppi, ppo or a PPO expert .safetensors file")
    return path


# -- training ----------------------------------------------------------------------------------------

class HeadingFrameEnvs:
    """`n` Ant-Dir envs stepped in lock-step, each with a random heading per episode; observations
    come rotated into the heading frame, so the task is always "walk along +x"."""

    def __init__(self, suite, n: int, rng: np.random.Generator, max_steps: int):
        self.envs = [suite.env_class() for _ in range(n)]
        self.rng = rng
        self.max_steps = max_steps
        self.heading = np.zeros(n)
        self.t = np.zeros(n, np.int64)
        self.episode_return = np.zeros(n)
        self.finished: list[float] = []  # returns of finished episodes, in order

    def _frame(self, obs: np.ndarray) -> np.ndarray:
        from tenet.symmetry import rotate_ant_observations

        return rotate_ant_observations(obs, -self.heading)

    def _reset(self, i: int) -> np.ndarray:
        self.heading[i] = self.rng.uniform(0.0, 2.0 * math.pi)
        self.envs[i].set_goal(math.degrees(self.heading[i]))
        obs, _ = self.envs[i].reset(seed=int(self.rng.integers(1 << 31)))
        self.t[i] = 0
        self.episode_return[i] = 0.0
        return obs

    def reset(self) -> np.ndarray:
        return self._frame(np.stack([self._reset(i) for i in range(len(self.envs))]))

    def step(self, actions: np.ndarray):
        """-> next obs (reset where an episode ended), reward, terminated, truncated, and the final
        obs of truncated episodes (heading frame; rows of others are unused)."""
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
        final = self._frame(raw)  # before the resets replace the rows; heading still the old one
        for i in ended:
            self.finished.append(float(self.episode_return[i]))
            raw[i] = self._reset(i)
        return self._frame(raw), reward, term, trunc, final


def _layer(torch, n_in: int, n_out: int, std: float):
    """Orthogonal weights, zero bias (CleanRL): the actor head starts at std 0.01 so the first
    actions are near zero, the critic head at 1."""
    layer = torch.nn.Linear(n_in, n_out)
    torch.nn.init.orthogonal_(layer.weight, std)
    torch.nn.init.zeros_(layer.bias)
    return layer


def train_ppo(suite, config: PPOConfig, progress: bool = True, log=print) -> tuple[list[np.ndarray], RunningMeanStd, dict]:
    """Run PPO; -> actor weights (numpy, `_LAYERS` order), the observation statistics, a summary."""
    import torch
    from tqdm import tqdm

    from tenet.symmetry import check_yaw_symmetric

    check_yaw_symmetric(suite)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    c, nn = config, torch.nn
    obs_dim, act_dim = suite.obs_dim, suite.act_dim
    root2 = math.sqrt(2.0)
    actor = nn.Sequential(_layer(torch, obs_dim, c.hidden, root2), nn.Tanh(), _layer(torch, c.hidden, c.hidden, root2),
                          nn.Tanh(), _layer(torch, c.hidden, act_dim, 0.01))
    critic = nn.Sequential(_layer(torch, obs_dim, c.hidden, root2), nn.Tanh(), _layer(torch, c.hidden, c.hidden, root2),
                           nn.Tanh(), _layer(torch, c.hidden, 1, 1.0))
    log_std = nn.Parameter(torch.zeros(act_dim))
    params = [*actor.parameters(), *critic.parameters(), log_std]
    opt = torch.optim.Adam(params, lr=c.lr, eps=1e-5)
    envs = HeadingFrameEnvs(suite, c.envs, rng, suite.max_steps)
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


def evaluate_heading_policy(suite, policy: HeadingPolicy, tasks: list[str], episodes: int = 1) -> dict[str, float]:
    """Mean return per task of the deterministic expert on the suite's own envs (train variations
    0.., through tenet-eval's episode loop)."""
    from tenet.evaluate import run_episodes

    out = {}
    for task in tasks:
        act = PPOExpert(policy, suite.goal(task)).act
        results = run_episodes(suite, task, [act] * episodes, split="train")
        out[task] = float(np.mean([r["return"] for r in results]))
    return out


def _main(argv: list[str] | None) -> int:
    p = argparse.ArgumentParser(prog="python -m tenet.experts.ppo", description=__doc__.splitlines()[0])
    p.add_argument("--suite", default="ant-dir", help="a yaw-symmetric suite (ant-dir)")
    p.add_argument("--steps", type=int, default=PPOConfig.total_steps, help="env steps (default 1,000,000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--envs", type=int, default=PPOConfig.envs)
    p.add_argument("--rollout-steps", type=int, default=PPOConfig.rollout_steps)
    p.add_argument("--out", help="the expert file to write (.safetensors)")
    p.add_argument("--evaluate", metavar="EXPERT",
                   help="instead of training: score an expert file ('ppo' = the shipped one), noise-free, "
                        "on the training and the held-out headings")
    p.add_argument("--episodes", type=int, default=3, help="episodes per heading for --evaluate (default 3)")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    import torch

    from tenet.suites import get_suite

    torch.set_num_threads(1)  # small networks: one thread is faster here
    suite = get_suite(args.suite)
    if args.evaluate is not None:
        return _report(suite, load_expert(resolve_ppo_expert(suite.name, args.evaluate)), args.episodes)
    if args.out is None:
        raise TenetError("--out is required to train (or give --evaluate EXPERT)")
    if not Path(args.out).expanduser().resolve().parent.is_dir():
        raise TenetError(f"output directory '{Path(args.out).parent}' does not exist")
    if args.steps < args.envs * args.rollout_steps:
        raise TenetError(f"--steps must be at least --envs x --rollout-steps ({args.envs * args.rollout_steps})")
    config = PPOConfig(total_steps=args.steps, seed=args.seed, envs=args.envs, rollout_steps=args.rollout_steps)
    weights, obs_rms, summary = train_ppo(suite, config, progress=not args.no_progress)
    meta = {"suite": suite.name, "ppo": asdict(config), "train": summary,
            "command": "python -m tenet.experts.ppo " + " ".join(sys.argv[1:] if argv is None else argv)}
    digest = save_expert(args.out, weights, obs_rms.mean, obs_rms.var, meta)
    policy = load_expert(args.out)
    test = evaluate_heading_policy(suite, policy, suite.test_tasks)
    print(f"wrote {args.out} (sha256 {digest[:12]}): {summary['steps']} steps in {summary['seconds']:.0f} s; "
          f"deterministic return on the held-out headings {np.mean(list(test.values())):.1f} "
          f"({', '.join(f'{v:.0f}' for v in test.values())})")
    return 0


def _report(suite, policy: HeadingPolicy, episodes: int) -> int:
    """--evaluate: the expert's noise-free mean return per split (how the shipped one was chosen)."""
    if episodes <= 0:
        raise TenetError("--episodes must be positive")
    print(f"expert sha256 {policy.sha256[:12]}, {episodes} noise-free episodes per heading")
    for split, tasks in (("training", suite.train_tasks), ("held-out", suite.test_tasks)):
        returns = np.array(list(evaluate_heading_policy(suite, policy, tasks, episodes).values()))
        print(f"{split} headings ({len(tasks)}): mean return {returns.mean():.1f}, min {returns.min():.1f}, "
              f"{int((returns < 300).sum())} below 300")
    return 0


def main(argv: list[str] | None = None) -> None:
    from tenet.cli import run_main

    run_main(_main, "python -m tenet.experts.ppo", argv)


if __name__ == "__main__":
    main()
