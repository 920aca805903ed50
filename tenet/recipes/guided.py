"""Policy-guided rounds: a trained checkpoint's per-task policies steer the MPPI expert.

Why: MPPI's labels are a noisy function of the state (its warm-started plan carries past random
draws), so cloning them directly stalls far below the expert (docs/notes/2026-12-cheetah.md).
With the policy's own rollout as the nominal plan each step (experts/mppi.py `prior_plan`), the
label is the policy's action plus the planner's improvement; fitting those labels, re-collecting
with the new policy and repeating is an approximate policy iteration with the planner as the
improvement operator (in the spirit of PLATO / DAgger-with-MPC).  `tenet-train --guided-rounds R`
runs the loop: each round's checkpoint is kept beside the final one (`<out>.round<k>`).
"""

from __future__ import annotations

import functools
import hashlib
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from tenet.checkpoint import load_checkpoint, resolve_checkpoint
from tenet.cli.options import option
from tenet.data.collect import Guide, load_demos
from tenet.data.store import Demos, concat_demos
from tenet.errors import TenetError
from tenet.grounding import GroundingOptions
from tenet.policy import reference_act
from tenet.suites import Suite
from tenet.text import TextEncoder, load_encoder
from tenet.train import PROG, Augment, TrainConfig, check_config, fit, plain_demos, plan_run


@dataclass
class GuidedOptions:
    guided_rounds: int = option(0, "policy-guided rounds (locomotion): collect with MPPI steered by the last policy, "
                                   "refit, repeat (tenet/recipes/guided.py); 0 = plain behaviour cloning of the "
                                   "expert demos")
    guided_episodes: int = option(8, "episodes per task collected in each guided round")
    guided_keep: int = option(3, "each guided round fits the data of this many latest guided rounds")
    guided_steps: int = option(0, "optimiser steps of each guided round's fit (0 = --steps); guided labels are a "
                                  "function of the state, so longer fits help there where they hurt on plain MPPI "
                                  "labels")
    guided_from: str = option("", "steer the first guided round with this checkpoint (shipped name or path) instead "
                                  "of fitting round 0 to the plain demos: continues an earlier guided run with other "
                                  "round settings")
    guided_iterations: int = option(1, "planner iterations per guided step on top of the policy's rollout: a larger "
                                       "improvement per round at proportional collection cost (the guided datasets' "
                                       "names record it when not 1)")


def check_guided(options: GuidedOptions, suite: Suite) -> None:
    """Refuse bad round settings before any data is collected."""
    o = options
    if o.guided_rounds < 0 or o.guided_episodes <= 0 or o.guided_keep <= 0 or o.guided_steps < 0 \
            or o.guided_iterations <= 0:
        raise TenetError("--guided-rounds and --guided-steps must be >= 0, --guided-episodes, --guided-keep and "
                         "--guided-iterations positive")
    if o.guided_rounds and suite.expert_name != "mppi":
        raise TenetError(f"--guided-rounds needs a planning expert (locomotion suites), not {suite.name}")
    if o.guided_from and not o.guided_rounds:
        raise TenetError("--guided-from needs --guided-rounds (it only steers guided rounds)")


def guide_from_checkpoint(checkpoint: str | Path, suite: Suite, tasks: list[str], encoder: TextEncoder | None = None,
                          iterations: int = 1) -> Guide:
    """Each task's policy for its first training (L0) description, as a float64 numpy prior;
    the expert runs `iterations` planner iterations per step on top of it."""
    ckpt = load_checkpoint(checkpoint)
    if ckpt.suite != suite.name:
        raise TenetError(f"guide checkpoint is for {ckpt.suite}, not {suite.name}")
    sentences = [suite.descriptions(t, "l0")[0] for t in tasks]
    encoder = encoder or load_encoder(ckpt.encoder, ckpt.pooling)
    embeddings = np.asarray(encoder.embed(sentences), dtype=np.float32)
    obs_mean = np.ascontiguousarray(ckpt.obs_mean, dtype=np.float32)
    obs_std = np.ascontiguousarray(ckpt.obs_std, dtype=np.float32)
    digest = hashlib.sha256()
    priors = {}
    for task, sentence, z in zip(tasks, sentences, embeddings):
        # one task per call, as the exporter instantiates: the guide's tag hashes these exact bits
        flat = np.ascontiguousarray(ckpt.instantiate(z[None, :], [sentence])[0], dtype=np.float32)
        if not np.all(np.isfinite(flat)):
            raise TenetError(f"the guide checkpoint gives non-finite policy weights for {task}")
        for arr in (flat, obs_mean, obs_std):
            digest.update(arr.tobytes())
        digest.update(task.encode())
        # float64 once here: reference_act would otherwise convert the weights at every call
        # (H calls per planned step); its outputs are the same either way.
        as64 = [np.asarray(x, np.float64) for x in (flat, obs_mean, obs_std)]
        priors[task] = functools.partial(reference_act, ckpt.spec, *as64)
    if iterations != 1:  # 1 adds nothing, so the datasets of one-iteration guides keep their names
        digest.update(f"prior_iterations={iterations}".encode())
    return Guide(tag=digest.hexdigest()[:10], priors=priors, iterations=iterations)


def round_path(out: Path, k: int) -> Path:
    """Where guided round k's checkpoint goes, beside the final one."""
    return out.with_name(f"{out.stem}.round{k}{out.suffix}")


def train_guided(config: TrainConfig, options: GuidedOptions, command: str, augment: Augment | None = None,
                 recipe_args: dict[str, Any] | None = None, grounding: GroundingOptions | None = None) -> Path:
    """Round 0 (plain cloning, or --guided-from), then `guided_rounds` rounds, each a fresh fit to
    the latest `guided_keep` rounds' guided data."""
    suite = check_config(config)
    check_guided(options, suite)
    tasks, out = plan_run(config, suite)
    encoder = load_encoder(config.encoder, config.pooling)
    recipe_args = {**asdict(options), **(recipe_args or {})}
    if options.guided_from:
        checkpoint = resolve_checkpoint(options.guided_from)
    else:
        checkpoint = fit(config, command, suite, tasks, encoder, plain_demos(config, suite, tasks), round_path(out, 0),
                         augment=augment, recipe_args=recipe_args, grounding=grounding)
    _, dart = suite.collection(config.episodes, config.dart)
    rounds: list[Demos] = []
    round_config = replace(config, steps=options.guided_steps or config.steps)
    for k in range(1, options.guided_rounds + 1):
        guide = guide_from_checkpoint(checkpoint, suite, tasks, encoder, options.guided_iterations)
        print(f"{PROG}: guided round {k}/{options.guided_rounds}: collecting with MPPI steered by "
              f"{checkpoint} (guide {guide.tag})", flush=True)
        rounds.append(load_demos(suite, options.guided_episodes, dart_sigma=dart, seed=config.data_seed + k,
                                 tasks=tasks, workers=config.workers, progress=config.progress, guide=guide))
        kept = rounds[-options.guided_keep:]
        info = {"guided_round": k, "guide": guide.tag, "datasets": [d.dataset_id for d in kept]}
        if options.guided_from:
            info["guided_from"] = options.guided_from
        checkpoint = fit(round_config, command, suite, tasks, encoder, concat_demos(kept),
                         out if k == options.guided_rounds else round_path(out, k), info, augment=augment,
                         recipe_args=recipe_args, grounding=grounding)
    return checkpoint
