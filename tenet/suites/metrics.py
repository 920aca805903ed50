"""Per-episode and per-task metrics that depend on what a suite's goal is (evaluation hooks).

Return suites report the episode return; Cheetah-Vel also the achieved velocity (the mean forward
velocity over the last 20 steps, Prompt-DT's and the paper's) against the instructed one, Ant-Dir
the walked heading (the direction of the torso's displacement) against the instructed heading.
Suites call these from their `summarize` hook; evaluate.py records the per-step quantities.
"""

from __future__ import annotations

import numpy as np

from tenet.errors import TenetError

VELOCITY_WINDOW = 20  # achieved velocity = mean forward velocity over the last 20 steps (the paper's)


def achieved_velocity(velocities, window: int = VELOCITY_WINDOW) -> float:
    """Mean of the last `window` per-step forward velocities (all of them if the episode is shorter)."""
    v = np.asarray(velocities, dtype=np.float64).ravel()
    if v.size == 0:
        raise TenetError("achieved velocity of an empty episode")
    return float(v[-window:].mean())


def walked_heading(start: tuple[float, float], end: tuple[float, float]) -> float:
    """Direction of the displacement start -> end in degrees, [0, 360), counterclockwise from +x."""
    return float(np.degrees(np.arctan2(end[1] - start[1], end[0] - start[0])) % 360.0)


def heading_error(walked: np.ndarray, heading: float) -> np.ndarray:
    """Absolute angle between walked headings and the instructed one, in [0, 180] degrees."""
    return np.abs((np.asarray(walked, np.float64) - heading + 180.0) % 360.0 - 180.0)


def summarize_success(episodes: list[dict]) -> dict:
    """Success-suite metrics of one (level, task) cell."""
    return {
        "success": float(np.mean([r["success"] for r in episodes])),
        "mean_steps": float(np.mean([r["steps"] for r in episodes])),
        "mean_return": float(np.mean([r["return"] for r in episodes])),
    }


def summarize_returns(episodes: list[dict], instructed: float | None = None, heading: float | None = None) -> dict:
    """Return-suite metrics of one (level, task) cell: mean/std return, and with `instructed` the
    achieved velocity mean/std and mean |achieved - instructed| over the episodes; with `heading`
    (degrees) the mean angle between the walked headings and it."""
    returns = np.array([r["return"] for r in episodes], dtype=np.float64)
    out = {
        "episodes": len(episodes),
        "mean_return": float(returns.mean()),
        "std_return": float(returns.std()),
        "mean_steps": float(np.mean([r["steps"] for r in episodes])),
        "returns": [round(float(r), 4) for r in returns],
    }
    if instructed is not None:
        v = np.array([r["achieved_velocity"] for r in episodes], dtype=np.float64)
        out.update(
            instructed_velocity=float(instructed),
            achieved_velocity_mean=float(v.mean()),
            achieved_velocity_std=float(v.std()),
            velocity_abs_error=float(np.mean(np.abs(v - instructed))),
            achieved_velocities=[round(float(x), 4) for x in v],
        )
    if heading is not None:
        walked = np.array([r["walked_heading"] for r in episodes], dtype=np.float64)
        out.update(instructed_heading=float(heading), heading_abs_error=float(heading_error(walked, heading).mean()),
                   walked_headings=[round(float(x), 2) for x in walked])
    return out
