"""Design of experiments and the statistics of screening, as the paper's Design-Expert steps.

- :mod:`.designs` -- Factor, Design; Plackett-Burman, full factorial, LHS, Sobol, CCD, Box-Behnken.
- :mod:`.anova` -- screening_anova -> ScreeningResult (Design-Expert's table, paper Table 3).
- :mod:`.ascent` -- steepest_ascent_path -> AscentPlan; choose_range -> AscentResult (Tables 4-5).
- :mod:`.objective` -- relative_error, weighted_relative_error (paper eq. 7).
- :mod:`.coding` -- geometric_coded, geometric_natural (log-scale factor coding).
- :mod:`.plots` -- Pareto chart of standardized effects, ascent step-error plot.

Submodules are imported on use (statsmodels and matplotlib are slow to import).
"""
