"""Parallel collection reports every episode to the progress bar (workers send them on a queue)."""

from __future__ import annotations

import numpy as np

from tenet.data import collect, naming, store
from tenet.suites import get_suite


def test_two_workers_tick_the_bar_per_episode(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("TENET_CACHE", str(tmp_path))
    s = get_suite("mt10")
    tasks = ["reach-v3", "drawer-close-v3"]
    did = collect.collect(s, 2, 0.0, 1, tasks=tasks, workers=2, progress=True)
    err = capsys.readouterr().err
    assert "mt10 demos (0/2 tasks cached)" in err and "4/4" in err  # 2 tasks x 2 episodes, all counted
    assert "reach-v3" in err or "drawer-close-v3" in err  # the postfix names a finished task
    demos = store.read_dataset(did, s, only_success=False)
    assert len(np.unique(demos.episode_index)) == 4
