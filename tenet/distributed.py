"""Training under torch.distributed, launched by torchrun: the process group and the step's split.

    torchrun --nproc-per-node 2 --standalone -m tenet.cli.train --suite mt10 ...
    tenet-train --nproc 2 --suite mt10 ...    # the same launch, after the options are checked here

Each rank draws the step's tasks, sentences and states from the same seeded RNG, so every rank
knows the whole global batch. The split follows the model: the hypernetwork (text -> theta, ~64 x
the policy's size in the dense head, but one row per task) runs whole on every rank, while the
generated policies' forward and backward over their B demo states each (most of a step's work) run
on the rank that owns the task (`share`, a contiguous block). Each rank's gradient with respect to
its tasks' theta is exchanged (`gather_rows`: T x P floats, far fewer than the hypernetwork's
gradient) and every rank then runs the same hypernetwork backward and optimiser step as one
process on the global batch. No reduction order differs from one process's, so P = 2 matches P = 1
to float rounding of a few ulps (tests/test_ddp.py), where summing per-rank weight gradients would
not: Adam amplifies the last-bit differences of near-zero gradients. Rank 0 alone writes the
checkpoint, the log lines and the progress bar.

Only a process started by torchrun (WORLD_SIZE, RANK and LOCAL_RANK in its environment) imports
torch.distributed, or `launch` (`tenet-train --nproc`): the single-process path neither pays for it nor
changes. gloo on CPU, nccl with `--device cuda` (one GPU per rank, cuda:LOCAL_RANK). `launch` runs
torchrun's own code (torch.distributed.run) in this process once the options are known good, so a
launch that cannot work ends in one line and exit 2 before any process starts, where torchrun
itself would start the ranks, watch each exit 2 and exit 1.
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterator

import torch

from tenet.errors import TenetError

_ENV = ("WORLD_SIZE", "RANK", "LOCAL_RANK")


def launched() -> bool:
    """Whether this process was started by torchrun (or another launcher setting its variables)."""
    return all(v in os.environ for v in _ENV)


def env_rank() -> int:
    """This process's rank from torchrun's variables (0 when not launched)."""
    return int(os.environ.get("RANK", "0")) if launched() else 0


def env_world_size() -> int:
    """The number of processes from torchrun's variables (1 when not launched)."""
    return int(os.environ.get("WORLD_SIZE", "1")) if launched() else 1


@dataclass(frozen=True)
class Group:
    """This rank's place in the process group."""

    rank: int
    world_size: int
    local_rank: int
    device: str

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def share(self, n: int) -> slice:
        """This rank's contiguous block of n items (np.array_split's blocks: the first n % P get one more)."""
        base, extra = divmod(n, self.world_size)
        start = self.rank * base + min(self.rank, extra)
        return slice(start, start + base + (1 if self.rank < extra else 0))

    def gather_rows(self, local: torch.Tensor, part: slice, n: int) -> torch.Tensor:
        """(n, ...) on every rank from each rank's rows `part` of it: an all_reduce of zero-padded
        blocks, exact because every entry is one rank's value plus zeros."""
        import torch.distributed as dist

        full = local.new_zeros((n, *local.shape[1:]))
        full[part] = local
        dist.all_reduce(full, op=dist.ReduceOp.SUM)
        return full

    def sum(self, values: torch.Tensor) -> torch.Tensor:
        """A small tensor summed over ranks (the step's logged loss terms)."""
        import torch.distributed as dist

        out = values.detach().clone()
        dist.all_reduce(out, op=dist.ReduceOp.SUM)
        return out

    def barrier(self) -> None:
        import torch.distributed as dist

        dist.barrier()


_current: Group | None = None


def current() -> Group | None:
    """The process group set up by `setup`, or None in a single process."""
    return _current


def check_launch(tasks_per_step: int, nproc: int | None = None) -> None:
    """Refuse a launch the step cannot be split over: more processes than tasks per step, whether
    torchrun started them or `--nproc` is about to (nproc)."""
    if nproc is None:
        world = env_world_size()
        if world > tasks_per_step:
            raise TenetError(f"torchrun started {world} processes but a step has only {tasks_per_step} tasks: use "
                             f"at most {tasks_per_step} processes (--nproc-per-node) or raise --tasks-per-step")
        return
    if nproc < 1:
        raise TenetError(f"--nproc must be at least 1 (got {nproc})")
    if nproc > tasks_per_step:
        raise TenetError(f"--nproc {nproc}: a step has only {tasks_per_step} tasks to split: use at most "
                         f"{tasks_per_step} processes or raise --tasks-per-step")


def launch(nproc: int, module: str, args: list[str]) -> int:
    """`torchrun --nproc-per-node nproc --standalone -m module args` in this process; -> exit code
    (0, or the first failed rank's: 2 when it refused, in its own one line)."""
    from torch.distributed.elastic.multiprocessing.api import SignalException
    from torch.distributed.elastic.multiprocessing.errors import ChildFailedError
    from torch.distributed.run import parse_args, run

    try:
        run(parse_args(["--nproc-per-node", str(nproc), "--standalone", "-m", module, *args]))
    except ChildFailedError as exc:
        _, failure = exc.get_first_failure()
        return failure.exitcode if failure.exitcode > 0 else 1
    except SignalException as exc:  # Ctrl-C or a kill: the launcher stopped the ranks
        return 128 + int(exc.sigval)
    return 0


def setup(device: str = "cpu") -> Group | None:
    """Join torchrun's process group (gloo on CPU, nccl on CUDA); None when not launched by torchrun.

    Ranks other than 0 get their stdout sent to /dev/null: one log, from rank 0. Their stderr stays,
    so a rank's own failure is still seen."""
    global _current
    if not launched():
        return None
    import torch.distributed as dist

    rank, world, local = (int(os.environ[v]) for v in ("RANK", "WORLD_SIZE", "LOCAL_RANK"))
    if device == "cuda":
        torch.cuda.set_device(local)
        device = f"cuda:{local}"
    dist.init_process_group(backend="nccl" if device.startswith("cuda") else "gloo")
    _current = Group(rank=rank, world_size=world, local_rank=local, device=device)
    if rank != 0:
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - lives as long as the process
    return _current


def teardown() -> None:
    global _current
    if _current is not None:
        import torch.distributed as dist

        dist.destroy_process_group()
        _current = None


@contextmanager
def rank_zero_first() -> Iterator[None]:
    """Rank 0 runs the block first (collects demos, fills the embedding cache), the others after it,
    reading what it cached; a no-op in a single process."""
    group = current()
    if group is not None and not group.is_main:
        group.barrier()
    yield
    if group is not None and group.is_main:
        group.barrier()
