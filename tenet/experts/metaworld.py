"""Meta-World's scripted policies as experts, with clipped labels and the hidden goal restored.

The scripted policies parse the full 39-d observation, goal included.  In ML1 the policy's
observation hides the goal, so the expert rebuilds the full observation from the env's true
goal (`env.unwrapped._target_pos`); the stored observation stays goal-free.

Three scripted policies are repaired, each at a knife-edge success threshold that its clones
miss: peg-insert-side-v3 (`PegInsertSideExpert`), reach-v3 (`ReachExpert`) and stick-pull-v3
(`StickPullExpert`); two more close their gripper too early and press the object into the table:
sweep-into-v3 (`SweepIntoExpert`) and basketball-v3 (`BasketballExpert`); and three copy a failure
their clones then copy too: soccer-v3's one-axis pushes (`SoccerExpert`), push-back-v3's stall
over a dropped cube (`PushBackExpert`), disassemble-v3's off-centre grasp (`DisassembleExpert`).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from metaworld.policies import ENV_POLICY_MAP
from metaworld.policies.policy import move

# `metaworld.policies.policy.move` warns on every step whose response exceeds 1 (most steps);
# the env clips anyway and so do we, so this particular warning carries no information.
warnings.filterwarnings("ignore", message="Constant\\(s\\) may be too high")

GOAL = slice(36, 39)


class MetaWorldExpert:
    """`act(obs, env)` -> clean expert action clipped to [-1, 1], float64 (4,)."""

    def __init__(self, env_name: str, goal_hidden: bool = False):
        self.env_name = env_name
        self.goal_hidden = goal_hidden
        self.policy = ENV_POLICY_MAP[env_name]()

    def full_obs(self, obs: np.ndarray, env: Any) -> np.ndarray:
        """The observation the scripted policy expects (true goal in obs[36:39]), always a fresh
        copy: door-open-v3's and door-close-v3's scripts edit the array they are given in place,
        which would corrupt the caller's (stored) observation."""
        full = np.array(obs, dtype=np.float64)
        if self.goal_hidden:
            full[GOAL] = env.unwrapped._target_pos
        return full

    GAIN = 25.0  # gain of the hand's move towards a repaired aim (most scripts' own)

    def aim(self, full: np.ndarray, env: Any) -> np.ndarray | None:
        """Where a repaired expert steers the hand instead of the script (None: the script's)."""
        return None

    def grab(self, full: np.ndarray, env: Any) -> float | None:
        """The gripper effort a repaired expert uses instead of the script's (None: the script's)."""
        return None

    def act_raw(self, obs: np.ndarray, env: Any) -> np.ndarray:
        """The scripted policy's unclipped action (entries may exceed 1), with the hand's motion
        replaced by a move towards `aim` and the gripper effort by `grab` where a repaired expert
        gives them."""
        full = self.full_obs(obs, env)
        action = np.asarray(self.policy.get_action(full), dtype=np.float64)
        target = self.aim(full, env)
        effort = self.grab(full, env)
        if target is not None or effort is not None:
            action = action.copy()
        if target is not None:
            action[:3] = move(full[:3], to_xyz=target, p=self.GAIN)
        if effort is not None:
            action[3] = effort
        return action

    def act(self, obs: np.ndarray, env: Any) -> np.ndarray:
        return np.clip(self.act_raw(obs, env), -1.0, 1.0)


class PegInsertSideExpert(MetaWorldExpert):
    """Meta-World's peg-insert-side-v3 script with its two knife-edge thresholds made robust.

    The original (a) starts lifting only once the hand is within 2.5 cm of the peg's height, but
    a grasped peg hangs 2.1-2.6 cm below the hand, so some grasps never lift; and (b) steers the
    HAND to z = 0.16 while requiring the PEG's y-z to be within 3 cm of (hole y, 0.16), so the
    sagging peg ends 2-3 cm off and the script dithers at that boundary. Cloned policies stall
    exactly there (measured, test variations of seed 1: script 0.90, its clone 0.70). Here the
    lift threshold is 3 cm and the peg itself is steered to z = 0.15 on the hole's line; the
    rest (waypoints, gains, grip) is unchanged. Script success: test 1.00, train 0.98 (50 each).
    """

    LIFT_GAP = 0.03  # original 0.025
    PEG_Z = 0.15  # peg height aimed at while carrying (the original aims the hand at 0.16)

    def aim(self, full: np.ndarray, env: Any) -> np.ndarray:
        hand, peg, goal = full[:3], full[4:7], full[GOAL]
        hole = np.array([-0.35, goal[1], 0.16])  # the script's own hole line
        if np.linalg.norm(hand[:2] - peg[:2]) > 0.04:
            return peg + np.array([0.0, 0.0, 0.3])
        if abs(hand[2] - peg[2]) > self.LIFT_GAP:
            return peg
        # steer the peg, not the hand: aim = where the hand must be for the peg to be on the line
        on_line = np.array([hole[0], hole[1], self.PEG_Z]) + (hand - peg) * np.array([0.0, 1.0, 1.0])
        if np.linalg.norm(peg[1:] - hole[1:]) > 0.03:
            return on_line + np.array([0.4, 0.0, 0.0])
        return on_line


class ReachExpert(MetaWorldExpert):
    """Meta-World's reach-v3 script, steering the gripper's centre instead of the hand.

    The script drives the observed hand position (obs[0:3]) onto the goal, but success is judged
    at the gripper's centre (`tcp_center`, between the finger pads), which sits 4.5 cm below the
    hand: every script episode ends 4.5 cm from the goal, 5 mm inside the 5 cm success radius
    (measured on 20 test variations: final distance 0.045-0.047). A clone that ends 1 cm off in
    x-y fails (MT50 trained on the script: reach 0.68, its failures within 1 cm of the radius).
    Here the hand is aimed at goal + (hand - tcp_center), so the gripper's centre ends on the
    goal; gain and grip are the script's.
    """

    GAIN = 5.0  # the script's own

    def aim(self, full: np.ndarray, env: Any) -> np.ndarray:
        hand_above_tcp = full[:3] - np.asarray(env.unwrapped.tcp_center, dtype=np.float64)
        return full[GOAL] + hand_above_tcp


class StickPullExpert(MetaWorldExpert):
    """Meta-World's stick-pull-v3 script, pulling the thermos handle itself onto the target.

    Success needs the handle within 12 cm of the target, but the handle slides at z = 0.132 and
    the target lies at z = 0.02, 11.2 cm lower: only 4.3 cm of x-y error is allowed. The script
    pulls the HAND to target + (-5 cm, 0, 0), and the handle trails the hand by 2.5 cm in y, so
    its episodes end 3.6-4.3 cm off in x-y and far targets fail (measured on 20 test
    variations: 17 successes, all at 11.2-11.5 cm; 3 failures stuck at 12.0-12.1 cm). Here, once
    the stick is in the handle, the hand is aimed so that the handle's x-y lands on the target's;
    grasping, insertion, gains and grip are the script's.
    """

    def aim(self, full: np.ndarray, env: Any) -> np.ndarray | None:
        hand, stick, handle, goal = full[:3], full[4:7], full[11:14], full[GOAL]
        if abs(stick[0] - handle[0]) > 0.04:  # not yet in the script's "inserted, now pull" branch
            return None
        target = goal + np.array([-0.05, 0.0, 0.0])  # the script's aim, then x-y corrected
        target[:2] = goal[:2] + (hand[:2] - handle[:2])
        return target


class LateGripExpert(MetaWorldExpert):
    """A script that closes its gripper while still descending onto the object, made to keep the
    gripper open until the hand is down at the object (within CLOSE_DZ of its height and 4 cm of
    it in x-y, as the script's own test); then the script's own effort. Waypoints and gains are
    the script's."""

    CLOSE_DZ = 0.15  # the scripts' own
    EFFORT = 1.0

    def grab(self, full: np.ndarray, env: Any) -> float:
        hand, obj = full[:3], full[4:7]
        if np.linalg.norm(hand[:2] - obj[:2]) > 0.04 or abs(hand[2] - obj[2]) > self.CLOSE_DZ:
            return -1.0
        return self.EFFORT


class SweepIntoExpert(LateGripExpert):
    """Meta-World's sweep-into-v3 script, closing the gripper only once it is down at the cube.

    The script starts closing (effort 0.7) as soon as the hand is within 4 cm of the cube in x-y
    and 15 cm in height, i.e. while still descending; where the hand arrives over the cube early
    the fingers are closed before they reach it, land on its top and press it into the table's
    soft contact (cube centre 0.07 -> 0.035). The hand then rests at z 0.094 and never gets within
    the script's 4 cm of the sunken cube's height, so the script stays in its "descend" branch for
    the rest of the episode, dragging the cube towards -y to the hand's limit (all 5 failures on
    the 50 train variations; each had its gripper at opening 0.43 when the hand passed z = 0.13,
    every success >= 0.65). Here the gripper closes within 5 cm of the cube's height
    (measured successes: docs/notes/2026-12-metaworld-experts.md, v4).
    """

    CLOSE_DZ = 0.05
    EFFORT = 0.7  # the script's


class BasketballExpert(LateGripExpert):
    """Meta-World's basketball-v3 script, closing the gripper only once it is down at the ball.

    As sweep-into's: the script closes (effort 0.6) from 15 cm above the ball; on train variation
    8 the closed fingers land on the ball and press it 2 cm into the table (z 0.03 -> 0.011), the
    hand never gets within the script's 2.5 cm of the ball's height and the script stays in its
    "descend" branch (drifting in y) to the end; on variation 2 the half-closed fingers take the
    ball off-centre and it slips out on the way up. Here the gripper closes within 8 cm of the
    ball's height (measured successes: docs/notes/2026-12-metaworld-experts.md, v4).
    """

    CLOSE_DZ = 0.08
    EFFORT = 0.6  # the script's


class SoccerExpert(MetaWorldExpert):
    """Meta-World's soccer-v3 script replaced by a push along the line from the ball to the goal.

    The script pushes along one axis at a time (from the side while the ball is more than 5 cm
    off the goal in x, else from behind) at gain 25; the ball rolls on past the band's edge, the
    push point jumps to its other side and the hand goes straight there, through the ball, and
    knocks it to the table's edge (every script failure on the train and val variations). Here the
    hand gets behind the ball on the ball-goal line (over the ball, at 12 cm, when it is beside or
    ahead of it), and only once within 1 cm of that line and low does it push, at gain 10, towards
    a point 4.5 cm past the ball, so the ball is pushed, not struck. Gripper closed throughout, as
    the script's (measured: docs/notes/2026-12-metaworld-experts.md, v5).
    """

    BACK = 0.05  # the start point, behind the ball on the line
    LINE = 0.01  # how far off the line the hand may be and still push
    HIGH = 0.12  # height of the way over the ball
    LOW = 0.03  # pushing height (the hand's fingers stop it near 0.05)
    DOWN = 0.07  # below this the hand counts as down at the ball
    PUSH_GAIN = 10.0
    THROUGH = 0.045  # the push aims this far past the ball

    def act_raw(self, obs: np.ndarray, env: Any) -> np.ndarray:
        full = self.full_obs(obs, env)
        hand, ball, goal = full[:3], full[4:7], full[GOAL]
        line = goal[:2] - ball[:2]
        u = line / max(float(np.linalg.norm(line)), 1e-6)
        rel = hand[:2] - ball[:2]
        along = float(rel @ u)  # < 0: behind the ball
        lateral = float(np.linalg.norm(rel - along * u))
        start = ball[:2] - self.BACK * u
        gain = self.GAIN
        if along < -0.02 and lateral < self.LINE and hand[2] < self.DOWN:
            target, gain = np.array([*(ball[:2] + self.THROUGH * u), self.LOW]), self.PUSH_GAIN
        else:
            blocked = float(np.linalg.norm(rel)) < 0.06 and along > -0.03  # beside or ahead of the ball
            away = float(np.linalg.norm(hand[:2] - start))
            if blocked and hand[2] < self.HIGH - 0.02:
                target = np.array([hand[0], hand[1], self.HIGH])  # up first
            elif away > 0.01 and (blocked or hand[2] > self.DOWN):
                height = self.HIGH if blocked else float(np.clip(hand[2], self.LOW, self.HIGH))
                target = np.array([*start, height])
            else:
                target = np.array([*start, self.LOW])
        action = np.zeros(4)
        action[:3] = move(full[:3], to_xyz=target, p=gain)
        action[3] = 1.0
        return action


class PushBackExpert(MetaWorldExpert):
    """Meta-World's push-back-v3 script, dragging the cube to the goal slowly enough to keep it.

    The script drags the grasped cube at gain 10; on goals off to the side the hand outruns the
    cube, and once the two are 4 cm apart in x-y the script's own test counts the cube as lost: it
    opens the fingers, lifts and comes back down onto the (now pressed) cube, hovering at z 0.083
    and creeping for hundreds of steps (38 % of the 50 train episodes; every failure of the clone
    on the test goals lies on such an episode). Here, from the script's own grasp test on, the
    hand holds the cube (effort 0.9) and drags it at GAIN, letting go only if the cube is
    more than RELEASE away in x-y (measured: docs/notes/2026-12-metaworld-experts.md, v6).

    The one piece of state, whether the cube is held, starts False at each episode's first step
    (Meta-World's step counter at 0), so one expert serves a task's episodes in turn.
    """

    GAIN = 3.0  # the drag's gain (the base class moves the hand to `aim` at GAIN)
    RELEASE = 0.06
    EFFORT = 0.9  # the script's

    def __init__(self, env_name: str, goal_hidden: bool = False):
        super().__init__(env_name, goal_hidden)
        self.holding = False

    def act_raw(self, obs: np.ndarray, env: Any) -> np.ndarray:
        full = self.full_obs(obs, env)
        hand, cube = full[:3], full[4:7]
        apart = float(np.linalg.norm(hand[:2] - cube[:2]))
        if env.unwrapped.curr_path_length == 0:
            self.holding = False
        if self.holding and apart > self.RELEASE:
            self.holding = False
        if not self.holding and apart <= 0.04 and abs(hand[2] - cube[2]) <= 0.055:  # the script's test
            self.holding = True
        return super().act_raw(obs, env)

    def aim(self, full: np.ndarray, env: Any) -> np.ndarray | None:
        """While holding: the goal, at the hand's height (the script's transport target)."""
        return np.array([full[GOAL][0], full[GOAL][1], full[2]]) if self.holding else None

    def grab(self, full: np.ndarray, env: Any) -> float | None:
        return self.EFFORT if self.holding else None


class DisassembleExpert(MetaWorldExpert):
    """Meta-World's disassemble-v3 script with open fingers on the way down and a grasp that
    closes before it lifts.

    The script starts closing (effort 0.8) 7 cm above its grasp point (the handle's site, 2 cm
    in -x, 1 cm up) and re-takes its "down yet?" test every step, so the half-closed fingers take
    the handle off-centre while the hand still chases it, the wrench turns in the grasp and slips
    out on the way up, or the hand dithers between descending and lifting (a third of its
    episodes take 140-485 steps against a median of 120; the clone fails on all of those and on
    every script failure). Here the fingers stay open (-1) until the hand is within the script's
    tolerances of the grasp point (2 cm x-y, 3 cm height); it then closes in place for CLOSE_STEPS
    steps and lifts straight up, closed, without re-taking the test; should the wrench stay more
    than 6 cm below the lifting hand, it opens and goes again (measured:
    docs/notes/2026-12-metaworld-experts.md, v7).

    The one piece of state, the steps since the grasp began, starts at 0 at each episode's first
    step (Meta-World's step counter at 0), so one expert serves a task's episodes in turn.
    """

    GRASP_OFFSET = np.array([-0.02, 0.0, 0.01])  # the script's grasp point, from the handle's site
    XY_TOL = 0.02  # the script's
    Z_TOL = 0.03  # the script's
    CLOSE_STEPS = 8
    LOST = 0.06  # the wrench this far below the lifting hand is not in the grasp
    EFFORT = 0.8  # the script's
    GAIN = 10.0  # the script's

    def __init__(self, env_name: str, goal_hidden: bool = False):
        super().__init__(env_name, goal_hidden)
        self.grasp_steps = 0

    def act_raw(self, obs: np.ndarray, env: Any) -> np.ndarray:
        full = self.full_obs(obs, env)
        hand, wrench = full[:3], full[4:7]
        grasp = wrench + self.GRASP_OFFSET
        if env.unwrapped.curr_path_length == 0:
            self.grasp_steps = 0
        if self.grasp_steps == 0 and np.linalg.norm(hand[:2] - grasp[:2]) > self.XY_TOL:
            target, effort = grasp + np.array([0.0, 0.0, 0.1]), -1.0  # over the grasp point
        elif self.grasp_steps == 0 and abs(hand[2] - grasp[2]) > self.Z_TOL:
            target, effort = grasp, -1.0  # down, open
        else:
            self.grasp_steps += 1
            effort = self.EFFORT
            lifting = self.grasp_steps > self.CLOSE_STEPS
            target = hand + np.array([0.0, 0.0, 0.1]) if lifting else hand.copy()
            if self.grasp_steps > self.CLOSE_STEPS + 5 and wrench[2] < hand[2] - self.LOST:
                self.grasp_steps = 0  # the wrench stayed behind: open and go again
        action = np.zeros(4)
        action[:3] = move(hand, to_xyz=target, p=self.GAIN)
        action[3] = effort
        return action


REPAIRED = {"peg-insert-side-v3": PegInsertSideExpert, "reach-v3": ReachExpert,
            "stick-pull-v3": StickPullExpert, "sweep-into-v3": SweepIntoExpert,
            "basketball-v3": BasketballExpert, "soccer-v3": SoccerExpert, "push-back-v3": PushBackExpert,
            "disassemble-v3": DisassembleExpert}


def scripted_expert(env_name: str, goal_hidden: bool = False) -> MetaWorldExpert:
    """The expert used for `env_name`: the scripted policy, or its repaired version."""
    return REPAIRED.get(env_name, MetaWorldExpert)(env_name, goal_hidden=goal_hidden)
