"""The demo's motion for the default dog, made procedurally: a walk, then a sit.

Everything is an in-plane rotation (about the subject frame's z, the dog's right side) added to
the rest pose of a bone, plus the root's in-plane pose: forward travel along x, height, pitch
(radians, positive lifts the nose). Angles follow docs/default_dog.md: positive swings a leg's
paw forward and lifts a forward-pointing bone's far end.

Walk: the lateral-sequence four-beat gait (left hind, left fore, right hind, right fore a quarter
cycle apart); each upper leg bone swings, the elbow/stifle flexes while its leg swings forward
and the wrist/hock counter-flexes, the head bobs twice a cycle, the tail wags gently in the
plane. Sit: the dog slows to a stop while its torso pitches up about the hips and the root
drops until the rump nears the ground, the hind legs fold under it (stifle and hock closing) and
the fore legs turn back against the pitch so they stay straight and upright.
"""

from dataclasses import dataclass

import numpy as np

GAIT_PERIOD = 22.0          # frames per stride at 24 fps (about 1.1 strides a second)
SPEED = 0.7 / 24.0          # metres a frame (0.7 m/s, a relaxed walk)
PHASES = {"lhind": 0.0, "lfore": 0.25, "rhind": 0.5, "rfore": 0.75}
SWING = {"fore": np.radians(22.0), "hind": np.radians(20.0)}
FLEX = {"fore": np.radians(-45.0), "hind": np.radians(-35.0)}

SIT_PITCH = np.radians(35.0)
SIT_DROP = 0.28             # metres the root comes down (rump just above the ground)
SIT_POSE = {                # in-plane offsets of the sitting pose (radians)
    # hind legs: thigh forward along the ground, shin back to the hock, foot forward, toes flat
    "lfemur": np.radians(12.0), "rfemur": np.radians(12.0),
    "ltibia": np.radians(-90.0), "rtibia": np.radians(-90.0),
    "lhindpaw": np.radians(90.0), "rhindpaw": np.radians(90.0),
    "lhindtoes": np.radians(-30.0), "rhindtoes": np.radians(-30.0),
    # fore legs turned back against the pitch, so they stay upright
    "lscapula": np.radians(-30.0), "rscapula": np.radians(-30.0),
    "lhumerus": np.radians(-5.0), "rhumerus": np.radians(-5.0),
    "lowerneck": np.radians(-12.0), "head": np.radians(-15.0),
    "tail1": np.radians(-60.0), "tail2": np.radians(-10.0),
}


@dataclass(frozen=True)
class DogMotion:
    """Per frame: bone in-plane offsets {name: (F,)}, root x, root height offset and pitch (F,)."""

    angles: dict
    root_x: np.ndarray
    root_dy: np.ndarray
    root_pitch: np.ndarray


def phases(frames):
    """Lengths of the walk, the sit transition and the held sit for a clip of `frames` frames."""
    walk = int(round(0.55 * frames))
    sit = int(round(0.3 * frames))
    return walk, sit, frames - walk - sit


def smoothstep(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def walk_angles(t, amount):
    """In-plane offsets of the walk at frames t (F,), scaled by `amount` (F,) in 0..1."""
    angles = {}
    for leg, phase in PHASES.items():
        side, kind = leg[0], leg[1:]
        phi = 2.0 * np.pi * (t / GAIT_PERIOD - phase)
        upper, middle, lower = (("femur", "tibia", "hindpaw") if kind == "hind" else ("humerus", "radius", "forepaw"))
        swinging = np.maximum(0.0, np.cos(phi))   # the leg moves forward while sin(phi) rises
        angles[side + upper] = amount * SWING[kind] * np.sin(phi)
        angles[side + middle] = amount * FLEX[kind] * swinging
        angles[side + lower] = -0.6 * amount * FLEX[kind] * swinging
    bob = np.sin(4.0 * np.pi * t / GAIT_PERIOD)
    angles["upperneck"] = amount * np.radians(3.0) * bob
    angles["head"] = amount * np.radians(-3.0) * bob
    for i, name in enumerate(("tail1", "tail2", "tail3", "tail4", "tail5")):
        angles[name] = amount * np.radians(6.0) * np.sin(2.0 * np.pi * t / GAIT_PERIOD - 0.6 * i)
    return angles


def walk_then_sit(frames):
    """The whole clip's motion."""
    walk, sit, _ = phases(frames)
    t = np.arange(frames, dtype=float)
    settle = smoothstep((t - walk) / max(sit, 1))   # 0 while walking, 1 once seated
    angles = walk_angles(t, 1.0 - settle)
    for name, value in SIT_POSE.items():
        angles[name] = angles.get(name, 0.0) + settle * value
    speed = SPEED * (1.0 - settle)
    root_x = np.concatenate(([0.0], np.cumsum(speed[:-1])))
    root_dy = -SIT_DROP * settle + 0.008 * (1.0 - settle) * np.cos(4.0 * np.pi * t / GAIT_PERIOD)
    return DogMotion(angles, root_x, root_dy, SIT_PITCH * settle)
