"""Calibration and inference on the runs: the searches over the factor box and what the runs say
about the calibrated parameters.

- :mod:`.calibrate` -- ``invert``: eq. 7 minimised on a trained surrogate (paper Table 6).
- :mod:`.sequential` -- ``SequentialPlanner``: start design, then GP + expected improvement.
- :mod:`.posterior` -- ``posterior``: the posterior of the factors (emcee on the GP of ln Y).
- :mod:`.reach` -- ``diagnose_reach``: which response the box cannot reach, which factor to move.
- :mod:`.advisor` -- ``advise``: the expected interval reduction of an extra test series.
- :mod:`.loggp` -- shared pieces: ``Box`` (factor coding), ``LogResponseGP`` (GP of ln Y).
- :mod:`.text` -- labels, units and numbers in words; the posterior's sentences.
- :mod:`.plots` -- the posterior's corner plot (matplotlib).

Submodules are imported on use (scikit-learn, emcee and matplotlib are slow to import).
"""
