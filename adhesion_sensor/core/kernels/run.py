"""Any estimator over a block of samples: its per-axle step, the peak flag on converged axles
and the divergence watch, in one compiled loop."""

from __future__ import annotations

import numpy as np

from adhesion_sensor.core.kernels.baselines import baseline_axle, baseline_hold
from adhesion_sensor.core.kernels.compile import jit
from adhesion_sensor.core.kernels.flag import peak_axle, reset_flag
from adhesion_sensor.core.kernels.layout import (
    ACCEL,
    CONVERGED,
    DIVERGED,
    FLAG,
    MU,
    MU_DOT,
    OUT_ROWS,
    PEAK,
    RESIDUAL,
    SMO_IMPLICIT,
    TORQUE_RATE,
    TORQUE_SURGE,
)
from adhesion_sensor.core.kernels.smo import smo_axle, smo_hold, smo_implicit_axle
from adhesion_sensor.core.kernels.start import reset_start
from adhesion_sensor.core.kernels.watch import diverged


@jit
def estimator_run(observer, flag, watch, samples, out):
    """The estimator ``observer`` (a ``layout.Observer``: its kind in ``ESTIMATOR_KINDS``, its
    state, the shared start-up and flag signals, the gains ``GAINS``) and, if ``flag.on``,
    the peak flag (``layout.Flag``) on converged axles, over a block of ``samples``
    (``layout.Samples``, (m, n)); out (m, len(OUT_ROWS), n). An axle whose residual diverges
    (``diverged`` with the ``layout.Watch``) is reset: not converged, no flag, DIVERGED set on
    that sample."""
    kind, s, base, g = observer
    f, c, with_flag = flag
    over, bound, needed = watch
    theta, torque, dt, active = samples
    m, n = theta.shape
    row = np.empty(len(OUT_ROWS))
    work = np.empty((3, 4, 4))
    smo = kind <= SMO_IMPLICIT
    implicit = kind == SMO_IMPLICIT
    for k in range(m):
        for i in range(n):
            if active[k, i] and smo and implicit:
                smo_implicit_axle(s, base, g, i, theta[k, i], torque[k, i], dt[k, i], row)
            elif active[k, i] and smo:
                smo_axle(s, base, g, i, theta[k, i], torque[k, i], dt[k, i], row)
            elif active[k, i]:
                baseline_axle(kind, s, base, g, i, theta[k, i], torque[k, i], dt[k, i], work,
                              row)
            elif smo:
                smo_hold(s, base, g, i, implicit, row)
            else:
                baseline_hold(kind, s, base, g, i, row)
            if with_flag:
                if active[k, i] and row[CONVERGED] == 1.0:
                    peak_axle(f, c, i, row[MU], row[MU_DOT], row[ACCEL], row[TORQUE_RATE],
                              row[TORQUE_SURGE], torque[k, i], dt[k, i])
                row[PEAK] = 1.0 if f[FLAG, i] == 1.0 and row[CONVERGED] == 1.0 else 0.0
            else:
                row[PEAK] = 0.0
            row[DIVERGED] = 0.0
            if active[k, i] and diverged(over, i, row[RESIDUAL], bound, needed):
                reset_start(base, i)
                if with_flag:
                    reset_flag(f, i)
                row[CONVERGED] = row[PEAK] = 0.0
                row[DIVERGED] = 1.0
            for r in range(len(OUT_ROWS)):
                out[k, r, i] = row[r]
