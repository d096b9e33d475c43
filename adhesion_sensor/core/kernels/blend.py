"""The blend of the flag's observer with the encoder-matched one for mu and T_L (gains
rule 6)."""

from __future__ import annotations

import math

from adhesion_sensor.core.kernels.compile import jit
from adhesion_sensor.core.kernels.layout import CONVERGED, MU, OUT_LOAD

#: Blend of the two observers' mu (``take_matched``): rows; the bands in RMS differences of the
#: low-passed and of the raw difference; the time constants [s] of the low pass and of the RMS;
#: the samples of plain mean before the RMS is clipped
BLEND_ROWS = ("blend_samples", "blend_variance", "blend_lowpass", "blend_lowpass_variance")
BLEND_SAMPLES, BLEND_VARIANCE, BLEND_LOWPASS, BLEND_LOWPASS_VARIANCE = range(4)
BLEND_LOWPASS_BAND = 3.0
BLEND_BAND = 4.0
BLEND_LOWPASS_TIME = 0.08
BLEND_TIME = 1.0
BLEND_YOUNG = 20


@jit
def beyond_band(x, variance, band):
    """0 while |x| is within ``band`` RMS (sqrt(variance)), rising to 1 at twice that."""
    width = band * math.sqrt(variance)
    return 1.0 if width == 0.0 else min(max((abs(x) - width) / width, 0.0), 1.0)


@jit
def mean_square(mean, x, weight, clip):
    """A running mean of x^2 (``weight`` of the new sample), x^2 clipped at 9 times the mean
    if ``clip``, so that a transient barely raises it."""
    square = min(x * x, 9.0 * mean) if clip else x * x
    return mean + weight * (square - mean)


@jit
def take_matched(out, matched, blend, dt, faster):
    """Blend the encoder-matched observer's mu and T_L (rows MU, OUT_LOAD of ``matched``) with
    the outputs ``out`` of the omega_o observer (both (m, len(OUT_ROWS), n); dt (m, n) [s])
    into ``out`` where both have converged. Of the two, the slower (the matched one unless
    ``faster``) is the quieter: the output is it plus w d, d = faster mu - slower mu. w = 0
    while d looks like noise (steady running: the quiet estimate) and rises to 1 (the fast
    one) on a lead of the faster estimate: a lasting one (d low-passed over
    BLEND_LOWPASS_TIME beyond BLEND_LOWPASS_BAND of its RMS) or a sudden one (d beyond
    BLEND_BAND of its RMS: a torque cut), full at twice the band. Each RMS is a running mean
    of the square from the first sample at which the two observers differ (before the
    encoder is learnt they are the same): a plain mean at first, then exponential over
    BLEND_TIME with the square clipped at 9 times the mean after BLEND_YOUNG samples."""
    for k in range(out.shape[0]):
        for i in range(out.shape[2]):
            if matched[k, CONVERGED, i] != 1.0 or out[k, CONVERGED, i] != 1.0:
                continue
            if not faster:               # the matched observer is the quiet one
                for row in (MU, OUT_LOAD):
                    value = out[k, row, i]
                    out[k, row, i] = matched[k, row, i]
                    matched[k, row, i] = value
            d = matched[k, MU, i] - out[k, MU, i]
            if blend[BLEND_SAMPLES, i] == 0.0:
                if d == 0.0:
                    continue             # not parted yet: nothing to blend
                blend[BLEND_LOWPASS, i] = d
            else:
                blend[BLEND_LOWPASS, i] += (1.0 - math.exp(-dt[k, i] / BLEND_LOWPASS_TIME)) * (
                    d - blend[BLEND_LOWPASS, i])
            blend[BLEND_SAMPLES, i] += 1.0
            weight = max(1.0 / blend[BLEND_SAMPLES, i], min(dt[k, i] / BLEND_TIME, 1.0))
            clip = blend[BLEND_SAMPLES, i] > BLEND_YOUNG
            blend[BLEND_VARIANCE, i] = mean_square(blend[BLEND_VARIANCE, i], d, weight, clip)
            blend[BLEND_LOWPASS_VARIANCE, i] = mean_square(
                blend[BLEND_LOWPASS_VARIANCE, i], blend[BLEND_LOWPASS, i], weight, clip)
            w = max(beyond_band(d, blend[BLEND_VARIANCE, i], BLEND_BAND),
                    beyond_band(blend[BLEND_LOWPASS, i], blend[BLEND_LOWPASS_VARIANCE, i],
                                BLEND_LOWPASS_BAND))
            out[k, MU, i] += w * d
            out[k, OUT_LOAD, i] += w * (matched[k, OUT_LOAD, i] - out[k, OUT_LOAD, i])
