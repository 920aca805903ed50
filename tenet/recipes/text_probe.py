"""How much of a task's number can be read off the frozen encoder's embedding of a sentence?

A linear (ridge) readout is fitted from the embeddings of the training sentences to the training
goals (Cheetah-Vel: velocity; Ant-Dir: the direction's (cos, sin)) and applied to the held-out
sentences of the held-out goals.  Its error is a floor for a direct TeNet policy: a hypernetwork
conditioned on the same embedding must tell the held-out targets apart from the same vectors.
The ridge weight is chosen by leave-one-goal-out cross-validation on the training goals, never on
the held-out ones.

    python -m tenet.cli.text_probe --suite cheetah-vel [--encoder DIR] [--levels L0,L1,L2]
"""

from __future__ import annotations

import numpy as np

from tenet.errors import TenetError
from tenet.evaluate import LEVELS
from tenet.suites import SUITE_NAMES, get_suite, suite_class
from tenet.text import load_encoder

PROG = "tenet-text-probe"
RIDGES = (1e-4, 1e-3, 1e-2, 1e-1, 1.0)
PROBED_QUANTITIES = ("velocity", "heading")  # goals that are a continuous number
PROBED_SUITES = tuple(n for n in SUITE_NAMES if suite_class(n).goal_quantity in PROBED_QUANTITIES)


def _quantity(suite_name: str) -> str | None:
    return suite_class(suite_name).goal_quantity if suite_name in SUITE_NAMES else None


def check_probed_suite(suite_name: str) -> None:
    if _quantity(suite_name) not in PROBED_QUANTITIES:
        raise TenetError(f"the text probe needs a suite with a continuous goal ({', '.join(PROBED_SUITES)}), "
                         f"not {suite_name}")


def goal_targets(suite_name: str, goals: np.ndarray) -> np.ndarray:
    """What the readout predicts: velocity (n, 1), or a direction as (cos, sin) (n, 2)."""
    check_probed_suite(suite_name)
    if _quantity(suite_name) == "velocity":
        return goals[:, None]
    rad = np.deg2rad(goals)
    return np.stack([np.cos(rad), np.sin(rad)], axis=1)


def read_out(suite_name: str, predicted: np.ndarray) -> np.ndarray:
    """The goal a prediction stands for: m/s, or a heading in degrees [0, 360)."""
    if _quantity(suite_name) == "velocity":
        return predicted[:, 0]
    return np.rad2deg(np.arctan2(predicted[:, 1], predicted[:, 0])) % 360.0


def goal_error(suite_name: str, predicted: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """|predicted - instructed| in the goal's unit: m/s, or degrees of heading."""
    difference = read_out(suite_name, predicted) - goals
    if _quantity(suite_name) == "velocity":
        return np.abs(difference)
    return np.abs((difference + 180.0) % 360.0 - 180.0)


def ridge_fit(x: np.ndarray, y: np.ndarray, ridge: float) -> np.ndarray:
    """Weights (dim + 1, k) of y ~ [x, 1] w, the intercept unpenalised."""
    a = np.c_[x, np.ones(len(x))]
    penalty = ridge * np.eye(a.shape[1])
    penalty[-1, -1] = 0.0
    return np.linalg.solve(a.T @ a + penalty, a.T @ y)


def ridge_predict(w: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.c_[x, np.ones(len(x))] @ w


def choose_ridge(suite_name: str, x: np.ndarray, goals: np.ndarray) -> tuple[float, dict[float, float]]:
    """Leave-one-goal-out mean error of each ridge weight on the training sentences."""
    y = goal_targets(suite_name, goals)
    scores = {}
    for ridge in RIDGES:
        errors = []
        for g in np.unique(goals):
            held = goals == g
            w = ridge_fit(x[~held], y[~held], ridge)
            errors.append(goal_error(suite_name, ridge_predict(w, x[held]), goals[held]).mean())
        scores[ridge] = float(np.mean(errors))
    return min(scores, key=scores.get), scores


def probe(suite_name: str, encoder_name: str, levels: list[str]) -> dict:
    suite = get_suite(suite_name)
    check_probed_suite(suite.name)  # before the encoder loads
    encoder = load_encoder(encoder_name)
    train_texts, train_goals = [], []
    for task in suite.train_tasks:
        for text in suite.descriptions(task, "l0"):
            train_texts.append(text)
            train_goals.append(suite.goal(task))
    x = encoder.embed(train_texts, prog=PROG).astype(np.float64)
    goals = np.array(train_goals, dtype=np.float64)
    ridge, cv = choose_ridge(suite.name, x, goals)
    w = ridge_fit(x, goal_targets(suite.name, goals), ridge)
    train_error = float(goal_error(suite.name, ridge_predict(w, x), goals).mean())
    result = {"suite": suite.name, "encoder": encoder.id, "ridge": ridge, "cv_error": cv,
              "train_error": train_error, "levels": {}}
    for level in levels:
        per_task = {}
        for task in suite.test_tasks:
            texts = suite.descriptions(task, LEVELS[level])
            xt = encoder.embed(texts, prog=PROG).astype(np.float64)
            g = np.full(len(texts), suite.goal(task))
            pred = ridge_predict(w, xt)
            per_task[task] = {"instructed": float(suite.goal(task)),
                              "read_out_mean": float(read_out(suite.name, pred).mean()),
                              "error": float(goal_error(suite.name, pred, g).mean())}
        result["levels"][level] = {"per_task": per_task,
                                   "mean_error": float(np.mean([v["error"] for v in per_task.values()]))}
    return result


def report(result: dict) -> str:
    unit = "m/s" if _quantity(result["suite"]) == "velocity" else "deg"
    lines = [f"{PROG}: {result['suite']}, encoder {result['encoder']}; ridge {result['ridge']:g} chosen by "
             f"leave-one-goal-out CV on the training sentences (CV error {result['cv_error'][result['ridge']]:.3f} "
             f"{unit}; train error {result['train_error']:.3f} {unit})"]
    for level, block in result["levels"].items():
        lines.append(f"[{level}] task            instructed   linear read-out (mean)   |error| ({unit})")
        for task, v in block["per_task"].items():
            lines.append(f"     {task:16s} {v['instructed']:9.3f}   {v['read_out_mean']:12.3f}   {v['error']:14.3f}")
        lines.append(f"     mean error {block['mean_error']:.3f} {unit} (over the held-out sentences of each goal)")
    return "\n".join(lines)
