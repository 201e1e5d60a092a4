"""A LeafSystem that plays a :class:`qverify.trajectory.Trajectory`.

Output ``desired_state`` is the 19-vector ``[p_d, p_d_dot, p_d_ddot, xi_d, w_d, w_d_dot]``
(xi wxyz, w in the base frame); the same quantities are also on ports named after them.
The trajectory is evaluated once per context time and shared by every port.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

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


class DesiredTrajectorySource(LeafSystem):
    """Outputs the desired pose trajectory at the context's time (see the module docstring)."""

    def __init__(self, trajectory: Trajectory) -> None:
        super().__init__()
        self.trajectory = trajectory
        self._sample_cache = self.DeclareCacheEntry(
            "desired_sample",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(np.zeros(DESIRED_SIZE)),
                calc=self._CalcSample,
            ),
            {self.time_ticket()},
        )
        self.DeclareVectorOutputPort(
            "desired_state",
            BasicVector(DESIRED_SIZE),
            self._CalcDesiredState,
            {self.time_ticket()},
        )
        for name, rows in DESIRED_LAYOUT.items():
            self.DeclareVectorOutputPort(
                name,
                BasicVector(rows.stop - rows.start),
                lambda context, output, rows=rows: output.SetFromVector(
                    self._sample_cache.Eval(context)[rows]
                ),
                {self.time_ticket()},
            )

    def _CalcSample(self, context, value) -> None:  # noqa: N802 (Drake callback naming)
        value.set_value(self.trajectory.sample(context.get_time()))

    def _CalcDesiredState(self, context, output) -> None:  # noqa: N802
        output.SetFromVector(self._sample_cache.Eval(context))
