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
    headline,
    markdown_report,
    pooled,
    summarise,
    tradeoff,
)
from supervisor.learning.evaluate.runner import CAPTURE_TRANSIENT_M, Evaluation, EvaluationInterrupted, evaluate
from supervisor.learning.evaluate.scenarios import (
    EXAMPLES_DIR,
    ROTATED_SQUARE_DEG,
    SCENARIOS,
    SQUARE_HEADINGS_DEG,
    SWEEP_FORCES_N,
    SWEEP_HEADINGS_DEG,
    Condition,
    build_conditions,
    mission_path_ned_m,
    path_runs,
    rotated_about_first,
    single_leg_runs,
)

__all__ = [
    "CAPTURE_TRANSIENT_M", "EXAMPLES_DIR", "REFERENCE_PREFIX", "ROTATED_SQUARE_DEG", "SCENARIOS", "SLOW_PID_PREFIX",
    "SQUARE_HEADINGS_DEG", "SWEEP_FORCES_N", "SWEEP_HEADINGS_DEG", "Condition", "Evaluation", "EvaluationInterrupted",
    "NamedController", "Summary", "build_conditions", "capture_table", "controller_from_policy", "evaluate",
    "headline", "is_baseline", "markdown_report", "mission_path_ned_m", "path_runs", "pid_controller", "pooled",
    "reference_named", "rotated_about_first", "single_leg_runs", "summarise", "tradeoff", "write_figures",
]
