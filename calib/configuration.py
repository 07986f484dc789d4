"""Arm configurations: which of the (up to eight) joint solutions of one tool pose a set
of joint angles is, as three flags a robot programmer knows (issue 13: which solution a
Cartesian target gets must be the user's choice, not the first seed that converged).

For an arm whose axis 1 is the base z axis and whose wrist centre is the origin of D-H
frame 4 (a spherical wrist, as the JR680's), at joint angles ``q``:

- **shoulder** ``front`` (+1) / ``back`` (-1): the sign of ``x1 . (o4 - o0)``, the wrist
  centre in front of or behind axis 1 along frame 1's x axis (the direction link 1
  points); the two differ by about 180 deg of q1, and meet where the wrist centre is on
  axis 1;
- **elbow** ``up`` (+1) / ``down`` (-1): the sign of ``y2 . (o4 - o2)``, the wrist centre
  on one or the other side of the line of link 2 (axis 2 to axis 3) in the arm's plane;
  they meet where the arm is stretched, and where it is folded back on itself half a
  turn of q3 on (on the JR680 q3 = -78.69 and 101.31 deg, both inside the limits);
- **wrist** ``noflip`` (+1) / ``flip`` (-1): the sign of ``sin(theta5 + q5)``; they meet
  at the wrist singularity, axes 4 and 6 in line.

The JR680's zero pose (upper arm up, forearm forward) is ``front up noflip``; on it
``noflip`` is |q5| < 90 deg. Flags are taken on the model given (a calibration moves
them only within micrometres of a boundary, where the two solutions coincide anyway).

Shapes: joint angles (N, 6) rad; flags (N, 3) int8, columns shoulder, elbow, wrist.
"""

from __future__ import annotations

import numpy as np

from calib.errors import DataError
from calib.kinematics import FloatArray, chain, kin_index
from calib.robot import Robot

#: the flags' names, by column: (name of +1, name of -1)
FLAG_NAMES = (("front", "back"), ("up", "down"), ("noflip", "flip"))
#: the three flags' own names, for messages
FLAGS = ("shoulder", "elbow", "wrist")
#: the words --configuration takes, for its messages
_WORDS = ", ".join("/".join(n) for n in FLAG_NAMES)


def configuration(robot: Robot, q: FloatArray) -> np.ndarray:
    """Configuration flags (N, 3) int8 (+1 / -1: front/back, up/down, noflip/flip; see
    the module) of joint angles ``q`` (N, 6) rad on ``robot``'s geometry."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    kin = robot.kin_vector()
    frames = chain(kin, q).frames
    wc = frames[:, 4, :3, 3]
    shoulder = np.einsum("ni,ni->n", frames[:, 1, :3, 0], wc - frames[:, 0, :3, 3])
    elbow = np.einsum("ni,ni->n", frames[:, 2, :3, 1], wc - frames[:, 2, :3, 3])
    wrist = np.sin(kin[kin_index("theta", 5)] + q[:, 4])
    flags = np.column_stack([shoulder, elbow, wrist])
    return np.where(flags >= 0.0, 1, -1).astype(np.int8)


def describe(flags: np.ndarray) -> list[str]:
    """Each row of flags (N, 3) as words, e.g. ``front up noflip``; a 0 (any, in
    required flags of :func:`parse_configuration`) has no word, e.g. ``back``."""
    flags = np.atleast_2d(flags)
    return [" ".join(FLAG_NAMES[j][0 if f[j] > 0 else 1] for j in range(3) if f[j] != 0)
            for f in flags]


def parse_configuration(text: str, where: str = "--configuration") -> np.ndarray:
    """Required flags (3,) int8 from words such as ``front,up,noflip`` or ``up`` (comma or
    space separated, any order, at most one per flag): +1 / -1 where given, 0 where any
    will do. A DataError naming ``where`` for no word, an unknown word or a flag given
    twice."""
    want = np.zeros(3, dtype=np.int8)
    words = [w for w in text.replace(",", " ").split() if w]
    if not words:
        raise DataError(f"{where}: empty; expected words from {_WORDS}")
    for word in words:
        w = word.lower()
        hit = [(j, 1 if w == pos else -1) for j, (pos, neg) in enumerate(FLAG_NAMES)
               if w in (pos, neg)]
        if not hit:
            raise DataError(f"{where}: {word!r} is not a configuration word; expected {_WORDS}")
        j, sign = hit[0]
        if want[j] != 0:
            raise DataError(f"{where}: the {FLAGS[j]} is given twice ({text!r})")
        want[j] = sign
    return want


def matches(flags: np.ndarray, want: np.ndarray) -> np.ndarray:
    """(...) bool: flags (..., 3) agree with ``want`` (3,) wherever it is not 0."""
    want = np.asarray(want)
    return np.asarray(np.all((want == 0) | (flags == want), axis=-1))


__all__ = ["FLAGS", "FLAG_NAMES", "configuration", "describe", "matches",
           "parse_configuration"]
