"""SAC / MIP and the shared-phase predictor for the two-link HUALEX leg: the N-joint ones with N = 2.

Kept for the names the docs and tests use; the work is in :mod:`backend.control.joints`.
"""

from __future__ import annotations

from .joints import JointController, JointPredictor, SharedPhase, sac_torque

__all__ = ["TwoLinkController", "TwoJointPredictor", "sac_torque", "SharedPhase"]

TwoLinkController = JointController
"""MIP / SAC for the two-link leg: :class:`~backend.control.joints.JointController` on a ``TwoLinkParams`` model."""

TwoJointPredictor = JointPredictor
"""The two-joint predictor: :class:`~backend.control.joints.JointPredictor` with two joints (hip leads)."""
