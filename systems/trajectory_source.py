"""A LeafSystem that plays a desired pose trajectory: a :class:`qverify.trajectory.Trajectory`
or a Drake trajectory.

Output ``desired_state`` is the 19-vector ``[p_d, p_d_dot, p_d_ddot, xi_d, w_d, w_d_dot]``
(xi wxyz, w in the base frame); the same quantities are also on ports named after them. A
qverify trajectory of geodesic segments under the quintic time law is sampled by the compiled
:func:`qverify.kernels.control.desired_state_into` (held to ``Trajectory.sample``); any other
by ``Trajectory.sample`` itself.

Drake trajectories (pydrake.trajectories) are accepted as

* a ``PiecewisePose`` (its position and orientation trajectories are used), or
* a ``PiecewisePolynomial`` position (3 x 1) with a ``PiecewiseQuaternionSlerp`` orientation,
  passed as ``DesiredTrajectorySource(position=..., orientation=...)``.

Drake's orientation trajectories give the angular velocity and acceleration of the frame
relative to, and expressed in, the parent (world) frame, as the paper's ``w_d``. Outside
``[start_time(), end_time()]`` the pose is held at the nearest end and its derivatives are zero
(as :class:`~qverify.trajectory.Trajectory` does; Drake's polynomials would extrapolate).

Quaternion sign: the continuous-lift controllers compare ``xi_d`` with the arm's own lift
``xi(q)``, and a desired quaternion of the wrong sign puts the loop at E2 (``eta~ = -1``, the
same orientation). A quaternion made from a rotation matrix has an arbitrary sign, so pass
``align_with`` (for example the chain's ``xi(q0)``): the whole trajectory's quaternion is then
negated if needed so that ``xi_d(start) . align_with >= 0``. Negating ``xi_d`` changes neither
``w_d`` nor ``w_d_dot``. Without ``align_with``, the continuous-lift controllers refuse, at
``Simulator.Initialize()``, a start with ``eta~(0) < 0`` (``StartOnOtherSheetError``, naming
the fix), so a run never starts at E2 by accident.

Scalar types (Drake's ``TemplateSystem``): ``DesiredTrajectorySource_[T]`` for ``float``,
``AutoDiffXd`` and ``Expression``; ``DesiredTrajectorySource`` is the double one. The output
is a function of time only: a non-double source evaluates the trajectory at the time's value
and outputs constants (no gradient). A time that carries a gradient (AutoDiffXd) or a
symbolic variable (Expression) raises :class:`~qverify.errors.ModelError` with the reason.
"""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.symbolic import Expression
from pydrake.systems.framework import BasicVector, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem
from pydrake.trajectories import PiecewisePolynomial, PiecewisePose, PiecewiseQuaternionSlerp

from qverify.errors import ModelError
from qverify.kernels.control import desired_pack, desired_state_into
from qverify.trajectory import Trajectory

DESIRED_LAYOUT = {
    "p_d": slice(0, 3),
    "p_d_dot": slice(3, 6),
    "p_d_ddot": slice(6, 9),
    "xi_d": slice(9, 13),
    "w_d": slice(13, 16),
    "w_d_dot": slice(16, 19),
}
DESIRED_SIZE = 19

__all__ = [
    "DESIRED_LAYOUT",
    "DESIRED_SIZE",
    "DesiredTrajectorySource",
    "DesiredTrajectorySource_",
    "desired_from_drake",
]


class _DrakePoseSampler:
    """The 19-vector of a Drake position + orientation trajectory at one time."""

    def __init__(self, position, orientation, align_with) -> None:
        if not isinstance(position, PiecewisePolynomial):
            raise ModelError(
                f"position: expected a pydrake PiecewisePolynomial, found {type(position).__name__}"
            )
        if position.rows() != 3 or position.cols() != 1:
            raise ModelError(
                f"position: expected a 3x1 PiecewisePolynomial, found "
                f"{position.rows()}x{position.cols()}"
            )
        if not isinstance(orientation, PiecewiseQuaternionSlerp):
            raise ModelError(
                "orientation: expected a pydrake PiecewiseQuaternionSlerp, found "
                f"{type(orientation).__name__}"
            )
        self.position = position
        self.orientation = orientation
        self.start_time = max(position.start_time(), orientation.start_time())
        self.end_time = min(position.end_time(), orientation.end_time())
        if not self.end_time >= self.start_time:
            raise ModelError(
                f"position, orientation: expected overlapping time ranges, found "
                f"[{position.start_time()}, {position.end_time()}] and "
                f"[{orientation.start_time()}, {orientation.end_time()}]"
            )
        self.sign = 1.0
        if align_with is not None:
            reference = np.asarray(align_with, dtype=float).reshape(-1)
            if reference.shape != (4,) or not np.all(np.isfinite(reference)):
                raise ModelError(
                    f"align_with: expected a wxyz quaternion (4,), found {np.shape(align_with)}"
                )
            if float(self._quaternion(self.start_time) @ reference) < 0.0:
                self.sign = -1.0

    def _quaternion(self, t: float) -> np.ndarray:
        quaternion = self.orientation.orientation(t)
        return np.array([quaternion.w(), quaternion.x(), quaternion.y(), quaternion.z()])

    def sample(self, t: float) -> np.ndarray:
        out = np.zeros(DESIRED_SIZE)
        inside = self.start_time <= t <= self.end_time
        t = min(max(t, self.start_time), self.end_time)
        out[0:3] = self.position.value(t)[:, 0]
        out[9:13] = self.sign * self._quaternion(t)
        if inside:
            out[3:6] = self.position.EvalDerivative(t, 1)[:, 0]
            out[6:9] = self.position.EvalDerivative(t, 2)[:, 0]
            out[13:16] = self.orientation.angular_velocity(t)
            out[16:19] = self.orientation.angular_acceleration(t)
        return out


def desired_from_drake(trajectory=None, *, position=None, orientation=None, align_with=None):
    """A sampler ``t -> 19-vector`` for a ``PiecewisePose`` or a position/orientation pair."""
    if trajectory is not None:
        if position is not None or orientation is not None:
            raise ModelError(
                "trajectory, position, orientation: expected a PiecewisePose or a "
                "position/orientation pair, found both"
            )
        if not isinstance(trajectory, PiecewisePose):
            raise ModelError(
                f"trajectory: expected a PiecewisePose, found {type(trajectory).__name__}"
            )
        position = trajectory.get_position_trajectory()
        orientation = trajectory.get_orientation_trajectory()
    if position is None or orientation is None:
        raise ModelError(
            "position, orientation: expected both (a PiecewisePolynomial and a "
            f"PiecewiseQuaternionSlerp), found {type(position).__name__} and "
            f"{type(orientation).__name__}"
        )
    return _DrakePoseSampler(position, orientation, align_with)


def _time_value(t) -> float:
    """The numeric value of the context's time, for a source whose output depends on it only."""
    if isinstance(t, AutoDiffXd):
        if np.any(t.derivatives() != 0.0):
            raise ModelError(
                "time: expected a time without a gradient for DesiredTrajectorySource "
                "(its output is a trajectory sample; derivatives with respect to time are not "
                f"propagated), found one with derivatives {t.derivatives().tolist()}"
            )
        return t.value()
    if isinstance(t, Expression):
        if not t.GetVariables().empty():
            raise ModelError(
                "time: expected a constant time for DesiredTrajectorySource (a trajectory is "
                f"sampled, not expressed symbolically), found the Expression {t}"
            )
        return float(t.Evaluate())
    return float(t)


@TemplateSystem.define("DesiredTrajectorySource_")
def DesiredTrajectorySource_(T):  # noqa: N802 (Drake's template naming)
    class DesiredTrajectorySource(LeafSystem_[T]):
        """Outputs the desired pose trajectory at the context's time (see the module
        docstring).

        ``DesiredTrajectorySource(trajectory)`` with a qverify ``Trajectory`` or a Drake
        ``PiecewisePose``; or ``DesiredTrajectorySource(position=..., orientation=...)`` with
        Drake's ``PiecewisePolynomial`` and ``PiecewiseQuaternionSlerp``. ``align_with``
        (wxyz) fixes the sign of a Drake trajectory's quaternion.
        """

        def _construct(
            self,
            trajectory: Trajectory | PiecewisePose | None = None,
            *,
            position: PiecewisePolynomial | None = None,
            orientation: PiecewiseQuaternionSlerp | None = None,
            align_with: np.ndarray | None = None,
            converter=None,
        ) -> None:
            LeafSystem_[T].__init__(self, converter)
            self._arguments = dict(
                trajectory=trajectory, position=position, orientation=orientation,
                align_with=align_with,
            )  # fmt: skip
            if isinstance(trajectory, Trajectory):
                if position is not None or orientation is not None or align_with is not None:
                    raise ModelError(
                        "position, orientation, align_with: expected none with a qverify "
                        "Trajectory (it carries its own continuous quaternion), found some"
                    )
                self.trajectory = trajectory
                self._sample = trajectory.sample
                # Geodesic segments under the quintic law: one compiled call per time.
                self._compiled = desired_pack(trajectory)
            else:
                self._compiled = None
                self.trajectory = desired_from_drake(
                    trajectory, position=position, orientation=orientation, align_with=align_with
                )
                self._sample = self.trajectory.sample
            # The 19-vector is computed once per time (the port's own cache); the named ports
            # slice it.
            sample = self._sample
            if T is not float:

                def calc(context, output) -> None:
                    values = sample(_time_value(context.get_time()))
                    output.SetFromVector(np.array([T(v) for v in values], dtype=object))

            elif self._compiled is not None:
                boundaries, segments, rest = self._compiled

                def calc(context, output) -> None:  # the hot path: prebound, one compiled call
                    desired_state_into(
                        context.get_time(), boundaries, segments, rest, output.get_mutable_value()
                    )

            else:

                def calc(context, output) -> None:
                    output.SetFromVector(sample(context.get_time()))

            self._desired_port = self.DeclareVectorOutputPort(
                "desired_state",
                BasicVector(DESIRED_SIZE) if T is float else DESIRED_SIZE,
                calc,
                {self.time_ticket()},
            )
            for name, rows in DESIRED_LAYOUT.items():
                self.DeclareVectorOutputPort(
                    name,
                    rows.stop - rows.start,
                    lambda context, output, rows=rows: output.SetFromVector(
                        self._desired_port.Eval(context)[rows]
                    ),
                    {self.time_ticket()},
                )

        def _construct_copy(self, other, converter=None) -> None:
            DesiredTrajectorySource._construct(self, converter=converter, **other._arguments)

        def get_output_port_desired_state(self):
            """The 19-vector ``[p_d, p_d_dot, p_d_ddot, xi_d, w_d, w_d_dot]``."""
            return self._desired_port

    return DesiredTrajectorySource


DesiredTrajectorySource = DesiredTrajectorySource_[None]
