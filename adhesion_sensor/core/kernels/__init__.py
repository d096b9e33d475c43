"""Per-sample equations of the estimators as scalar loops over (samples, axles), compiled.

The one implementation of each estimator's step, the shared start-up, the peak-flag signals,
the peak flag, the divergence watch, the input gate, the encoder watch and the blend, one module
per job (``compile``: numba and its cache; ``layout``: state rows and vectors; ``start``,
``smo``, ``baselines``, ``flag``, ``watch``, ``gate``, ``encoder``, ``blend``; ``run``: an
estimator over a block). State lives in 2-D float arrays, one row per variable (the ``*_ROWS``
names of ``layout``), one column per axle; booleans are 0/1. This face hands on every name, so
callers write ``kernels.X1`` or ``kernels.estimator_run``.
"""

from adhesion_sensor.core.kernels.baselines import *  # noqa: F403
from adhesion_sensor.core.kernels.blend import *  # noqa: F403
from adhesion_sensor.core.kernels.compile import COMPILED, jit, jit_calling  # noqa: F401
from adhesion_sensor.core.kernels.encoder import *  # noqa: F403
from adhesion_sensor.core.kernels.flag import *  # noqa: F403
from adhesion_sensor.core.kernels.gate import *  # noqa: F403
from adhesion_sensor.core.kernels.layout import *  # noqa: F403
from adhesion_sensor.core.kernels.run import *  # noqa: F403
from adhesion_sensor.core.kernels.smo import *  # noqa: F403
from adhesion_sensor.core.kernels.start import *  # noqa: F403
from adhesion_sensor.core.kernels.watch import *  # noqa: F403
