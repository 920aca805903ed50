"""Grounded TeNet: align the projected text embedding g(z) with an embedding of the task's expert
trajectories during training (paper, §Grounded TeNet), so that sentences carry behaviour.

Reads top to bottom: options, episode index and window sampling, the trajectory encoder
(Prompt-DT style), the losses, and the head the trainer adds to its optimiser. Grounding is
training only: the trajectory encoder is not saved in the checkpoint and export never needs it;
at inference the policy is instantiated from text alone.

The loss the trainer adds is `lambda_g * L_ground` (paper: L = L_BC + lambda_g L_ground), with
L_ground either the MSE alignment ||g(z_d) - z_xi||^2 or the contrastive objective
L_text-traj + L_text-text (cosine similarity, temperature beta).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from tenet.cli.options import option
from tenet.data.store import Demos
from tenet.errors import TenetError


GROUNDINGS = ("none", "mse", "contrastive")
MAX_TIMESTEP = 512  # learned timestep embeddings; later steps share the last one (clamped)
HEADS = 4
SMALL_CONDITION = 16  # a g(z) this narrow gets a one-layer trajectory encoder by default


# ---- options ------------------------------------------------------------------------------------

@dataclass
class GroundingOptions:
    """`tenet-train`'s grounding flags (paper §Grounded TeNet; issue #18 item 1-2)."""

    grounding: str = option("none", "align g(z) with an embedding of the task's expert trajectories during training: "
                                    "none (Direct TeNet), mse (||g(z) - z_traj||^2) or contrastive (symmetric "
                                    "text-trajectory InfoNCE + text-text InfoNCE)", choices=GROUNDINGS)
    ground_weight: float = option(0.1, "lambda_g: weight of the grounding loss beside the BC loss")
    temperature: float = option(0.1, "beta: InfoNCE temperature of the contrastive grounding (cosine similarity / "
                                     "beta)")
    ground_window: int = option(10, "consecutive expert steps per trajectory window")
    ground_width: int = option(64, "width of the trajectory encoder's transformer (a multiple of 4 heads); 64 "
                                   "wide and 10-step windows keep grounding's cost per step near half a BC step")
    ground_layers: int = option(0, "transformer layers of the trajectory encoder (0: by the width of g(z): 1 where "
                                   f"--cond-dim <= {SMALL_CONDITION}, whose BC step is cheap beside a 2-layer "
                                   "encoder, else 2)")
    ground_windows: int = option(4, "trajectory windows per task per step")


def check_grounding(options: GroundingOptions) -> None:
    """Refuse bad grounding settings before any data is collected (one-line TenetError)."""
    if options.grounding not in GROUNDINGS:
        raise TenetError(f"--grounding must be one of {', '.join(GROUNDINGS)} (got {options.grounding!r})")
    for flag, value in (("--ground-window", options.ground_window), ("--ground-width", options.ground_width),
                        ("--ground-windows", options.ground_windows)):
        if int(value) != value or value <= 0:
            raise TenetError(f"{flag} must be a positive integer (got {value})")
    if int(options.ground_layers) != options.ground_layers or options.ground_layers < 0:
        raise TenetError(f"--ground-layers must be a positive integer, or 0 for the default "
                         f"(got {options.ground_layers})")
    if options.ground_width % HEADS:
        raise TenetError(f"--ground-width must be a multiple of {HEADS} (the encoder's attention heads; "
                         f"got {options.ground_width})")
    if not (math.isfinite(options.ground_weight) and options.ground_weight >= 0):
        raise TenetError(f"--ground-weight must be >= 0 (got {options.ground_weight})")
    if not (math.isfinite(options.temperature) and options.temperature > 0):
        raise TenetError(f"--temperature must be a positive number (got {options.temperature})")


def encoder_layers(options: GroundingOptions, cond_dim: int) -> int:
    """The trajectory encoder's depth: `--ground-layers`, or by the width of g(z) where it is 0."""
    if options.ground_layers:
        return options.ground_layers
    return 1 if cond_dim <= SMALL_CONDITION else 2


def resolve_grounding(options: GroundingOptions, cond_dim: int) -> GroundingOptions:
    """The options with the encoder's depth written out, as the checkpoint records them."""
    return replace(options, ground_layers=encoder_layers(options, cond_dim))


# ---- episodes and windows -----------------------------------------------------------------------

@dataclass
class EpisodeIndex:
    """Where each episode's rows lie in the flat demo arrays, and which episodes each task has.

    Built once per fit so that each step's windows are drawn with a few vectorised look-ups.
    An episode is a maximal run of consecutive rows with one (task, episode id): Demos keeps an
    episode's rows contiguous and in time order, and the Ant-Dir rotation recipe repeats episode
    ids under other tasks, so the id alone would not be unique.
    """

    start: np.ndarray  # (E,) first row of each episode
    length: np.ndarray  # (E,) rows of each episode
    task: np.ndarray  # (E,) position of the episode's task in `tasks` (-1: a task outside the run)
    table: np.ndarray  # (n_tasks, max episodes) episode numbers of each task, padded with -1
    count: np.ndarray  # (n_tasks,) episodes of each task
    tasks: list[str]

    @classmethod
    def build(cls, demos: Demos, tasks: list[str] | None = None) -> EpisodeIndex:
        """tasks: the run's tasks, whose positions the trainer samples (default: demos.task_names)."""
        tasks = list(demos.task_names) if tasks is None else list(tasks)
        suite_index = [demos.task_names.index(t) for t in tasks]
        return cls.from_arrays(demos.task_index, demos.episode_index, suite_index, tasks)

    @classmethod
    def from_arrays(cls, task_index: np.ndarray, episode_index: np.ndarray, suite_index: list[int],
                    tasks: list[str]) -> EpisodeIndex:
        """task_index, episode_index: (N,) per row; suite_index[k]: the task_index value of tasks[k]."""
        task_index = np.asarray(task_index, np.int64)
        episode_index = np.asarray(episode_index, np.int64)
        n = len(task_index)
        if n == 0:
            start = np.zeros(0, np.int64)
        else:
            change = (task_index[1:] != task_index[:-1]) | (episode_index[1:] != episode_index[:-1])
            start = np.concatenate([[0], np.flatnonzero(change) + 1]).astype(np.int64)
        length = np.diff(np.concatenate([start, [n]])).astype(np.int64)
        position = {int(s): k for k, s in enumerate(suite_index)}
        task = np.array([position.get(int(task_index[s]), -1) for s in start], np.int64)
        per_task = [np.flatnonzero(task == k) for k in range(len(tasks))]
        count = np.array([len(e) for e in per_task], np.int64)
        table = np.full((len(tasks), max(1, int(count.max(initial=0)))), -1, np.int64)
        for k, episodes in enumerate(per_task):
            table[k, : len(episodes)] = episodes
        return cls(start=start, length=length, task=task, table=table, count=count, tasks=tasks)


class Windows(NamedTuple):
    """A batch of trajectory windows (all CPU tensors; B = tasks x windows per task)."""

    states: Tensor  # (B, W, obs_dim) float32, zero on padding
    actions: Tensor  # (B, W, act_dim) float32, clean expert labels, zero on padding
    timesteps: Tensor  # (B, W) int64, step within the episode, 0 on padding
    mask: Tensor  # (B, W) bool, False on padding
    owner: Tensor  # (B,) int64, position 0..T-1 of the window's task in `task_ids`


def sample_windows(index: EpisodeIndex, states: Tensor | np.ndarray, actions: Tensor | np.ndarray,
                   task_ids: np.ndarray | list[int], windows_per_task: int, window: int,
                   rng: np.random.Generator) -> Windows:
    """K windows of W consecutive steps for each of the step's tasks, from random episodes.

    states: (N, obs_dim), normalised as the policy sees them; actions: (N, act_dim), the clean
    expert labels (what the policy imitates), not the executed (DART-noisy) actions. task_ids:
    (T,) positions into index.tasks. Each window is a uniformly chosen episode of its task and a
    uniform offset in it; an episode shorter than W is taken whole, left-aligned, and padded
    (mask False). Prompt-DT's tokens are (return-to-go, state, action); Demos stores no per-step
    reward, so the windows carry states and actions only.
    """
    task_ids = np.asarray(task_ids, np.int64)
    missing = [index.tasks[int(k)] for k in task_ids if index.count[int(k)] == 0]
    if missing:
        raise TenetError(f"no expert episode to ground {', '.join(missing[:5])}")
    owner = np.repeat(np.arange(len(task_ids)), windows_per_task)  # (B,)
    task = task_ids[owner]
    pick = np.floor(rng.random(len(owner)) * index.count[task]).astype(np.int64)
    episode = index.table[task, np.minimum(pick, index.count[task] - 1)]
    length = index.length[episode]
    offset = np.floor(rng.random(len(owner)) * np.maximum(length - window + 1, 1)).astype(np.int64)
    steps = np.arange(window, dtype=np.int64)
    valid = steps[None, :] < (length - offset)[:, None]  # (B, W)
    timestep = np.where(valid, offset[:, None] + steps[None, :], 0)
    rows = index.start[episode][:, None] + timestep  # padding points at the episode's first row
    states_t = torch.as_tensor(states, dtype=torch.float32)
    actions_t = torch.as_tensor(actions, dtype=torch.float32)
    rows_t = torch.from_numpy(rows)
    mask = torch.from_numpy(valid)
    keep = mask.unsqueeze(-1).float()
    return Windows(states=states_t[rows_t] * keep, actions=actions_t[rows_t] * keep,
                   timesteps=torch.from_numpy(timestep), mask=mask, owner=torch.from_numpy(owner))


# ---- trajectory encoder -------------------------------------------------------------------------

class TrajectoryEncoder(nn.Module):
    """f_traj: a window of (state, action) steps -> z_xi in the space of g(z) (Prompt-DT style).

    One token per step: the embedded state plus the embedded action plus a learned timestep
    embedding (W tokens). Prompt-DT interleaves separate state and action tokens because it
    predicts each action from the tokens before it; a summary of the whole window needs no such
    order, and one token per step halves the sequence, which is most of grounding's cost per
    training step (docs/results/quantities-and-grounding.md). A pre-norm transformer encoder
    (bidirectional: the window is summarised, not continued); masked mean over the valid steps;
    a linear map to cond_dim and a LayerNorm, as g(z) ends in one, so both sides share one scale
    (||c||^2 ~ cond_dim) and neither can shrink to zero to satisfy the MSE.
    """

    def __init__(self, obs_dim: int, act_dim: int, cond_dim: int, width: int = 128, layers: int = 2,
                 heads: int = HEADS, max_timestep: int = MAX_TIMESTEP):
        super().__init__()
        self.max_timestep = max_timestep
        self.state_embed = nn.Linear(obs_dim, width)
        self.action_embed = nn.Linear(act_dim, width)
        self.time_embed = nn.Embedding(max_timestep, width)
        self.embed_norm = nn.LayerNorm(width)
        layer = nn.TransformerEncoderLayer(width, heads, dim_feedforward=4 * width, dropout=0.0, activation="gelu",
                                           batch_first=True, norm_first=True)
        self.transformer = nn.TransformerEncoder(layer, layers, norm=nn.LayerNorm(width), enable_nested_tensor=False)
        self.out = nn.Sequential(nn.Linear(width, cond_dim), nn.LayerNorm(cond_dim))

    def forward(self, states: Tensor, actions: Tensor, timesteps: Tensor, mask: Tensor) -> Tensor:
        """states (B, W, obs_dim), actions (B, W, act_dim), timesteps (B, W), mask (B, W) -> (B, cond_dim).

        Padded steps (mask False) cannot influence the output: their inputs are zeroed, attention
        ignores them as keys and the pooling leaves them out. A window with no valid step gives
        the encoder's constant output for an empty window (finite), not NaN."""
        mask = mask.bool()
        keep = mask.unsqueeze(-1).to(states.dtype)
        t = self.time_embed(timesteps.long().clamp(0, self.max_timestep - 1) * mask.long())
        tokens = self.embed_norm(self.state_embed(states * keep) + self.action_embed(actions * keep) + t)
        token_mask = mask  # (B, W), True = valid
        empty = ~token_mask.any(dim=1)
        # An all-padding row would softmax over nothing (NaN); let it attend to its own (zeroed)
        # tokens instead. Its pooled value is still zero, since the pooling weights stay False.
        attend = token_mask | empty.unsqueeze(1)
        hidden = self.transformer(tokens, src_key_padding_mask=~attend)
        weight = token_mask.unsqueeze(-1).to(hidden.dtype)
        pooled = (hidden * weight).sum(1) / weight.sum(1).clamp(min=1.0)
        return self.out(pooled)


class GroundingHead(nn.Module):
    """What grounding adds to training: the trajectory encoder (the trainer adds its parameters to
    the optimiser). Training only: it is not saved in the checkpoint; export never needs it."""

    def __init__(self, obs_dim: int, act_dim: int, cond_dim: int, options: GroundingOptions):
        super().__init__()
        self.encoder = TrajectoryEncoder(obs_dim, act_dim, cond_dim, width=options.ground_width,
                                         layers=encoder_layers(options, cond_dim))

    def forward(self, states: Tensor, actions: Tensor, timesteps: Tensor, mask: Tensor) -> Tensor:
        """-> z_xi (B, cond_dim), one per window."""
        return self.encoder(states, actions, timesteps, mask)

    def encode(self, windows: Windows) -> Tensor:
        """z_xi of a batch from `sample_windows`."""
        return self.encoder(windows.states, windows.actions, windows.timesteps, windows.mask)


# ---- losses -------------------------------------------------------------------------------------

def mse_grounding(text_c: Tensor, traj_c: Tensor, owner: Tensor) -> Tensor:
    """L_align: mean over windows of ||g(z_d) - z_xi||^2 / C, window i paired with text owner[i].

    Gradients flow into both sides: the paper trains the trajectory encoder only through this
    loss (L = L_BC + lambda_g L_ground, no other objective for f_traj), so a stop-gradient on
    z_xi would leave it at its random initialisation."""
    diff = text_c[owner.long()] - traj_c
    return diff.pow(2).sum(-1).mean() / text_c.shape[-1]


def info_nce(a: Tensor, b: Tensor, temperature: float) -> Tensor:
    """Symmetric InfoNCE with cosine similarity, row i of `a` paired with row i of `b`:
    0.5 * (CE(a b^T / beta, diag) + CE(b a^T / beta, diag)). The other rows are the negatives."""
    a_n = F.normalize(a, dim=-1)
    b_n = F.normalize(b, dim=-1)
    logits = a_n @ b_n.T / temperature
    labels = torch.arange(a.shape[0], device=a.device)
    return 0.5 * (F.cross_entropy(logits, labels) + F.cross_entropy(logits.T, labels))


def task_means(traj_c: Tensor, owner: Tensor, n_tasks: int) -> Tensor:
    """The mean window embedding of each task: (B, C) -> (n_tasks, C)."""
    owner = owner.long()
    total = torch.zeros(n_tasks, traj_c.shape[-1], dtype=traj_c.dtype, device=traj_c.device)
    total = total.index_add(0, owner, traj_c)
    count = torch.bincount(owner, minlength=n_tasks).clamp(min=1).to(traj_c.dtype)
    return total / count.unsqueeze(-1)


def contrastive_grounding(text_c: Tensor, traj_c: Tensor, owner: Tensor, temperature: float,
                          text_pos: Tensor | None = None) -> tuple[Tensor, dict[str, float]]:
    """L_contrastive = L_text-traj + L_text-text over the step's T tasks (paper eq. text-traj, text-text).

    text_c: (T, C) g(z_d), one description per task; traj_c: (T*K, C) window embeddings;
    owner: (T*K,). The K windows of a task are averaged into one trajectory embedding, so each
    task has exactly one positive and the candidate sets are the T tasks of the step (the other
    tasks' trajectories and descriptions are the negatives; no window of the same task is
    counted as a negative). text_pos: (T, C) g(z_d') of another training description of each
    task, the text-text positives; None uses text_c itself, the paper's literal
    sim(z_d, z_d) numerator (the term then only pushes the tasks' descriptions apart).
    One task per step gives zero (a softmax over one candidate)."""
    traj_task = task_means(traj_c, owner, text_c.shape[0])
    text_traj = info_nce(text_c, traj_task, temperature)
    text_text = info_nce(text_c, text_c if text_pos is None else text_pos, temperature)
    total = text_traj + text_text
    return total, {"ground/text_traj": float(text_traj.detach()), "ground/text_text": float(text_text.detach())}


def grounding_loss(options: GroundingOptions, text_c: Tensor, traj_c: Tensor | None, owner: Tensor | None,
                   text_pos: Tensor | None = None) -> tuple[Tensor, dict[str, float]]:
    """lambda_g * L_ground, ready to add to the BC loss, and its unweighted parts for logging.

    options.grounding picks L_ground: "none" -> a zero tensor (traj_c/owner unused, may be None),
    "mse" -> `mse_grounding`, "contrastive" -> `contrastive_grounding`. The logs hold the
    unweighted value as "ground/<variant>" (plus the contrastive parts)."""
    if options.grounding == "none":
        return text_c.new_zeros(()), {}
    if traj_c is None or owner is None:
        raise TenetError(f"--grounding {options.grounding} needs trajectory embeddings")
    if options.grounding == "mse":
        value = mse_grounding(text_c, traj_c, owner)
        logs: dict[str, float] = {}
    elif options.grounding == "contrastive":
        value, logs = contrastive_grounding(text_c, traj_c, owner, options.temperature, text_pos)
    else:
        raise TenetError(f"--grounding must be one of {', '.join(GROUNDINGS)} (got {options.grounding!r})")
    logs = {f"ground/{options.grounding}": float(value.detach()), **logs}
    return options.ground_weight * value, logs
