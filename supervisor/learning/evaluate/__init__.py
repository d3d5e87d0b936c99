"""The paper's experiments, PID-only beside the learned supervisor on identical seeds, all batched: scenarios,
controllers, the runner, the report and the figures, one module each; this package is their public face.

Scenarios (``--scenario``, several allowed, default all):

* ``single``  - 30 training-distribution legs (random start in the box, random velocity, to the centre),
  without wind and in the evaluation wind (default 5 N from 90 deg); the paper's reward density plot.
* ``square``  - the square of ``mission/examples/square.yaml`` under 5 N from 8 headings (0..315 deg),
  10 random starts each; the paper's polar plot.
* ``sweep``   - the square under 0..10 N from 0/90/180/270 deg, 5 starts each; the degradation curve.
* ``langley`` - the NASA Langley path (``mission/examples/langley.yaml``) without wind, with 5 N from 0 deg,
  and with 5 N from 0 deg switched on halfway through the flight's kinematic minimum time.
* ``rotated`` - the square turned by 30 deg about its first corner, calm and 5 N from 8 headings.
* ``random``  - random multi-leg paths (2-6 legs of 2 m .. box, turns up to 180 deg) in random winds 0-20 N
  with gusts, from a held-out random stream (``--random-paths``, 200 for the results page).
* ``tilt``    - the square in a steady wind needing 90 % of ANGLE_MAX to hold (m g tan(0.9 ANGLE_MAX)), 8 headings.
* ``mismatch``- the square in 5 N from 8 headings, flown by a vehicle 20 % heavier with motors twice as slow.
* ``mission`` - a user's mission file (``--mission``), once per ``--wind``, with ``--gusts``/``--wind-change``.

The forces are the T-18's: another airframe flies them times its weight over the T-18's (weight_scale).

Equal time (equal_time.py): a controller is judged against PID-only's speed sweep and ref-line's lookahead
sweep read at its own flight time; the headline is its path deviation / PID-only's there.

Runs of a square/Langley flight start airborne at the first path point plus a random offset (uniform in
+-box/4 per axis, never below 2 m) with a random velocity (+-1.5 m/s per axis); every controller flies
the same starts. Metrics per run (supervisor.metrics, as for the daemon's flights): the path deviation
(distance to the planned path, the polyline of the legs, from the first waypoint reached; mean / p95 / max),
the paper's total reward (sum over legs), waypoints reached, the paper's mean and max cross-track error
(distance to the current leg's start->target line, every physics step), and flight time against the kinematic
minimum (rest to rest on every leg at WPNAV_SPEED and WPNAV_ACCEL).
"""

from supervisor.learning.evaluate.controllers import (
    REFERENCE_PREFIX,
    SLOW_PID_PREFIX,
    NamedController,
    controller_from_policy,
    is_baseline,
    pid_controller,
    reference_named,
)
from supervisor.learning.evaluate.figures import write_figures
from supervisor.learning.evaluate.report import (
    Summary,
    capture_table,
    equal_time_headline,
    equal_time_readings,
    equal_time_table,
    goals,
    headline,
    markdown_report,
    plain_verdict,
    pooled,
    summarise,
    time_deviation_points,
    tradeoff,
)
from supervisor.learning.evaluate.runner import CAPTURE_TRANSIENT_M, Evaluation, EvaluationInterrupted, evaluate
from supervisor.learning.evaluate.scenarios import (
    DEFAULT_SCENARIOS,
    EXAMPLES_DIR,
    ROTATED_SQUARE_DEG,
    SCENARIOS,
    SQUARE_HEADINGS_DEG,
    SWEEP_FORCES_N,
    SWEEP_HEADINGS_DEG,
    Condition,
    UserMission,
    build_conditions,
    mission_path_ned_m,
    mission_runs,
    path_runs,
    random_path_runs,
    rotated_about_first,
    single_leg_runs,
    weight_scale,
)

__all__ = [
    "DEFAULT_SCENARIOS", "UserMission", "mission_runs", "random_path_runs", "equal_time_headline",
    "equal_time_readings", "equal_time_table", "goals", "plain_verdict", "time_deviation_points",
    "CAPTURE_TRANSIENT_M", "EXAMPLES_DIR", "REFERENCE_PREFIX", "ROTATED_SQUARE_DEG", "SCENARIOS", "SLOW_PID_PREFIX",
    "SQUARE_HEADINGS_DEG", "SWEEP_FORCES_N", "SWEEP_HEADINGS_DEG", "Condition", "Evaluation", "EvaluationInterrupted",
    "NamedController", "Summary", "build_conditions", "capture_table", "controller_from_policy", "evaluate",
    "headline", "is_baseline", "markdown_report", "mission_path_ned_m", "path_runs", "pid_controller", "pooled",
    "reference_named", "rotated_about_first", "single_leg_runs", "summarise", "tradeoff", "weight_scale",
    "write_figures",
]
