"""Honest error bars: the mean of a time series with its standard error, the correlation
time counted (pymbar's statistical inefficiency).  A room of its own below everything that
measures, so that the fits of the body forces and the walls and the observables share it.
"""

from __future__ import annotations

import contextlib
import io
import math
import warnings
from dataclasses import dataclass

import numpy as np

from .errors import InputError

__all__ = ["Estimate", "estimate"]


@dataclass(frozen=True)
class Estimate:
    """A time average with its standard error and the statistical inefficiency g it used."""

    mean: float
    stderr: float
    inefficiency: float
    n_samples: int


def _timeseries():
    # pymbar prints a banner about JAX on import; keep the CLI's output clean
    sink = io.StringIO()
    with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            from pymbar import timeseries
    return timeseries


def estimate(samples) -> Estimate:
    """Mean and standard error sqrt(g · var / n), g = 1 + 2τ from pymbar's timeseries."""
    x = np.asarray(samples, dtype=float)
    n = len(x)
    if n < 2:
        raise InputError("an error estimate needs at least 2 samples; run more steps")
    if np.ptp(x) == 0.0:
        return Estimate(float(x[0]), 0.0, 1.0, n)
    timeseries = _timeseries()
    sink = io.StringIO()
    with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
        g = float(timeseries.statistical_inefficiency(x, fft=False))
    return Estimate(float(x.mean()), math.sqrt(g * x.var(ddof=1) / n), g, n)
