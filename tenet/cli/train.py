"""tenet-train: behaviour cloning (tenet/train.py), optionally with a recipe (tenet/recipes/).

Options come from four dataclasses: TrainConfig (plain cloning), GroundingOptions (Grounded TeNet),
GuidedOptions (policy-guided rounds) and RotateOptions (Ant-Dir's heading rotation); all are
recorded in the checkpoint's train_args.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import asdict

from tenet.cli import keep_freed_memory, limit_threads, run_main
from tenet.cli.options import add_options, from_namespace
from tenet.grounding import GroundingOptions, check_grounding
from tenet.recipes.guided import GuidedOptions, check_guided, train_guided
from tenet.recipes.rotation import RotateOptions, augment_by_rotation
from tenet.suites.locomotion.symmetry import check_yaw_symmetric
from tenet.train import PROG, TrainConfig, check_config, train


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
    command = "tenet-train " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    suite = check_config(config)
    check_grounding(grounding)
    check_guided(guided, suite)
    if rotation.rotate:
        check_yaw_symmetric(suite)
    limit_threads(config.threads)
    keep_freed_memory()  # ~10% less CPU per step: no page faults re-mapping the same activations
    augment = augment_by_rotation if rotation.rotate else None
    recipe_args = {**asdict(grounding), **asdict(rotation)}
    if guided.guided_rounds:
        train_guided(config, guided, command, augment, recipe_args, grounding)
    else:
        train(config, command, augment, {**asdict(guided), **recipe_args}, grounding)
    return 0


def main(argv: list[str] | None = None) -> None:
    run_main(_main, PROG, argv)


if __name__ == "__main__":
    main()
