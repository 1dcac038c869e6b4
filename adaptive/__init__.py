"""Online, physically consistent inertial-parameter estimation for free-flying robots.

Importable without gymnasium or torch: it runs on logs from a real robot.
"""

from adaptive.inertia import InertialParameters, attach_payload, detach_payload, group_errors

__all__ = ["InertialParameters", "attach_payload", "detach_payload", "group_errors"]
__version__ = "0.1.0"
