"""The simulated Pepper study (an application of the library): ``simsensors study pepper``.

:mod:`.study` captures the whiteboard with Pepper's Xtion behind its lens cover and the monocular estimator,
fuses them (:mod:`simsensors.fusion`) and measures each method; :mod:`.report` writes the figures and
``report.html`` beside the published values.
"""
from __future__ import annotations

from .study import PepperConfig, run_pepper_study

__all__ = ["PepperConfig", "run_pepper_study"]
