"""Robot log CSV files (docs/contracts.md#robot-logs): reading with validation, and writing.

A log has a header row and one row per sample, at any increasing time:
``t,px,py,pz,qw,qx,qy,qz,wx,wy,wz,vx,vy,vz,tx,ty,tz,fx,fy,fz``

* ``t`` [s]; ``p*`` position of B in I [m]; ``q*`` attitude ``q_IB`` (scalar first, body → inertial;
  the sign may flip between rows);
* ``w*``, ``v*`` the body twist ``[ω; v]`` [rad/s, m/s] (optional: only the FD method needs them);
* ``t*``, ``f*`` the commanded body wrench ``[τ; F]`` [Nm, N] (torque about B), held from its row's
  ``t`` until the next row's.

A *merged asynchronous* log has the same columns: a row whose pose fields are all empty is a
command event, a row whose wrench fields are all empty is a pose sample, a row with both is both.

Columns are read by name (order free, extra columns ignored).  :func:`read_log_csv` raises
``ValueError`` naming the file line (1-based, the header is line 1) and the column for: a missing
required column, a duplicated column, a row with the wrong number of fields, an empty (in a
partly filled pose, twist or wrench group) / non-numeric / non-finite (NaN, inf) entry, a time
going backwards, a quaternion whose norm differs from 1 by more than ``QUAT_NORM_TOL``, and an
asynchronous log whose command stream starts after the last pose.  Quaternions within that
tolerance are renormalised.  Twist columns must be all present or all absent.

Times are made relative to the first row (exactly, from the decimal text: a log starting at
``t = 0`` reads as the floats it holds); ``RobotLog.t0`` / ``t0_ns`` keep the first row's time.
Exact duplicate rows are dropped and counted in ``RobotLog.warnings``; two different samples at one
time stamp keep the first (for commands: the last, the one that is held), with a warning.  Steps
longer than ``GAP_FACTOR · h`` (``OUTAGE_FACTOR · h`` between asynchronous poses) are reported in
``RobotLog.gaps``; what to do with them is the estimator's decision.
"""

from __future__ import annotations

from adaptive.log_csv import read_log_csv, relative_times, write_async_log_csv, write_log_csv
from adaptive.log_model import (
    GAP_FACTOR,
    OUTAGE_FACTOR,
    PHYSICAL_RANGE,
    POSE_COLUMNS,
    QUAT_NORM_TOL,
    REQUIRED_COLUMNS,
    TIME_STEP_RTOL,
    TWIST_COLUMNS,
    WRENCH_COLUMNS,
    RobotLog,
    assemble_log,
    check_physical_range,
    find_gaps,
    log_from_samples,
    sampled_commands,
    typical_step,
    validate_log_arrays,
)

__all__ = [
    "GAP_FACTOR",
    "OUTAGE_FACTOR",
    "PHYSICAL_RANGE",
    "POSE_COLUMNS",
    "QUAT_NORM_TOL",
    "REQUIRED_COLUMNS",
    "TIME_STEP_RTOL",
    "TWIST_COLUMNS",
    "WRENCH_COLUMNS",
    "RobotLog",
    "assemble_log",
    "check_physical_range",
    "find_gaps",
    "log_from_samples",
    "read_log_csv",
    "relative_times",
    "sampled_commands",
    "typical_step",
    "validate_log_arrays",
    "write_async_log_csv",
    "write_log_csv",
]
