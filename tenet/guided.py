"""Policy-guided collection: a trained checkpoint's per-task policies steer the MPPI expert.

Why: MPPI's labels are a noisy function of the state (its warm-started plan carries past random
draws), so cloning them directly stalls far below the expert (Cheetah-Dir, Dec 2026: an MLP fitted
to 16 episodes explains ~18% of the held-out label variance).  With the policy's own rollout as
the nominal plan each step (experts/mppi.py `prior_plan`), the label is the policy's action plus the
planner's improvement; fitting those labels, re-collecting with the new policy and repeating is an
approximate policy iteration with the planner as the improvement operator (in the spirit of
PLATO / DAgger-with-MPC).  `tenet-train --guided-rounds R` runs the loop.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

import numpy as np

from tenet.data import Guide
from tenet.errors import TenetError


def guide_from_checkpoint(checkpoint: str | Path, suite, tasks: list[str], encoder=None,
                          iterations: int = 1) -> Guide:
    """Each task's policy for its first training (L0) description, as a float64 numpy prior;
    the expert runs `iterations` planner iterations per step on top of it."""
    from tenet.codegen.instantiate import instantiate, load
    from tenet.policy import reference_act

    ckpt = load(checkpoint)
    if ckpt.suite != suite.name:
        raise TenetError(f"guide checkpoint is for {ckpt.suite}, not {suite.name}")
    sentences = [suite.descriptions(t, "l0")[0] for t in tasks]
    embeddings = encoder.embed(sentences) if encoder is not None else [None] * len(tasks)
    digest = hashlib.sha256()
    priors = {}
    for task, sentence, z in zip(tasks, sentences, embeddings):
        pol = instantiate(ckpt, sentence, embedding=z)
        for arr in (pol.flat, pol.obs_mean, pol.obs_std):
            digest.update(np.ascontiguousarray(arr).tobytes())
        digest.update(task.encode())
        # float64 once here: reference_act would otherwise convert the weights at every call
        # (H calls per planned step); its outputs are the same either way.
        as64 = [np.asarray(x, np.float64) for x in (pol.flat, pol.obs_mean, pol.obs_std)]
        priors[task] = functools.partial(reference_act, pol.spec, *as64)
    if iterations != 1:  # 1 adds nothing, so the datasets of one-iteration guides keep their names
        digest.update(f"prior_iterations={iterations}".encode())
    return Guide(tag=digest.hexdigest()[:10], priors=priors, iterations=iterations)
