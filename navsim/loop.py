"""The control loop's steady steps in one compiled call.

Most control steps of an episode need no Python: the drone flies a plan it keeps, sees no
label change, and nothing asks for a replan. For navsim's own stages (``LabelSensor``, with any
sensing option, drawing from its model or from a proposal; ``VoxelBelief``,
``GuardedTracker``, the scorer) and the compiled MuJoCo sub-steps, ``SteadyLoop.fly`` runs
such steps back to back in one numba call (``fly_steady``): the sensor's draws, the tracker's
command and guards, MuJoCo's sub-steps, the ground truth's score of each sub-step, the rest and
no-progress rules, and the check that the plan has not run out. It hands over to the Python
loop at the first step that needs it, at the phase the Python loop takes up:

- ``START``: nothing of the step is done (a replan is due, there is no plan, a late belief is
  being reviewed, or it is the first step);
- ``OBSERVED``: the sensor has observed, and labels changed (the belief and the pilot's
  decisions are Python's; the step's command and physics come back here);
- ``COMMANDED``: the command is chosen, and the physics window must move before the step;
- ``TOUCHED``: MuJoCo's sub-steps ran into a contact (which object is read from MuJoCo's data);
- ``ENDED``: the episode ended (goal, no progress, time limit).

Every rule is the Python loop's, computed with the same operations in the same order, so the
records are identical either way (tests compare both loops on every agent of the default
scenario, on sensing options, proposals, a collision and a windowed world). A user's planner
works with it (plans are made in Python); a user's sensor, belief or controller, a trace, RK4
or a missing MuJoCo C library take the Python loop for every step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from navsim.dynamics import (
    _TRACK,
    _TRACK_CAREFULLY,
    CAREFUL_LOOKAHEAD_M,
    _guard_near,
    _project,
    _track,
)
from navsim.perception.sampler import _NONE, _perceive
from navsim.physics import StepRecord, _substeps
from navsim.scoring import _score_near, polyline_length

NO_OBJECTS = _NONE
"""An empty, read-only index array: no object."""

REST_SPEED_MPS = 1e-9
"""Below this speed the drone is at rest; at rest, commanding no motion and seeing nothing new,
nothing can change."""

START, OBSERVED, COMMANDED, TOUCHED, ENDED = range(5)
"""Where ``fly_steady`` hands a step over to the Python loop (see the module docstring)."""

SHORT = -1
"""``fly_steady`` stopped before a step whose due objects are short of numbers (returned as
the changed objects)."""

RUNNING, GOAL, NO_PROGRESS = 0, 1, 2
"""The outcome as ``fly_steady`` keeps it."""

# ints: what _fly reads and updates, by index
I_STEP, I_MAX_STEPS, I_OUTCOME, I_NEED_PLAN, I_SEGMENT, I_CAREFUL, I_GUARD_ZONES = range(7)
I_GUARD_BRAKES, I_ZONE_BRAKES, I_LAST_CAREFUL, I_ESCAPE_STEPS, I_WINDOW, I_DRAWS = range(7, 13)
I_CHANGES, I_INSIDE, I_FIRST_CAUSE, I_REMEMBER, I_WINDOWED, I_INDEXED, I_OBSERVED = range(13, 20)
I_COMMANDING, I_SAW_NOTHING, I_LATE = range(20, 23)
N_INTS = 23

# floats, likewise
F_DT, F_DT2, F_REST2, F_SUBSTEP, F_REST_SINCE, F_END_TIME, F_PATH = range(7)
F_NO_PROGRESS_M, F_LOOKAHEAD, F_CORNER_SPEED, F_MAX_SPEED, F_BRAKE, F_GAIN = range(7, 13)
F_MAX_ACCEL, F_GUARD_REACH, F_DEEPEST, F_MARGIN, F_BOUND, F_ZONE_MAX = range(13, 19)
F_GOAL_RADIUS, F_HEADING_SPEED, F_WINDOW_M, F_DRONE_RADIUS, F_RANGE_M = range(19, 24)
F_REDRAW_M, F_COS_REDRAW, F_KEEP, F_WIDEST, F_SCORE_RADIUS = range(24, 29)
N_FLOATS = 29


@dataclass(frozen=True)
class Handover:
    """Where the compiled loop left the episode (``SteadyLoop.fly``).

    Attributes:
        phase: ``START``, ``OBSERVED``, ``COMMANDED``, ``TOUCHED`` or ``ENDED``.
        changed: at ``OBSERVED``, the objects whose label changed.
        accel_mps2: at ``COMMANDED`` and ``TOUCHED``, the command of the step.
        record: at ``TOUCHED``, the step's sub-steps up to the contact.
    """

    phase: int
    changed: np.ndarray = field(default_factory=lambda: _NONE)
    accel_mps2: np.ndarray | None = None
    record: StepRecord | None = None


FROM_START = Handover(START)
"""The handover of a step that Python flies from its start."""


@numba.njit(cache=True)
def fly_steady(ints, floats, vectors, sensor, scorer, groups, trapped_ids, flight, steps, starts):
    """Fly steady control steps until one needs the Python loop; see the module docstring.

    ``ints`` and ``floats`` hold the loop's counters and parameters (indices above) and are
    updated in place, as are the sensor's, scorer's and MuJoCo's arrays. Returns (phase, the
    changed objects, the objects drawn and missed at the last observation, the command, the
    contact sub-step, the trapped objects, the position and velocity at the last step's start
    (empty if no step was begun)).
    """
    (sensed, reach, last_draw, sensor_index, tables, labels, uniforms, used, misses, tilt,
     sight) = sensor  # fmt: skip
    (centres, radii, zones, classes, out_min, belief, believed_zone, trapped, late, run,
     cause_steps, score_index) = scorer  # fmt: skip
    ids_id, ids_ood, ids_bg, zoned = groups
    waypoints, lengths, remaining_after, corner_limits, body_centres, guard_m, zone_m, soft, \
        guard_index = flight  # fmt: skip
    function, model, data, qpos, qvel, ctrl, touch, positions, velocities = steps
    none = np.empty(0, dtype=np.int64)
    unbegun = np.empty(0)
    drawn, missed = none, none
    accel = np.zeros(3)
    p, v = unbegun, unbegun
    dt, dt2, rest2 = floats[F_DT], floats[F_DT2], floats[F_REST2]
    flown_zones = zone_m
    if soft.shape[0]:
        flown_zones = zone_m.copy()
        for j in soft:
            flown_zones[j] = np.nan  # the way out may cross them: its guard lets it
    guard_reach = floats[F_GUARD_REACH] if ints[I_INDEXED] else -1.0
    commanding = ints[I_COMMANDING] != 0
    while True:
        k = ints[I_STEP]
        if not commanding:
            if ints[I_OUTCOME] != RUNNING or k >= ints[I_MAX_STEPS]:
                return ENDED, none, drawn, missed, accel, -1, trapped_ids, p, v
            if ints[I_NEED_PLAN] or ints[I_LATE]:
                return START, none, drawn, missed, accel, -1, trapped_ids, unbegun, unbegun
        # the step's start (Episode.perceive)
        begun_p = qpos[:3].copy()
        begun_v = qvel[:3].copy()
        t0 = k * dt
        speed2 = begun_v[0] * begun_v[0] + begun_v[1] * begun_v[1] + begun_v[2] * begun_v[2]
        at_rest = speed2 < rest2
        speed = math.sqrt(speed2)
        if commanding:  # perceived and decided in Python
            commanding = False
            ints[I_COMMANDING] = 0  # a call again (after SHORT) begins at a step's start
            p, v = begun_p, begun_v
        else:
            if speed > floats[F_HEADING_SPEED]:  # LabelSensor.observe: Heading.update
                vectors[0] = begun_v / speed
            p, v = begun_p, begun_v
            short, changed, drawn_now, missed_now, draws = _perceive(
            p, sensed, reach, floats[F_WIDEST], last_draw, sensor_index,
            floats[F_RANGE_M], floats[F_REDRAW_M], floats[F_COS_REDRAW], tables, floats[F_KEEP],
            ints[I_REMEMBER] != 0, labels, uniforms, used, misses, tilt, sight, vectors[0],
            )  # fmt: skip
            if short.shape[0]:
                return SHORT, short, drawn, missed, accel, -1, trapped_ids, unbegun, unbegun
            ints[I_DRAWS] += draws
            ints[I_CHANGES] += changed.shape[0]
            ints[I_OBSERVED] += 1
            drawn, missed = drawn_now, missed_now
            if changed.shape[0]:
                return OBSERVED, changed, drawn, missed, accel, -1, trapped_ids, p, v
            ints[I_SAW_NOTHING] = 1
        # decide (Autopilot.act with nothing changed: GuardedTracker.command on its plan)
        careful = ints[I_SEGMENT] < ints[I_CAREFUL]
        lookahead = floats[F_LOOKAHEAD]
        if careful:
            lookahead = min(lookahead, CAREFUL_LOOKAHEAD_M)
        tracked, segment = _track(
            p, v, waypoints, lengths, remaining_after, corner_limits, ints[I_SEGMENT], lookahead,
            floats[F_CORNER_SPEED] if careful else floats[F_MAX_SPEED], floats[F_BRAKE],
            floats[F_GAIN], dt, floats[F_MAX_ACCEL],
        )  # fmt: skip
        ints[I_SEGMENT] = segment
        brake = -floats[F_GAIN] * v / dt
        norm = math.sqrt(brake[0] * brake[0] + brake[1] * brake[1] + brake[2] * brake[2])
        if norm > floats[F_MAX_ACCEL]:
            brake = brake * (floats[F_MAX_ACCEL] / norm)
        mode = _TRACK_CAREFULLY if careful or ints[I_GUARD_ZONES] else _TRACK
        accel, replaced, bent = _guard_near(
            p, v, tracked, brake, body_centres, guard_m, flown_zones, mode, guard_index,
            guard_reach, dt, floats[F_MAX_ACCEL], floats[F_GAIN], floats[F_MAX_SPEED],
        )  # fmt: skip
        ints[I_GUARD_BRAKES] += replaced
        ints[I_ZONE_BRAKES] += bent
        ints[I_LAST_CAREFUL] = careful
        ints[I_ESCAPE_STEPS] += careful
        # step (Episode.step, Physics.step)
        a2 = accel[0] * accel[0] + accel[1] * accel[1] + accel[2] * accel[2]
        still = at_rest and ints[I_SAW_NOTHING] != 0 and a2 * dt2 < rest2
        moving = not (at_rest and accel[0] == 0.0 and accel[1] == 0.0 and accel[2] == 0.0)
        if moving:
            if ints[I_WINDOWED]:
                step_reach = dt * (speed + math.sqrt(a2) * dt)
                c = vectors[1]
                o0, o1, o2 = p[0] - c[0], p[1] - c[1], p[2] - c[2]
                offset = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
                if offset + step_reach > floats[F_WINDOW_M] - floats[F_DRONE_RADIUS]:
                    return COMMANDED, none, drawn, missed, accel, -1, trapped_ids, p, v
            ctrl[0], ctrl[1], ctrl[2] = accel[0], accel[1], accel[2]
            touched = _substeps(function, model, data, qpos, qvel, touch, positions, velocities)
            if touched >= 0:
                return TOUCHED, none, drawn, missed, accel, touched, trapped_ids, p, v
        else:
            for s in range(positions.shape[0]):
                positions[s, 0], positions[s, 1], positions[s, 2] = p[0], p[1], p[2]
        if not still:
            floats[F_REST_SINCE] = np.nan
        elif floats[F_REST_SINCE] != floats[F_REST_SINCE]:
            floats[F_REST_SINCE] = t0
        inside, deepest, at_goal, first, cause, margin = _score_near(
            positions, centres, radii, zones, classes, out_min, vectors[2], floats[F_GOAL_RADIUS],
            belief, believed_zone, trapped, late, run, cause_steps, score_index,
            floats[F_SCORE_RADIUS], floats[F_BOUND], trapped_ids, ids_id, ids_ood, ids_bg, zoned,
            floats[F_ZONE_MAX], floats[F_MARGIN],
        )  # fmt: skip
        if trapped_ids.shape[0]:
            trapped_ids = trapped_ids[trapped[trapped_ids]]
        if first >= 0 and ints[I_FIRST_CAUSE] < 0:
            ints[I_FIRST_CAUSE] = cause
        ints[I_INSIDE] += inside
        floats[F_DEEPEST] = max(floats[F_DEEPEST], deepest)
        floats[F_MARGIN] = min(floats[F_MARGIN], margin)
        n_flown = positions.shape[0]
        if at_goal >= 0:
            ints[I_OUTCOME] = GOAL
            floats[F_END_TIME] = t0 + (at_goal + 1) * floats[F_SUBSTEP]
            n_flown = at_goal + 1
        floats[F_PATH] += polyline_length(p, positions[:n_flown])
        k += 1
        ints[I_STEP] = k
        last = positions[positions.shape[0] - 1]
        if ints[I_OUTCOME] == RUNNING:  # Episode._review_progress
            starts[k] = last
            window = ints[I_WINDOW]
            if k >= window:
                then = starts[k - window]
                d0, d1, d2 = last[0] - then[0], last[1] - then[1], last[2] - then[2]
                if math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) < floats[F_NO_PROGRESS_M]:
                    ints[I_OUTCOME] = NO_PROGRESS
                    floats[F_END_TIME] = k * dt
                    if floats[F_REST_SINCE] != floats[F_REST_SINCE]:
                        floats[F_REST_SINCE] = (k - window) * dt
        # Autopilot.after_step: a chain that has run out needs a new plan
        if ints[I_OUTCOME] == RUNNING and k < ints[I_MAX_STEPS]:
            segment, _, remaining = _project(
                qpos[:3], waypoints, lengths, remaining_after, ints[I_SEGMENT]
            )
            ints[I_SEGMENT] = segment
            if remaining <= 1e-6:
                ints[I_NEED_PLAN] = 1
