"""tenet-train: behaviour cloning (tenet/train.py), optionally with a recipe (tenet/recipes/).

Options come from four dataclasses: TrainConfig (plain cloning), GroundingOptions (Grounded TeNet),
GuidedOptions (policy-guided rounds) and RotateOptions (Ant-Dir's heading rotation); all are
recorded in the checkpoint's train_args.

Under torchrun (`torchrun --nproc-per-node P --standalone -m tenet.cli.train ...`) each step's tasks
are split over the P processes (tenet/distributed.py); rank 0 writes the checkpoint and the bar.
--task-loss-norm running (its task scale needs every rank's errors first) and guided rounds
(collection between fits) are refused there; everything else, grounding and --quantities included,
trains as in one process.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import asdict, replace

from tenet import distributed

from tenet.cli import keep_freed_memory, limit_threads, run_main
from tenet.cli.options import add_options, from_namespace
from tenet.grounding import GroundingOptions, check_grounding
from tenet.recipes.guided import GuidedOptions, check_guided, train_guided
from tenet.recipes.rotation import RotateOptions, augment_by_rotation
from tenet.suites.locomotion.symmetry import check_yaw_symmetric
from tenet.errors import TenetError
from tenet.train import PROG, TrainConfig, check_config, run_tasks, train


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description="Train Direct TeNet by behaviour cloning.")
    for options in (TrainConfig, GroundingOptions, GuidedOptions, RotateOptions):
        add_options(parser, options, show_defaults=True)
    return parser


def _main(argv: list[str] | None) -> int:
    namespace = build_parser().parse_args(argv)
    config = from_namespace(TrainConfig, namespace)
    guided = from_namespace(GuidedOptions, namespace)
    rotation = from_namespace(RotateOptions, namespace)
    grounding = from_namespace(GroundingOptions, namespace)
    args = " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    command = f"tenet-train {args}"
    if distributed.launched():  # the checkpoint records how it was launched
        command = f"torchrun --nproc-per-node {distributed.env_world_size()} -m tenet.cli.train {args}"
    try:
        suite = check_config(config)
        check_grounding(grounding)
        check_guided(guided, suite)
        if rotation.rotate:
            check_yaw_symmetric(suite)
        if distributed.launched():
            check_distributed(config, guided, len(run_tasks(config, suite)))
    except TenetError:
        if distributed.env_rank() != 0:
            sys.exit(2)  # every rank finds the same fault: rank 0 alone says it, in one line
        raise
    limit_threads(config.threads)
    group = distributed.setup(config.device)
    if group is not None and not group.is_main:
        config = replace(config, progress=False)
    try:
        _run(config, guided, rotation, grounding, command)
    finally:
        distributed.teardown()
    return 0


def check_distributed(config: TrainConfig, guided: GuidedOptions, n_tasks: int) -> None:
    """Refuse, before the process group forms, what a split step cannot do."""
    if config.task_loss_norm == "running":
        raise TenetError("--task-loss-norm running is not supported under torchrun (its task scale needs every "
                         "rank's errors): train it in one process")
    if guided.guided_rounds:
        raise TenetError("--guided-rounds is not supported under torchrun (it collects between fits): train it in "
                         "one process")
    distributed.check_launch(min(config.tasks_per_step, n_tasks))


def _run(config: TrainConfig, guided: GuidedOptions, rotation: RotateOptions, grounding: GroundingOptions,
         command: str) -> None:
    keep_freed_memory()  # ~10% less CPU per step: no page faults re-mapping the same activations
    augment = augment_by_rotation if rotation.rotate else None
    recipe_args = {**asdict(grounding), **asdict(rotation)}
    if guided.guided_rounds:
        train_guided(config, guided, command, augment, recipe_args, grounding)
    else:
        train(config, command, augment, {**asdict(guided), **recipe_args}, grounding)


def main(argv: list[str] | None = None) -> None:
    run_main(_main, PROG, argv)


if __name__ == "__main__":
    main()
