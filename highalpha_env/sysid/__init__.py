"""Model vs measurements: compare, see where it fails, find the missing effect, add it.

=================  ==============================================================
module             contents
=================  ==============================================================
:mod:`.data`       CSV loading and checks (:func:`load_csv`), α groups, noise floor
:mod:`.effects`    the named effects and :class:`ModelSpec`
:mod:`.fit`        per-group fits (:func:`fit`), Fourier derivatives, eq. (5)
:mod:`.diagnose`   the criterion, evidence, :func:`diagnose`, :func:`explain`
:mod:`.model`      :class:`FittedAero`, a fit as an AeroModel
:mod:`.report`     figures, ``report.md``, rerun recordings
:mod:`.synth`      synthetic forced oscillations with hidden effects (tests, tutorial)
:mod:`.calibrate`  false-discovery calibration on data with nothing missing
=================  ==============================================================
"""

from .data import MeasurementError, Measurements, load_csv, noise_floor, write_csv
from .diagnose import Diagnosis, Explanation, diagnose, explain
from .effects import EFFECT_ORDER, EFFECTS, ModelSpec
from .fit import FitError, FitResult, fit, fourier_derivatives, two_step_regression
from .model import FallbackWarning, FittedAero

__all__ = ["load_csv", "write_csv", "Measurements", "MeasurementError", "noise_floor", "ModelSpec", "EFFECTS",
           "EFFECT_ORDER", "fit", "FitResult", "FitError", "fourier_derivatives", "two_step_regression",
           "diagnose", "explain", "Diagnosis", "Explanation", "FittedAero", "FallbackWarning"]
