"""The demonstrations as whole episodes with returns-to-go, and the windows and prompts cut from them.

`demo_episodes` reads the very dataset tenet-train would (tenet.data.collect.load_demos: same suite,
episodes, DART, expert and data seed; collected once and cached) and adds the returns-to-go.

Returns-to-go. `tenet.data.store.Demos` (what tenet-train reads) keeps no per-step rewards, but the
Minari dataset it was read from stores every executed step's reward (store.py: `rewards`, aligned
with `actions`), so `episode_rewards` reads them back by episode id and R_t = sum_{t' >= t} r_t' over
the recorded episode. For Meta-World the recorded episode is the expert's until 20 steps past its
first success (collect.py), not the full 500 steps: R_0 is the return of what was recorded.
Nothing is invented: a demo whose episode has no rewards stored is an error.

Context windows end at a sampled step and hold up to K steps before it (left-padded at the start
of an episode, exactly what a rollout sees in its first K steps); states are sampled uniformly, so
episodes weigh by their length, as DT samples. Prompts: `prompt_steps` steps of each of
`prompt_episodes` demonstrations of the task, the last ones (Prompt-DT's default) or a random
segment; a prompt episode shorter than the prompt is left-padded and masked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from tenet.baselines.dt import Prompt
from tenet.data.collect import load_demos
from tenet.data.store import Demos, use_local_minari
from tenet.errors import TenetError
from tenet.suites import Suite


@dataclass
class Episodes:
    """Step arrays grouped in episodes (rows of one episode are contiguous, in time order)."""

    obs: np.ndarray  # (N, obs_dim) float32, raw observations
    action: np.ndarray  # (N, act_dim) float32, executed (the context's action tokens)
    label: np.ndarray  # (N, act_dim) float32, clean expert action in [-1, 1] (the regression target)
    rtg: np.ndarray  # (N,) float32, return-to-go over the recorded episode
    timestep: np.ndarray  # (N,) int64, step within the episode
    episode: np.ndarray  # (N,) int64, index into start/length/task
    start: np.ndarray  # (E,) int64, first row of each episode
    length: np.ndarray  # (E,) int64
    task: np.ndarray  # (E,) int64, index into tasks
    tasks: list[str]

    def episodes_of(self, k: int) -> np.ndarray:
        return np.flatnonzero(self.task == k)

    def rows_of(self, k: int) -> np.ndarray:
        return np.flatnonzero(self.task[self.episode] == k)

    def initial_returns(self, k: int) -> np.ndarray:
        """R_0 of each demonstration of task k."""
        return self.rtg[self.start[self.episodes_of(k)]]


def episode_rewards(dataset_id: str) -> dict[int, np.ndarray]:
    """Minari episode id -> its per-step rewards (T,), from the local dataset `dataset_id`."""
    if not dataset_id or "+" in dataset_id:
        raise TenetError(f"the baselines read rewards from one Minari dataset (got {dataset_id!r})")
    minari = use_local_minari()
    try:
        ds = minari.load_dataset(dataset_id)
    except Exception as exc:  # minari raises FileNotFoundError / ValueError variants
        raise TenetError(f"cannot load dataset {dataset_id}: {exc}") from None
    return {int(ep.id): np.asarray(ep.rewards, dtype=np.float64) for ep in ds.iterate_episodes()}


def build_episodes(demos: Demos, tasks: list[str], rewards: dict[int, np.ndarray]) -> Episodes:
    """Demos of `tasks` (their rows, in order) as Episodes, with returns-to-go from `rewards`."""
    wanted = {demos.task_names.index(t): k for k, t in enumerate(tasks)}
    keep = np.isin(demos.task_index, list(wanted))
    ids = demos.episode_index[keep]
    if len(ids) == 0:
        raise TenetError(f"no demonstrations of {', '.join(tasks[:5])}")
    cut = np.flatnonzero(np.diff(ids) != 0) + 1
    start = np.concatenate([[0], cut]).astype(np.int64)
    length = np.diff(np.concatenate([start, [len(ids)]])).astype(np.int64)
    rtg = np.empty(len(ids), np.float32)
    timestep = np.empty(len(ids), np.int64)
    for s, n in zip(start, length):
        r = rewards.get(int(ids[s]))
        if r is None or len(r) != n:
            raise TenetError(f"dataset {demos.dataset_id}: episode {int(ids[s])} has "
                             f"{'no' if r is None else len(r)} rewards for {n} steps")
        rtg[s:s + n] = np.cumsum(r[::-1])[::-1]  # R_t = sum of r_t' for t' >= t
        timestep[s:s + n] = np.arange(n)
    task_index = demos.task_index[keep]
    return Episodes(
        obs=demos.obs[keep].astype(np.float32), action=demos.action[keep].astype(np.float32),
        label=np.clip(demos.label[keep], -1.0, 1.0).astype(np.float32), rtg=rtg, timestep=timestep,
        episode=np.repeat(np.arange(len(start)), length), start=start, length=length,
        task=np.array([wanted[int(task_index[s])] for s in start], np.int64), tasks=list(tasks))


@dataclass
class Normaliser:
    """What the models see: (obs - mean) / std (non-finite entries -> the mean), R / rtg_scale."""

    obs_mean: np.ndarray
    obs_std: np.ndarray
    rtg_scale: float

    def obs(self, obs: np.ndarray) -> np.ndarray:
        obs = np.where(np.isfinite(obs), obs, self.obs_mean)
        return ((obs - self.obs_mean) / self.obs_std).astype(np.float32)

    def rtg(self, rtg: np.ndarray) -> np.ndarray:
        return (np.asarray(rtg, np.float32) / self.rtg_scale)[..., None].astype(np.float32)


def rtg_scale(ep: Episodes) -> float:
    """The largest |R_0| of the training demos (>= 1): scaled returns-to-go lie in [-1, 1]."""
    return float(max(1.0, np.abs(ep.rtg[ep.start]).max()))


def windows(ep: Episodes, end_rows: np.ndarray, context: int, norm: Normaliser) -> dict[str, torch.Tensor]:
    """Context windows ending at `end_rows` (B,), up to `context` steps each, left-padded."""
    idx = end_rows[:, None] + np.arange(1 - context, 1)  # (B, K) rows, the last is the end step
    valid = idx >= ep.start[ep.episode[end_rows]][:, None]  # (B, K) inside the end step's episode
    idx = np.where(valid, idx, end_rows[:, None])  # padding reads some valid row; zeroed below
    zero = ~valid[..., None]
    return {
        "rtg": torch.from_numpy(np.where(zero, 0.0, norm.rtg(ep.rtg[idx])).astype(np.float32)),  # (B, K, 1)
        "obs": torch.from_numpy(np.where(zero, 0.0, norm.obs(ep.obs[idx])).astype(np.float32)),  # (B, K, obs)
        "act": torch.from_numpy(np.where(zero, 0.0, ep.action[idx]).astype(np.float32)),  # (B, K, act)
        "timesteps": torch.from_numpy(np.where(valid, ep.timestep[idx], 0)),  # (B, K)
        "mask": torch.from_numpy(valid),  # (B, K)
        "label": torch.from_numpy(np.where(zero, 0.0, ep.label[idx]).astype(np.float32)),  # (B, K, act)
    }


def prompt_rows(ep: Episodes, episodes: np.ndarray, steps: int, mode: str,
                rng: np.random.Generator | None) -> tuple[np.ndarray, np.ndarray]:
    """Rows (B, J*steps) and validity of prompts from `episodes` (B, J): `steps` steps of each."""
    start, length = ep.start[episodes], ep.length[episodes]  # (B, J)
    if mode == "last":
        first = start + length - steps
    elif mode == "random":
        if rng is None:
            raise TenetError("random prompts need a random generator")
        first = start + np.floor(rng.random(episodes.shape) * np.maximum(length - steps + 1, 1)).astype(np.int64)
        first = np.where(length >= steps, first, start + length - steps)
    else:
        raise TenetError(f"unknown prompt mode {mode!r} (last or random)")
    rows = first[..., None] + np.arange(steps)  # (B, J, steps)
    valid = rows >= start[..., None]  # short episodes: left-padded
    rows = np.where(valid, rows, start[..., None])
    return rows.reshape(len(episodes), -1), valid.reshape(len(episodes), -1)


@dataclass
class PromptBank:
    """Raw prompt steps (M prompts of P steps) and the task each belongs to: what a checkpoint holds."""

    rtg: np.ndarray  # (M, P) float32, raw returns-to-go
    obs: np.ndarray  # (M, P, obs_dim) float32, raw observations
    act: np.ndarray  # (M, P, act_dim) float32, executed actions
    timestep: np.ndarray  # (M, P) int64
    mask: np.ndarray  # (M, P) bool
    task: np.ndarray  # (M,) int64 into the checkpoint's task list

    def of_task(self, k: int) -> np.ndarray:
        return np.flatnonzero(self.task == k)

    def select(self, index: np.ndarray) -> "PromptBank":
        return PromptBank(self.rtg[index], self.obs[index], self.act[index], self.timestep[index], self.mask[index],
                          self.task[index])

    def tensors(self, norm: Normaliser) -> Prompt:
        zero = ~self.mask[..., None]
        return Prompt(
            rtg=torch.from_numpy(np.where(zero, 0.0, norm.rtg(self.rtg)).astype(np.float32)),  # (M, P, 1)
            obs=torch.from_numpy(np.where(zero, 0.0, norm.obs(self.obs)).astype(np.float32)),  # (M, P, obs)
            act=torch.from_numpy(np.where(zero, 0.0, self.act).astype(np.float32)),  # (M, P, act)
            timesteps=torch.from_numpy(np.where(self.mask, self.timestep, 0).astype(np.int64)),  # (M, P)
            mask=torch.from_numpy(self.mask.copy()),  # (M, P)
        )

    @staticmethod
    def concat(parts: list["PromptBank"]) -> "PromptBank":
        return PromptBank(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                            ("rtg", "obs", "act", "timestep", "mask", "task")))


def gather_prompts(ep: Episodes, episodes: np.ndarray, steps: int, mode: str,
                   rng: np.random.Generator | None, task: np.ndarray) -> PromptBank:
    rows, valid = prompt_rows(ep, episodes, steps, mode, rng)
    return PromptBank(rtg=ep.rtg[rows], obs=ep.obs[rows], act=ep.action[rows], timestep=ep.timestep[rows],
                      mask=valid, task=task.astype(np.int64))


def sample_prompts(ep: Episodes, tasks: np.ndarray, steps: int, n_episodes: int, mode: str,
                   rng: np.random.Generator) -> PromptBank:
    """One prompt per entry of `tasks` (B,): `n_episodes` random demonstrations of that task."""
    chosen = np.stack([rng.choice(ep.episodes_of(int(k)), size=n_episodes) for k in tasks])  # (B, J)
    return gather_prompts(ep, chosen, steps, mode, rng, tasks)


def prompt_bank(ep: Episodes, steps: int, n_episodes: int, mode: str, per_task: int, seed: int) -> PromptBank:
    """Up to `per_task` prompts per task from its demonstrations in order (prompt j uses demos
    j*J .. j*J + J - 1, wrapping): the prompts evaluation draws from, saved in the checkpoint."""
    parts = []
    for k in range(len(ep.tasks)):
        eps = ep.episodes_of(k)
        if len(eps) == 0:
            raise TenetError(f"no demonstration of {ep.tasks[k]} to prompt with")
        count = max(1, min(per_task, len(eps) // n_episodes))
        chosen = np.array([[eps[(j * n_episodes + i) % len(eps)] for i in range(n_episodes)] for j in range(count)])
        rng = np.random.default_rng([seed, k])
        parts.append(gather_prompts(ep, chosen, steps, mode, rng, np.full(count, k)))
    return PromptBank.concat(parts)


def demo_episodes(suite: Suite, tasks: list[str], episodes: int | None, dart: float | None, data_seed: int,
                  expert: str, workers: int, progress: bool) -> tuple[Episodes, dict]:
    """tenet-train's demos of `tasks` (collected once, cached) as Episodes with returns-to-go."""
    n, sigma = suite.collection(episodes, dart)
    demos = load_demos(suite, n, dart_sigma=sigma, seed=data_seed, tasks=tasks, workers=workers, progress=progress,
                       expert=expert)
    info = {"dataset_id": demos.dataset_id, "expert_success": demos.success_rate, "expert_return": demos.mean_return,
            "demo_states": int(len(demos))}
    return build_episodes(demos, tasks, episode_rewards(demos.dataset_id)), info
