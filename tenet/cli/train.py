"""tenet-train: behaviour cloning (tenet/train.py), optionally with a recipe (tenet/recipes/).

Options come from four dataclasses: TrainConfig (plain cloning), GroundingOptions (Grounded TeNet),
GuidedOptions (policy-guided rounds) and RotateOptions (Ant-Dir's heading rotation); all are
recorded in the checkpoint's train_args. A fifth, LaunchOptions (--nproc), says how to start the
run and is not.

Under torchrun (`torchrun --nproc-per-node P --standalone -m tenet.cli.train ...`, or `tenet-train
--nproc P ...`, which checks the options and P first and then makes that very launch) each step's
tasks are split over the P processes (tenet/distributed.py); rank 0 writes the checkpoint and the
bar. --task-loss-norm running (its task scale needs every rank's errors first) and guided rounds
(collection between fits) are refused there; everything else, grounding and --quantities included,
trains as in one process.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from dataclasses import asdict, dataclass, replace

import torch

from tenet import distributed

from tenet.cli import keep_freed_memory, limit_threads, run_main
from tenet.cli.options import add_options, from_namespace, option
from tenet.grounding import GroundingOptions, check_grounding, resolve_grounding
from tenet.paths import check_output_path
from tenet.recipes.guided import GuidedOptions, check_guided, train_guided
from tenet.recipes.rotation import RotateOptions, augment_by_rotation
from tenet.suites.locomotion.symmetry import check_yaw_symmetric
from tenet.text import resolve_encoder_path
from tenet.errors import TenetError
from tenet.train import PROG, TrainConfig, check_config, run_tasks, train


MODULE = "tenet.cli.train"  # what the launched ranks run


@dataclass
class LaunchOptions:
    """How to start the training; not a training setting, so not in the checkpoint's train_args."""

    nproc: int | None = option(None, "train in P processes: checks the options and P (1 <= P <= tasks per step) "
                                     "here, then launches torchrun --nproc-per-node P --standalone -m "
                                     f"{MODULE} with the other options (P = 1: this process)", metavar="P")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description="Train Direct TeNet by behaviour cloning.")
    for options in (TrainConfig, GroundingOptions, GuidedOptions, RotateOptions, LaunchOptions):
        add_options(parser, options, show_defaults=True)
    return parser


def _main(argv: list[str] | None) -> int:
    namespace = build_parser().parse_args(argv)
    config = from_namespace(TrainConfig, namespace)
    guided = from_namespace(GuidedOptions, namespace)
    rotation = from_namespace(RotateOptions, namespace)
    grounding = from_namespace(GroundingOptions, namespace)
    nproc = from_namespace(LaunchOptions, namespace).nproc
    words = list(sys.argv[1:] if argv is None else argv)
    args = " ".join(shlex.quote(a) for a in words)
    command = f"tenet-train {args}"
    if distributed.launched():  # the checkpoint records how it was launched
        command = f"torchrun --nproc-per-node {distributed.env_world_size()} -m {MODULE} {args}"
    try:
        if nproc is not None and distributed.launched():
            raise TenetError("--nproc launches torchrun itself: give it without torchrun, or drop it")
        suite = check_config(config)
        check_grounding(grounding)
        check_guided(guided, suite)
        if rotation.rotate:
            check_yaw_symmetric(suite)
        if distributed.launched() or (nproc is not None and nproc != 1):
            check_distributed(config, guided, len(run_tasks(config, suite)), nproc)
    except TenetError:
        if distributed.env_rank() != 0:
            sys.exit(2)  # every rank finds the same fault: rank 0 alone says it, in one line
        raise
    if nproc is not None and nproc > 1:
        return launch(nproc, config, words)
    limit_threads(config.threads)
    group = distributed.setup(config.device)
    if group is not None and not group.is_main:
        config = replace(config, progress=False)
    try:
        _run(config, guided, rotation, grounding, command)
        if group is not None:
            group.barrier()  # no rank leaves the group while another still works (rank 0 writes the file)
    finally:
        distributed.teardown()
    return 0


def check_distributed(config: TrainConfig, guided: GuidedOptions, n_tasks: int, nproc: int | None = None) -> None:
    """Refuse, before the process group forms (or, for --nproc, before any process starts), what a
    split step cannot do."""
    distributed.check_launch(min(config.tasks_per_step, n_tasks), nproc)
    if config.task_loss_norm == "running":
        raise TenetError("--task-loss-norm running is not supported under torchrun or --nproc (its task scale needs "
                         "every rank's errors): train it in one process")
    if guided.guided_rounds:
        raise TenetError("--guided-rounds is not supported under torchrun or --nproc (it collects between fits): "
                         "train it in one process")
    if nproc is not None and config.device == "cuda" and nproc > torch.cuda.device_count():
        raise TenetError(f"--nproc {nproc} --device cuda: one GPU per process, and torch sees "
                         f"{torch.cuda.device_count()}")
    if nproc is not None:  # what the ranks would find only after starting, each saying it
        resolve_encoder_path(config.encoder)
        if config.out:
            check_output_path(config.out, "--out")


def launch(nproc: int, config: TrainConfig, words: list[str]) -> int:
    """The checked options, less --nproc, on nproc ranks under torchrun's launcher; -> its exit code.
    The ranks record the command the torchrun route records, so the checkpoint is the same."""
    os.environ.setdefault("OMP_NUM_THREADS", str(config.threads))  # what torchrun would set, and warn of
    return distributed.launch(nproc, MODULE, without_nproc(words))


def without_nproc(words: list[str]) -> list[str]:
    """The command line less --nproc P (also --nproc=P and abbreviations argparse accepted, --np P)."""
    out, skip = [], False
    for word in words:
        if skip:
            skip = False
            continue
        name, eq, _ = word.partition("=")
        if len(name) >= 4 and "--nproc".startswith(name):
            skip = not eq
            continue
        out.append(word)
    return out


def _run(config: TrainConfig, guided: GuidedOptions, rotation: RotateOptions, grounding: GroundingOptions,
         command: str) -> None:
    keep_freed_memory()  # ~10% less CPU per step: no page faults re-mapping the same activations
    augment = augment_by_rotation if rotation.rotate else None
    grounding = resolve_grounding(grounding, config.cond_dim)
    recipe_args = {**asdict(grounding), **asdict(rotation)}
    if guided.guided_rounds:
        train_guided(config, guided, command, augment, recipe_args, grounding)
    else:
        train(config, command, augment, {**asdict(guided), **recipe_args}, grounding)


def main(argv: list[str] | None = None) -> None:
    run_main(_main, PROG, argv)


if __name__ == "__main__":
    main()
